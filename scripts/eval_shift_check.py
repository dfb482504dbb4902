"""How much of Table 1's PSNR@salient is a chaotic pattern rather than a method's error.

    python scripts/eval_shift_check.py runs/eval jet-impact@16000 --seed 0

Scores, in the salient mask of one (scene, n*, seed) group of an evaluation directory, (a) HiRes's
own frames k = 2, 5, 10 after the compared one (the same run shifted in time: what the flow's own
motion costs in PSNR), and (b) each compared method's image sharp and after a 1 and 2 px Gaussian
blur (what smoothness alone gains). Reads compare/SCENE@N/seedS/ (reference.png, METHOD.png,
mask-salient.png) and runs/SCENE@N/seedS/hires/frames.npy; writes nothing. Not part of the
evaluation (docs/results/eval-paper/README.md quotes it)."""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np


def main(argv=None) -> int:
    import imageio.v3 as iio
    from skimage.filters import gaussian

    from vipfluid.metrics.image import psnr, read_png
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("eval_dir", type=Path)
    ap.add_argument("group", help="SCENE@N, e.g. jet-impact@16000")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--methods", default="lores,fovfluid,vip")
    a = ap.parse_args(argv)
    cmp_dir = a.eval_dir / "compare" / a.group / f"seed{a.seed}"
    frames_p = a.eval_dir / "runs" / a.group / f"seed{a.seed}" / "hires" / "frames.npy"
    for p in (cmp_dir / "reference.png", cmp_dir / "mask-salient.png", frames_p):
        if not p.exists():
            ap.error(f"{p} is missing (a finished group of a `vipfluid eval --out` directory, reported)")
    ref = read_png(cmp_dir / "reference.png")
    m = iio.imread(cmp_dir / "mask-salient.png")
    mask = (m[..., 0] if m.ndim == 3 else m) > 127
    frames = np.load(frames_p, mmap_mode="r")
    k0 = int(np.argmin([np.abs(frames[i].astype(float) - ref).mean() for i in range(len(frames))]))
    print(f"{a.group} seed {a.seed}: the reference is HiRes's frame {k0 + 1}; PSNR@salient against it")

    def score(img) -> float:                       # Table 1's PSNR (metrics.image), in the salient mask
        return psnr(ref, img, mask).value
    for k in (2, 5, 10):
        if k0 + k < len(frames):
            print(f"  HiRes, {k:2d} frames later: {score(frames[k0 + k]):6.2f} dB")
    for meth in a.methods.split(","):
        p = cmp_dir / f"{meth}.png"
        if not p.exists():
            print(f"  {meth}: no compared image", file=sys.stderr)
            continue
        img = read_png(p)
        blur = [score(gaussian(img, sigma=s, channel_axis=2)) for s in (1.0, 2.0)]     # floats in [0, 1]
        print(f"  {meth:9s} sharp {score(img):6.2f} dB, blurred 1 px {blur[0]:6.2f}, 2 px {blur[1]:6.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
