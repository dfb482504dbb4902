"""``vipfluid eval``: the paper's comparison (§5.2) as a resumable set of runs, then its tables
and figures.

Layout of DIR::

    eval.json                       the configuration (a rerun must match it, or use --force)
    runs/SCENE@N/seedS/METHOD/      one job each (job.py); result.json marks it finished
    table1.md|csv|json, table2.*    Tables 1 and 2 (metrics/tables.py): mean over seeds, 95 % interval
    compare/SCENE@N/seedS/reference.png, METHOD.png   the compared frames (recompute the metrics anywhere)
    figures/                        series plots, Figure 6/7/8-like images (the first seed)
    report.md                       links to all of it, the exact command, the machine

A job runs in its own process; a finished job is never recomputed, an interrupted one leaves no
result.json and is started again from scratch. The jobs run here one after the other
(``executor="local"``) or as Dask tasks (``executor="dask"``, eval/executors.py), HiRes of each
(scene, n*, seed) before the methods compared with it.
"""
from __future__ import annotations

import json
import shutil
import sys
import time
from pathlib import Path

from ..config import ConfigError
from .config import EvalConfig
from .executors import EvalError, Job, LocalExecutor, get_executor, run_job
from .groups import merged
from .layout import LAYOUT, job_dir, migrate_single_seed

__all__ = ["EvalError", "Job", "finished", "jobs", "prepare", "run_eval", "run_job", "upgrade_layout"]


def jobs(cfg: EvalConfig) -> list[Job]:
    """(scene, n*, seed, method), HiRes first in each (scene, n*, seed): it is the others' reference."""
    order = ["hires"] + [m for m in cfg.methods if m != "hires"]
    return [(s, n, seed, m) for s in cfg.scenes for n in cfg.n_stars for seed in cfg.seeds_for(n) for m in order]


def finished(out: Path, job: Job) -> bool:
    """The job's result.json exists and holds this version's comparison (job.COMPARE_VERSION)."""
    from .job import current
    return current(job_dir(out, *job) / "result.json", job[3])


def _same_runs(have: dict | None, cfg: EvalConfig) -> bool:
    """Whether a stored configuration makes the same runs as ``cfg`` wherever both make one: all
    but the lists of scenes, n*, seeds and methods must agree (more or other ones only add runs; a
    run's result depends on none of them, HiRes being in every list). A configuration this version cannot read is
    another one."""
    if have is None:
        return False
    from .groups import runs_identity
    try:
        old = runs_identity(EvalConfig.model_validate(have))
    except ValueError:
        return False
    return old == runs_identity(cfg)


def upgrade_layout(out: Path, stored: dict) -> None:
    """Move the runs of an evaluation made before seeds (eval.json without ``layout``) to
    runs/SCENE@N/seedS/ (S: its one seed)."""
    if stored.get("layout") == LAYOUT:
        return
    cfg = stored.get("config") or {}
    migrate_single_seed(out, int(cfg.get("seed", 0)), cfg.get("methods") or EvalConfig().methods)


def prepare(cfg: EvalConfig, out: Path, force: bool) -> None:
    """Check DIR: a new one, or one holding this same evaluation (resume; other seeds may be
    added); never silently mixed. Runs of an evaluation made before seeds (runs/SCENE@N/METHOD/)
    are moved to their seed's directory."""
    from .job import PAUSE_FILE
    out.mkdir(parents=True, exist_ok=True)
    meta = out / "eval.json"
    want = cfg.model_dump(mode="json")
    if meta.exists():
        stored = json.loads(meta.read_text())
        if not _same_runs(stored.get("config"), cfg):
            if not force:
                raise ConfigError(f"--out: {out} holds an evaluation with another configuration; "
                                  "use another directory or --force to start it again")
            shutil.rmtree(out / "runs", ignore_errors=True)
            shutil.rmtree(out / "compare", ignore_errors=True)
        else:
            upgrade_layout(out, stored)
    elif any(p.name != PAUSE_FILE for p in out.iterdir()) and not force:
        # a lone PAUSE file: an evaluation queued to start held (docs/eval.md, *Pausable*)
        raise ConfigError(f"--out: {out} is not empty and holds no evaluation (use --force)")
    from ..io.output import machine_info, write_json_atomic
    write_json_atomic(meta, {"config": want, "layout": LAYOUT, "machine": machine_info()})


def group_finished(cfg: EvalConfig, out: Path, scene: str, n_star: int, seed: int) -> bool:
    """Every method of the (scene, n*, seed) has finished here."""
    return all(finished(out, (scene, n_star, seed, m)) for m in cfg.methods)


def _merge(cfg: EvalConfig, out: Path, sources) -> list[str]:
    from .groups import merge as merge_groups
    took = merge_groups(cfg, out, sources, lambda *g: group_finished(cfg, out, *g)) if sources else []
    if took:
        print(f"merged {len(took)} finished group(s): {', '.join(took)}", file=sys.stderr)
    return took


def run_eval(cfg: EvalConfig, out, force: bool = False, progress: bool = True, command: str = "",
             report_only: bool = False, executor: str = "local", workers: int | None = None,
             scheduler: str | None = None, merge=()) -> dict:
    """Run the evaluation's unfinished jobs (none with ``report_only``) on ``executor`` (local:
    here, in order; dask: a LocalCluster of ``workers`` or the cluster at ``scheduler``), then
    write its tables, figures and report from every finished scene and n*. ``merge``: evaluation
    directories (or published ones) of the same configuration whose finished groups are taken in
    instead of run here (eval/groups.py)."""
    from ..metrics.flip import require_flip
    from .groups import find_groups
    out = Path(out)
    require_flip()                                  # Table 1's FLIP rows: fail before anything runs
    for src in merge:
        find_groups(src)                            # a bad --merge fails before anything is written
    if report_only:
        from .report import aggregate
        if not (out / "eval.json").exists():
            if not merge:
                raise ConfigError(f"--out: {out} holds no evaluation (with --merge DIR, --report starts one "
                                  "from DIR's finished groups)")
            prepare(cfg, out, force)                # this command's configuration; nothing is run
        meta = json.loads((out / "eval.json").read_text())
        stored = EvalConfig.model_validate(meta["config"])
        if meta.get("layout") != LAYOUT:
            from ..io.output import write_json_atomic
            upgrade_layout(out, meta)
            write_json_atomic(out / "eval.json", {**meta, "layout": LAYOUT})
        _merge(stored, out, merge)
        return aggregate(stored, out, command=command)
    ex = get_executor(executor, workers=workers, scheduler=scheduler)   # checks dask before anything is written
    prepare(cfg, out, force)
    if not isinstance(ex, LocalExecutor):
        out = out.resolve()                         # the workers may run elsewhere (a shared file system)
    _merge(cfg, out, merge)
    todo = jobs(cfg)
    done = [j for j in todo if finished(out, j) or merged(out, *j[:3])]
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(todo), initial=len(done), unit="run", desc="eval", file=sys.stderr)
    t0 = time.perf_counter()
    run = [j for j in todo if j not in done]
    try:
        ran = ex.run(cfg, out, run, bar, on_done=_group_reporter(cfg, out, run, command, ex.describe(), bar))
    finally:
        if bar:
            bar.close()
    from .report import aggregate
    summary = aggregate(cfg, out, command=command, wall_s=time.perf_counter() - t0, ran=ran, executor=ex.describe())
    return summary


def _group_reporter(cfg: EvalConfig, out: Path, run: list[Job], command: str, executor: str, bar):
    """``on_done`` for the executors: when the last job of a (scene, n*, seed) group has finished
    and others are still to run, write the tables, report and the group's file (report.aggregate)
    now, so that an evaluation stopped later (a session's end, a failure) has published every
    group it finished. A report that fails here is said on stderr and the jobs go on; the final
    report, after the last job, raises as before."""
    from .report import aggregate
    left: dict[tuple, set] = {}
    for j in run:
        left.setdefault(j[:3], set()).add(j)

    def on_done(job: Job) -> None:
        group = left[job[:3]]
        group.discard(job)
        if group or not any(left.values()):
            return                                  # the group is not done, or the final report follows
        try:
            aggregate(cfg, out, command=command, executor=executor)
        except Exception as err:                    # noqa: BLE001 - said, and the final report raises
            msg = f"warning: the report after {job[0]}@{job[1]} seed {job[2]} failed: {type(err).__name__}: {err}"
            (bar.write if bar else print)(msg, file=sys.stderr)
    return on_done
