"""Where the jobs of ``vipfluid eval`` run (docs/decisions/eval-executors.md), and
:func:`run_job`, which runs one job in its own process.

``local``: here, one after the other, in :func:`harness.jobs` order; the first failure stops the
evaluation. ``dask``: every job is one Dask task (still one subprocess, :func:`run_job`) on a
``distributed.LocalCluster`` of ``workers`` here, or on the running cluster at ``scheduler`` (e.g.
one started by dask-jobqueue on Slurm or PBS; the workers must see the same file system and have
vipfluid installed). The methods of a (scene, n*, seed) depend on its HiRes task: they read its
checkpoint and reference. A failed job fails its dependants only; the others run on, and the
first failure is raised at the end (one line), the finished runs kept for a rerun to resume.
Both call ``on_done(job)`` after each finished job (the harness writes the report of every
(scene, n*, seed) group as soon as its last job is in).
"""
from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import uuid
from pathlib import Path

from ..config import ConfigError
from .config import EvalConfig
from .job import make_spec
from .layout import job_dir

Job = tuple[str, int, int, str]          # (scene, n*, seed, method)


class EvalError(RuntimeError):
    """A job failed (the message names it and its log)."""


def run_job(cfg: EvalConfig, out: Path, scene: str, n_star: int, seed: int, method: str,
            threads: int | None = None) -> bool:
    """Run one job unless it has finished before; True if it ran. ``threads`` caps the job's CPU
    threads (VIPFLUID_THREADS) where the environment does not already."""
    from .job import PAUSE_ENV, PAUSE_FILE, current, has_resume_point, hold_while_paused
    out = Path(out)
    d = job_dir(out, scene, n_star, seed, method)
    if current(d / "result.json", method):
        return False
    spec = make_spec(cfg, scene, n_star, seed, method, d, job_dir(out, scene, n_star, seed, "hires"))
    if (d / "result.json").exists():
        spec["compare_only"] = True                 # an older comparison: compare the run again
    elif not has_resume_point(d):
        shutil.rmtree(d, ignore_errors=True)        # an interrupted job with no resume point starts again
        d.mkdir(parents=True)
    (d / "spec.json").write_text(json.dumps(spec, indent=2))
    hold_while_paused(out / PAUSE_FILE)             # a pause asked for between two jobs holds the next one
    log = d.parent / f"{method}{'.recompare' if spec.get('compare_only') else ''}.log"
    env = dict(os.environ)
    src = str(Path(__file__).resolve().parents[2])
    env["PYTHONPATH"] = src + (os.pathsep + env["PYTHONPATH"] if env.get("PYTHONPATH") else "")
    env[PAUSE_ENV] = str(out / PAUSE_FILE)        # touch OUT/PAUSE: every job holds before its next frame
    if threads and not env.get("VIPFLUID_THREADS"):
        env["VIPFLUID_THREADS"] = str(int(threads))
    with open(log, "a" if has_resume_point(d) else "w") as f:     # a resumed job's log goes on
        r = subprocess.run([sys.executable, "-m", "vipfluid.eval.job", str(d / "spec.json")], stdout=f,
                           stderr=subprocess.STDOUT, env=env)
    if r.returncode != 0 or not (d / "result.json").exists():
        tail = [ln for ln in log.read_text().splitlines() if ln.strip()][-1:] or ["no output"]
        raise EvalError(f"{scene}@{n_star} seed {seed} {method} failed (exit {r.returncode}): {tail[0]} (log: {log})")
    return True


EXECUTORS = ("local", "dask")
MISSING_DASK = ("--executor dask needs dask.distributed, which is not installed; "
                "install the eval extra: pip install 'vipfluid[eval]'")


def _label(job: Job) -> str:
    s, n, seed, m = job
    return f"{s}@{n} seed {seed} {m}"


class LocalExecutor:
    def describe(self) -> str:
        return "local (one job after the other)"

    def run(self, cfg: EvalConfig, out: Path, todo: list[Job], bar=None, on_done=None) -> int:
        ran = 0
        for job in todo:
            if bar:
                bar.set_postfix_str(_label(job))
            ran += run_job(cfg, out, *job)
            if bar:
                bar.update(1)
            if on_done:
                on_done(job)
        return ran


def _task(cfg_json: dict, out: str, scene: str, n_star: int, seed: int, method: str, threads, _after=None) -> bool:
    """One job on a Dask worker. ``_after``: the HiRes task's result, only there to order the task after it."""
    return run_job(EvalConfig.model_validate(cfg_json), Path(out), scene, n_star, seed, method, threads=threads)


class DaskExecutor:
    def __init__(self, workers: int | None = None, scheduler: str | None = None):
        try:
            import distributed  # noqa: F401
        except ImportError:
            raise ConfigError(MISSING_DASK) from None
        if workers is not None and workers < 1:
            raise ConfigError(f"--workers: expected a positive integer, got {workers}")
        if workers is not None and scheduler:
            raise ConfigError("--workers: the cluster at --scheduler has its own workers; give one or the other")
        self.workers = workers or 2
        self.scheduler = scheduler

    def describe(self) -> str:
        if self.scheduler:
            return f"dask (scheduler {self.scheduler})"
        return f"dask (LocalCluster, {self.workers} workers)"

    def _client(self):
        from distributed import Client, LocalCluster
        if self.scheduler:
            return Client(self.scheduler), None
        # each task waits on its own subprocess: threads in this process are enough
        cluster = LocalCluster(n_workers=self.workers, threads_per_worker=1, processes=False,
                               dashboard_address=None)
        return Client(cluster), cluster

    def run(self, cfg: EvalConfig, out: Path, todo: list[Job], bar=None, on_done=None) -> int:
        if not todo:
            return 0
        from distributed import as_completed
        # here the jobs share this machine's cores; a remote cluster's workers keep their environment
        threads = None if self.scheduler else max(1, (os.cpu_count() or 1) // self.workers)
        cfg_json, run_id = cfg.model_dump(mode="json"), uuid.uuid4().hex[:8]
        client, cluster = self._client()
        ran, errors = 0, []
        try:
            futures, hires = {}, {}
            for job in todo:           # HiRes first in each group (harness.jobs)
                s, n, seed, m = job
                after = hires.get((s, n, seed)) if m != "hires" else None
                f = client.submit(_task, cfg_json, str(out), s, n, seed, m, threads, after,
                                  key=f"{m}-{s}@{n}-seed{seed}-{run_id}", pure=False)
                if m == "hires":
                    hires[(s, n, seed)] = f
                futures[f] = job
            for f in as_completed(list(futures)):
                job = futures[f]
                if f.status == "error":
                    errors.append((job, f.exception()))
                else:
                    ran += bool(f.result())
                if bar:
                    bar.set_postfix_str(_label(job))
                    bar.update(1)
                if on_done and f.status != "error":
                    on_done(job)
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
        if errors:
            # a job whose HiRes failed fails with HiRes's error: report each cause once
            causes = list(dict.fromkeys(_one_line(job, e) for job, e in errors))
            extra, other = len(errors) - 1, len(causes) - 1
            more = (f" ({extra} more job(s) not finished" + (f", {other} other failure(s) in their logs" if other else "")
                    + "; the finished runs are kept, rerun to resume)") if extra else ""
            first = errors[0][1]
            raise EvalError(f"{causes[0]}{more}") from (first if isinstance(first, BaseException) else None)
        return ran


def _one_line(job: Job, err) -> str:
    if isinstance(err, EvalError):
        return str(err)
    text = (str(err).strip().splitlines() or [""])[0]
    return f"{_label(job)} failed on its Dask worker: {type(err).__name__}: {text}"


def get_executor(name: str, workers: int | None = None, scheduler: str | None = None):
    """The executor ``name`` (local | dask); ``scheduler`` implies dask."""
    if scheduler and name == "local":
        name = "dask"
    if name not in EXECUTORS:
        raise ConfigError(f"--executor: expected one of {', '.join(EXECUTORS)}, got {name!r}")
    if name == "local":
        if workers is not None:
            raise ConfigError("--workers: only with --executor dask (the local executor runs one job at a time)")
        return LocalExecutor()
    return DaskExecutor(workers=workers, scheduler=scheduler)
