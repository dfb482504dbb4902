"""Where an evaluation keeps each run: ``OUT/runs/SCENE@N/seedS/METHOD/`` and its compared frames
``OUT/compare/SCENE@N/seedS/`` (shared by the harness that runs the jobs and the report that reads
them). Evaluations made before seeds kept one seed as ``OUT/runs/SCENE@N/METHOD/``;
:func:`migrate_single_seed` moves such runs to the seed's directory."""
from __future__ import annotations

import shutil
from pathlib import Path


def group_dir(out: Path, scene: str, n_star: int, seed: int) -> Path:
    """The runs of one (scene, n*, seed): HiRes and the methods compared with it."""
    return Path(out) / "runs" / f"{scene}@{n_star}" / f"seed{seed}"


def job_dir(out: Path, scene: str, n_star: int, seed: int, method: str) -> Path:
    return group_dir(out, scene, n_star, seed) / method


def compare_dir(out: Path, scene: str, n_star: int, seed: int) -> Path:
    """The compared frames and masks of one (scene, n*, seed), beside the tables."""
    return Path(out) / "compare" / f"{scene}@{n_star}" / f"seed{seed}"


def migrate_single_seed(out: Path, seed: int, methods) -> list[str]:
    """Move the runs of an evaluation made before seeds (``runs/SCENE@N/METHOD/`` and
    ``METHOD.log``) to ``runs/SCENE@N/seedS/``, and drop its ``compare/SCENE@N/*.png`` (rewritten
    from the runs by the report). Returns the moved run directories (relative to ``out``)."""
    out = Path(out)
    moved = []
    for g in sorted((out / "runs").glob("*@*")):
        if not g.is_dir():
            continue
        for m in methods:
            for old, new in ((g / m, g / f"seed{seed}" / m), (g / f"{m}.log", g / f"seed{seed}" / f"{m}.log")):
                if old.exists() and not new.exists():
                    new.parent.mkdir(parents=True, exist_ok=True)
                    shutil.move(str(old), str(new))
                    if old.name == m:
                        moved.append(str(new.relative_to(out)))
    for c in sorted((out / "compare").glob("*@*")):
        for f in c.glob("*.png"):
            f.unlink()
    return moved


LAYOUT = "runs/SCENE@N/seedS/METHOD"
"""Recorded in eval.json; an eval.json without it holds the single-seed layout before seeds."""
