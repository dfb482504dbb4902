"""f_T (Eq. 6) over a smaller gradient support than the paper's 2h: its cost and its correlation
with the 2h version on a real frame (issue 13's lever; benchmarks/NOTES.md §13).

    PYTHONPATH=src python benchmarks/saliency_support.py --scene faucet --n-star 4000 --frame 100

Runs vip to the frame (saliency every frame), then evaluates the saliency model on that one state,
G-buffer and densities with each --supports value; prints the f_T time (best of 3, its grid sort
included), the correlation of f_T (after the thickness trim), of the raw f_T and of s with the
first support's, and the share of particles whose target level (Eq. 9) is the same.
"""
from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="single-dam")
    ap.add_argument("--n-star", type=int, default=4000)
    ap.add_argument("--frame", type=int, default=100)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--supports", default="2.0,1.5,1.0", help="gradient supports in h_i; the first is the reference")
    a = ap.parse_args(argv)
    from vipfluid.simulation import Simulation

    sim = Simulation(a.scene, n_star=a.n_star, method="vip", seed=a.seed, adaptivity={"saliency_every": 1})
    for _ in range(a.frame):
        sim.step()
    p, n, sal = sim.particles, sim.particles.n, sim.saliency
    gs = sim.gaze.sample(sim.time, sim.camera)
    sim.solver.measure_density()
    sim.gbuf.render_fields(p.x, p.r, n=n, level=p.level)
    cfg0, out = sal.cfg, {}
    for sp in (float(v) for v in a.supports.split(",")):
        sal.cfg = cfg0.model_copy(update={"gradient_support": sp})
        ms = []
        for _ in range(3):
            sal.compute(p, n, sim.solver.rho, sim.gbuf.gbuffer, sim.camera, gs)
            ms.append(sal.timings["temporal"])
        out[sp] = {"ms": min(ms), **{k: getattr(sal, k).to_numpy()[:n].copy() for k in ("f_T", "f_T_raw", "s", "level")}}
    sal.cfg = cfg0
    corr = lambda u, v: float(np.corrcoef(u, v)[0, 1])  # noqa: E731
    ref_sp = next(iter(out))
    ref = out[ref_sp]
    print(f"{a.scene}, n* = {a.n_star}, frame {a.frame}, {n} particles; reference support {ref_sp} h\n")
    print("| support (h) | f_T ms | corr f_T | corr raw f_T | corr s | same target level |\n|---:|---:|---:|---:|---:|---:|")
    for sp, r in out.items():
        print(f"| {sp} | {r['ms']:.1f} | {corr(ref['f_T'], r['f_T']):.3f} | {corr(ref['f_T_raw'], r['f_T_raw']):.3f} | "
              f"{corr(ref['s'], r['s']):.3f} | {np.mean(ref['level'] == r['level']) * 100:.1f} % |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
