"""Table 1's PSNR@salient of one method against HiRes, per seed and mean (issue 13, item 6).

    PYTHONPATH=src python benchmarks/quality.py --scenes single-dam,jet-impact,faucet \
        --n-star 2000 --seeds 0,1,2 --methods vip,fovfluid --out runs/quality-2000
    PYTHONPATH=src python benchmarks/quality.py ... --tag vip-k1 --set saliency_every=1

The quick evaluation's protocol (`vipfluid eval --preset quick`: 40 frames, the HiRes frame 30
converted into each method's particles, compared 5 frames later at 192x108; the paper's §5.2.1,
docs/decisions/eval-protocol.md) at any n* and scenes, through the same job code as the
harness. One HiRes reference per (scene, n*, seed) under --out, made once and reused by every
later call with the same --out: run this script at another commit (its src on PYTHONPATH) with
the same --out and a --tag to compare that commit's method against the same references.
``--set KEY=VALUE`` (repeatable) gives AdaptivityConfig overrides (JSON values) to the adaptive
runs of this call. Prints one row per (scene, seed, tag) and the mean per scene; writes
``<out>/<tag>.json``.
"""
from __future__ import annotations

import argparse
import json
import statistics as st
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

METRICS = ("psnr_salient", "psnr_overall", "psnr_fovea", "ssim_static")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", default="single-dam,jet-impact,faucet")
    ap.add_argument("--n-star", type=int, default=2000)
    ap.add_argument("--seeds", default="0,1,2")
    ap.add_argument("--methods", default="vip")
    ap.add_argument("--tag", default=None, help="name of this call's runs (default: the method)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="AdaptivityConfig override for the adaptive runs (JSON value)")
    ap.add_argument("--out", required=True)
    a = ap.parse_args(argv)
    from vipfluid.eval import job
    from vipfluid.eval.config import eval_config

    over = {}
    for kv in a.set:
        k, _, v = kv.partition("=")
        if not k or not v:
            ap.error(f"--set: expected KEY=VALUE, got {kv!r}")
        over[k] = json.loads(v)
    scenes, seeds = a.scenes.split(","), [int(s) for s in a.seeds.split(",")]
    methods = a.methods.split(",")
    cfg = eval_config("quick", scenes=scenes, n_stars=[a.n_star], methods=["hires", *methods])
    base = Path(a.out)
    rows = []
    for method in methods:
        tag = a.tag if a.tag and len(methods) == 1 else (f"{a.tag}-{method}" if a.tag else method)
        for sc in scenes:
            for seed in seeds:
                d = base / f"{sc}-{a.n_star}-{seed}"
                if not (d / "hires" / "result.json").exists():
                    job.run(job.make_spec(cfg, sc, a.n_star, seed, "hires", d / "hires", d / "hires"))
                r = job.run(job.make_spec(cfg, sc, a.n_star, seed, method, d / tag, d / "hires", adaptivity=over))
                q = r["quality"]
                parts = st.mean(row["particles"] for row in r["rows"])
                rows.append({"tag": tag, "method": method, "scene": sc, "seed": seed, "particles": parts,
                             **{m: q[m] for m in METRICS}})
                print(f"{tag:>14} {sc:>11} seed {seed}: " + "  ".join(f"{m} {q[m]:.3f}" for m in METRICS)
                      + f"  particles {parts:.0f}", flush=True)
        per = [r for r in rows if r["tag"] == tag]
        (base / f"{tag}.json").write_text(json.dumps({"n_star": a.n_star, "overrides": over, "rows": per}, indent=1))
    print("\n| tag | scene | seeds | PSNR@salient | PSNR@overall | SSIM-static | particles |\n|---|---|---:|---:|---:|---:|---:|")
    for tag in dict.fromkeys(r["tag"] for r in rows):
        for sc in scenes:
            g = [r for r in rows if r["tag"] == tag and r["scene"] == sc]
            print(f"| {tag} | {sc} | {len(g)} | {st.mean(r['psnr_salient'] for r in g):.2f} | "
                  f"{st.mean(r['psnr_overall'] for r in g):.2f} | {st.mean(r['ssim_static'] for r in g):.3f} | "
                  f"{st.mean(r['particles'] for r in g):.0f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
