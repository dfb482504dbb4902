"""`vipfluid eval`: argument parsing (no Taichi at import)."""
from __future__ import annotations

import sys


def _list(kind):
    def f(s):
        items = [x.strip() for x in s.split(",") if x.strip()]
        if not items:
            raise ValueError
        return [kind(x) for x in items]
    f.__name__ = "comma-separated list"
    return f


def add_parser(sub) -> None:
    e = sub.add_parser("eval", help="reproduce the paper's Tables 1 and 2 with figures (resumable)")
    e.add_argument("--preset", default="paper", help="paper | quick (small n*, few frames: minutes on 2 cores)")
    e.add_argument("--scenes", type=_list(str), default=None, help="e.g. single-dam,jet-impact,faucet")
    e.add_argument("--n-star", type=_list(int), default=None, dest="n_stars", help="e.g. 16000,32000")
    e.add_argument("--methods", type=_list(str), default=None, help="e.g. lores,fovfluid,vip,vip-tsp,hires")
    e.add_argument("--frames", type=int, default=None)
    e.add_argument("--checkpoint", type=int, default=None, help="HiRes frame of the quality protocol (default frames/2)")
    e.add_argument("--width", type=int, default=None)
    e.add_argument("--height", type=int, default=None)
    e.add_argument("--arch", default=None, choices=["cpu", "cuda", "vulkan", "auto"])
    e.add_argument("--temporal", default=None, metavar="FILE", help="temporal settings (model clock, PTPE a, b) for every run")
    e.add_argument("--out", required=True)
    e.add_argument("--force", action="store_true", help="start again in a DIR that holds another evaluation")
    e.add_argument("--report", action="store_true",
                   help="only (re)write the tables, figures and report from the runs finished so far")
    e.add_argument("--quiet", action="store_true")


def run(args) -> int:
    from ..temporal import load_temporal
    from ..config import ConfigError
    from .config import eval_config
    from .harness import EvalError, run_eval
    for name in ("frames", "checkpoint", "width", "height"):
        v = getattr(args, name)
        if v is not None and v < 1:
            raise ConfigError(f"--{name}: expected a positive integer, got {v}")
    temporal = load_temporal(args.temporal) if args.temporal else None
    cfg = eval_config(args.preset, scenes=args.scenes, n_stars=args.n_stars, methods=args.methods, frames=args.frames,
                      checkpoint=args.checkpoint, width=args.width, height=args.height, arch=args.arch, temporal=temporal)
    from ..scenes import load_scene
    for s in cfg.scenes:
        load_scene(s)                                  # a bad scene fails before anything runs
    try:
        s = run_eval(cfg, args.out, force=args.force, progress=not args.quiet, report_only=args.report,
                     command="vipfluid " + " ".join(sys.argv[1:]))
    except EvalError as err:
        print(f"vipfluid: error: {err}", file=sys.stderr)
        return 1
    print(f"wrote {s['report']} (tables: {args.out}/table1.md, {args.out}/table2.md)"
          + (f"; not finished: {', '.join(s['missing'])}" if s["missing"] else ""))
    return 0
