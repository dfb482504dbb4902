"""Figures like the paper's: Figure 4 (saliency maps for alpha = 0, 1/3, 2/3, 1) and a Figure 1-like
row (lores, fovfluid, vip, hires; shaded and level views) for single-dam.

    python scripts/figures.py --n-star 2000 --frames 45 --out docs/img

Every method starts from the same scene and seed and runs the same number of frames; the gaze is
the scene camera's look-at point unless --gaze says otherwise.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np


def _grid(images, titles, rows, cols, path, suptitle):
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    h, w = images[0].shape[:2]
    fig, axes = plt.subplots(rows, cols, figsize=(cols * w / 100, rows * h / 100 + 0.5), dpi=100, squeeze=False)
    for ax, img, t in zip(axes.flat, images, titles, strict=False):
        ax.imshow(img)
        ax.set_title(t, fontsize=9)
        ax.axis("off")
    fig.suptitle(suptitle, fontsize=10)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    print(f"wrote {path}")


def figure4(args, out: Path) -> None:
    from vipfluid import Simulation
    from vipfluid.render.scene_view import renderer_for
    from vipfluid.saliency import SaliencyConfig, saliency_of_state
    sim = Simulation(args.scene, n_star=args.n_star, method="vip", seed=args.seed, gaze=args.gaze,
                     view_size=(args.width, args.height))
    for _ in range(args.frames):
        sim.step()
    p, n = sim.particles, sim.particles.n
    gs = sim.gaze.sample(sim.time, sim.camera)
    r = renderer_for(sim.scene, "scalar", False, args.width, args.height, sim.cfg.n_levels, scalar_range=(0.0, 1.0))
    x, rad = p.x.to_numpy()[:n], p.r.to_numpy()[:n]
    imgs, titles = [], []
    for alpha, label in ((0.0, "0"), (1 / 3, "1/3"), (2 / 3, "2/3"), (1.0, "1")):
        m, _gb, _cam = saliency_of_state(sim, gs, SaliencyConfig(alpha=alpha, n_levels=sim.cfg.n_levels),
                                         args.width, args.height)
        imgs.append(r.render(x, rad, scalar=m.s.to_numpy()[:n], gaze=gs.overlay(sim.camera)))
        titles.append(f"alpha = {label}" + (" (spatial only)" if alpha == 0 else " (temporal only)" if alpha == 1 else ""))
    _grid(imgs, titles, 1, 4, out / "figure4-saliency-alpha.jpg",
          f"{args.scene}: saliency s for alpha = 0, 1/3, 2/3, 1 (Eq. 1), frame {args.frames}, n* = {args.n_star}")


def figure1(args, out: Path) -> None:
    from vipfluid import Simulation
    from vipfluid.render.scene_view import renderer_for
    shaded, level, titles = [], [], []
    for m in ("lores", "fovfluid", "vip", "hires"):
        sim = Simulation(args.scene, n_star=args.n_star, method=m, seed=args.seed, gaze=args.gaze,
                         view_size=(args.width, args.height))
        ns = []
        for _ in range(args.frames):
            ns.append(sim.step().particles)
        st = sim.state()
        gaze = sim.gaze.sample(sim.time, sim.camera).overlay(sim.camera) if sim.method.adaptive else None
        for mode, acc in (("shaded", shaded), ("level", level)):
            r = renderer_for(sim.scene, mode, False, args.width, args.height, sim.cfg.n_levels)
            acc.append(r.render(st["x"], st["r"], level=st["level"], gaze=gaze))
        titles.append(f"{m}: {st['x'].shape[0]:,} particles (mean {np.mean(ns):,.0f})")
    _grid(shaded + level, titles + [t.split(":")[0] + " levels (white fine, blue coarse)" for t in titles], 2, 4,
          out / "figure1-methods.jpg", f"{args.scene}, n* = {args.n_star}, frame {args.frames}")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="single-dam")
    ap.add_argument("--n-star", type=int, default=2000)
    ap.add_argument("--frames", type=int, default=45)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--gaze", default="center")
    ap.add_argument("--width", type=int, default=480)
    ap.add_argument("--height", type=int, default=270)
    ap.add_argument("--arch", default="cpu")
    ap.add_argument("--out", default="docs/img")
    ap.add_argument("--only", choices=["figure1", "figure4"], default=None)
    a = ap.parse_args(argv)
    from vipfluid import backend
    backend.init(a.arch)
    out = Path(a.out)
    if a.only in (None, "figure4"):
        figure4(a, out)
    if a.only in (None, "figure1"):
        figure1(a, out)
    return 0


if __name__ == "__main__":
    sys.exit(main())
