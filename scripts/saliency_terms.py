"""Which saliency term drives s, and the target level, where: by eccentricity and by speed.

    python scripts/saliency_terms.py jet-impact --n-star 4000 --frames 60

Runs ``vip`` (gaze "center", 960x540 G-buffer) for the given frames, makes one fresh saliency
evaluation, bins the live particles by gaze eccentricity and by speed and prints, per bin, the mean
s, the raw terms f_a (Eq. 3-4), f_m (Eq. 5) and f_T (Eq. 6-7), how much of s comes from
(1 - α)(f_a + f_m) and from α f_T after the per-term normalisation (Eq. 1-2,
docs/decisions/saliency-term-balance.md), and the mean Eq. 9 target level with its share at level 0
(the finest). Writes nothing. Not part of the evaluation
(docs/results/eval-paper/README.md quotes it)."""
from __future__ import annotations

import argparse

import numpy as np

ECC_BINS = [(0, 3), (3, 7.5), (7.5, 15), (15, 30), (30, 180)]
SPEED_BINS = [(0, 0.3), (0.3, 1), (1, 2), (2, 4), (4, 1e9)]


def main(argv=None) -> int:
    from vipfluid.saliency.terms import eccentricity_deg
    from vipfluid.simulation import Simulation
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("scene")
    ap.add_argument("--n-star", type=int, default=4000)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--alpha", type=float, default=None, help="Eq. 1's α (default: the model's, 2/3)")
    ap.add_argument("--term-balance", choices=["fixed", "per_term", "raw"], default=None,
                    help="saliency term_balance (default: the model's)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="another saliency setting, e.g. --set normalisation=running_percentile (repeatable)")
    a = ap.parse_args(argv)
    from vipfluid.cli import _kv
    sal = {k: v for k, v in (("alpha", a.alpha), ("term_balance", a.term_balance)) if v is not None}
    sal.update(_kv(item) for item in a.set)
    sim = Simulation(a.scene, n_star=a.n_star, method="vip", seed=a.seed, gaze="center", view_size=(960, 540),
                     saliency=sal)
    for _ in range(a.frames):
        sim.step()
    # one fresh evaluation on the particles as they are now (the model's per-particle fields are
    # in the order of its last evaluation; the solver's sort since may have moved the particles)
    sim.evaluate_targets()
    gs = sim.gaze.sample(sim.time, sim.camera)
    st = sim.state()
    n = len(st["x"])
    d = sim.saliency.numpy(n)
    ls = sim.saliency.last_stats
    w_s, w_t, scale = ls["w_s"], ls["w_t"], ls["scale"]
    from_s = w_s * (d["f_a"] + d["f_m"]) / scale
    from_t = w_t * d["f_T"] / scale
    ecc = eccentricity_deg(st["x"], gs.eye, gs.direction)
    speed = np.linalg.norm(st["v"], axis=1)
    print(f"{a.scene}, n* = {a.n_star}, frame {a.frames}: {n} particles; share of F from f_T "
          f"{from_t.sum() / (from_s.sum() + from_t.sum()):.2f}; s = 1 for {(d['s'] >= 0.999).mean():.2f}")

    def table(name, key, bins):
        print(f"{name:>12} | count | s    | f_a  | f_m  | f_T    | s from f_a+f_m | s from f_T | target | level 0")
        for lo, hi in bins:
            m = (key >= lo) & (key < hi)
            if m.any():
                print(f"{f'{lo:g}-{hi:g}' if hi < 1e8 else f'>= {lo:g}':>12} | {m.sum():5d} | {d['s'][m].mean():.2f} | "
                      f"{d['f_a'][m].mean():.2f} | {d['f_m'][m].mean():.2f} | {d['f_T'][m].mean():.4f} | "
                      f"{from_s[m].mean():14.2f} | {from_t[m].mean():10.2f} | {d['level'][m].mean():6.2f} | "
                      f"{(d['level'][m] == 0).mean():.2f}")
    table("ecc. (deg)", ecc, ECC_BINS)
    table("speed (m/s)", speed, SPEED_BINS)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
