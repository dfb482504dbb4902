"""Backfill ``saliency_rank.npy`` (the HiRes reference's F per pixel, which ranks Table 1's salient
region without the ties of the clamped s) for HiRes runs of an evaluation made before the hires job
wrote it (docs/decisions/eval-masks.md).

The reference frame is the continuous HiRes run's frame ``compare_frame``. Its state was not
kept, only the checkpoint ``compare_after`` frames earlier, so this reruns HiRes from that
checkpoint for ``compare_after`` frames, renders it and compares the render with the kept
``reference.png`` (printed: identical pixels, PSNR), then computes the saliency of that state.

    python scripts/eval_backfill_rank.py DIR [--force]
"""
import argparse
import json
import sys
from pathlib import Path

import numpy as np


def backfill(out: Path, scene: str, n_star: int, seed: int, force: bool) -> dict | None:
    from vipfluid import backend
    from vipfluid.eval.config import EvalConfig
    from vipfluid.eval.job import reference_saliency
    from vipfluid.eval.layout import job_dir
    from vipfluid.gaze import gaze_from_spec
    from vipfluid.io.output import write_json_atomic
    from vipfluid.metrics import psnr, read_png
    from vipfluid.render.scene_view import camera_for, renderer_for
    from vipfluid.simulation import Simulation

    cfg = EvalConfig.model_validate(json.loads((out / "eval.json").read_text())["config"])
    d = job_dir(out, scene, n_star, seed, "hires")
    if not (d / "result.json").exists() or ((d / "saliency_rank.npy").exists() and not force):
        return None
    backend.init(cfg.arch)
    W, H = cfg.width, cfg.height
    sim = Simulation(scene, n_star=n_star, method="hires", seed=seed, arch=cfg.arch, gaze=cfg.gaze,
                     view_size=(W, H), temporal=cfg.temporal)
    sim.load_state(d / "checkpoint.npz", convert=False)   # a State file, or an older x, v, level checkpoint
    for _ in range(cfg.compare_after):
        sim.step()
    shaded = renderer_for(sim.scene, "shaded", False, W, H, sim.cfg.n_levels)
    st = sim.state()
    img = shaded.render(st["x"], st["r"], level=st.get("level"))
    ref = read_png(d / "reference.png")
    cam = camera_for(sim.scene, W, H)
    maps = reference_saliency(sim, W, H, gaze_from_spec(cfg.gaze, cam).sample(sim.time, cam))
    np.save(d / "saliency_rank.npy", maps["F"])
    info = {"source": "rerun from checkpoint.npz (scripts/eval_backfill_rank.py)",
            "pixels_identical_to_reference": float(np.mean(np.all(img == ref, axis=-1))),
            "psnr_to_reference_db": psnr(ref, img).value}
    write_json_atomic(d / "saliency_rank.json", info)
    return info


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("out")
    ap.add_argument("--force", action="store_true")
    a = ap.parse_args(argv)
    out = Path(a.out)
    # runs/SCENE@N/seedS/ (an evaluation made before seeds is moved there by the next `vipfluid eval`)
    runs = sorted(p for p in (out / "runs").glob("*@*/seed*") if p.is_dir())
    for r in runs:
        scene, n = r.parent.name.split("@")
        info = backfill(out, scene, int(n), int(r.name.removeprefix("seed")), a.force)
        print(f"{r.parent.name}/{r.name}: " + (json.dumps(info) if info else "nothing to do"))
    return 0


if __name__ == "__main__":
    sys.exit(main())
