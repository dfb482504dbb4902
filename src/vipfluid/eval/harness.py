"""``vipfluid eval``: the paper's comparison (§5.2) as a resumable set of runs, then its tables
and figures.

Layout of DIR::

    eval.json                       the configuration (a rerun must match it, or use --force)
    runs/SCENE@N/METHOD/            one job each (job.py); result.json marks it finished
    table1.md|csv|json, table2.*    Tables 1 and 2 (metrics/tables.py)
    compare/SCENE@N/reference.png, METHOD.png   the compared frames (recompute the metrics anywhere)
    figures/                        series plots, Figure 6/7/8-like images
    report.md                       links to all of it, the exact command, the machine

A job runs in its own process; a finished job is never recomputed, an interrupted one leaves no
result.json and is started again from scratch.
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

from ..config import ConfigError
from .config import EvalConfig
from .layout import job_dir


class EvalError(RuntimeError):
    """A job failed (the message names it and its log)."""


def jobs(cfg: EvalConfig) -> list[tuple[str, int, str]]:
    """(scene, n*, method), HiRes first in each group: it is the others' reference."""
    order = ["hires"] + [m for m in cfg.methods if m != "hires"]
    return [(s, n, m) for s in cfg.scenes for n in cfg.n_stars for m in order]


def prepare(cfg: EvalConfig, out: Path, force: bool) -> None:
    """Check DIR: a new one, or one holding this same evaluation (resume); never silently mixed."""
    out.mkdir(parents=True, exist_ok=True)
    meta = out / "eval.json"
    want = cfg.model_dump(mode="json")
    if meta.exists():
        have = json.loads(meta.read_text()).get("config")
        if have != want:
            if not force:
                raise ConfigError(f"--out: {out} holds an evaluation with another configuration; "
                                  "use another directory or --force to start it again")
            shutil.rmtree(out / "runs", ignore_errors=True)
    elif any(out.iterdir()) and not force:
        raise ConfigError(f"--out: {out} is not empty and holds no evaluation (use --force)")
    from ..io.output import machine_info, write_json_atomic
    write_json_atomic(meta, {"config": want, "machine": machine_info()})


def run_job(cfg: EvalConfig, out: Path, scene: str, n_star: int, method: str) -> bool:
    """Run one job unless it has finished before; True if it ran."""
    d = job_dir(out, scene, n_star, method)
    if (d / "result.json").exists():
        return False
    shutil.rmtree(d, ignore_errors=True)            # an interrupted job starts again
    d.mkdir(parents=True)
    spec = {"config": cfg.model_dump(mode="json"), "scene": scene, "n_star": n_star, "method": method,
            "dir": str(d), "reference_dir": str(job_dir(out, scene, n_star, "hires"))}
    (d / "spec.json").write_text(json.dumps(spec, indent=2))
    log = d.parent / f"{method}.log"
    env = dict(os.environ)
    src = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    with open(log, "w") as f:
        r = subprocess.run([sys.executable, "-m", "vipfluid.eval.job", str(d / "spec.json")], stdout=f,
                           stderr=subprocess.STDOUT, env=env)
    if r.returncode != 0 or not (d / "result.json").exists():
        tail = [ln for ln in log.read_text().splitlines() if ln.strip()][-1:] or ["no output"]
        raise EvalError(f"{scene}@{n_star} {method} failed (exit {r.returncode}): {tail[0]} (log: {log})")
    return True


def run_eval(cfg: EvalConfig, out, force: bool = False, progress: bool = True, command: str = "",
             report_only: bool = False) -> dict:
    """Run the evaluation's unfinished jobs (none with ``report_only``), then write its tables,
    figures and report from every finished scene and n*."""
    out = Path(out)
    if report_only:
        from .report import aggregate
        if not (out / "eval.json").exists():
            raise ConfigError(f"--out: {out} holds no evaluation")
        stored = EvalConfig.model_validate(json.loads((out / "eval.json").read_text())["config"])
        return aggregate(stored, out, command=command)
    prepare(cfg, out, force)
    todo = jobs(cfg)
    bar = None
    if progress:
        from tqdm import tqdm
        bar = tqdm(total=len(todo), unit="run", desc="eval", file=sys.stderr)
    t0 = time.perf_counter()
    ran = 0
    try:
        for scene, n, m in todo:
            if bar:
                bar.set_postfix_str(f"{scene}@{n} {m}")
            ran += run_job(cfg, out, scene, n, m)
            if bar:
                bar.update(1)
    finally:
        if bar:
            bar.close()
    from .report import aggregate
    summary = aggregate(cfg, out, command=command, wall_s=time.perf_counter() - t0, ran=ran)
    return summary
