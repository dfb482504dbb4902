"""`vipfluid view` (issue 7): argument parsing and dispatch. Keep imports here light (no Taichi at import)."""
from __future__ import annotations

import argparse

from ..backend import ARCHES
from .controller import DEFAULT_N_STAR, VIEWS


def _int_in(name: str, lo: int, hi: int):
    def f(s):
        try:
            v = int(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: expected an integer, got {s!r}") from None
        if not lo <= v <= hi:
            raise argparse.ArgumentTypeError(f"{name}: expected an integer in [{lo}, {hi}], got {v}")
        return v
    return f


def add_parser(sub) -> None:
    v = sub.add_parser("view", help="interactive viewer: the live simulation, the mouse is the gaze",
                       description="A window showing the live simulation through the SSF renderer; the mouse "
                                   "position is the gaze point. Keys: m method, v view, p pause, n step, r reset, "
                                   "c record, s screenshot, g gaze lock, h readout, q quit (docs/viewer.md).")
    v.add_argument("--scene", default="single-dam", help="shipped scene name or path to a scene .toml")
    v.add_argument("--method", default="vip", help="lores | hires | fovfluid | vip (switch with m)")
    v.add_argument("--n-star", type=_int_in("--n-star", 8, 50_000_000), default=DEFAULT_N_STAR,
                   help=f"baseline count n* (default {DEFAULT_N_STAR}: interactive on a CPU)")
    v.add_argument("--view", default="shaded", choices=VIEWS, help="initial view (switch with v or 1-5)")
    v.add_argument("--stereo", action="store_true", help="both eyes side by side")
    v.add_argument("--arch", default="cpu", choices=ARCHES, metavar="{" + ",".join(ARCHES) + "}",
                   help="Taichi backend for simulation and rendering (cuda / vulkan for a GPU)")
    v.add_argument("--threads", type=_int_in("--threads", 1, 1024), default=None, help="CPU threads")
    v.add_argument("--width", type=_int_in("--width", 16, 8192), default=640, help="pixels per eye")
    v.add_argument("--height", type=_int_in("--height", 16, 8192), default=360)
    v.add_argument("--seed", type=_int_in("--seed", 0, 2**31 - 1), default=0)
    v.add_argument("--record-dir", default="vipfluid-view",
                   help="where screenshots (s) and recordings (c) go (default ./vipfluid-view)")
    v.add_argument("--fps", type=_int_in("--fps", 1, 1000), default=60, help="frame rate of recorded videos")
    v.add_argument("--headless", action="store_true",
                   help="no window (off-screen canvas): runs the --script, or --frames frames, then exits")
    v.add_argument("--frames", type=_int_in("--frames", 1, 10_000_000), default=None,
                   help="stop after this many displayed frames")
    v.add_argument("--reset", choices=("restore", "rebuild"), default="restore",
                   help="how r and method switches start over: restore an in-memory checkpoint (default; "
                        "instant after the first time) or build a new simulation (recompiles kernels)")
    v.add_argument("--script", default="",
                   help="scripted input, e.g. '5 move:0.3,0.5 10 key:v shot:out.png quit' "
                        "(N frames, key:K, move:U,V, shot:PATH, quit)")


def run(args) -> int:
    from pathlib import Path

    from ..methods import get_method
    from ..scenes import load_scene
    from .controller import parse_script

    # validate everything before Taichi starts
    scene = load_scene(args.scene)
    get_method(args.method)
    parse_script(args.script)
    from .app import ViewerOptions, Viewer

    frames = args.frames
    if args.headless and frames is None and not args.script.strip():
        frames = 30
    opts = ViewerOptions(scene=scene, method=args.method, n_star=args.n_star, view=args.view, stereo=args.stereo,
                         arch=args.arch, threads=args.threads, width=args.width, height=args.height, seed=args.seed,
                         record_dir=Path(args.record_dir), fps=args.fps, headless=args.headless, frames=frames,
                         script=args.script, reset=args.reset)
    viewer = Viewer(opts)
    rc = viewer.run()
    if viewer.frame_ms:
        import statistics
        ms = statistics.median(viewer.frame_ms)
        print(f"{viewer.frames_shown} frames shown, {viewer.sim.frame} simulated; median {ms:.0f} ms per frame "
              f"({1000.0 / ms:.1f} fps, simulation + rendering + display)")
    for p in viewer.screenshots:
        print(f"screenshot {p}")
    for p in viewer.recordings:
        print(f"recording {p} (frames/ and video.mp4)")
    return rc
