"""Gaze sources: where the eye is and where it looks, per frame (paper Sec. 3.1, Fig. 2).

Every source answers :meth:`GazeSource.sample` with a :class:`GazeSample` for a time ``t`` (s)
and a camera (the head pose; a scripted camera path can feed a different camera every frame).
Conventions are the renderer's (``vipfluid.render.camera``):

- world space in metres, y up; the camera basis is (right, up, forward);
- *normalised image coordinates* (u, v): u = pixel x / width to the right, v = pixel y / height
  downwards, origin at the top-left corner of the image; (0.5, 0.5) is the image centre. This is
  the ``gaze`` argument of ``Renderer.render``;
- a *head-relative direction* (dx, dy, dz) is given in the camera's (right, up, forward) frame, so
  (0, 0, 1) is straight ahead.

Sources: :class:`CenterGaze` (the camera's look-at point), :class:`FixedGaze` (a world point),
:class:`PathGaze` (timed targets with saccades and smooth pursuit, TOML or JSON),
:class:`TraceGaze` (a CSV recording, see its docstring for the format) and :class:`MouseGaze`
(set by the viewer). :func:`gaze_from_spec` parses the CLI's ``--gaze``.
"""
from __future__ import annotations

import json
import math
import tomllib
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, field_validator

from ..config import ConfigError, validate


# ----------------------------------------------------------------------------------------------
# geometry helpers (numpy, float64)
def _unit(v, what: str = "direction") -> np.ndarray:
    v = np.asarray(v, np.float64).reshape(3)
    n = float(np.linalg.norm(v))
    if not np.isfinite(n) or n < 1e-12:
        raise ConfigError(f"{what}: expected a non-zero finite 3-vector, got {v.tolist()}")
    return v / n


def uv_to_direction(camera, uv, eye=None) -> np.ndarray:
    """World-space unit direction (3,) of the ray through normalised image point ``uv`` = (u, v)
    (origin top-left, v down) of ``camera``; the same ray as ``Camera.project`` inverts. ``eye``
    is unused (rays of a pinhole eye only depend on the orientation) and kept for symmetry."""
    r, u, f = camera.basis()
    px = float(uv[0]) * camera.width
    py = float(uv[1]) * camera.height
    fp = camera.focal_px
    d = r * (px - 0.5 * camera.width) / fp - u * (py - 0.5 * camera.height) / fp + f
    return d / np.linalg.norm(d)


def direction_to_uv(camera, direction) -> np.ndarray | None:
    """Normalised image coordinates (2,) where the world direction ``direction`` meets the image
    of ``camera`` (may lie outside [0, 1]); None when it points behind the camera."""
    r, u, f = camera.basis()
    d = np.asarray(direction, np.float64)
    z = float(d @ f)
    if z <= 1e-9:
        return None
    fp = camera.focal_px
    px = 0.5 * camera.width + fp * float(d @ r) / z
    py = 0.5 * camera.height - fp * float(d @ u) / z
    return np.array([px / camera.width, py / camera.height])


def head_to_world(camera, d_head) -> np.ndarray:
    """Head-relative direction (right, up, forward components) to a world unit vector."""
    r, u, f = camera.basis()
    d = np.asarray(d_head, np.float64)
    return _unit(d[0] * r + d[1] * u + d[2] * f)


@dataclass(frozen=True)
class GazeSample:
    """Gaze of one frame.

    - ``t``: time (s);
    - ``eye``: (3,) float64 world position of the (mono / cyclopean) eye, the camera's eye (m);
    - ``direction``: (3,) float64 world-space unit gaze direction g (paper Eq. 3);
    - ``uv``: (2,) normalised image coordinates of the gaze point (origin top-left, v down;
      outside [0, 1] when looking off-screen), or None when the gaze points behind the camera;
    - ``point``: (3,) world fixation point when the source knows one (fixed, path), else None.
    """

    t: float
    eye: np.ndarray
    direction: np.ndarray
    uv: np.ndarray | None
    point: np.ndarray | None = None

    def per_eye(self, camera, stereo: bool = False, ipd: float = 0.064) -> list[tuple[np.ndarray, np.ndarray]]:
        """(eye position, unit direction) per rendered eye, left first. With a known fixation
        point both eyes converge on it (vergence); otherwise their gaze is parallel."""
        out = []
        for e in camera.eye_positions(stereo, ipd):
            if self.point is not None and np.linalg.norm(self.point - e) > 1e-9:
                out.append((e, _unit(self.point - e)))
            else:
                out.append((e, self.direction.copy()))
        return out

    def overlay(self, camera, stereo: bool = False, ipd: float = 0.064):
        """The renderer's ``gaze`` argument: (u, v), or ((uL, vL), (uR, vR)) in stereo; None when
        the gaze points behind the camera."""
        uvs = []
        for _eye, d in self.per_eye(camera, stereo, ipd):
            uv = direction_to_uv(camera, d)
            if uv is None:
                return None
            uvs.append(tuple(float(c) for c in uv))
        return uvs[0] if not stereo else (uvs[0], uvs[1])


def _sample_towards(t: float, camera, point) -> GazeSample:
    eye = np.asarray(camera.eye, np.float64)
    p = np.asarray(point, np.float64)
    # looking at one's own eye: fall back to the camera axis
    d = camera.basis()[2] if np.linalg.norm(p - eye) < 1e-9 else _unit(p - eye)
    return GazeSample(float(t), eye, d, direction_to_uv(camera, d), p)


def _sample_direction(t: float, camera, d_world) -> GazeSample:
    eye = np.asarray(camera.eye, np.float64)
    d = _unit(d_world)
    return GazeSample(float(t), eye, d, direction_to_uv(camera, d), None)


# ----------------------------------------------------------------------------------------------
class GazeSource:
    """Base class: ``sample(t, camera=None)``; ``camera`` defaults to the one given at
    construction (the head pose; pass the current camera when it moves)."""

    def __init__(self, camera=None):
        self.camera = camera

    def _cam(self, camera):
        cam = camera if camera is not None else self.camera
        if cam is None:
            raise ValueError(f"{type(self).__name__}.sample: no camera given (head pose)")
        return cam

    def sample(self, t: float, camera=None) -> GazeSample:  # pragma: no cover - abstract
        raise NotImplementedError

    def describe(self) -> dict:
        """What the source is, for a run's manifest (a trace adds its sample and gap counts)."""
        return {"source": type(self).__name__}


class CenterGaze(GazeSource):
    """Looks at the camera's look-at point (the default ``--gaze center``); follows the camera."""

    def sample(self, t: float, camera=None) -> GazeSample:
        cam = self._cam(camera)
        return _sample_towards(t, cam, cam.look_at)


class FixedGaze(GazeSource):
    """Fixates one world point ``point`` (3,) (m) for ever."""

    def __init__(self, point, camera=None):
        super().__init__(camera)
        p = np.asarray(point, np.float64).reshape(-1)
        if p.shape != (3,) or not np.all(np.isfinite(p)):
            raise ConfigError(f"gaze fixed: expected a finite point x,y,z, got {np.asarray(point).tolist()}")
        self.point = p

    def sample(self, t: float, camera=None) -> GazeSample:
        return _sample_towards(t, self._cam(camera), self.point)


class MouseGaze(GazeSource):
    """Gaze set by the viewer from the mouse: :meth:`set` takes normalised image coordinates
    (u, v) (origin top-left); the gaze is the camera ray through that point. Starts at the centre."""

    def __init__(self, camera=None, uv=(0.5, 0.5)):
        super().__init__(camera)
        self.uv = (0.5, 0.5)
        self.set(*uv)

    def set(self, u: float, v: float) -> None:
        if not (math.isfinite(u) and math.isfinite(v)):
            raise ValueError(f"mouse gaze: expected finite (u, v), got ({u}, {v})")
        self.uv = (float(u), float(v))

    def set_pixel(self, x: float, y: float, camera=None) -> None:
        """Set from window pixel coordinates (x right, y down) of ``camera``'s image."""
        cam = self._cam(camera)
        self.set(x / cam.width, y / cam.height)

    def sample(self, t: float, camera=None) -> GazeSample:
        cam = self._cam(camera)
        d = uv_to_direction(cam, self.uv)
        return GazeSample(float(t), np.asarray(cam.eye, np.float64), d, np.array(self.uv, np.float64), None)


# ----------------------------------------------------------------------------------------------
# scripted path
class PathTarget(BaseModel):
    """One timed target of a gaze path: reached at ``t`` (s), by a ``saccade`` (the gaze stays on
    the previous target until t, then jumps) or by smooth ``pursuit`` (the gaze moves at constant
    velocity from the previous target, reached at the previous t, to this one)."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    t: Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
    target: tuple[Annotated[float, Field(allow_inf_nan=False)], Annotated[float, Field(allow_inf_nan=False)],
                  Annotated[float, Field(allow_inf_nan=False)]]
    mode: Literal["saccade", "pursuit"] = "saccade"


class PathFile(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)

    targets: list[PathTarget] = Field(min_length=1)

    @field_validator("targets")
    @classmethod
    def _increasing(cls, v):
        for k in range(1, len(v)):
            if not v[k].t > v[k - 1].t:
                raise ValueError(f"targets[{k}].t = {v[k].t} must be greater than targets[{k - 1}].t = {v[k - 1].t}")
        return v


class PathGaze(GazeSource):
    """Scripted fixations and smooth pursuit between timed world-space targets.

    File format (TOML, or JSON with the same keys; a JSON file may also be a bare list)::

        [[targets]]
        t = 0.0
        target = [0.5, 0.3, 0.5]
        [[targets]]
        t = 1.5
        target = [0.8, 0.3, 0.5]
        mode = "pursuit"      # or "saccade" (default)

    Times are strictly increasing (s); before the first target the gaze is on it, after the last
    it stays on the last. Saccades are instantaneous (they last 20-100 ms, 1-6 frames at 60 Hz,
    and vision is suppressed during them).
    """

    def __init__(self, targets: list[PathTarget] | list[dict], camera=None, source: str = "gaze path"):
        super().__init__(camera)
        data = {"targets": [t.model_dump() if isinstance(t, PathTarget) else t for t in targets]}
        self.path = validate(PathFile, data, source)
        self.times = np.array([p.t for p in self.path.targets], np.float64)
        self.points = np.array([p.target for p in self.path.targets], np.float64)
        self.modes = [p.mode for p in self.path.targets]

    @classmethod
    def from_file(cls, path, camera=None) -> PathGaze:
        path = Path(path)
        src = f"gaze path {path.name}"
        try:
            text = path.read_text()
        except OSError as err:
            raise ConfigError(f"{src}: cannot read file ({err.strerror})") from None
        if path.suffix.lower() == ".json":
            try:
                data = json.loads(text)
            except json.JSONDecodeError as err:
                raise ConfigError(f"{src} line {err.lineno}: invalid JSON ({err.msg})") from None
        else:
            try:
                data = tomllib.loads(text)
            except tomllib.TOMLDecodeError as err:
                raise ConfigError(f"{src}: invalid TOML ({err})") from None
        if isinstance(data, list):
            data = {"targets": data}
        if not isinstance(data, dict) or set(data) != {"targets"} or not isinstance(data["targets"], list):
            raise ConfigError(f"{src}: expected a list 'targets' of {{t, target, mode}} tables")
        return cls(data["targets"], camera, src)

    def point_at(self, t: float) -> np.ndarray:
        """World fixation point (3,) at time t (s)."""
        T, P = self.times, self.points
        if t <= T[0]:
            return P[0].copy()
        if t >= T[-1]:
            return P[-1].copy()
        k = int(np.searchsorted(T, t, side="right"))   # T[k-1] <= t < T[k]
        if self.modes[k] == "pursuit":
            w = (t - T[k - 1]) / (T[k] - T[k - 1])
            return (1.0 - w) * P[k - 1] + w * P[k]
        return P[k - 1].copy()                          # fixating the previous target until the saccade

    def sample(self, t: float, camera=None) -> GazeSample:
        return _sample_towards(t, self._cam(camera), self.point_at(float(t)))


# ----------------------------------------------------------------------------------------------
# recorded trace
_TRACE_HEADERS = {("t", "gx", "gy"): "image", ("t", "dx", "dy", "dz"): "direction"}


class TraceGaze(GazeSource):
    """A recorded gaze trace (CSV), interpolated linearly in time.

    Format: one header line, then one sample per line; blank lines and lines starting with ``#``
    are ignored (also before the header):

    - ``t,gx,gy``: time (s) and the gaze point in normalised image coordinates (gx right, gy
      down, origin at the top-left corner, (0.5, 0.5) = centre; values outside [0, 1] are
      off-screen gaze and allowed), as eye trackers in HMDs report it;
    - ``t,dx,dy,dz``: time (s) and a head-relative gaze direction in the camera's
      (right, up, forward) frame (need not be unit length, must not be zero).

    Times must be strictly increasing. Before the first / after the last sample the first / last
    one holds. Directions are interpolated by normalised linear interpolation. Both kinds are
    relative to the head (camera), so a moving camera carries the recorded gaze with it.

    Gaps: a sample whose time is a number but whose gaze fields are empty or NaN (a blink, a lost
    track, as eye-tracker exports write them: ``2.3083,,`` or ``2.3083,nan,nan``) holds the last
    valid gaze (the first valid one before any); ``gap_samples`` counts them
    (docs/decisions/gaze-gaps.md). Refused, with the line number: text that is not a number, an
    infinite value, a missing time, times that do not increase, a file with no valid sample.
    """

    def __init__(self, t, values, kind: str, camera=None, gap_samples: int = 0):
        super().__init__(camera)
        self.t = np.asarray(t, np.float64)
        self.values = np.asarray(values, np.float64)
        if kind not in ("image", "direction"):
            raise ValueError(f"kind: expected 'image' or 'direction', got {kind!r}")
        self.kind = kind
        self.gap_samples = int(gap_samples)     # samples with empty / NaN gaze, holding the last valid one

    def describe(self) -> dict:
        return {"source": type(self).__name__, "kind": self.kind, "samples": int(len(self.t)),
                "gap_samples": self.gap_samples,
                "duration_s": float(self.t[-1] - self.t[0]) if len(self.t) else 0.0}

    @classmethod
    def from_file(cls, path, camera=None) -> TraceGaze:
        path = Path(path)
        try:
            text = path.read_text()
        except OSError as err:
            raise ConfigError(f"gaze trace {path.name}: cannot read file ({err.strerror})") from None
        return cls.parse(text, path.name, camera)

    @classmethod
    def parse(cls, text: str, name: str = "trace", camera=None) -> TraceGaze:
        """Parse CSV ``text``; every bad line is refused with its (1-based) line number."""
        src = f"gaze trace {name}"
        kind, ncol, ts, vals = None, 0, [], []
        for lineno, raw in enumerate(text.splitlines(), start=1):
            line = raw.strip()
            if not line or line.startswith("#"):
                continue
            cells = [c.strip() for c in line.split(",")]
            if kind is None:
                key = tuple(c.lower() for c in cells)
                if key not in _TRACE_HEADERS:
                    raise ConfigError(f"{src} line {lineno}: expected the header 't,gx,gy' or 't,dx,dy,dz', got {line!r}")
                kind, ncol = _TRACE_HEADERS[key], len(key)
                continue
            want = "t,gx,gy" if kind == "image" else "t,dx,dy,dz"
            if len(cells) != ncol:
                raise ConfigError(f"{src} line {lineno}: expected {ncol} numbers {want}, got {line!r}")
            try:
                t = float(cells[0])
                gaze = [None if c == "" else float(c) for c in cells[1:]]
            except ValueError:
                raise ConfigError(f"{src} line {lineno}: expected {ncol} numbers {want}, got {line!r} (in a gap "
                                  f"the gaze fields may be empty or NaN, the time may not)") from None
            if not math.isfinite(t) or any(g is not None and math.isinf(g) for g in gaze):
                raise ConfigError(f"{src} line {lineno}: expected finite numbers {want}, got {line!r}")
            gap = any(g is None or math.isnan(g) for g in gaze)      # a blink or a lost track
            if not gap and kind == "direction" and math.hypot(*gaze) < 1e-12:
                raise ConfigError(f"{src} line {lineno}: expected a non-zero direction dx,dy,dz, got {line!r}")
            if ts and not t > ts[-1]:
                raise ConfigError(f"{src} line {lineno}: time t = {t:g} s is not after the previous {ts[-1]:g} s "
                                  f"(times must be strictly increasing)")
            ts.append(t)
            vals.append(None if gap else gaze)
        if kind is None:
            raise ConfigError(f"{src}: empty file, expected the header 't,gx,gy' or 't,dx,dy,dz'")
        if not ts:
            raise ConfigError(f"{src}: no samples after the header")
        valid = [v for v in vals if v is not None]
        if not valid:
            raise ConfigError(f"{src}: no valid gaze sample (all {len(ts)} samples have empty or NaN gaze fields)")
        held, filled = valid[0], []          # a gap holds the last valid gaze (the first one before any)
        for v in vals:
            held = v if v is not None else held
            filled.append(held)
        return cls(ts, filled, kind, camera, gap_samples=len(vals) - len(valid))

    def value_at(self, t: float) -> np.ndarray:
        """Interpolated (gx, gy) or unit head-relative (dx, dy, dz) at time t (s)."""
        T, V = self.t, self.values
        out = np.array([np.interp(t, T, V[:, c]) for c in range(V.shape[1])])
        if self.kind == "direction":
            n = np.linalg.norm(out)
            if n < 1e-12:        # opposite directions at the two ends of an interval: keep the earlier
                k = max(int(np.searchsorted(T, t, side="right")) - 1, 0)
                out = V[k]
                n = np.linalg.norm(out)
            out = out / n
        return out

    def sample(self, t: float, camera=None) -> GazeSample:
        cam = self._cam(camera)
        val = self.value_at(float(t))
        if self.kind == "image":
            d = uv_to_direction(cam, val)
            return GazeSample(float(t), np.asarray(cam.eye, np.float64), d, val, None)
        return _sample_direction(t, cam, head_to_world(cam, val))


# ----------------------------------------------------------------------------------------------
GAZE_SPECS = "center | fixed:x,y,z | path:FILE | trace:FILE | mouse"


def gaze_from_spec(spec: str, camera=None) -> GazeSource:
    """Parse the CLI's ``--gaze`` value: ``center`` (default: the camera's look-at point),
    ``fixed:x,y,z`` (world point, m), ``path:FILE`` (TOML / JSON, :class:`PathGaze`),
    ``trace:FILE`` (CSV, :class:`TraceGaze`) or ``mouse`` (:class:`MouseGaze`, for the viewer).
    ``camera`` is the head pose used when ``sample`` is called without one."""
    s = (spec or "center").strip()
    kind, _, arg = s.partition(":")
    kind = kind.strip().lower()
    if kind == "center" and not arg:
        return CenterGaze(camera)
    if kind == "mouse" and not arg:
        return MouseGaze(camera)
    if kind == "fixed":
        parts = [p.strip() for p in arg.split(",")]
        try:
            xyz = [float(p) for p in parts]
        except ValueError:
            xyz = []
        if len(xyz) != 3 or not all(math.isfinite(c) for c in xyz):
            raise ConfigError(f"--gaze: expected fixed:x,y,z with three finite numbers (m), got {spec!r}")
        return FixedGaze(xyz, camera)
    if kind == "path" and arg:
        return PathGaze.from_file(arg, camera)
    if kind == "trace" and arg:
        return TraceGaze.from_file(arg, camera)
    raise ConfigError(f"--gaze: expected {GAZE_SPECS}, got {spec!r}")
