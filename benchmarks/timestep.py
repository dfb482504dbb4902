"""Does the flow depend on the time step? The same scene at the default CFL and at a quarter of it.

    python benchmarks/timestep.py                       # flow + rest, every scene (about 1 h on 2 cores)
    python benchmarks/timestep.py --part flow --scenes single-dam --methods hires
    python benchmarks/timestep.py --part rest
    python benchmarks/timestep.py --part convert --n-star 16000   # item 3, hours: HiRes to frame 100
    python benchmarks/timestep.py --set scorr_k=0 ...   # a solver setting for every run (a design)

Parts (issue "one flow at any time step"):

* ``flow``: each scene with ``hires`` at n* = 1000 and ``vip`` at n* = 2000, once at the default
  CFL (``cfl``, ``max_dt`` of SolverConfig) and once at a quarter of both (about 4x the
  substeps). Per pair: kinetic energy over frames 60-150 (mean, and the ratio small / default),
  the median of the per-frame largest speed over the same frames, substeps per frame, mean
  particle count, and for single-dam the surge front (99.8th percentile of x) every 5 frames
  until it meets the far wall, as a difference in % of the tank length.
* ``rest``: the resting column of ``tests/test_physics.py`` (0.3 x 0.5 x 0.3 m of water in a
  0.3 x 0.8 x 0.3 m tank), settled for 120 frames at the default step, then held for 300 frames
  at 1, 4 and 16 substeps per frame: the largest kinetic energy per particle over those frames,
  and the nearest-neighbour distance of the free-surface particles over the spacing (its 1st
  percentile and minimum, every 30 frames).
* ``convert``: §5.2.1's checkpoint conversion: HiRes to frame 100, converted to LoRes,
  FovFluid and Ours, five scored frames each (101-105): each method's kinetic energy over
  those frames against HiRes's own (vipfluid.eval's conversion, ``Simulation.load_state``).

Not a test: it prints tables and writes JSON (``--out``). Every run has a process of its own,
one after the other (``--jobs 2``: two at a time, one thread each); no timing is read from them.
"""
from __future__ import annotations

import argparse
import json
import multiprocessing
import os
import sys
import time
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "src"))

SCENES = ("single-dam", "jet-impact", "faucet")
KE_FRAMES = (60, 150)          # KE and largest speed over frames 60-150 (1-based, inclusive)
FRONT_EVERY = 5


def kinetic_energy(sim) -> float:
    n = sim.particles.n
    v = sim.particles.v.to_numpy()[:n].astype(np.float64)
    m = sim.particles.m.to_numpy()[:n].astype(np.float64)
    return 0.5 * float(np.dot(m, (v * v).sum(1)))


def quarter(solver: dict) -> dict:
    """The same settings at a quarter of the CFL number and of the largest substep."""
    from vipfluid.config import SolverConfig
    d = SolverConfig().model_dump()
    cfl = float(solver.get("cfl", d["cfl"])); mdt = float(solver.get("max_dt", d["max_dt"]))
    return {**solver, "cfl": cfl / 4, "max_dt": mdt / 4}


def _init(threads: int) -> None:
    from vipfluid import backend
    backend.init("cpu", threads=threads)


# ---------------------------------------------------------------- flow
def run_flow(scene: str, method: str, n_star: int, frames: int, solver: dict, seed: int = 0) -> dict:
    from vipfluid import Simulation
    sim = Simulation(scene, n_star=n_star, method=method, seed=seed, solver=solver)
    far = float(sim.scene.domain.max[0]); x0 = float(sim.scene.domain.min[0])
    rows = []
    t0 = time.perf_counter()
    for f in range(1, frames + 1):
        s = sim.step()
        x = sim.particles.x.to_numpy()[: sim.particles.n]
        rows.append({"frame": f, "ke": kinetic_energy(sim), "vmax": s.max_speed, "substeps": s.substeps,
                     "iterations": s.iterations, "particles": s.particles, "mean_y": float(x[:, 1].mean()),
                     "density_error": s.density_error, "density_error_max": s.density_error_max,
                     "front": float(np.percentile(x[:, 0], 99.8))})
    return {"scene": scene, "method": method, "n_star": n_star, "seed": seed, "solver": solver,
            "cfl": sim.cfg.cfl, "max_dt": sim.cfg.max_dt, "tank": [x0, far], "wall_s": time.perf_counter() - t0,
            "outside": sim.outside_domain(), "frames": rows}


def _window(rows, key, lo=KE_FRAMES[0], hi=KE_FRAMES[1]):
    return [r[key] for r in rows if lo <= r["frame"] <= hi]


def summarise_pair(a: dict, b: dict) -> dict:
    """a at the default step, b at a quarter of it."""
    ra, rb = a["frames"], b["frames"]
    ke_a, ke_b = np.mean(_window(ra, "ke")), np.mean(_window(rb, "ke"))
    v_a, v_b = np.median(_window(ra, "vmax")), np.median(_window(rb, "vmax"))
    out = {"scene": a["scene"], "method": a["method"], "n_star": a["n_star"], "seed": a["seed"],
           "ke": [float(ke_a), float(ke_b)], "ke_ratio": float(ke_b / ke_a),
           "vmax": [float(v_a), float(v_b)], "vmax_ratio": float(v_b / v_a),
           "substeps": [float(np.mean([r["substeps"] for r in ra])), float(np.mean([r["substeps"] for r in rb]))],
           "iterations": [float(np.mean([r["iterations"] / r["substeps"] for r in ra])),
                          float(np.mean([r["iterations"] / r["substeps"] for r in rb]))],
           "particles": [float(np.mean([r["particles"] for r in ra])), float(np.mean([r["particles"] for r in rb]))],
           "density_error": [float(np.mean([r.get("density_error", np.nan) for r in ra])),
                             float(np.mean([r.get("density_error", np.nan) for r in rb]))],
           "ke_5_10": [[ra[4]["ke"], ra[9]["ke"]], [rb[4]["ke"], rb[9]["ke"]]],
           "outside": [a["outside"], b["outside"]]}
    out["particles_ratio"] = out["particles"][1] / out["particles"][0]
    if a["scene"] == "single-dam":
        x0, far = a["tank"]
        L = far - x0
        diffs = []
        for f in range(FRONT_EVERY, len(ra) + 1, FRONT_EVERY):
            fa, fb = ra[f - 1]["front"], rb[f - 1]["front"]
            diffs.append((f, fa, fb, 100.0 * (fb - fa) / L))
            if max(fa, fb) >= far - 0.02 * L:    # the surge met the far wall
                break
        out["front"] = diffs
        out["front_max_pct"] = float(max(abs(d[3]) for d in diffs))
    return out


def flow_table(pairs: list[dict]) -> str:
    out = ["| scene | method | n* | seed | KE 60-150 default / quarter (J) | ratio | largest speed (m/s) | ratio | "
           "substeps | iterations/substep | density error | particles | front max diff (% tank) |",
           "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]
    for p in pairs:
        fr = f"{p['front_max_pct']:.2f}" if "front_max_pct" in p else "–"
        out.append(f"| {p['scene']} | {p['method']} | {p['n_star']} | {p.get('seed', 0)} | {p['ke'][0]:,.1f} / {p['ke'][1]:,.1f} | "
                   f"{p['ke_ratio']:.3f} | {p['vmax'][0]:.2f} / {p['vmax'][1]:.2f} | {p['vmax_ratio']:.3f} | "
                   f"{p['substeps'][0]:.1f} / {p['substeps'][1]:.1f} | {p['iterations'][0]:.2f} / {p['iterations'][1]:.2f} | "
                   f"{p['density_error'][0] * 100:.2f} / {p['density_error'][1] * 100:.2f} % | "
                   f"{p['particles'][0]:,.0f} / {p['particles'][1]:,.0f} | {fr} |")
    return "\n".join(out)


def flow_verdict(p: dict) -> list[str]:
    """Issue item 1's bounds; a list of what fails (empty: holds)."""
    bad = []
    ke_tol = 0.05 if p["method"] == "hires" else 0.10
    if abs(p["ke_ratio"] - 1) > ke_tol:
        bad.append(f"KE x{p['ke_ratio']:.3f} (±{ke_tol:.0%})")
    if p["method"] == "hires" and abs(p["vmax_ratio"] - 1) > 0.10:
        bad.append(f"speed x{p['vmax_ratio']:.3f} (±10%)")
    if p["method"] != "hires" and abs(p["particles_ratio"] - 1) > 0.10:
        bad.append(f"particles x{p['particles_ratio']:.3f} (±10%)")
    if p.get("front_max_pct", 0) > 1.0:
        bad.append(f"front {p['front_max_pct']:.2f} % of the tank (1 %)")
    return bad


# ---------------------------------------------------------------- rest
def rest_scene():
    from vipfluid.scenes import scene_from_dict
    return scene_from_dict({"name": "rest-column", "description": "resting column (tests/test_physics.py)",
                            "domain": {"min": [0, 0, 0], "max": [0.3, 0.8, 0.3]},
                            "fluid": {"blocks": [{"min": [0, 0, 0], "max": [0.3, 0.5, 0.3]}]},
                            "camera": {"eye": [0.15, 0.4, 1.5], "look_at": [0.15, 0.25, 0.15]}})


def run_rest(substeps: int, frames: int, solver: dict, dx: float = 0.02, settle: int = 120) -> dict:
    """The column settles for ``settle`` frames at the default step (its fill leaves a gap of half
    a spacing at the floor, which it falls into), then is held ``frames`` frames at ``substeps``."""
    from scipy.spatial import cKDTree

    from vipfluid import Simulation
    n_star = max(8, int(round(0.3 * 0.5 * 0.3 / dx**3 / 8)))
    fdt = 1.0 / 60.0
    sim = Simulation(rest_scene(), n_star=n_star, method="hires", solver=solver)
    for _ in range(settle):
        sim.step()
    held = Simulation(rest_scene(), n_star=n_star, method="hires",
                      solver={**solver, "cfl": 1.0, "max_dt": fdt / substeps * (1 + 1e-6)})
    st = sim.state()
    held.load_state({k: st[k] for k in ("x", "v", "level")}, time=sim.time, frame=sim.frame, convert=False)
    del sim
    sim = held
    spacing = float(sim.table.spacing(0)); h = float(sim.table.support(0))
    n = sim.particles.n
    ke, nn, subs = [], [], []
    for f in range(1, frames + 1):
        s = sim.step()
        subs.append(s.substeps)
        ke.append(kinetic_energy(sim) / n)
        if f % 30 == 0:
            x = sim.particles.x.to_numpy()[:n].astype(np.float64)
            d, _ = cKDTree(x).query(x, k=2)
            top = x[:, 1].max()
            surf = x[:, 1] > top - h          # the free surface's layers, within one support of the top
            nn.append((f, float(np.percentile(d[surf, 1], 1) / spacing), float(d[surf, 1].min() / spacing),
                       float(np.median(d[~surf, 1]) / spacing)))
    return {"substeps": substeps, "substeps_seen": [int(min(subs)), int(max(subs))], "particles": n,
            "spacing": spacing, "ke_per_particle_max": float(max(ke)), "ke_per_particle_last": float(ke[-1]),
            "ke_per_particle_median": float(np.median(ke)), "nn_surface": nn, "outside": sim.outside_domain()}


def rest_table(rows: list[dict]) -> str:
    out = ["| substeps/frame | particles | KE/particle, max over the held frames (J) | median (J) | "
           "surface nn / spacing, p1 (min over checks) | surface nn / spacing, min | interior nn median |",
           "|---|---|---|---|---|---|---|"]
    for r in rows:
        p1 = min(x[1] for x in r["nn_surface"]); mn = min(x[2] for x in r["nn_surface"])
        inner = np.median([x[3] for x in r["nn_surface"]])
        out.append(f"| {r['substeps']} ({r['substeps_seen'][0]}-{r['substeps_seen'][1]}) | {r['particles']:,} | "
                   f"{r['ke_per_particle_max']:.2e} | {r['ke_per_particle_median']:.2e} | {p1:.3f} | {mn:.3f} | {inner:.3f} |")
    return "\n".join(out)


# ---------------------------------------------------------------- conversion
def run_convert(scene: str, n_star: int, solver: dict, frame: int = 100, scored: int = 5, seed: int = 0,
                threads: int | None = None) -> dict:
    from vipfluid import Simulation, backend
    ref = Simulation(scene, n_star=n_star, method="hires", seed=seed, solver=solver)
    for _ in range(frame):
        ref.step()
    st = {k: v.copy() for k, v in ref.state().items()}
    t = ref.time
    ke_ref = []
    for _ in range(scored):
        ref.step()
        ke_ref.append(kinetic_energy(ref))
    cap = ref.capacity
    del ref
    out = {"scene": scene, "n_star": n_star, "seed": seed, "frame": frame, "hires": ke_ref}
    for method in ("lores", "fovfluid", "vip"):
        backend.reset(); backend.init("cpu", threads=threads)
        sim = Simulation(scene, n_star=n_star, method=method, seed=seed, solver=solver, capacity=cap,
                         view_size=(960, 540))    # the paper preset's frames (vip's G-buffer)
        sim.load_state(st, time=t, frame=frame)
        kes = [kinetic_energy(sim)]
        for _ in range(scored):
            sim.step()
            kes.append(kinetic_energy(sim))
        out[method] = kes
    return out


def convert_table(rows: list[dict]) -> str:
    out = ["| scene | n* | HiRes KE, 5 frames (J) | LoRes | FovFluid | Ours | worst ratio to HiRes (frame by frame) |",
           "|---|---|---|---|---|---|---|"]
    for r in rows:
        h = np.asarray(r["hires"])
        cells, worst = [], 1.0
        for m in ("lores", "fovfluid", "vip"):
            k = np.asarray(r[m][1:])
            q = k / h
            w = q[np.argmax(np.abs(q - 1))]
            worst = w if abs(w - 1) > abs(worst - 1) else worst
            cells.append(f"{k.mean():,.1f} (x{k.mean() / h.mean():.3f}; {q.min():.2f}-{q.max():.2f})")
        out.append(f"| {r['scene']} | {r['n_star']} | {h.mean():,.1f} | " + " | ".join(cells) + f" | {worst:.3f} |")
    return "\n".join(out)


# ---------------------------------------------------------------- main
def _parse_set(items):
    out = {}
    for it in items or []:
        k, _, v = it.partition("=")
        try:
            out[k] = json.loads(v)
        except json.JSONDecodeError:
            out[k] = v
    return out


def _call(args):
    fn, kw, threads = args
    _init(threads)
    return fn(**kw)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--part", default="flow,rest", help="flow, rest, convert (comma separated)")
    ap.add_argument("--scenes", default=",".join(SCENES))
    ap.add_argument("--methods", default="hires,vip")
    ap.add_argument("--frames", type=int, default=150)
    ap.add_argument("--n-star", type=int, default=None, help="n* of every flow run (default: hires 1000, vip 2000); "
                    "of the conversion (default 16000)")
    ap.add_argument("--set", action="append", help="solver KEY=VALUE for every run (a design under test)")
    ap.add_argument("--rest-frames", type=int, default=300)
    ap.add_argument("--seeds", default="0", help="flow: seeds (comma separated); each seed its own pair")
    ap.add_argument("--jobs", type=int, default=1)
    ap.add_argument("--out", type=Path, default=None, help="JSON with every run and the tables")
    a = ap.parse_args(argv)
    solver = _parse_set(a.set)
    parts = a.part.split(",")
    scenes = a.scenes.split(",")
    methods = a.methods.split(",")
    threads = max(1, (os.cpu_count() or 2) // a.jobs)
    result = {"solver": solver, "argv": sys.argv[1:]}
    report = []

    def pool_map(calls):
        # every run in a process of its own: a fresh Taichi runtime (one runtime accumulating
        # many simulations' fields has crashed, tests/conftest.py)
        calls = [(fn, kw, threads) for fn, kw in calls]
        with ProcessPoolExecutor(a.jobs, mp_context=multiprocessing.get_context("spawn"), max_tasks_per_child=1) as ex:
            return list(ex.map(_call, calls))

    if "flow" in parts:
        calls = []
        for sc in scenes:
            for m in methods:
                ns = a.n_star or (1000 if m == "hires" else 2000)
                for seed in (int(x) for x in a.seeds.split(",")):
                    for s in (solver, quarter(solver)):
                        calls.append((run_flow, dict(scene=sc, method=m, n_star=ns, frames=a.frames, solver=s, seed=seed)))
        runs = pool_map(calls)
        pairs = [summarise_pair(runs[i], runs[i + 1]) for i in range(0, len(runs), 2)]
        result["flow"] = {"runs": runs, "pairs": pairs}
        txt = flow_table(pairs)
        fails = [f"{p['scene']} {p['method']}: " + ", ".join(flow_verdict(p)) for p in pairs if flow_verdict(p)]
        txt += "\n\n" + ("Every pair within the bounds." if not fails else "Outside the bounds:\n- " + "\n- ".join(fails))
        fronts = [p for p in pairs if "front" in p]
        for p in fronts:
            txt += f"\n\n{p['method']} surge front (m), default / quarter / diff % tank: " + "; ".join(
                f"f{f}: {x:.3f} / {y:.3f} / {d:+.2f}" for f, x, y, d in p["front"])
        report.append("## Time-step convergence (flow)\n\n" + txt)
    if "rest" in parts:
        rows = pool_map([(run_rest, dict(substeps=k, frames=a.rest_frames, solver=solver)) for k in (1, 4, 16)])
        result["rest"] = rows
        report.append("## Resting column (rest)\n\n" + rest_table(rows))
    if "convert" in parts:
        rows = pool_map([(run_convert, dict(scene=sc, n_star=a.n_star or 16000, solver=solver, threads=threads))
                         for sc in scenes])
        result["convert"] = rows
        report.append("## Checkpoint conversion (convert)\n\n" + convert_table(rows))
    text = f"solver settings: {solver or 'defaults'}\n\n" + "\n\n".join(report)
    print(text)
    result["report"] = text
    if a.out:
        a.out.parent.mkdir(parents=True, exist_ok=True)
        a.out.write_text(json.dumps(result, indent=1))


if __name__ == "__main__":
    main()
