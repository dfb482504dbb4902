"""The interactive viewer: a ``ti.GUI`` window showing a live :class:`~vipfluid.Simulation`
through the SSF renderer, the mouse as the gaze point (docs/viewer.md).

``Viewer(options)`` builds the simulation and the window; :meth:`Viewer.run` loops until the
window is closed, ``q`` / Esc, ``--frames`` frames, or (headless) the end of the script. One
loop iteration (:meth:`Viewer.tick`):

    events -> controller -> (rebuild) -> step -> render the view -> readout -> show / save

The window is ``ti.GUI`` (X11 on Linux, works with every Taichi backend); ``headless=True``
opens it with ``show_gui=False``, which draws into an off-screen canvas (screenshots and
recordings still work), so it runs without a display. The key handling lives in
:class:`~vipfluid.viewer.controller.Controller`.

This module imports Taichi (through the renderer) but does not initialise it; :class:`Viewer`
calls :func:`vipfluid.backend.init`.
"""
from __future__ import annotations  # no Taichi kernels in this module

import contextlib
import logging
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ..config import ConfigError
from ..timing import ms_since
from .controller import (DEFAULT_N_STAR, HELP, SALIENCY_VIEW, VIEWS, Controller, ScriptEvent, parse_script,
                         window_to_eye_uv)

log = logging.getLogger("vipfluid")


@dataclass
class ViewerOptions:
    """What to show and how. ``scene``: a shipped scene name, a TOML path or a Scene;
    ``width`` x ``height``: pixels per eye (the window is twice as wide in stereo);
    ``record_dir``: where screenshots and recordings go; ``frames``: stop after this many
    displayed frames (None: run until closed, or to the end of the script when headless);
    ``reset``: ``restore`` (reset and method switches restore an in-memory checkpoint of each
    method's simulation, :mod:`vipfluid.viewer.checkpoint`: instant after the first time) or
    ``rebuild`` (a new Simulation every time: recompiles its kernels)."""

    scene: object = "single-dam"
    method: str = "vip"
    n_star: int | None = DEFAULT_N_STAR
    view: str = "shaded"
    stereo: bool = False
    arch: str = "cpu"
    threads: int | None = None
    width: int = 640
    height: int = 360
    seed: int = 0
    record_dir: Path = Path("vipfluid-view")
    fps: int = 60
    headless: bool = False
    frames: int | None = None
    script: str = ""
    saliency: dict = field(default_factory=dict)
    reset: str = "restore"


def method_cycle() -> tuple[list[str], frozenset[str]]:
    """Names of all methods in :data:`vipfluid.methods.METHODS` (the ``m`` key's cycle) and
    those that compute a saliency (policy ``vip``: the saliency view)."""
    from ..methods import METHODS
    names = list(METHODS)
    sal = frozenset(n for n, m in METHODS.items() if getattr(m, "policy", None) == "vip")
    return names, sal


def fmt(x, spec: str = ".2f") -> str:
    """A number for the readout; ``n/a`` when missing, NaN or infinite."""
    try:
        v = float(x)
    except (TypeError, ValueError):
        return "n/a"
    return format(v, spec) if math.isfinite(v) else "n/a"


def to_gui(img: np.ndarray) -> np.ndarray:
    """uint8 (H, W, 3) image, row 0 on top -> ``ti.GUI``'s (W, H, 3), j = 0 at the bottom."""
    return np.ascontiguousarray(img[::-1].transpose(1, 0, 2))


def from_gui(canvas: np.ndarray) -> np.ndarray:
    """``ti.GUI.get_image()`` (W, H, 4) float in [0, 1], y up -> uint8 (H, W, 3), row 0 on top."""
    a = np.clip(np.asarray(canvas)[..., :3], 0.0, 1.0)
    return np.ascontiguousarray((a * 255.0 + 0.5).astype(np.uint8).transpose(1, 0, 2)[::-1])


class Recorder:
    """Frames to ``DIR/frames/frame_NNNNN.png`` and ``DIR/video.mp4`` (written on :meth:`stop`)."""

    def __init__(self, out: Path, fps: int):
        from ..render.io import VideoWriter
        self.out = Path(out)
        (self.out / "frames").mkdir(parents=True, exist_ok=True)
        self.video = VideoWriter(self.out / "video.mp4", fps=fps)
        self.frames = 0

    def add(self, img: np.ndarray) -> None:
        from ..render.io import write_png
        write_png(self.out / "frames" / f"frame_{self.frames:05d}.png", img)
        self.video.append(img)
        self.frames += 1

    def stop(self) -> Path:
        self.video.close()
        return self.out

    def abort(self) -> None:
        self.video.abort()


def _next_free(folder: Path, stem: str, suffix: str = "") -> Path:
    k = 1
    while (folder / f"{stem}-{k:04d}{suffix}").exists():
        k += 1
    return folder / f"{stem}-{k:04d}{suffix}"


class Viewer:
    """The viewer. After construction: ``sim`` (the live Simulation), ``controller``,
    ``gui`` (the ``ti.GUI``), ``last_image`` (the last rendered frame, uint8 (H, W*eyes, 3),
    without the readout), ``last_stats`` (the last FrameStats), ``clock`` (the
    :class:`~vipfluid.temporal.FrameRateWindow` of displayed frame times that gives tau)."""

    def __init__(self, options: ViewerOptions | None = None, **kw):
        o = options or ViewerOptions(**kw)
        if options is not None and kw:
            raise TypeError("Viewer: pass either options or keyword arguments")
        o.record_dir = Path(o.record_dir)
        self.opts = o
        from ..scenes import Scene, load_scene
        self.scene = o.scene if isinstance(o.scene, Scene) else load_scene(o.scene)
        methods, sal = method_cycle()
        self.controller = Controller(methods, o.method, o.view, sal)   # validates method and view
        self.script: list[ScriptEvent] = parse_script(o.script)
        if o.reset not in ("restore", "rebuild"):
            raise ConfigError(f"reset: expected 'restore' or 'rebuild', got {o.reset!r}")
        if o.width < 16 or o.height < 16:
            raise ConfigError(f"width/height: expected at least 16 pixels, got {o.width} x {o.height}")
        if not o.headless and sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
            raise ConfigError("no display (DISPLAY is not set): run under xvfb-run, or pass --headless")
        from .. import backend
        from ..temporal import FrameRateWindow
        self.arch = backend.init(o.arch, threads=o.threads)
        self.clock = FrameRateWindow()
        self.eyes = 2 if o.stereo else 1
        self.res = (o.width * self.eyes, o.height)          # window (x, y)
        self._renderers: dict[str, object] = {}
        self.sim = None
        self.last_stats = None
        self.last_image: np.ndarray | None = None
        self.frames_shown = 0
        self.builds = 0
        self._skip_clock = True
        self._dirty = True
        self._recorder: Recorder | None = None
        self._shot_paths: list[Path] = []
        self.screenshots: list[Path] = []
        self.recordings: list[Path] = []
        self._wait = 0
        self._sims: dict[str, tuple[object, object]] = {}     # method -> (Simulation, Checkpoint or None)
        self.restores = 0
        self.frame_ms: list[float] = []    # displayed frames that stepped (not the first after a build)
        import taichi as ti
        self._ti = ti
        self.gui = ti.GUI(f"vipfluid view: {self.scene.name}", res=self.res, show_gui=not o.headless,
                          background_color=0x000000)
        if o.headless:
            self.gui.fps_limit = None
        self._activate()

    # ------------------------------------------------------------------ simulation
    def _activate(self) -> None:
        """Make the controller's method live, from its initial state: restore the checkpoint of
        a simulation built before (instant), or build one (its first frame compiles kernels)."""
        c = self.controller
        cached = self._sims.get(c.method)
        self.sim = None
        if cached is not None and cached[1] is not None:
            sim, ck = cached
            try:
                ck.restore()
                self.sim = sim
                self.restores += 1
            except Exception as err:   # pragma: no cover - a state the checkpoint cannot restore
                log.warning("reset: restoring the checkpoint failed (%s); building a new simulation", err)
                self._sims.pop(c.method, None)
        if self.sim is None:
            self._build()
        self._set_gaze()
        self.last_stats = None
        self.clock.reset()
        self._skip_clock = True           # the first frame may compile kernels: not a frame time
        self._dirty = True

    def _build(self) -> None:
        from ..simulation import Simulation
        c, o = self.controller, self.opts
        t = time.perf_counter()
        note = c.message
        c.say(f"building {c.method} (the first frame compiles kernels: seconds on a CPU) ...")
        self._show(self.last_image // 2 if self.last_image is not None
                   else np.zeros((self.res[1], self.res[0], 3), np.uint8))
        self._sims.pop(c.method, None)
        sim = Simulation(self.scene, n_star=o.n_star, method=c.method, seed=o.seed, arch=self.arch,
                         gaze="mouse", saliency=o.saliency, view_size=(o.width, o.height),
                         temporal={"clock": "wall"})    # vip-tsp reacts to this machine's frame rate
        sim.keep_saliency = c.method in c.saliency_methods
        ck = None
        if o.reset == "restore":
            from .checkpoint import Checkpoint
            ck = Checkpoint(sim)
        self._sims[c.method] = (sim, ck)
        self.sim = sim
        self.builds += 1
        c.say(note)
        log.info("built %s (%d particles) in %.1f s", c.method, sim.particles.n, time.perf_counter() - t)

    def _set_gaze(self) -> None:
        if self.sim is not None and self.sim.method.adaptive:
            self.sim.gaze.set(*self.controller.gaze_uv)

    def gaze_overlay(self):
        """The renderer's gaze argument for the current gaze (None for non-adaptive methods)."""
        sim = self.sim
        if not sim.method.adaptive:
            return None
        return sim.gaze.sample(sim.time, sim.camera).overlay(sim.camera, self.opts.stereo)

    # ------------------------------------------------------------------ rendering
    def renderer(self, view: str):
        if view not in self._renderers:
            from ..render.scene_view import renderer_for
            o = self.opts
            mode = "scalar" if view == SALIENCY_VIEW else view
            extra = {"scalar_range": (0.0, 1.0)} if view == SALIENCY_VIEW else {}
            self._renderers[view] = renderer_for(self.scene, mode, o.stereo, o.width, o.height,
                                                 self.sim.cfg.n_levels, **extra)
        return self._renderers[view]

    def render(self) -> np.ndarray:
        """Render the current state in the current view; uint8 (H, W * eyes, 3)."""
        view = self.controller.view
        sim, gaze = self.sim, self.gaze_overlay()
        if view == SALIENCY_VIEW:
            s = sim.last_saliency
            if s is None:          # no frame stepped yet: nothing computed, show the levels
                view = "level"
            else:
                return self.renderer(view).render(s["x"], s["r"], scalar=s["s"], gaze=gaze)
        p = sim.particles
        return self.renderer(view).render(p.x, p.r, n=p.n, level=p.level, gaze=gaze)

    def readout(self) -> tuple[list[str], str]:
        """The readout's lines (top) and the help line (bottom)."""
        c, sim, st = self.controller, self.sim, self.last_stats
        ps = self.clock.state()
        state = "PAUSED" if c.paused else "running"
        rec = f"  REC {self._recorder.frames}" if self._recorder else ""
        lines = [f"{c.method} | {c.view} | {fmt(ps.mu, '.1f')} fps | {state}{rec}"]
        if sim is None:               # building
            return lines + ([c.message] if c.message else []), "keys: " + HELP
        n = sim.particles.n
        per = st.particles_per_level.replace(";", "/") if st and st.particles_per_level else ""
        lines.append(f"particles {n}" + (f" (L0..L{sim.cfg.n_levels - 1} {per})" if per and sim.method.adaptive else "")
                     + f" | frame {sim.frame} t {sim.time:.2f} s")
        sim_tau = getattr(st, "tau", float("nan")) if st else float("nan")
        active = getattr(st, "active_fraction", float("nan")) if st else float("nan")
        sim_part = f" | sim tau {fmt(sim_tau, '.1f')}" if math.isfinite(float(sim_tau)) else ""
        lines.append(f"tau {fmt(ps.tau, '.1f')} (beta {fmt(ps.beta if math.isfinite(ps.tau) else float('nan'))})"
                     f"{sim_part} | active {fmt(active, '.2f')}")
        if c.message:
            lines.append(c.message)
        return lines, ("gaze locked | " if c.gaze_locked else "") + "keys: " + HELP

    def _draw_readout(self, img: np.ndarray) -> np.ndarray:
        """Darken the strips behind the text (in a copy of ``img``); returns the image to show."""
        if not self.controller.show_help:
            return img
        lines, _ = self.readout()
        H = img.shape[0]
        fs = self._font_size()
        out = img.copy()
        top = min(H, int((len(lines) * 1.25 + 0.6) * fs))
        out[:top] = (out[:top].astype(np.uint16) * 2 // 5).astype(np.uint8)
        bot = min(H, int(1.6 * fs))
        out[H - bot:] = (out[H - bot:].astype(np.uint16) * 2 // 5).astype(np.uint8)
        return out

    def _compose(self, img: np.ndarray) -> None:
        """The window's next frame: ``img`` with the readout."""
        self.gui.set_image(to_gui(self._draw_readout(img)))
        self._draw_text()

    def _show(self, img: np.ndarray) -> None:
        self._compose(img)
        self.gui.show()

    def _font_size(self) -> int:
        return int(max(8, min(16, self.res[1] // 24)))

    def _draw_text(self) -> None:
        if not self.controller.show_help:
            return
        lines, help_line = self.readout()
        W, H = self.res
        fs = self._font_size()
        gui = self.gui
        for k, line in enumerate(lines):
            msg = k > 0 and k == len(lines) - 1 and line == self.controller.message
            gui.text(line, pos=(4.0 / W, 1.0 - (0.3 + 1.25 * k) * fs / H), font_size=fs,
                     color=0xFFFF66 if msg else 0xFFFFFF)
        gui.text(help_line, pos=(4.0 / W, 1.3 * fs / H), font_size=max(8, fs - 2), color=0xCCCCCC)

    # ------------------------------------------------------------------ input
    def _poll_window(self) -> None:
        ti, gui, c = self._ti, self.gui, self.controller
        for e in gui.get_events():
            if e.key == ti.GUI.EXIT:
                c.apply("quit")
            elif e.type == ti.GUI.PRESS:
                c.press(e.key, "Shift" in (e.modifier or []))
            elif e.type == ti.GUI.MOTION and e.pos is not None:
                self.mouse_window(*e.pos)
        if not gui.running:
            c.apply("quit")

    def mouse_window(self, x: float, y: float) -> None:
        """The mouse at window coordinates (x right, y up, both in [0, 1], ``ti.GUI``'s): in
        stereo the left half is the left eye's image and the right half the right eye's."""
        if self.controller.move(*window_to_eye_uv(x, y, self.eyes)):
            self._dirty = True

    def _script_events(self) -> None:
        """Apply scripted events up to the next frame count or screenshot."""
        c = self.controller
        while self._wait == 0 and self.script:
            ev = self.script.pop(0)
            if ev.kind == "frames":
                self._wait = int(ev.value)
            elif ev.kind == "key":
                c.press(*ev.value)
            elif ev.kind == "move":
                if c.move(*ev.value):
                    self._dirty = True
            elif ev.kind == "shot":      # of this frame: later events wait for the next one
                self._shot_paths.append(Path(ev.value))
                return
            elif ev.kind == "quit":
                c.apply("quit")

    # ------------------------------------------------------------------ the loop
    def tick(self) -> bool:
        """Handle input, advance and show one frame; False once the viewer should stop."""
        t0 = time.perf_counter()
        c, o = self.controller, self.opts
        if not o.headless:
            self._poll_window()
        self._script_events()
        if c.quit:
            return False
        if c.take("record_changed"):
            self._toggle_record()
        if c.take("rebuild"):
            self._activate()
        view_before = getattr(self, "_shown_view", None)
        self._set_gaze()
        stepped = c.take_step()
        if stepped:
            try:
                self.last_stats = self.sim.step()
            except FloatingPointError as err:      # blew up: hold the last state, let the user reset
                c.paused, c.pending_steps, stepped = True, 0, False
                c.say(f"{err}; press r to reset")
                log.warning("%s", err)
            self._dirty = True
        if self._dirty or view_before != c.view or self.last_image is None or self._shot_paths or c.screenshot:
            self.last_image = self.render()
            self._shown_view = c.view
            self._dirty = False
        if self._recorder is not None and (stepped or self._recorder.frames == 0):
            self._recorder.add(self.last_image)
        gui = self.gui
        self._compose(self.last_image)
        shots = self._shot_paths
        self._shot_paths = []
        if c.take("screenshot"):
            self.opts.record_dir.mkdir(parents=True, exist_ok=True)
            shots.append(_next_free(self.opts.record_dir, "screenshot", ".png"))
        if shots:
            from ..render.io import write_png
            canvas = from_gui(gui.get_image())
            for p in shots:
                write_png(p, canvas)
                self.screenshots.append(p)
                c.say(f"screenshot {p}")
                log.info("screenshot %s", p)
        gui.show()
        self.frames_shown += 1
        if stepped:
            ms = ms_since(t0)
            if self._skip_clock:
                self._skip_clock = False
            elif ms > 0:
                self.clock.push(ms)
                self.frame_ms.append(ms)
        if self._wait > 0:
            self._wait -= 1
        if o.frames is not None and self.frames_shown >= o.frames:
            return False
        return not (o.headless and o.frames is None and not self.script and self._wait == 0)

    def _toggle_record(self) -> None:
        c = self.controller
        if c.recording and self._recorder is None:
            self.opts.record_dir.mkdir(parents=True, exist_ok=True)
            self._recorder = Recorder(_next_free(self.opts.record_dir, "recording"), self.opts.fps)
            c.say(f"recording to {self._recorder.out}")
        elif not c.recording and self._recorder is not None:
            self._stop_record()

    def _stop_record(self) -> None:
        r, self._recorder = self._recorder, None
        if r.frames:
            out = r.stop()
            self.recordings.append(out)
            self.controller.say(f"recorded {r.frames} frames to {out}")
        else:
            r.abort()
        self.controller.recording = False

    def run(self) -> int:
        """Loop until quit; returns 0. Always closes the window and finishes a recording."""
        try:
            while self.tick():
                pass
        finally:
            self.close()
        return 0

    def close(self) -> None:
        if self._recorder is not None:
            self._stop_record()
        gui = getattr(self, "gui", None)
        if gui is not None:
            with contextlib.suppress(Exception):  # the window may be gone already
                gui.close()
            self.gui = None


__all__ = ["DEFAULT_N_STAR", "VIEWS", "Recorder", "Viewer", "ViewerOptions", "method_cycle"]
