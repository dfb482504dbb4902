"""Methods benchmark: the compared conditions side by side on one scene and n*.

    python benchmarks/methods.py --scene single-dam --n-star 4000 --frames 200
    python benchmarks/methods.py --scene faucet --n-star 8000 --methods vip,vip-tsp --temporal clock.toml
    python benchmarks/methods.py --calibrate benchmarks/results/clock-cpu.toml   # fit the model clock here
    # real frames without every method's warm-up: HiRes saves its frame 100, the others start there
    python benchmarks/methods.py --scene faucet --n-star 16000 --methods hires --frames 130 --save-state s.npz --save-at 100
    python benchmarks/methods.py --scene faucet --n-star 16000 --methods fovfluid,vip --from-state s.npz --frames 40 \
        --profile-from 11

Per method: particles (mean ± std over frames), wall ms per frame (median; frame 1, the JIT
compile, excluded), the adaptivity's share, the model clock's ms, fps mean and standard
deviation and PTPE tau (Eq. 11) on the wall and on the model clock, the active fraction
(vip-tsp). Each method runs in its own process, one after the other on this machine.
``--calibrate FILE`` fits the model clock (ms = c0 + c1 solved + c2 particles) to the wall
times of all the runs by least squares and writes it as a ``[temporal]`` TOML for --temporal.
``--from-state FILE`` starts every run from a saved state (``Simulation.get_state().save``, e.g.
HiRes's ``--save-state FILE --save-at K``), converted to the method (``Simulation.load_state``,
the evaluation's checkpoint conversion); ``--frames`` and ``--profile-from`` then count from it,
and the KE columns read its frames 151-200 only in a run that long.
Not a test: it prints a table and writes JSON.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def measure(scene: str, n_star: int, method: str, frames: int, temporal: str | None, arch: str,
            profile_from: int = 100, settings: list[str] | None = None, from_state: str | None = None,
            save_state: str | None = None, save_at: int = 100) -> dict:
    from vipfluid import Simulation, backend
    from vipfluid.temporal import frame_rate_stats, load_temporal
    backend.init(arch)
    solver = {}
    for kv in settings or []:
        k, v = kv.split("=", 1)
        solver[k.removeprefix("solver.")] = json.loads(v) if v[:1] in "0123456789-[{tf" else v
    sim = Simulation(scene, n_star=n_star, method=method, arch=arch, temporal=load_temporal(temporal),
                     **({"solver": solver} if solver else {}))
    start = None
    if from_state:
        conv = sim.load_state(from_state)           # converted to this method's levels
        start = {"file": str(from_state), "frame": sim.frame, "particles": int(conv["particles"]),
                 "unconverted": int(conv["unconverted"])}
    stats, ke = [], []
    work = 0.0                                   # particle-substeps of the profiled frames
    for f in range(1, frames + 1):
        if f == profile_from:
            # per-phase solver timers (pbf._tick: a sync per phase) on frames >= profile_from
            sim.solver.profile = True
            sim.solver.timers = {}
        stats.append(sim.step())                 # wall_ms is timed inside step: the energy below is not in it
        if save_state and f == save_at:
            sim.get_state().save(save_state)
        if f >= profile_from:
            work += stats[-1].particles * stats[-1].substeps
        if f > 150:
            n = sim.particles.n
            v = sim.particles.v.to_numpy()[:n].astype(np.float64)
            ke.append(0.5 * float(np.dot(sim.particles.m.to_numpy()[:n].astype(np.float64), (v * v).sum(1))))
    late = stats[150:]
    cfg = sim.temporal_cfg
    st = stats[1:]
    solved = [round(s.particles * s.active_fraction) for s in st]
    model = cfg.frames_ms([s.particles for s in st], [s.active_fraction for s in st], [s.frame for s in st], sim.seed)
    return {
        "scene": scene, "method": method, "n_star": n_star, "arch": sim.arch, "frames": frames, "from_state": start,
        "particles_mean": float(np.mean([s.particles for s in st])), "particles_std": float(np.std([s.particles for s in st])),
        "wall_ms_median": float(np.median([s.wall_ms for s in st])), "wall_ms_mean": float(np.mean([s.wall_ms for s in st])),
        "adapt_ms_median": float(np.median([s.adapt_ms for s in st])),
        "model_ms_mean": float(np.mean(model)),
        "wall": frame_rate_stats([s.wall_ms for s in st], cfg.ptpe_a, cfg.ptpe_b),
        "model": frame_rate_stats(model, cfg.ptpe_a, cfg.ptpe_b),
        "clock": cfg.clock,
        "tau_window_mean": float(np.mean([s.tau for s in st if np.isfinite(s.tau)] or [np.nan])),
        "active_fraction_mean": float(np.mean([s.active_fraction for s in st])),
        "substeps_mean": float(np.mean([s.substeps for s in st])),
        # everything but the adaptivity (solver, emitters, vip-tsp's activation and grids) per substep
        "solver_ms_per_substep_median": float(np.median([(s.wall_ms - s.adapt_ms) / max(s.substeps, 1) for s in st])),
        "density_error_mean": float(np.mean([s.density_error for s in st])),
        # issue 34's per-particle costs over frames >= profile_from (solver timers, us per particle-substep):
        # lists = the neighbour-list build, sort = predict + sort + reorder, solver = every phase
        "profile_from": profile_from,
        "iterations_per_substep": (float(np.mean([s.iterations / max(s.substeps, 1) for s in stats[profile_from - 1:]]))
                                   if frames >= profile_from else None),
        "timers_ms": dict(sim.solver.timers),
        "list_us_per_particle_substep": 1e3 * sim.solver.timers.get("neighbours", 0.0) / work if work else None,
        "sort_us_per_particle_substep": 1e3 * sim.solver.timers.get("sort", 0.0) / work if work else None,
        "solver_us_per_particle_substep": 1e3 * sum(sim.solver.timers.values()) / work if work else None,
        "neighbours_mean": float(sim.solver.grid.n_nbr.to_numpy()[:sim.particles.n].mean()),
        # issue 12's energy criteria over frames 151-200 (None for shorter runs)
        "ke_late": float(np.mean(ke)) if ke else None,
        "vmax_late": float(np.median([s.max_speed for s in late])) if late else None,
        "substeps_late": float(np.mean([s.substeps for s in late])) if late else None,
        "samples": [[s.wall_ms, a, s.particles] for a, s in zip(solved, st, strict=True)],
    }


def table(rows: list[dict]) -> str:
    out = ["| method | particles | wall ms/frame (median) | adapt ms | substeps | solver ms/substep | active | model ms | "
           "fps / δ / τ (wall) | fps / δ / τ (model) | τ window mean (run clock) |", "|---|---|---|---|---|---|---|---|---|---|---|"]
    f = lambda d: f"{d['fps_mean']:.2f} / {d['fps_std']:.2f} / {d['tau']:.2f}" if d["fps_mean"] is not None else "–"
    for r in rows:
        out.append(f"| {r['method']} | {r['particles_mean']:,.0f} ± {r['particles_std']:,.0f} | {r['wall_ms_median']:.0f} | "
                   f"{r['adapt_ms_median']:.0f} | {r['substeps_mean']:.1f} | {r.get('solver_ms_per_substep_median', float('nan')):.1f} | "
                   f"{r['active_fraction_mean']:.3f} | "
                   f"{r['model_ms_mean']:.1f} | {f(r['wall'])} | {f(r['model'])} | {r['tau_window_mean']:.2f} ({r['clock']}) |")
    by = {r["method"]: r for r in rows}
    h = by.get("hires")
    if any(r.get("solver_us_per_particle_substep") for r in rows):
        # issue 34: the solver's cost per particle and substep, and against hires's
        out += ["", f"Per particle and substep, frames >= {rows[0].get('profile_from')} (solver timers; x hires in brackets):", "",
                "| method | iterations / substep | neighbours / particle | list us | sort us | solver us | speed-up (wall ms/frame) |",
                "|---|---:|---:|---:|---:|---:|---:|"]
        for r in rows:
            if not r.get("solver_us_per_particle_substep"):
                continue
            x = lambda k, r=r: (f" ({r[k] / h[k]:.2f}x)" if h and h.get(k) else "")
            out.append(f"| {r['method']} | {r['iterations_per_substep']:.2f}{x('iterations_per_substep')} | "
                       f"{r['neighbours_mean']:.1f} | {r['list_us_per_particle_substep']:.3f}{x('list_us_per_particle_substep')} | "
                       f"{r['sort_us_per_particle_substep']:.3f}{x('sort_us_per_particle_substep')} | "
                       f"{r['solver_us_per_particle_substep']:.3f}{x('solver_us_per_particle_substep')} | "
                       f"{(h['wall_ms_median'] / r['wall_ms_median']) if h else float('nan'):.2f}x |")
    if h and h.get("ke_late"):
        out += ["", "Frames 151-200 against hires (issue 12): KE / largest speed (median) / substeps", ""]
        for r in rows:
            if r.get("ke_late") is not None:
                out.append(f"- {r['method']}: KE {r['ke_late']:.1f} J ({r['ke_late'] / h['ke_late']:.2f}x), "
                           f"{r['vmax_late']:.2f} m/s ({r['vmax_late'] / h['vmax_late']:.2f}x), "
                           f"{r['substeps_late']:.1f} substeps ({r['substeps_late'] / h['substeps_late']:.2f}x)")
    if "vip" in by and "vip-tsp" in by and "solver_ms_per_substep_median" in by["vip"]:
        # issue 13 item 5: an unsolved particle really skips the solver
        v, t = by["vip"], by["vip-tsp"]
        ratio = (t["solver_ms_per_substep_median"] / t["particles_mean"]) / (v["solver_ms_per_substep_median"] / v["particles_mean"])
        a = t["active_fraction_mean"]
        out.append(f"\nvip-tsp solver ms per substep and particle / vip's: {ratio:.2f} "
                   f"(active fraction {a:.2f}; 0.15 + 0.85 x active = {0.15 + 0.85 * a:.2f})")
    return "\n".join(out)


def calibrate(rows: list[dict]) -> dict:
    """Least squares of wall ms = c0 + c1 solved + c2 particles over every timed frame."""
    s = np.array([x for r in rows for x in r["samples"]], float)
    A = np.stack([np.ones(len(s)), s[:, 1], s[:, 2]], 1)
    c, *_ = np.linalg.lstsq(A, s[:, 0], rcond=None)
    c = np.maximum(c, 0.0)
    resid = s[:, 0] - A @ c
    # the timing noise: the sd of log(wall / line) about each run's own mean (a run's offset from the
    # line is the line's misfit, not noise), as a constant log-sd (docs/decisions/temporal-clock-noise.md)
    logr = []
    for r in rows:
        if r["samples"]:
            x = np.asarray(r["samples"], float)
            lr = np.log(np.maximum(x[:, 0], 1e-6) / np.maximum(c[0] + x[:, 1:] @ c[1:], 1e-6))
            logr.append(lr - lr.mean())
    sd = float(np.sqrt(np.mean(np.concatenate(logr) ** 2))) if logr else 0.0
    return {"clock_c0_ms": float(c[0]), "clock_c1_us": float(c[1] * 1e3), "clock_c2_us": float(c[2] * 1e3),
            "clock_noise_sd0": sd, "clock_noise_sd_per_ms": 0.0,
            "rms_ms": float(np.sqrt(np.mean(resid ** 2))), "frames": len(s)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="single-dam")
    ap.add_argument("--n-star", type=int, default=4000)
    ap.add_argument("--methods", default="lores,fovfluid,vip,vip-tsp,hires")
    ap.add_argument("--frames", type=int, default=200)
    ap.add_argument("--temporal", default=None, help="TOML with temporal settings for every run")
    ap.add_argument("--arch", default="cpu")
    ap.add_argument("--json", default=str(HERE / "results" / "methods.json"))
    ap.add_argument("--calibrate", default=None, metavar="FILE", help="fit the model clock and write it here")
    ap.add_argument("--profile-from", type=int, default=100, help="solver phase timers from this frame on")
    ap.add_argument("--set", action="append", default=[], metavar="solver.KEY=VALUE",
                    help="a solver setting for every run (e.g. solver.cfl=0.3)")
    ap.add_argument("--from-state", default=None, metavar="FILE",
                    help="start every run from this saved state, converted to the method")
    ap.add_argument("--save-state", default=None, metavar="FILE", help="save the run's state at --save-at (one method)")
    ap.add_argument("--save-at", type=int, default=100, help="the frame --save-state saves")
    ap.add_argument("--one", action="store_true", help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.one:
        print(json.dumps(measure(a.scene, a.n_star, a.methods, a.frames, a.temporal, a.arch, a.profile_from, a.set,
                                 a.from_state, a.save_state, a.save_at)))
        return 0
    from vipfluid.io import machine_info, write_json_atomic
    info = machine_info()
    rows = []
    methods = a.methods.split(",")
    if a.save_state and len(methods) != 1:
        print("--save-state: expected one method in --methods", file=sys.stderr)
        return 2
    for m in methods:
        cmd = [sys.executable, __file__, "--one", "--scene", a.scene, "--n-star", str(a.n_star), "--methods", m,
               "--frames", str(a.frames), "--arch", a.arch, "--profile-from", str(a.profile_from)]
        cmd += (["--temporal", a.temporal] if a.temporal else []) + [x for kv in a.set for x in ("--set", kv)]
        cmd += (["--from-state", a.from_state] if a.from_state else [])
        cmd += (["--save-state", a.save_state, "--save-at", str(a.save_at)] if a.save_state else [])
        r = subprocess.run(cmd, capture_output=True, text=True)
        if r.returncode != 0:
            print(f"{m}: failed\n{r.stderr[-2000:]}", file=sys.stderr)
            continue
        rows.append(json.loads(r.stdout.strip().splitlines()[-1]))
        print(f"  done: {m} ({rows[-1]['particles_mean']:,.0f} particles, {rows[-1]['wall_ms_median']:.0f} ms/frame)",
              file=sys.stderr)
        # the finished methods survive an interrupted run
        write_json_atomic(Path(a.json), {"machine": info, "args": vars(a), "partial": True,
                                         "results": [{k: v for k, v in x.items() if k != "samples"} for x in rows]})
    print(f"\nmethods benchmark, scene {a.scene}, n* {a.n_star}, {a.frames} frames"
          f"{' from ' + a.from_state if a.from_state else ''}, arch {a.arch}, "
          f"{info.get('cpu_model', '?')}, {os.environ.get('VIPFLUID_THREADS') or info['cpu_count']} threads\n")
    print(table(rows))
    out = {"machine": info, "args": vars(a), "results": [{k: v for k, v in r.items() if k != "samples"} for r in rows]}
    if a.calibrate and rows:
        c = calibrate(rows)
        Path(a.calibrate).parent.mkdir(parents=True, exist_ok=True)
        Path(a.calibrate).write_text(
            f"# model clock fitted by benchmarks/methods.py on {info.get('cpu_model', '?')} ({a.arch}), "
            f"{c['frames']} frames, rms {c['rms_ms']:.1f} ms\n[temporal]\nclock = \"model\"\n"
            f"clock_c0_ms = {c['clock_c0_ms']:.4f}\nclock_c1_us = {c['clock_c1_us']:.5f}\nclock_c2_us = {c['clock_c2_us']:.5f}\n"
            f"clock_noise_sd0 = {c['clock_noise_sd0']:.4f}\nclock_noise_sd_per_ms = 0.0\n")
        out["calibration"] = c
        print(f"\nmodel clock: {c['clock_c0_ms']:.2f} ms + {c['clock_c1_us']:.4f} us/solved + {c['clock_c2_us']:.4f} us/particle"
              f" (rms {c['rms_ms']:.1f} ms over {c['frames']} frames); wrote {a.calibrate}")
    write_json_atomic(Path(a.json), out)
    print(f"\nwrote {a.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
