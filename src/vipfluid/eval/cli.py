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


def _seeds(s):
    """--seeds K (a count from --seed) or --seeds A,B,C (these seeds)."""
    if "," in s:
        return _list(int)(s)
    return int(s)


_seeds.__name__ = "count or comma-separated list"


def _seeds_at(s):
    """--seeds-at 32000:1,16000:3 -> {32000: 1, 16000: 3}."""
    out = {}
    for part in s.split(","):
        n, sep, k = part.partition(":")
        if not sep:
            raise ValueError(part)
        out[int(n)] = int(k)
    return out


_seeds_at.__name__ = "N:K pairs (n* and a seed count, comma-separated)"

EPILOG = """\
seeds: every seed is a full set of runs with its own HiRes reference; every table cell is the mean
over the seeds with its 95 % interval (Student t; one seed: no interval, n/a); paper.md ranks two
methods only where their intervals do not overlap, a tie otherwise (one seed: the single values).
executors: local runs the jobs here one after the other; dask runs each job (still one process) as a
Dask task, HiRes of a (scene, n*, seed) before the methods compared with it, on a LocalCluster of
--workers here or on the cluster at --scheduler (e.g. dask-jobqueue on Slurm/PBS: docs/eval.md).
merge: machines without a shared file system (or sessions one after the other) run some of the seeds
each; --merge DIR takes another's finished groups (their rows, runs.md's times) into the tables.
FLIP (Table 1) and the dask executor need the eval extra: pip install 'vipfluid[eval]'."""


def add_parser(sub) -> None:
    import argparse
    e = sub.add_parser("eval", help="reproduce the paper's Tables 1 and 2 with figures (resumable)",
                       description="Reproduce the paper's Tables 1 and 2 (§5.2) with figures: one resumable run per\n"
                                   "(scene, n*, seed, method) under --out, then the tables, figures and report.",
                       epilog=EPILOG, formatter_class=argparse.RawDescriptionHelpFormatter)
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
    e.add_argument("--seed", type=int, default=None, help="the first seed (default 0)")
    e.add_argument("--seeds", type=_seeds, default=None,
                   help="K: K seeds from --seed (default 1), or A,B,C: these seeds; tables give mean and 95%% interval")
    e.add_argument("--seeds-at", type=_seeds_at, default=None, dest="seeds_at", metavar="N:K[,N:K]",
                   help="run only the first K of the seeds at n* N (e.g. --seeds 3 --seeds-at 32000:1)")
    e.add_argument("--executor", default="local", choices=["local", "dask"],
                   help="local: here, one job after the other (default); dask: each job a Dask task")
    e.add_argument("--workers", type=int, default=None,
                   help="--executor dask: jobs at once on a LocalCluster here (default 2)")
    e.add_argument("--scheduler", default=None, metavar="ADDRESS",
                   help="run the jobs on the Dask cluster at ADDRESS (tcp://host:8786; implies --executor dask)")
    e.add_argument("--merge", action="append", default=[], metavar="DIR",
                   help="take in the finished (scene, n*, seed) groups of DIR (another evaluation of the same "
                        "configuration, or one published by scripts/publish_eval.py) instead of running them; repeatable")
    e.add_argument("--out", required=True)
    e.add_argument("--force", action="store_true", help="start again in a DIR that holds another evaluation")
    e.add_argument("--report", action="store_true",
                   help="only (re)write the tables, figures and report from the runs finished so far; into a new "
                        "--out with --merge: from the merged groups alone (publish part of an evaluation)")
    e.add_argument("--quiet", action="store_true")


def run(args) -> int:
    from ..temporal import load_temporal
    from ..config import ConfigError
    from .config import eval_config
    from .harness import EvalError, run_eval
    for name in ("frames", "checkpoint", "width", "height", "workers"):
        v = getattr(args, name)
        if v is not None and v < 1:
            raise ConfigError(f"--{name}: expected a positive integer, got {v}")
    if args.seed is not None and args.seed < 0:
        raise ConfigError(f"--seed: expected a non-negative integer, got {args.seed}")
    temporal = load_temporal(args.temporal) if args.temporal else None
    cfg = eval_config(args.preset, scenes=args.scenes, n_stars=args.n_stars, methods=args.methods, frames=args.frames,
                      checkpoint=args.checkpoint, width=args.width, height=args.height, arch=args.arch, temporal=temporal,
                      seed=args.seed, seeds=args.seeds, seeds_at=args.seeds_at)
    from ..scenes import load_scene
    for s in cfg.scenes:
        load_scene(s)                                  # a bad scene fails before anything runs
    try:
        s = run_eval(cfg, args.out, force=args.force, progress=not args.quiet, report_only=args.report,
                     command="vipfluid " + " ".join(sys.argv[1:]), executor=args.executor, workers=args.workers,
                     scheduler=args.scheduler, merge=args.merge)
    except EvalError as err:
        print(f"vipfluid: error: {err}", file=sys.stderr)
        return 1
    print(f"wrote {s['report']} (tables: {args.out}/table1.md, {args.out}/table2.md)"
          + (f"; not finished: {', '.join(s['missing'])}" if s["missing"] else ""))
    return 0
