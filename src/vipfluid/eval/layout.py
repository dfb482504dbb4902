"""Where an evaluation keeps each run: ``OUT/runs/SCENE@N/METHOD/`` (shared by the harness that
runs the jobs and the report that reads them)."""
from __future__ import annotations

from pathlib import Path


def job_dir(out: Path, scene: str, n_star: int, method: str) -> Path:
    return Path(out) / "runs" / f"{scene}@{n_star}" / method
