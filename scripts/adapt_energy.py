"""Where does vip's extra kinetic energy come from? One simulation per variant, one table.

    PYTHONPATH=src python scripts/adapt_energy.py --n-star 2000 --frames 200 \
        hires vip vip:freeze=40 vip:hysteresis=1.5

A variant is a method with options: ``freeze=F`` stops split and merge after frame F (the levels
stay as they are), ``hysteresis=H`` sets the coarsening margin of the target level (levels;
Simulation.level_hysteresis, default 0.5), ``relax=K`` sets ``relax_iterations``. Printed per
variant after frame 150: mean kinetic energy 1/2 sum m v^2 (J), median of the largest speed,
mean substeps, mean splits + merges per frame (after frame 100) and the mass fraction above
``--high`` metres. Used for the closing note of issue 6 (docs/results/eval-paper-16000/README.md).
"""
from __future__ import annotations

import argparse
import json
import statistics as st
import sys
from pathlib import Path

import numpy as np


def window(rows: list, start: int) -> list:
    """Rows from frame ``start`` + 1 on, or the second half of a shorter run."""
    return rows[start:] if len(rows) > start else rows[len(rows) // 2:]


def run(variant: str, scene: str, n_star: int, frames: int, high: float) -> dict:
    from vipfluid import Simulation
    method, _, opts = variant.partition(":")
    kv = dict(o.split("=", 1) for o in opts.split(",") if o)
    solver = {"relax_iterations": int(kv["relax"])} if "relax" in kv else None
    sim = Simulation(scene, n_star=n_star, method=method, solver=solver)
    if "hysteresis" in kv:
        sim.level_hysteresis = float(kv["hysteresis"])
    freeze = int(kv["freeze"]) if "freeze" in kv else None
    rows = []
    for _ in range(frames):
        if freeze is not None and sim.frame >= freeze:
            sim._adapt_frame = lambda: {}          # levels frozen from here on
        s = sim.step()
        n = sim.particles.n
        m = sim.particles.m.to_numpy()[:n]
        x = sim.particles.x.to_numpy()[:n]
        v = sim.particles.v.to_numpy()[:n]
        rows.append({"frame": s.frame, "ke": 0.5 * float(np.sum(m * np.sum(v * v, 1))), "vmax": s.max_speed,
                     "substeps": s.substeps, "events": s.splits + s.merges,
                     "high": float(np.sum(m[x[:, 1] > high]) / np.sum(m))})
    late, mid = window(rows, 150), window(rows, 100)
    return {"variant": variant, "late": late[0]["frame"], "mid": mid[0]["frame"], "ke": st.mean(r["ke"] for r in late), "vmax": st.median(r["vmax"] for r in late),
            "substeps": st.mean(r["substeps"] for r in late), "events": st.mean(r["events"] for r in mid),
            "high": st.mean(r["high"] for r in late), "rows": rows}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("variants", nargs="+")
    ap.add_argument("--scene", default="single-dam")
    ap.add_argument("--n-star", type=int, default=2000)
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--high", type=float, default=0.55, help="height (m) above which mass counts as thrown up")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--json", type=Path, default=None, help="write every variant's per-frame rows here")
    a = ap.parse_args(argv)
    from vipfluid import backend
    backend.init("cpu", threads=a.threads)
    res = [run(v, a.scene, a.n_star, a.frames, a.high) for v in a.variants]
    print(f"{a.scene}, n* = {a.n_star}, {a.frames} frames; KE, max speed, substeps and mass over frames "
          f"{res[0]['late']}-{a.frames}, splits+merges over frames {res[0]['mid']}-{a.frames}")
    print(f"| variant | KE (J) | max speed (m/s) | substeps | splits+merges / frame | mass above {a.high} m |")
    print("|---|---:|---:|---:|---:|---:|")
    for r in res:
        print(f"| {r['variant']} | {r['ke']:.1f} | {r['vmax']:.2f} | {r['substeps']:.1f} | {r['events']:.0f} | {100 * r['high']:.2f} % |")
    if a.json:
        a.json.write_text(json.dumps(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
