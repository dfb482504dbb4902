"""Table 1's comparison of vip under another reading of Eq. 1, against a kept HiRes reference.

    python scripts/eval_reading_check.py runs/eval single-dam@32000 --seed 0 --reading raw

Re-runs only the Table 1 part of one vip job (the HiRes checkpoint converted into vip's particles,
``compare_after`` frames, rendered and scored in the reference's masks, :func:`vipfluid.eval.job.
compare`) with the saliency override of ``--reading``: ``default`` (today's model,
docs/decisions/saliency-absolute.md), ``relative`` (the reading before issue 35, with which the
published rows were made; the split/merge settings of the run are today's), ``raw`` (that reading
with Eq. 1 on the raw terms) or ``a13`` (that reading with α = 1/3). Writes compare.png under ``--out``; prints PSNR@fovea / salient / overall, SSIM-static
and the particles at the compared frame. The run from the initial state (Table 2) is not redone.
Not part of the evaluation (docs/results/eval-paper/README.md quotes it)."""
from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

# the saliency readings before issue 35 (docs/decisions/saliency-absolute.md has today's default)
RELATIVE = {"term_balance": "per_term", "normalisation": "running_percentile", "acuity": "display",
            "velocity_term": "relative", "manifold_occlusion": False}
READINGS = {"default": {}, "relative": RELATIVE, "raw": {**RELATIVE, "term_balance": "raw"},
            "a13": {**RELATIVE, "alpha": 1.0 / 3.0}}


def main(argv=None) -> int:
    from vipfluid import backend
    from vipfluid.eval import job
    from vipfluid.eval.config import EvalConfig
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("eval_dir", type=Path)
    ap.add_argument("group", help="SCENE@N, e.g. single-dam@32000")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--reading", choices=sorted(READINGS), default="raw")
    ap.add_argument("--out", type=Path, default=Path("runs/reading-check"))
    a = ap.parse_args(argv)
    spec = json.loads((a.eval_dir / "runs" / a.group / f"seed{a.seed}" / "vip" / "spec.json").read_text())
    spec["saliency"] = {**spec.get("saliency", {}), **READINGS[a.reading]}   # the job spec's override (job.make_spec)
    spec["dir"] = str(a.out / a.group / f"seed{a.seed}" / a.reading)
    spec["reference_dir"] = str(a.eval_dir / "runs" / a.group / f"seed{a.seed}" / "hires")
    Path(spec["dir"]).mkdir(parents=True, exist_ok=True)
    cfg = EvalConfig.model_validate(spec["config"])
    backend.init(cfg.arch)
    t0 = time.perf_counter()
    r = job.compare(spec, cfg, False)
    q, last = r["quality"], r["compare_rows"][-1]
    sc = r["compare_saliency"]
    print(f"{a.group} seed {a.seed} {a.reading} (term_balance {sc['term_balance']}, alpha {sc['alpha']:.3f}): PSNR@fovea {q['psnr_fovea']:.2f}, @salient {q['psnr_salient']:.2f}, "
          f"@overall {q['psnr_overall']:.2f} dB, SSIM-static {q['ssim_static']:.3f}; {last['particles']} particles "
          f"(per level {last.get('particles_per_level')}); {time.perf_counter() - t0:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
