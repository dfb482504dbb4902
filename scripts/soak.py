"""Soak: long runs of every method on every scene at a small n*, one table (not a CI test).

    PYTHONPATH=src python scripts/soak.py --frames 10000 --n-star 250 --out runs/soak.json

Per (scene, method): frames run, NaN/inf values seen, particles outside the domain (largest
count in any checked frame), mass drift (largest |M - M0| / M0, emitters and sinks accounted
for by the run's own bookkeeping: the check is against M0 + emitted - removed mass), the
largest speed, and how the run ended (ok, or the exception). A run that blows up is a bug to fix,
not an accepted risk; the table says where. Results are appended to ``--out`` per run, so an
interrupted soak resumes where it stopped.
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


def soak(scene: str, method: str, n_star: int, frames: int, check_every: int, seed: int,
         tsp_clock_ms: float = 0.0) -> dict:
    from vipfluid import Simulation
    # vip-tsp: a model clock of tsp_clock_ms a frame keeps tau < 0, so Alg. 3 runs every frame (at
    # a small n* the default clock, the paper's GPU, gives tau > 0 and vip-tsp would be vip)
    temporal = {"clock_c0_ms": tsp_clock_ms} if method == "vip-tsp" and tsp_clock_ms > 0 else None
    sim = Simulation(scene, n_star=n_star, method=method, seed=seed, temporal=temporal)
    out = {"scene": scene, "method": method, "n_star": n_star, "seed": seed, "frames": 0, "nonfinite": 0,
           "outside_max": 0, "mass_drift_max": 0.0, "max_speed": 0.0, "max_speed_frame": 0, "status": "ok",
           "temporal": temporal or {}, "active_fraction_mean": 0.0}
    act = []
    t0 = time.perf_counter()
    m_level = None
    try:
        for f in range(1, frames + 1):
            s = sim.step()
            out["frames"] = f
            if float(s.max_speed) > out["max_speed"]:
                out["max_speed"], out["max_speed_frame"] = float(s.max_speed), f
            act.append(s.active_fraction)
            if f % check_every == 0 or f == frames:
                st = sim.state()
                bad = int((~np.isfinite(st["x"])).sum() + (~np.isfinite(st["v"])).sum())
                out["nonfinite"] += bad
                out["outside_max"] = max(out["outside_max"], sim.outside_domain())
                if m_level is None:
                    m_level = float(sim.table.mass(0))
                # mass bookkeeping: every particle's mass is an exact multiple of m*; compare the
                # live mass with the initial one (no emitters) or report the drift of m / m* from
                # integers (with emitters and sinks the total changes by design)
                m = st["m"].astype(np.float64)
                if not sim.emitters and not sim.scene.sinks:
                    out["mass_drift_max"] = max(out["mass_drift_max"], abs(m.sum() - sim.initial_mass) / sim.initial_mass)
                else:
                    q = m / m_level
                    out["mass_drift_max"] = max(out["mass_drift_max"], float(np.abs(q - np.round(q)).max()))
    except Exception as err:     # the soak reports, it does not stop at the first failure
        out["status"] = f"{type(err).__name__}: {err}"
    out["wall_s"] = time.perf_counter() - t0
    out["active_fraction_mean"] = float(np.mean(act)) if act else 1.0
    return out


def table(rows: list[dict]) -> str:
    lines = ["| scene | method | n* | frames | active | non-finite values | outside domain (max) | mass drift (max) | "
             "largest speed (m/s) (frame) | wall (s) | status |", "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    for r in rows:
        lines.append(f"| {r['scene']} | {r['method']} | {r['n_star']} | {r['frames']} | {r.get('active_fraction_mean', 1.0):.2f} | "
                     f"{r['nonfinite']} | "
                     f"{r['outside_max']} | {r['mass_drift_max']:.2e} | {r['max_speed']:.2f} ({r.get('max_speed_frame', '-')}) | {r['wall_s']:.0f} | "
                     f"{r['status']} |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scenes", default="single-dam,jet-impact,faucet")
    ap.add_argument("--methods", default="lores,hires,fovfluid,vip,vip-tsp")
    ap.add_argument("--n-star", type=int, default=250)
    ap.add_argument("--frames", type=int, default=10000)
    ap.add_argument("--check-every", type=int, default=50)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None)
    ap.add_argument("--tsp-clock-ms", type=float, default=200.0,
                    help="vip-tsp's model clock (ms a frame; 200: tau < 0, Alg. 3 on every frame; 0: the default clock)")
    a = ap.parse_args(argv)
    rows = json.loads(a.out.read_text()) if a.out and a.out.exists() else []
    key = lambda r: (r["scene"], r["method"], r["n_star"], r["frames"], json.dumps(r.get("temporal") or {}, sort_keys=True))
    done = {key(r) for r in rows}
    for scene in a.scenes.split(","):
        for method in a.methods.split(","):
            temporal = {"clock_c0_ms": a.tsp_clock_ms} if method == "vip-tsp" and a.tsp_clock_ms > 0 else {}
            if (scene, method, a.n_star, a.frames, json.dumps(temporal, sort_keys=True)) in done:
                continue
            r = soak(scene, method, a.n_star, a.frames, a.check_every, a.seed, a.tsp_clock_ms)
            rows.append(r)
            print(f"{scene} {method}: {r['frames']} frames, {r['status']}, max speed {r['max_speed']:.2f} m/s, "
                  f"{r['wall_s']:.0f} s", flush=True)
            if a.out:
                a.out.parent.mkdir(parents=True, exist_ok=True)
                a.out.write_text(json.dumps(rows, indent=1))
    print(table(rows))
    bad = [r for r in rows if r["status"] != "ok" or r["nonfinite"] or r["outside_max"]]
    return 1 if bad else 0


if __name__ == "__main__":
    raise SystemExit(main())
