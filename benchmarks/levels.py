"""Where the levels are (issue 35, item 1): the fovea, the regions outside it, the count and KE.

    PYTHONPATH=src python benchmarks/levels.py --scene single-dam --n-star 4000 --frames 200 \
        --methods vip,fovfluid --out runs/levels-single-dam-4000.json [--set saliency.KEY=VALUE ...]

Every method runs in this process, one after the other, with the centre gaze (the default) and
the same seed. At the sample frames (``--sample``, default 30, 60, 90, 120, 150, 180):

* **fovea at level 0**: the fovea (``--fovea-deg``, 7.5: Table 1's) is cut into cells of
  ``--cell-deg`` (0.25) by the two angles of a particle's direction from the eye about the gaze;
  in each cell the particle nearest the eye (what a viewer sees there) is taken; the share of
  those at level 0. Cells without a particle do not count;
* **levels by region** (every live particle, in one region each, first match): ``fovea``
  (eccentricity < fovea), ``fast`` (|v| >= ``--fast`` m/s: splash, jet, impact), ``surface``
  (density < ``--surface`` rho0: the free surface's kernel deficiency), ``interior`` (the rest);
  per region the particle count and the share at each level.

Over the whole run: the mean particle count, mean CFL substeps and the kinetic energy
1/2 sum m v^2 averaged over ``--ke-frames`` (default 151-200). Prints one table per method and
writes every number to ``--out`` (JSON). Not timed: this measures where the particles are.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

REGIONS = ("fovea", "fast", "surface", "interior")


def fovea_level0(x, level, eye, g, fovea_deg: float, cell_deg: float) -> tuple[float, int]:
    """Share at level 0 of the particles nearest the eye in each ``cell_deg`` cell of the fovea
    disc (angles about the gaze direction ``g``), and the number of cells holding a particle."""
    g = np.asarray(g, np.float64) / np.linalg.norm(g)
    up = np.array([0.0, 1.0, 0.0]) if abs(g[1]) < 0.9 else np.array([1.0, 0.0, 0.0])
    right = np.cross(g, up)
    right /= np.linalg.norm(right)
    up = np.cross(right, g)
    d = np.asarray(x, np.float64) - np.asarray(eye, np.float64)
    z = d @ g
    ok = z > 1e-6
    ax = np.degrees(np.arctan2(d @ right, z))
    ay = np.degrees(np.arctan2(d @ up, z))
    ok &= ax * ax + ay * ay < fovea_deg * fovea_deg
    if not ok.any():
        return float("nan"), 0
    idx = np.flatnonzero(ok)
    cx = np.floor(ax[idx] / cell_deg).astype(np.int64)
    cy = np.floor(ay[idx] / cell_deg).astype(np.int64)
    key = (cy + 10_000) * 20_000 + (cx + 10_000)
    dist = np.linalg.norm(d[idx], axis=1)
    order = np.lexsort((dist, key))                 # by cell, then nearest first
    first = np.ones(len(order), bool)
    first[1:] = key[order][1:] != key[order][:-1]
    nearest = idx[order[first]]
    return float((np.asarray(level)[nearest] == 0).mean()), int(first.sum())


def regions(x, v, rho, eye, g, rho0: float, fovea_deg: float, fast: float, surface: float) -> np.ndarray:
    """Region index (REGIONS) of every particle."""
    from vipfluid.saliency.terms import eccentricity_deg
    ecc = eccentricity_deg(x, eye, g)
    speed = np.linalg.norm(v, axis=1)
    r = np.full(len(x), 3, np.int8)
    r[rho < surface * rho0] = 2
    r[speed >= fast] = 1
    r[ecc < fovea_deg] = 0
    return r


def run_method(method: str, a, overrides: dict) -> dict:
    from vipfluid.simulation import Simulation
    kw = {k: dict(v) for k, v in overrides.items() if v}
    if method not in ("vip", "vip-tsp"):
        kw.pop("saliency", None)
    if method not in ("vip", "vip-tsp", "fovfluid"):
        kw.pop("adaptivity", None)
    sim = Simulation(a.scene, n_star=a.n_star, method=method, seed=a.seed, **kw)
    rho0 = float(sim.table.rest_density)
    if getattr(sim, "gaze", None) is None:       # hires / lores read no gaze: the same centre gaze
        from vipfluid.gaze import gaze_from_spec
        from vipfluid.render.scene_view import camera_for
        cam = camera_for(sim.scene, *sim.view_size)
        gaze, camera = gaze_from_spec("center", cam), cam
    else:
        gaze, camera = sim.gaze, sim.camera
    N = sim.cfg.n_levels
    ke, counts, substeps, samples, nonfinite = [], [], [], [], 0
    lo, hi = a.ke_frames
    t0 = time.perf_counter()
    for f in range(1, a.frames + 1):
        st = sim.step()
        counts.append(st.particles)
        nonfinite += int((getattr(sim, "last_targets", None) or {}).get("nonfinite", 0))
        substeps.append(st.substeps)
        if lo <= f <= hi:
            s = sim.state()
            ke.append(0.5 * float((s["m"] * (s["v"] ** 2).sum(axis=1)).sum()))
        if f in a.sample:
            s = sim.state()
            n = len(s["x"])
            rho = sim.solver.rho.to_numpy()[:n]
            gs = gaze.sample(sim.time, camera)
            share, cells = fovea_level0(s["x"], s["level"], gs.eye, gs.direction, a.fovea_deg, a.cell_deg)
            reg = regions(s["x"], s["v"], rho, gs.eye, gs.direction, rho0, a.fovea_deg, a.fast, a.surface)
            by = {}
            for k, name in enumerate(REGIONS):
                m = reg == k
                h = np.bincount(s["level"][m], minlength=N)[:N]
                by[name] = {"n": int(m.sum()), "levels": [round(float(c) / max(int(m.sum()), 1), 3) for c in h]}
            samples.append({"frame": f, "fovea_level0": share, "fovea_cells": cells, "particles": n,
                            "regions": by})
    return {"method": method, "frames": a.frames, "seconds": round(time.perf_counter() - t0, 1),
            "mean_particles": float(np.mean(counts)), "mean_substeps": float(np.mean(substeps)),
            "ke_mean": float(np.mean(ke)) if ke else float("nan"), "ke_frames": [lo, hi], "samples": samples,
            "saliency_nonfinite": nonfinite,
            "settings": overrides}


def print_table(r: dict) -> None:
    print(f"\n{r['method']}: mean particles {r['mean_particles']:.0f}, substeps {r['mean_substeps']:.2f}, "
          f"KE frames {r['ke_frames'][0]}-{r['ke_frames'][1]} {r['ke_mean']:.1f} J, non-finite saliency "
          f"{r['saliency_nonfinite']} ({r['seconds']:.0f} s)")
    print("frame | fovea L0 (cells) | particles | " + " | ".join(f"{k}: n, L0..L3 %" for k in REGIONS))
    for s in r["samples"]:
        parts = []
        for k in REGIONS:
            g = s["regions"][k]
            parts.append(f"{g['n']:5d} " + "/".join(f"{100 * c:.0f}" for c in g["levels"]))
        print(f"{s['frame']:5d} | {s['fovea_level0']:.2f} ({s['fovea_cells']:4d})      | {s['particles']:9d} | "
              + " | ".join(parts))


def main(argv=None) -> int:
    from vipfluid import backend
    from vipfluid.cli import _kv as parse_set    # the CLI's --set KEY=VALUE reading (TOML values)
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--scene", default="single-dam")
    ap.add_argument("--n-star", type=int, default=4000)
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--methods", default="vip,fovfluid")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sample", default="30,60,90,120,150,180")
    ap.add_argument("--ke-frames", default="151-200")
    ap.add_argument("--fovea-deg", type=float, default=7.5)
    ap.add_argument("--cell-deg", type=float, default=0.25)
    ap.add_argument("--fast", type=float, default=2.0, help="m/s from which a particle is in 'fast'")
    ap.add_argument("--surface", type=float, default=0.95, help="density / rho0 below which it is in 'surface'")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--set", action="append", default=[], metavar="SECTION.KEY=VALUE",
                    help="saliency.* / adaptivity.* / solver.* overrides (vip's saliency only)")
    ap.add_argument("--out", type=Path)
    a = ap.parse_args(argv)
    a.sample = {int(s) for s in a.sample.split(",") if s}
    a.ke_frames = tuple(int(s) for s in a.ke_frames.split("-"))
    overrides: dict[str, dict] = {"saliency": {}, "adaptivity": {}, "solver": {}}
    for item in a.set:
        key, value = parse_set(item)
        sec, _, field = key.partition(".")
        if sec not in overrides or not field:
            ap.error(f"--set {item}: expected saliency.KEY, adaptivity.KEY or solver.KEY")
        overrides[sec][field] = value
    backend.init("cpu", threads=a.threads)
    out = {"scene": a.scene, "n_star": a.n_star, "seed": a.seed, "fovea_deg": a.fovea_deg, "cell_deg": a.cell_deg,
           "fast": a.fast, "surface": a.surface, "runs": []}
    for m in a.methods.split(","):
        r = run_method(m, a, overrides)
        print_table(r)
        out["runs"].append(r)
        if a.out:
            a.out.parent.mkdir(parents=True, exist_ok=True)
            tmp = a.out.with_suffix(".tmp")
            tmp.write_text(json.dumps(out, indent=1))
            tmp.replace(a.out)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
