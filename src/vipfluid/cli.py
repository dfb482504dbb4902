"""Command line: ``vipfluid run | render | scenes``, and ``eval``, ``view``, ``study``, whose parsers live
beside their code (``eval/cli.py``, ``viewer/cli.py``, ``study/cli.py``) and are dispatched from here.

Bad input gets one line naming the field and what was expected, exit status 2, no traceback,
and nothing is written before every argument has been checked. ``vipfluid`` alone lists the
commands, one line each. The CLI turns Taichi's import banner off (``ENABLE_TAICHI_HEADER_PRINT``,
unless set), so that a refused command prints its one line alone; the manifest records the
versions.
"""
from __future__ import annotations

import argparse
import logging
import math
import os
import re
import sys
import time
from pathlib import Path

from .backend import ARCHES, BackendError
from .config import ConfigError
from .timing import ms_since

EXIT_USAGE = 2


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, no usage dump
        self.exit(EXIT_USAGE, f"vipfluid: error: {message}\n")


def _positive_int(name, lo=1, hi=None):
    def f(s):
        try:
            v = int(s)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{name}: expected an integer, got {s!r}") from None
        if v < lo or (hi is not None and v > hi):
            rng = f">= {lo}" if hi is None else f"in [{lo}, {hi}]"
            raise argparse.ArgumentTypeError(f"{name}: expected an integer {rng}, got {v}")
        return v
    return f


def _kv(s):
    if "=" not in s:
        raise argparse.ArgumentTypeError(f"--set: expected KEY=VALUE, got {s!r}")
    k, v = s.split("=", 1)
    import tomllib
    try:
        val = tomllib.loads(f"v = {v}")["v"]
    except tomllib.TOMLDecodeError:
        val = v
    return k.strip(), val


def build_parser() -> argparse.ArgumentParser:
    p = _Parser(prog="vipfluid", description="ViP-Fluid: perception-driven multi-resolution PBF for VR")
    sub = p.add_subparsers(dest="cmd", required=True, parser_class=_Parser)

    r = sub.add_parser("run", help="simulate a scene and write a run directory")
    r.add_argument("--scene", default=None, help="shipped scene name or path to a scene .toml (default single-dam)")
    r.add_argument("--n-star", type=_positive_int("--n-star", 8, 50_000_000), default=None,
                   help="baseline count n*: coarsest-level particles of the reference volume")
    r.add_argument("--frames", type=_positive_int("--frames", 1), default=None)
    r.add_argument("--out", default=None,
                   help="output directory (must be empty unless --force); default: a new folder "
                        "runs/SCENE-METHOD-NSTAR-YYYYMMDD-HHMMSS, printed")
    r.add_argument("--method", default=None, help="lores | hires (default) | fovfluid | vip | vip-tsp")
    r.add_argument("--gaze", default=None,
                   help="gaze source: center (default) | fixed:x,y,z | path:FILE (TOML/JSON) | trace:FILE (CSV); "
                        "read by fovfluid, vip and vip-tsp, checked whatever the method")
    r.add_argument("--seed", type=_positive_int("--seed", 0), default=None, help="(default 0)")
    r.add_argument("--arch", default="cpu", choices=ARCHES, metavar="{" + ",".join(ARCHES) + "}")
    r.add_argument("--save-every", type=_positive_int("--save-every", 1), default=10,
                   help="write a particle snapshot every K frames (and the last frame)")
    r.add_argument("--export", choices=["vtk", "mesh"], default=None,
                   help="also write VTK (.vtu + .pvd) snapshots, or (mesh) a splashsurf surface mesh per snapshot "
                        "(mesh/*.ply, *.vtu, surface.pvd; needs pysplashsurf)")
    r.add_argument("--set", type=_kv, action="append", default=[], metavar="KEY=VALUE",
                   help="override a setting, e.g. --set cfl=0.5, --set adaptivity.persist_coarsen=10, --set saliency.alpha=0.5, "
                        "--set render.anisotropic=false (repeatable)")
    r.add_argument("--clock", choices=["model", "wall"], default=None,
                   help="frame clock feeding the PTPE tau (Eq. 11): model (deterministic cost model, default) or wall")
    r.add_argument("--temporal", default=None, metavar="FILE",
                   help="TOML with temporal settings ([temporal] table or top-level keys), e.g. a `study fit` result")
    r.add_argument("--state-every", type=_positive_int("--state-every", 1), default=None, metavar="K",
                   help="also write the whole state every K frames and at the last one (DIR/state/frame_NNNNN.npz), "
                        "to continue with --resume")
    r.add_argument("--resume", default=None, metavar="STATE",
                   help="continue from a state file (--state-every) for --frames more frames: its scene, method, n*, "
                        "seed and settings, so the frames are the bits of the run that never stopped")
    r.add_argument("--force", action="store_true", help="write into a non-empty output directory")
    r.add_argument("--threads", type=_positive_int("--threads", 1, 1024), default=None, help="CPU threads")
    r.add_argument("--quiet", action="store_true", help="no progress bar")
    _render_args(r)

    v = sub.add_parser("render", help="render the particle snapshots of a finished run")
    v.add_argument("run_dir", help="a directory written by `vipfluid run`")
    v.add_argument("--arch", default="cpu", choices=ARCHES, metavar="{" + ",".join(ARCHES) + "}")
    v.add_argument("--out", default=None, help="where to write (default: RUN_DIR/render-VIEW)")
    v.add_argument("--force", action="store_true")
    v.add_argument("--quiet", action="store_true")
    _render_args(v, with_flag=False, views=VIEWS[:-1])

    sub.add_parser("scenes", help="list the shipped scenes")
    for module in _COMMANDS.values():
        _command_module(module).add_parser(sub)
    return p


# subcommands that live beside their code: each module has add_parser(sub) and run(args) -> int
_COMMANDS = {"eval": "vipfluid.eval.cli", "view": "vipfluid.viewer.cli", "study": "vipfluid.study.cli"}


def _command_module(module: str):
    import importlib
    return importlib.import_module(module)


VIEWS = ("shaded", "depth", "normal", "thickness", "level", "saliency")


def _view_list(s: str) -> list[str]:
    views = [v.strip() for v in s.split(",") if v.strip()]
    bad = [v for v in views if v not in VIEWS]
    if not views or bad or len(set(views)) != len(views):
        raise argparse.ArgumentTypeError(f"--view: expected distinct views from {', '.join(VIEWS)}, got {s!r}")
    return views


def _render_args(p, with_flag: bool = True, views=None) -> None:
    if with_flag:
        p.add_argument("--render", action="store_true", help="render every frame: DIR/frames/*.png and DIR/video.mp4")
        p.add_argument("--view", default=["shaded"], type=_view_list, metavar="VIEW[,VIEW...]",
                       help=f"visualisation mode(s), one of {', '.join(VIEWS)}; the first goes to video.mp4 and "
                            "frames/, each further one to video-VIEW.mp4 and frames-VIEW/")
    else:
        p.add_argument("--view", default="shaded", choices=views or VIEWS, help="visualisation mode")
    p.add_argument("--stereo", action="store_true", help="render both eyes side by side")
    p.add_argument("--width", type=_positive_int("--width", 16, 8192), default=None, help="pixels per eye (default 640)")
    p.add_argument("--height", type=_positive_int("--height", 16, 8192), default=None, help="(default 360)")
    from .view_presets import add_view_args
    add_view_args(p)
    p.add_argument("--fps", type=_positive_int("--fps", 1, 1000), default=60, help="video frame rate")


def commands(parser: argparse.ArgumentParser) -> list[tuple[str, str]]:
    """(name, one-line help) of each subcommand, in the parser's order."""
    sub = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return [(a.dest, a.help or "") for a in sub._choices_actions]


def _print_commands(parser) -> int:
    """`vipfluid` alone: the commands, one line each (exit 0, not argparse's missing-argument error)."""
    print("usage: vipfluid COMMAND [OPTIONS]   (vipfluid COMMAND --help for its options)")
    cmds = commands(parser)
    width = max(len(name) for name, _ in cmds)
    for name, text in cmds:
        print(f"  {name:{width}s}  {text}")
    return 0


def main(argv=None) -> int:
    # before anything imports Taichi: its import banner would come before a refused command's one line
    os.environ.setdefault("ENABLE_TAICHI_HEADER_PRINT", "false")
    argv = sys.argv[1:] if argv is None else list(argv)
    parser = build_parser()
    if not argv:
        return _print_commands(parser)
    args = parser.parse_args(argv)
    if args.cmd in ("run", "render"):
        from .view_presets import resolve_view
        try:
            resolve_view(args)
        except ValueError as err:
            print(f"vipfluid: error: {err}", file=sys.stderr)
            return EXIT_USAGE
    logging.basicConfig(level=logging.WARNING, format="vipfluid: %(levelname)s: %(message)s")
    try:
        if args.cmd == "scenes":
            return _scenes()
        if args.cmd == "run":
            return _run(args)
        if args.cmd == "render":
            return _render_run(args)
        if args.cmd in _COMMANDS:
            return _command_module(_COMMANDS[args.cmd]).run(args)
    except (ConfigError, BackendError) as err:
        print(f"vipfluid: error: {err}", file=sys.stderr)
        return EXIT_USAGE
    except KeyboardInterrupt:
        print("vipfluid: interrupted", file=sys.stderr)
        return 130
    return 0


def _scenes() -> int:
    from .scenes import list_scenes
    for s in list_scenes():
        print(f"{s.name:12s} {s.description}")
    return 0


def _run(args) -> int:
    from .io import RunWriter
    from .methods import get_method
    from .scenes import load_scene

    # ---- validate everything before anything is written
    resume = _resume_state(args)
    if resume is not None:
        from .scenes import scene_from_dict
        c = resume.config
        scene = scene_from_dict(c["scene"], "state.config.scene")
        args.method, args.seed = c["method"], int(c["seed"])
    else:
        args.method = args.method or "hires"
        args.seed = 0 if args.seed is None else args.seed
        scene = load_scene(args.scene or "single-dam")
    method = get_method(args.method)
    if "saliency" in args.view and method.policy != "vip":
        raise ConfigError("--view: 'saliency' needs --method vip (the other methods compute no saliency)")
    from .view_presets import split_render_overrides
    try:
        overrides, args.render_set = split_render_overrides(args.set)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    if args.export == "mesh":
        from .io.mesh import require_pysplashsurf
        require_pysplashsurf()
    # solver settings as KEY=VALUE or solver.KEY=VALUE (the manifest's section name)
    overrides = {(k[len("solver."):] if k.startswith("solver.") else k): v for k, v in overrides.items()}
    adapt_set = {k[len("adaptivity."):]: overrides.pop(k) for k in list(overrides) if k.startswith("adaptivity.")}
    if adapt_set:
        from .adaptivity import AdaptivityConfig
        from .config import validate
        validate(AdaptivityConfig, {k: v for k, v in adapt_set.items() if k != "level_hysteresis"}, "--set adaptivity")
        lh = adapt_set.get("level_hysteresis", 0.5)
        if not isinstance(lh, (int, float)) or isinstance(lh, bool) or not 0 <= lh <= 4:
            raise ConfigError(f"--set adaptivity.level_hysteresis: expected a number of levels in [0, 4], got {lh!r}")
    sal_set = {k[len("saliency."):]: overrides.pop(k) for k in list(overrides) if k.startswith("saliency.")}
    if sal_set:
        from .config import validate
        from .saliency import SaliencyConfig
        if method.policy != "vip":
            raise ConfigError(f"--set saliency.{next(iter(sal_set))}: the saliency model is vip's "
                              f"(vip, vip-tsp); --method {method.name} has none")
        validate(SaliencyConfig, {**scene.saliency, **sal_set}, "--set saliency")
    scene.solver_config(**overrides)
    from .temporal import load_temporal
    temporal = load_temporal(args.temporal)
    if args.clock:
        temporal["clock"] = args.clock
    from .temporal import TemporalConfig
    TemporalConfig.from_dict({**scene.temporal, **temporal})
    n_star = int(resume.config["n_star"]) if resume else (args.n_star or scene.defaults.n_star)
    frames = args.frames or scene.defaults.frames
    gaze_info = _check_gaze(resume.config.get("gaze") if resume else args.gaze, scene, method)
    claimed = None
    if args.out is None:        # every argument checked: name a fresh folder and claim it
        claimed = args.out = fresh_run_dir(Path("runs"), scene.name, method.name, n_star)
    RunWriter.check_writable(args.out)
    writer = RunWriter(args.out, force=args.force, export_vtk=args.export == "vtk")

    try:
        from . import backend
        backend.init(args.arch, threads=args.threads)
        from .simulation import Simulation

        if resume is not None:
            sim = Simulation.from_state(resume, arch=args.arch)
        else:
            sim = Simulation(scene, n_star=n_star, method=args.method, seed=args.seed, arch=args.arch,
                             solver=overrides, gaze=gaze_info["spec"], view_size=(args.width, args.height),
                             temporal=temporal, adaptivity=adapt_set or None, saliency=sal_set or None)
    except BaseException:
        if claimed is not None and not any(claimed.iterdir()):
            claimed.rmdir()     # refused before anything was written: leave no empty folder behind
        raise
    if claimed is not None:
        print(f"writing {claimed}")
    sim.keep_saliency = args.render and "saliency" in args.view
    render = None
    if args.render:
        render = _FrameRenderer(scene, args, writer.out, sim.cfg.n_levels)
    manifest = {"command": "vipfluid " + " ".join(sys.argv[1:]) if sys.argv else "", "frames": frames,
                "save_every": args.save_every, "export": args.export, "config": sim.describe(), "gaze": gaze_info,
                "render": render.describe() if render else None, "state_every": args.state_every,
                "resumed_from": ({"path": str(Path(args.resume).resolve()), "frame": resume.frame, "time": resume.time}
                                 if resume else None)}
    writer.begin(manifest)
    stats = []
    status, error, rc = "complete", None, 0
    t0 = time.perf_counter()
    bar = None
    if not args.quiet:
        from tqdm import tqdm
        bar = tqdm(total=frames, unit="frame", desc=f"{scene.name} {args.method}", file=sys.stderr)
    try:
        mesh_writer = None
        if args.export == "mesh":
            from .io.mesh import MeshWriter
            mesh_writer = MeshWriter(writer.out)
            mesh_writer.write(0, 0.0, sim.state())
        writer.snapshot(sim.frame, sim.time, sim.state())
        for f in range(frames):
            s = sim.step()
            stats.append(s)
            row = s.row()
            if render:
                row["render_ms"] = render.frame(s.frame, sim)
                row.update(render.diffuse_row())
            writer.frame(row)
            if s.frame % args.save_every == 0 or f == frames - 1:
                writer.snapshot(s.frame, s.sim_time, sim.state())
                if mesh_writer:
                    mesh_writer.write(s.frame, s.sim_time, sim.state())
            if args.state_every and (s.frame % args.state_every == 0 or f == frames - 1):
                sim.get_state().save(writer.out / "state" / f"frame_{s.frame:05d}.npz")
            if bar:
                bar.set_postfix(n=s.particles, ms=f"{s.wall_ms:.0f}", err=f"{s.density_error:.4f}", refresh=False)
                bar.update(1)
    except KeyboardInterrupt:
        status = "interrupted"
        error = {"type": "KeyboardInterrupt", "message": "interrupted by the user", "frame": len(stats) + 1}
        raise       # main() prints one line and exits 130
    except Exception as err:     # any error ends the run as `failed`, recorded and reported
        import traceback
        status, rc = "failed", 1
        error = {"type": type(err).__name__, "message": str(err), "frame": len(stats) + 1,
                 "traceback": traceback.format_exc()}
        print(f"vipfluid: error: frame {len(stats) + 1}: {type(err).__name__}: {err} "
              f"(run recorded as failed in {writer.out / 'manifest.json'}, with the traceback)", file=sys.stderr)
    finally:
        if bar:
            bar.close()
        summary = _finish(writer, render, sim, stats, time.perf_counter() - t0, status, error)
    if status == "complete":
        _print_summary(summary, args.out)
    return rc


def _resume_state(args):
    """``--resume``'s state (None without it), checked: complete, with its configuration, and no
    option that would choose another scene, method, n* or setting beside it."""
    if args.resume is None:
        return None
    given = [o for o, v in (("--scene", args.scene), ("--method", args.method), ("--n-star", args.n_star),
                            ("--seed", args.seed), ("--gaze", args.gaze), ("--set", args.set),
                            ("--temporal", args.temporal), ("--clock", args.clock)) if v not in (None, [])]
    if given:
        raise ConfigError(f"--resume: the state's own configuration is used; drop {', '.join(given)}")
    from .state import State
    st = State.load(args.resume)
    if not st.complete or st.config is None:
        raise ConfigError(f"--resume: {args.resume} is a partial state (x, v, level only); expected a file "
                          "written with --state-every")
    return st


def fresh_run_dir(root: Path, scene: str, method: str, n_star: int, now: float | None = None) -> Path:
    """Create and return a new, empty ``root/SCENE-METHOD-NSTAR-YYYYMMDD-HHMMSS`` (``-2``, ``-3``, ...
    appended when that exists): the folder of a `vipfluid run` without ``--out``. Created here
    (``mkdir`` without ``exist_ok``), so two runs started in the same second never share one."""
    stamp = time.strftime("%Y%m%d-%H%M%S", time.localtime(now))
    base = re.sub(r"[^A-Za-z0-9._-]+", "_", f"{scene}-{method}-{n_star}-{stamp}")
    root.mkdir(parents=True, exist_ok=True)
    for k in range(1, 10_000):
        path = root / (base if k == 1 else f"{base}-{k}")
        try:
            path.mkdir()
        except FileExistsError:
            continue
        return path
    raise ConfigError(f"out: no free folder name {base}-N under {str(root)!r}; pass --out")


def _finish(writer, render, sim, stats, wall_s: float, status: str, error: dict | None) -> dict:
    """Close the videos and write the manifest's final status, summary and error. Runs after a
    failure too, so what it can not compute is recorded instead of hiding the first error."""
    summary: dict = {"frames": len(stats)}
    try:
        if render:
            render.close(ok=status == "complete")
        summary = summarize(sim, stats, wall_s)
        if render:
            summary["render_ms_median"] = render.median_ms()
    except Exception as err:
        if status == "complete":
            raise
        summary["summary_error"] = f"{type(err).__name__}: {err}"
    writer.end(summary, status, error=error)
    return summary


def _check_gaze(spec, scene, method) -> dict:
    """Parse --gaze whatever the method, so a malformed one is refused before any output (a
    method that reads no gaze gets a warning, never a silent pass). The manifest's ``gaze``."""
    from .gaze import gaze_from_spec
    from .render.scene_view import camera_for
    source = gaze_from_spec(spec or "center", camera_for(scene))
    info = {"spec": spec or "center", "used": method.adaptive, **source.describe()}
    if spec is not None and not method.adaptive:
        logging.getLogger("vipfluid").warning(
            "--gaze %s has no effect with --method %s (only fovfluid, vip and vip-tsp read the gaze)", spec, method.name)
    if info.get("gap_samples"):
        logging.getLogger("vipfluid").warning(
            "--gaze %s: %d of %d samples are gaps (empty or NaN gaze: blinks, lost track); each holds the last "
            "valid gaze (docs/decisions/gaze-gaps.md)", spec, info["gap_samples"], info["samples"])
    return info


class _FrameRenderer:
    """Renders each frame in every requested view: the first to DIR/frames/frame_NNNNN.png and
    DIR/video.mp4, each further one to DIR/frames-VIEW/ and DIR/video-VIEW.mp4."""

    def __init__(self, scene, args, out, n_levels: int):
        from .render.io import VideoWriter
        from .render.scene_view import renderer_for
        from .render.diffuse import DiffuseParticles
        self.args = args
        self.out = out
        self.views = []
        rset = getattr(args, "render_set", {"settings": {}, "diffuse": False})
        self.diffuse = None
        if rset["diffuse"] and "shaded" in args.view:     # spray, foam, bubbles (visual only)
            self.diffuse = DiffuseParticles(seed=args.seed, domain=(scene.domain.min, scene.domain.max))
        for k, view in enumerate(args.view):
            mode = "scalar" if view == "saliency" else view
            extra = {"scalar_range": (0.0, 1.0)} if view == "saliency" else {}
            r = renderer_for(scene, mode, args.stereo, args.width, args.height, n_levels,
                             **{**rset["settings"], **extra})
            suffix = "" if k == 0 else f"-{view}"
            self.views.append((view, r, out / f"frames{suffix}", VideoWriter(out / f"video{suffix}.mp4", fps=args.fps)))
        self.ms: list[float] = []

    def diffuse_row(self) -> dict:
        """frames.csv's diffuse columns: the count after this frame and the ms to advect and emit."""
        if self.diffuse is None:
            return {}
        return {"diffuse": self.diffuse.last["count"], "diffuse_ms": self.diffuse.last["ms"]}

    def describe(self) -> dict:
        r0 = self.views[0][1]
        return {"view": self.args.view[0], "views": list(self.args.view), "stereo": self.args.stereo,
                "width": self.args.width, "height": self.args.height, "fps": self.args.fps,
                "settings": r0.settings.model_dump(mode="json"), "camera": r0.camera.model_dump(mode="json"),
                "diffuse": self.diffuse.cfg.model_dump(mode="json") if self.diffuse else None}

    def frame(self, frame: int, sim) -> float:
        """Render the frame in every view; returns the ms of the first."""
        from .render.io import write_png
        state = sim.state()
        xd = None
        if self.diffuse is not None:
            import numpy as np
            self.diffuse.g = np.asarray(sim.cfg.gravity, np.float64)
            self.diffuse.step(state["x"], state["v"], state["r"], dt=sim.cfg.frame_dt)
            xd = self.diffuse.x
        first = None
        for view, r, folder, video in self.views:
            gaze = None
            if sim.method.adaptive:
                gaze = sim.gaze.sample(sim.time, sim.camera).overlay(r.camera, self.args.stereo)
            t = time.perf_counter()
            if view == "saliency":
                s = sim.last_saliency      # the saliency of the frame's start (what drove its levels)
                img = r.render(s["x"], s["r"], scalar=s["s"], gaze=gaze)
            else:
                img = r.render(state["x"], state["r"], level=state["level"], gaze=gaze, diffuse=xd)
            ms = ms_since(t)
            first = ms if first is None else first
            write_png(folder / f"frame_{frame:05d}.png", img)
            video.append(img)
        self.ms.append(first)
        return first

    def close(self, ok: bool) -> None:
        for *_, video in self.views:
            if ok:
                video.close()
            else:
                video.abort()

    def median_ms(self) -> float | None:
        import numpy as np
        return float(np.median(self.ms[1:] or self.ms)) if self.ms else None


def _render_run(args) -> int:
    """`vipfluid render DIR`: render a saved run's particle snapshots after the fact."""
    import json

    import numpy as np

    from .scenes import scene_from_dict
    run = Path(args.run_dir)
    man_path = run / "manifest.json"
    if not man_path.is_file():
        raise ConfigError(f"run_dir: {str(run)!r} has no manifest.json (not a vipfluid run directory)")
    try:
        man = json.loads(man_path.read_text())
        cfg = man["config"]
        scene = scene_from_dict(cfg["scene"], f"{man_path} config.scene")
        n_levels = int(cfg["solver"]["n_levels"])
    except (json.JSONDecodeError, KeyError, TypeError) as err:
        raise ConfigError(f"run_dir: {man_path} is not a valid run manifest ({err})") from None
    snaps = sorted((run / "particles").glob("frame_*.npz"))
    if not snaps:
        raise ConfigError(f"run_dir: {str(run)!r} has no particles/frame_*.npz snapshots")
    out = Path(args.out) if args.out else run / f"render-{args.view}{'-stereo' if args.stereo else ''}"
    if out.is_dir() and any(out.iterdir()) and not args.force:
        raise ConfigError(f"out: directory {str(out)!r} is not empty; choose another or pass --force")
    from . import backend
    backend.init(args.arch)
    from .io import write_json_atomic
    from .render.io import VideoWriter, write_png
    from .render.scene_view import renderer_for
    from .view_presets import CLI_RENDER_DEFAULTS
    r = renderer_for(scene, args.view, args.stereo, args.width, args.height, n_levels, **CLI_RENDER_DEFAULTS)
    out.mkdir(parents=True, exist_ok=True)
    ms = []
    frames_written = []
    it = snaps
    if not args.quiet:
        from tqdm import tqdm
        it = tqdm(snaps, unit="frame", desc="render", file=sys.stderr)
    with VideoWriter(out / "video.mp4", fps=args.fps) as video:
        for p in it:
            try:
                z = np.load(p)
                x, rad, lv = z["x"], z["r"], z["level"]
            except (OSError, ValueError, KeyError) as err:
                raise ConfigError(f"{p}: unreadable snapshot ({err})") from None
            t = time.perf_counter()
            img = r.render(x, rad, level=lv)
            ms.append(ms_since(t))
            write_png(out / p.with_suffix(".png").name, img)
            video.append(img)
            frames_written.append(p.name)
    write_json_atomic(out / "manifest.json", {"source": str(run), "snapshots": frames_written, "view": args.view,
                                              "stereo": args.stereo, "render_ms": ms,
                                              "settings": r.settings.model_dump(mode="json")})
    print(f"wrote {out}: {len(snaps)} frames and video.mp4 ({np.median(ms):.0f} ms/frame median)")
    return 0


def summarize(sim, stats, wall_s: float) -> dict:
    import numpy as np

    from .temporal import frame_rate_stats
    if not stats:
        return {"frames": 0}
    ms = np.array([s.wall_ms for s in stats[1:]] or [stats[0].wall_ms])  # frame 1 includes JIT compilation
    mass = np.array([s.mass for s in stats])
    m0 = sim.initial_mass
    x = sim.state()
    finite = bool(np.isfinite(x["x"]).all() and np.isfinite(x["v"]).all())
    return {
        "frames": len(stats),
        "sim_time": stats[-1].sim_time,
        "wall_s": wall_s,
        "ms_per_frame_median": float(np.median(ms)),
        "particles_final": stats[-1].particles,
        "particles_mean": float(np.mean([s.particles for s in stats])),
        "mass_initial": m0,
        "mass_final": float(mass[-1]),
        "mass_max_relative_change": float(np.max(np.abs(mass - m0)) / m0) if m0 > 0 else None,
        "emitted": int(sum(s.emitted for s in stats)),
        "removed": int(sum(s.removed for s in stats)),
        "density_error_mean": float(np.mean([s.density_error for s in stats])),
        "density_error_max": float(max(s.density_error_max for s in stats)),
        "iterations_per_substep": float(sum(s.iterations for s in stats) / max(sum(s.substeps for s in stats), 1)),
        "substeps_per_frame": float(np.mean([s.substeps for s in stats])),
        "max_speed": float(max(s.max_speed for s in stats)),
        "outside_domain": sim.outside_domain(),
        "finite": finite,
        "warnings": sorted({w for s in stats for w in s.warnings.split(";") if w}),
        "clock": sim.temporal_cfg.clock,
        "frame_rate": frame_rate_stats([s.clock_ms for s in stats[1:]] or [stats[0].clock_ms],
                                       sim.temporal_cfg.ptpe_a, sim.temporal_cfg.ptpe_b),
        "tau_window_mean": float(np.mean(taus)) if (taus := [s.tau for s in stats if math.isfinite(s.tau)]) else None,
        "active_fraction_mean": float(np.mean([s.active_fraction for s in stats])),
    }


def _print_summary(s: dict, out) -> None:
    print(f"wrote {out}: {s['frames']} frames, {s['sim_time']:.3f} s simulated in {s['wall_s']:.1f} s wall "
          f"({s['ms_per_frame_median']:.0f} ms/frame median)")
    print(f"  particles {s['particles_final']}, mass change {s['mass_max_relative_change']:.2e} (relative), "
          f"density error mean {s['density_error_mean'] * 100:.2f} % (max {s['density_error_max'] * 100:.1f} %), "
          f"{s['iterations_per_substep']:.1f} iterations x {s['substeps_per_frame']:.1f} substeps per frame")
    if s.get("render_ms_median") is not None:
        print(f"  rendered {s['frames']} frames to video.mp4 ({s['render_ms_median']:.0f} ms/frame median)")
    fr = s.get("frame_rate") or {}
    if fr.get("fps_mean") is not None:
        tw = s.get("tau_window_mean")
        print(f"  {s['clock']} clock: fps mean {fr['fps_mean']:.1f}, fps std {fr['fps_std']:.1f}, PTPE tau {fr['tau']:.2f}"
              + (f" (window mean {tw:.2f})" if tw is not None else "")
              + f", active fraction {s['active_fraction_mean']:.3f}")
    print(f"  max speed {s['max_speed']:.2f} m/s, outside domain {s['outside_domain']}, finite {s['finite']}"
          + (f", warnings: {', '.join(s['warnings'])}" if s['warnings'] else ""))


if __name__ == "__main__":
    sys.exit(main())
