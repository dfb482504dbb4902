"""Solver benchmark: ms per step and per solver iteration, wall time per simulated second,
mean density error, for lores / hires at several n* (single-dam by default).

    python benchmarks/solver.py                      # n* = 16000,32000, lores + hires, CPU
    python benchmarks/solver.py --arch cuda --json benchmarks/results/solver-cuda.json
    python benchmarks/solver.py --mixed --n-star 4000     # mixed-level cost per particle-iteration

Each configuration runs in its own process (fresh Taichi, so no run's fields or caches
affect the next); the first frame (JIT compilation) is excluded. Not a test: it prints a
table and writes JSON.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent


def measure(scene: str, n_star: int, method: str, frames: int, arch: str, threads: int | None) -> dict:
    from vipfluid import Simulation, backend
    backend.init(arch, threads=threads)
    sim = Simulation(scene, n_star=n_star, method=method, arch=arch)
    sim.step()                                   # compile
    sim.solver.profile = True
    sim.solver.timers = {}
    stats = []
    t0 = time.perf_counter()
    for _ in range(frames):
        stats.append(sim.step())
    wall = time.perf_counter() - t0
    subs = sum(s.substeps for s in stats)
    its = sum(s.iterations for s in stats)
    per_step = [s.wall_ms / s.substeps for s in stats]
    tm = sim.solver.timers
    return {
        "scene": scene, "method": method, "n_star": n_star, "particles": sim.particles.n, "arch": sim.arch,
        "frames": frames, "substeps": subs, "iterations": its,
        "ms_per_step_median": float(np.median(per_step)),
        "ms_per_iteration": tm.get("iterations", 0.0) / max(its, 1),
        "iterations_per_step": its / max(subs, 1),
        "phase_ms_per_step": {k: v / subs for k, v in tm.items()},
        "wall_s_per_sim_s": wall / (frames * sim.cfg.frame_dt),
        "density_error_mean": float(np.mean([s.density_error for s in stats])),
        "density_error_max": float(max(s.density_error_max for s in stats)),
        "sim_time_s": float(sim.time),
    }


def _lattice(lo, hi, dx):
    axes = [np.arange(a + dx / 2, b - dx / 4, dx) for a, b in zip(lo, hi, strict=True)]
    g = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    return g


def measure_mixed(scene: str, n_star: int, mixed: bool, frames: int, arch: str, threads: int | None) -> dict:
    """The solver alone (split and merge off) on the scene's fluid blocks: all at level 0, or
    (``mixed``) the lower half at level 0 and the upper half one level coarser (layers), the
    same volume. Returns ms per particle-iteration of the constraint loop and of a whole substep."""
    from vipfluid import Simulation, backend
    backend.init(arch, threads=threads)
    sim = Simulation(scene, n_star=n_star, method="vip", arch=arch, view_size=(64, 36),
                     adaptivity={"split": False, "merge": False})
    t = sim.table
    parts = []
    for b in sim.scene.fluid.blocks:
        lo, hi = np.asarray(b.min, float), np.asarray(b.max, float)
        if not mixed:
            x = _lattice(lo, hi, float(t.spacing(0)))
            parts.append((x, np.zeros(len(x), np.int32)))
        else:
            mid = lo.copy(); mid[1] = 0.5 * (lo[1] + hi[1])      # y up
            top_lo = lo.copy(); top_lo[1] = mid[1]
            x0 = _lattice(lo, np.where(np.arange(3) == 1, mid[1], hi), float(t.spacing(0)))
            x1 = _lattice(top_lo, hi, float(t.spacing(1)))
            parts += [(x0, np.zeros(len(x0), np.int32)), (x1, np.ones(len(x1), np.int32))]
    x = np.concatenate([p[0] for p in parts]); lv = np.concatenate([p[1] for p in parts])
    sim.load_state({"x": x, "v": np.zeros_like(x), "level": lv}, convert=False)
    sim.step()                                   # compile
    sim.solver.profile = True
    sim.solver.timers = {}
    pi = ps = 0
    subs = 0
    for _ in range(frames):
        s = sim.step()
        pi += s.particles * s.iterations
        ps += s.particles * s.substeps
        subs += s.substeps
    tm = sim.solver.timers
    total = sum(tm.values())
    return {"scene": scene, "n_star": n_star, "state": "mixed (levels 0/1 in layers)" if mixed else "level 0",
            "particles": int(sim.particles.n), "levels": np.bincount(lv, minlength=2).tolist(),
            "iterations": int(pi), "substeps": subs,
            "us_per_particle_iteration": tm.get("iterations", 0.0) * 1e3 / max(pi, 1),
            "us_per_particle_substep": total * 1e3 / max(ps, 1),
            "neighbours_us_per_particle_substep": tm.get("neighbours", 0.0) * 1e3 / max(ps, 1)}


def table_mixed(rows: list[dict]) -> str:
    out = ["| state | particles | µs / particle-iteration | µs / particle-substep (all phases) | neighbours µs / particle-substep |",
           "|---|---|---|---|---|"]
    for r in rows:
        out.append(f"| {r['state']} | {r['particles']:,} | {r['us_per_particle_iteration']:.3f} | "
                   f"{r['us_per_particle_substep']:.3f} | {r['neighbours_us_per_particle_substep']:.3f} |")
    if len(rows) == 2:
        a, b = rows
        out.append(f"\nmixed / single-level: {b['us_per_particle_iteration'] / a['us_per_particle_iteration']:.2f}x per "
                   f"particle-iteration, {b['us_per_particle_substep'] / a['us_per_particle_substep']:.2f}x per particle-substep")
    return "\n".join(out)


def table(rows: list[dict]) -> str:
    out = ["| method | n* | particles | ms/step (median) | iterations/step | ms/iteration | sort+nbr ms/step | "
           "wall s / sim s | mean density error |", "|---|---|---|---|---|---|---|---|---|"]
    for r in rows:
        ph = r["phase_ms_per_step"]
        out.append(f"| {r['method']} | {r['n_star']} | {r['particles']:,} | {r['ms_per_step_median']:.1f} | "
                   f"{r['iterations_per_step']:.2f} | {r['ms_per_iteration']:.1f} | "
                   f"{ph.get('sort', 0) + ph.get('neighbours', 0):.1f} | {r['wall_s_per_sim_s']:.1f} | "
                   f"{r['density_error_mean'] * 100:.2f} % |")
    return "\n".join(out)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--scene", default="single-dam")
    ap.add_argument("--n-star", default="16000,32000")
    ap.add_argument("--methods", default="lores,hires")
    ap.add_argument("--frames", type=int, default=12, help="timed frames after the first (compile) frame")
    ap.add_argument("--arch", default="cpu")
    ap.add_argument("--threads", type=int, default=None)
    ap.add_argument("--json", default=str(HERE / "results" / "solver.json"))
    ap.add_argument("--mixed", action="store_true",
                    help="mixed-level solver cost: the same volume at level 0, then half one level coarser")
    ap.add_argument("--one", action="store_true", help=argparse.SUPPRESS)  # child process mode
    ap.add_argument("--one-mixed", type=int, default=None, help=argparse.SUPPRESS)
    a = ap.parse_args(argv)
    if a.one_mixed is not None:
        print(json.dumps(measure_mixed(a.scene, int(a.n_star), bool(a.one_mixed), a.frames, a.arch, a.threads)))
        return 0
    if a.mixed:
        rows = []
        for mixed in (0, 1):
            cmd = [sys.executable, __file__, "--one-mixed", str(mixed), "--scene", a.scene, "--n-star",
                   a.n_star.split(",")[0], "--frames", str(a.frames), "--arch", a.arch] + \
                (["--threads", str(a.threads)] if a.threads else [])
            r = subprocess.run(cmd, capture_output=True, text=True)
            if r.returncode != 0:
                print(f"mixed={mixed}: failed\n{r.stderr[-2000:]}", file=sys.stderr)
                return 1
            rows.append(json.loads(r.stdout.strip().splitlines()[-1]))
        print(table_mixed(rows))
        from vipfluid.io import write_json_atomic
        write_json_atomic(Path(a.json).with_name("solver-mixed.json"), {"args": vars(a), "results": rows})
        return 0
    if a.one:
        print(json.dumps(measure(a.scene, int(a.n_star), a.methods, a.frames, a.arch, a.threads)))
        return 0
    rows = []
    for n_star in [int(s) for s in a.n_star.split(",")]:
        for m in a.methods.split(","):
            cmd = [sys.executable, __file__, "--one", "--scene", a.scene, "--n-star", str(n_star), "--methods", m,
                   "--frames", str(a.frames), "--arch", a.arch] + (["--threads", str(a.threads)] if a.threads else [])
            r = subprocess.run(cmd, capture_output=True, text=True)
            if r.returncode != 0:
                print(f"{m} n*={n_star}: failed\n{r.stderr[-2000:]}", file=sys.stderr)
                continue
            rows.append(json.loads(r.stdout.strip().splitlines()[-1]))
            print(f"  done: {m} n*={n_star} ({rows[-1]['particles']:,} particles)", file=sys.stderr)
    from vipfluid.io import machine_info, write_json_atomic
    info = machine_info()
    print(f"\nsolver benchmark, scene {a.scene}, arch {a.arch}, {info.get('cpu_model', '?')}, "
          f"{os.environ.get('VIPFLUID_THREADS') or a.threads or info['cpu_count']} threads, {a.frames} frames\n")
    print(table(rows))
    write_json_atomic(Path(a.json), {"machine": info, "args": vars(a), "results": rows})
    print(f"\nwrote {a.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
