"""A simulation's whole state, to save, load and resume (``Simulation.get_state`` / ``set_state``).

A :class:`State` has three parts:

* ``fields``: every per-particle field the particles' registry marks ``saved``
  (``particles.fields``, docs/decisions/field-registry.md), live rows only, by name: x, v, m,
  r, h, level, pid, then the solver's, the adaptivity's, a held saliency, vip-tsp's pause
  marks, a user's field. The run's particle files (``Particles.numpy``) are its ``snapshot``
  subset, the eval's checkpoint the whole of it.
* ``host``: each component's host-side state (counters, clocks, running scales, random
  generators), a JSON document by component (``simulation``, ``particles``, ``solver``,
  ``emitters``, ``clock``, ``adaptivity``, ``saliency``, ``temporal``).
* ``arrays``: the Taichi data that is not per particle but carries over a frame: the solver's
  neighbour lists and cells while they are reused by the next frame, vip-tsp's coarse grids,
  a pending blend.

``config`` is the manifest's ``config`` section (``Simulation.describe``), so that a state file
is enough to rebuild the simulation (``Simulation.from_state``). Restored into a simulation of
the same configuration, a state gives the bits of the run that never stopped
(tests/test_state.py, every method, vip-tsp on the model clock). The file is one ``.npz``
written atomically; an older eval checkpoint (x, v, level, time, frame) loads as a partial
state, which only ``load_state`` (a conversion) accepts.
"""
from __future__ import annotations  # no Taichi kernels in this module

import json
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .config import ConfigError

STATE_FORMAT = 1


def _encode(o):
    """JSON with numpy scalars kept as their type (a float32 scale stays float32 on reload)."""
    if isinstance(o, np.generic):
        return {"__np__": o.dtype.str, "v": o.item()}
    if isinstance(o, dict):
        return {str(k): _encode(v) for k, v in o.items()}
    if isinstance(o, (list, tuple)):
        return [_encode(v) for v in o]
    if isinstance(o, np.ndarray):
        return {"__nd__": o.dtype.str, "v": o.tolist()}
    if isinstance(o, Path):
        return str(o)
    return o


def _decode(o):
    if isinstance(o, dict):
        if "__np__" in o and set(o) == {"__np__", "v"}:
            return np.dtype(o["__np__"]).type(o["v"])
        if "__nd__" in o and set(o) == {"__nd__", "v"}:
            return np.asarray(o["v"], dtype=np.dtype(o["__nd__"]))
        return {k: _decode(v) for k, v in o.items()}
    if isinstance(o, list):
        return [_decode(v) for v in o]
    return o


@dataclass
class State:
    """One simulation's state (module doc). ``complete`` is False for a partial state (an old
    eval checkpoint: x, v, level, time and frame only)."""

    fields: dict[str, np.ndarray]
    host: dict = field(default_factory=dict)
    arrays: dict[str, np.ndarray] = field(default_factory=dict)
    config: dict | None = None
    complete: bool = True

    @property
    def time(self) -> float:
        return float(self.host.get("simulation", {}).get("time", 0.0))

    @property
    def frame(self) -> int:
        return int(self.host.get("simulation", {}).get("frame", 0))

    @property
    def n(self) -> int:
        return len(self.fields["x"])

    def particles(self, names=("x", "v", "level")) -> dict[str, np.ndarray]:
        """The per-particle arrays ``names`` (what ``Simulation.load_state`` converts)."""
        missing = [k for k in names if k not in self.fields]
        if missing:
            raise ConfigError(f"state: missing per-particle field {missing[0]!r}")
        return {k: self.fields[k] for k in names}

    # ------------------------------------------------------------------ files
    def save(self, path) -> Path:
        """Write the state to ``path`` (.npz), atomically: a reader never sees half a file."""
        from .io.atomic import write_atomic
        path = Path(path)
        meta = {"format": STATE_FORMAT, "complete": self.complete, "host": _encode(self.host),
                "config": self.config, "fields": list(self.fields), "arrays": list(self.arrays)}
        data = {f"p.{k}": np.asarray(v) for k, v in self.fields.items()}
        data.update({f"a.{k}": np.asarray(v) for k, v in self.arrays.items()})
        data["meta"] = np.frombuffer(json.dumps(meta, default=str).encode(), np.uint8)

        def w(tmp):
            with open(tmp, "wb") as f:
                np.savez_compressed(f, **data)
        write_atomic(path, w)
        return path

    @classmethod
    def load(cls, path) -> State:
        """Read a state file (or an older eval checkpoint, as a partial state). A file that is
        neither gets a one-line ConfigError."""
        path = Path(path)
        try:
            z = np.load(path, allow_pickle=False)
        except (OSError, ValueError) as err:
            raise ConfigError(f"state: cannot read {path} ({err.__class__.__name__}: expected a .npz state file)") from None
        with z:
            keys = set(z.files)
            if "meta" not in keys:
                if {"x", "v", "level"} <= keys:          # an eval checkpoint before state files
                    host = {"simulation": {"time": float(z["time"]) if "time" in keys else 0.0,
                                           "frame": int(z["frame"]) if "frame" in keys else 0}}
                    return cls({k: z[k] for k in ("x", "v", "level")}, host, complete=False)
                raise ConfigError(f"state: {path} has no 'meta' entry (expected a vipfluid state file)")
            meta = json.loads(bytes(z["meta"]).decode())
            if meta.get("format") != STATE_FORMAT:
                raise ConfigError(f"state: {path} is format {meta.get('format')!r}, this version reads {STATE_FORMAT}")
            fields = {k: z[f"p.{k}"] for k in meta["fields"]}
            arrays = {k: z[f"a.{k}"] for k in meta["arrays"]}
        return cls(fields, _decode(meta["host"]), arrays, meta.get("config"), bool(meta.get("complete", True)))

