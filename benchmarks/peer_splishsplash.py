#!/usr/bin/env python3
"""Peer benchmark: SPlisHSPlasH (PyPI ``pysplishsplash``) on our dam-break scene.

Runs the dam break of the peer's shared scene ``splishsplash_dambreak_32k_pbf.json``
(kept outside this repository; :func:`build_scene` rebuilds it: a cube of water
in the corner of a 3 x 2 x 1 m tank, Akinci boundary particles) with
SPlisHSPlasH's PBF (method id 2) or DFSPH (method id 4), CFL time stepping, headless, and reports per-step cost, solver iterations and the
density error reached, so that it can be compared with vipfluid at equal
particle count.

Every measurement runs in its own child process (this file, ``--child``) with
``OMP_NUM_THREADS`` set and the system ``libGLdispatch.so.0`` in
``LD_PRELOAD`` (``import pysplishsplash`` segfaults without it).  The parent
process never imports ``pysplishsplash``; this file imports only the standard
library at module level (numpy is imported in the child), so it also runs under
an interpreter that has ``pysplishsplash`` but not vipfluid.

Units worth knowing: SPlisHSPlasH's ``maxError`` is given in *percent* of the
rest density (its solvers stop when ``avg_err <= maxError * 0.01 * rho0``).
``run_peer(max_error=...)`` takes a *fraction* (0.01 = 1 %) and writes
``maxError = 100 * max_error`` into the scene.  The shared scene JSON's
``"maxError": 0.01`` therefore means 0.01 %, not 1 % (and, sitting outside a
``"PBF"`` block, it is ignored anyway; the solver default is also 0.01 %).

Kernels: SPlisHSPlasH switches PBF to Poly6 (density) / Spiky (gradient), but
the per-particle ``density`` field it leaves after a step comes from
TimeStep::computeDensities, which in the PyPI (AVX) build uses the cubic
spline.  So by default the PBF density error reported here is a cubic-kernel
measurement of a Poly6-constrained state, and it sits far above the PBF
tolerance at tight tolerances; ``kernel="cubic"`` (CLI ``--kernel cubic``) makes
PBF use the cubic spline, so the solver and the measurement agree.  Poly6 also
reads the initial 2r lattice as compressed, so PBF's first step kicks the
block (about 2 m/s at n_side 32; at n_side 12 it blows up).

Every child also reports the host's busy cores during its run (``/proc/stat``)
next to its own, and adds a note when another process shared the CPUs;
``--repeat N`` keeps the fastest of N runs.

Usage::

    python benchmarks/peer_splishsplash.py --method pbf dfsph --n-side 32 \
        --sim-seconds 0.3 --threads 2 --json benchmarks/results/peer.json

    # pysplishsplash installed in another interpreter:
    python benchmarks/peer_splishsplash.py --python /path/to/peervenv/bin/python ...

Install the peer with ``pip install pysplishsplash`` (the ``peer`` extra).
"""

from __future__ import annotations

import argparse
import contextlib
import json
import os
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

METHOD_IDS = {"pbf": 2, "dfsph": 4}
# Reference resolution of the shared scene: r = 0.0141 m gives 32^3 particles.
REF_N_SIDE = 32
REF_RADIUS = 0.0141
INSTALL_HINT = (
    "pysplishsplash is not installed for {py}. Install the SPlisHSPlasH Python "
    "bindings with `pip install pysplishsplash` (vipfluid's optional extra `peer`), "
    "or pass python=/path/to/python (CLI: --python) of an environment that has it "
    "(env var VIPFLUID_PEER_PYTHON)."
)


class PeerNotInstalledError(RuntimeError):
    """pysplishsplash is not importable by the interpreter chosen for the peer."""


# --------------------------------------------------------------------------- scene

def particle_radius(n_side: int) -> float:
    """Radius so that n_side particles (spacing 2r) span the same 0.9024 m as the
    shared 32^3 scene: r = 0.0141 * 32 / n_side (32 -> 0.0141, 50 -> 0.009024)."""
    return REF_RADIUS * REF_N_SIDE / n_side


def build_scene(method: str, n_side: int, geometry_file: str, max_error: float = 0.01) -> dict:
    """Scene dict of the shared dam break, for ``method`` and ``n_side``^3 particles.

    ``max_error`` is a fraction of rho0 (0.01 = 1 %); SPlisHSPlasH wants percent.
    """
    method = method.lower()
    if method not in METHOD_IDS:
        raise ValueError(f"method must be one of {sorted(METHOD_IDS)}, got {method!r}")
    r = particle_radius(n_side)
    diam = 2.0 * r
    # SPlisHSPlasH (denseMode 0) places round((end-start)/diam) - 1 particles per axis,
    # the first at start + diam.  start = 2r as in the shared JSON; end = start +
    # (n + 1.46) diam reproduces its 0.9718 for n = 32 and gives exactly n per axis.
    start = diam
    end = start + (n_side + 1.46) * diam
    solver = {
        "minIterations": 2,
        "maxIterations": 100,
        "maxError": 100.0 * max_error,  # percent
    }
    if method == "pbf":
        solver["velocityUpdateMethod"] = 0
        block = {"PBF": solver}
    else:
        solver.update({"maxIterationsV": 100, "maxErrorV": 0.1, "enableDivergenceSolver": True})
        block = {"DFSPH": solver}
    scale_res = n_side / REF_N_SIDE
    config = {
        "particleRadius": r,
        "simulationMethod": METHOD_IDS[method],
        "gravitation": [0.0, -9.81, 0.0],
        "timeStepSize": 0.001,
        "cflMethod": 1,
        "cflFactor": 1.0,
        "cflMaxTimeStepSize": 0.005,
        "boundaryHandlingMethod": 0,  # Akinci 2012 boundary particles
        "enableZSort": True,
        "numberOfStepsPerRenderUpdate": 1,
        "enablePartioExport": False,
        "enableVTKExport": False,
        "enableStateExport": False,
        "dataExportFPS": 60.0,
        "particleAttributes": "velocity;density",
    }
    config.update(block)
    return {
        "Configuration": config,
        "Materials": [{
            "id": "Fluid",
            "density0": 1000.0,
            "viscosityMethod": 0,
            "surfaceTensionMethod": 0,
            "vorticityMethod": 0,
            "dragMethod": 0,
        }],
        "RigidBodies": [{
            "geometryFile": geometry_file,
            "translation": [1.5, 1.0, 0.5],
            "rotationAxis": [1, 0, 0],
            "rotationAngle": 0,
            "scale": [3.0, 2.0, 1.0],
            "color": [0.1, 0.4, 0.6, 1.0],
            "isDynamic": False,
            "isWall": True,
            "mapInvert": True,
            "mapThickness": 0.0,
            "mapResolution": [max(8, round(78 * scale_res)), max(8, round(58 * scale_res)),
                              max(8, round(38 * scale_res))],
            "samplingMode": 1,
        }],
        "FluidBlocks": [{
            "denseMode": 0,
            "start": [start] * 3,
            "end": [end] * 3,
            "translation": [0.0, 0.0, 0.0],
            "scale": [1, 1, 1],
        }],
    }


# --------------------------------------------------------------------------- environment

def find_gl_dispatch() -> str | None:
    """Path of the system libGLdispatch.so.0 (what ``ldconfig -p`` lists), or None."""
    try:
        out = subprocess.run(["ldconfig", "-p"], capture_output=True, text=True, timeout=20).stdout
        for line in out.splitlines():
            parts = line.strip().split()
            if parts and parts[0] == "libGLdispatch.so.0" and "=>" in parts:
                path = parts[-1]
                if os.path.exists(path):
                    return path
    except (OSError, subprocess.SubprocessError):
        pass
    for d in ("/lib/x86_64-linux-gnu", "/usr/lib/x86_64-linux-gnu", "/usr/lib64", "/usr/lib",
              "/lib/aarch64-linux-gnu", "/usr/lib/aarch64-linux-gnu"):
        p = os.path.join(d, "libGLdispatch.so.0")
        if os.path.exists(p):
            return p
    return None


def child_env(threads: int) -> dict:
    env = dict(os.environ)
    env["OMP_NUM_THREADS"] = str(threads)
    gl = find_gl_dispatch()
    if gl:
        prev = env.get("LD_PRELOAD", "")
        if gl not in prev.split():
            env["LD_PRELOAD"] = f"{gl} {prev}".strip()
    else:
        print("peer_splishsplash: warning: libGLdispatch.so.0 not found; "
              "`import pysplishsplash` may segfault", file=sys.stderr)
    return env


def peer_python(python: str | None = None) -> str:
    return python or os.environ.get("VIPFLUID_PEER_PYTHON") or sys.executable


def check_installed(python: str) -> None:
    """Raise PeerNotInstalledError unless ``python`` can find pysplishsplash.

    Uses importlib.util.find_spec in a subprocess: it locates the extension
    module without loading it, so nothing here needs the GL preload.
    """
    code = ("import importlib.util, sys; "
            "sys.exit(0 if importlib.util.find_spec('pysplishsplash') else 3)")
    try:
        rc = subprocess.run([python, "-c", code], capture_output=True, timeout=120).returncode
    except OSError as exc:
        raise PeerNotInstalledError(INSTALL_HINT.format(py=python) + f" ({exc})") from exc
    if rc != 0:
        raise PeerNotInstalledError(INSTALL_HINT.format(py=python))


# --------------------------------------------------------------------------- parent API

def run_peer(method: str = "pbf", n_side: int = 32, sim_seconds: float = 0.5,
             threads: int = 2, workdir=None, *, max_error: float = 0.01,
             kernel: str = "default", python: str | None = None,
             timeout: float | None = None) -> dict:
    """Run SPlisHSPlasH on the dam break in a child process and return its figures.

    method: "pbf" (SPlisHSPlasH id 2) or "dfsph" (id 4); n_side: particles per
    axis of the water cube (n_side**3 particles); sim_seconds: simulated time;
    threads: OMP_NUM_THREADS of the child; workdir: where the scene, the
    boundary-sampling cache and the child's result go (a temp dir, removed
    afterwards, when None); max_error: density-solver tolerance as a fraction of
    rho0 (0.01 = 1 %, written as maxError = 1.0 percent); kernel: "default"
    keeps SPlisHSPlasH's choice (PBF: Poly6 density / Spiky gradient; DFSPH:
    cubic spline), "cubic" forces the cubic spline for both (then PBF's
    constraint and the reported density field use the same kernel); python: interpreter
    that has pysplishsplash (default $VIPFLUID_PEER_PYTHON or this one).

    Raises PeerNotInstalledError (a RuntimeError) when pysplishsplash is missing.
    """
    method = method.lower()
    if method not in METHOD_IDS:
        raise ValueError(f"method must be one of {sorted(METHOD_IDS)}, got {method!r}")
    if kernel not in ("default", "cubic"):
        raise ValueError(f"kernel must be 'default' or 'cubic', got {kernel!r}")
    py = peer_python(python)
    check_installed(py)
    cleanup = workdir is None
    wd = Path(tempfile.mkdtemp(prefix="peer_sph_")) if cleanup else Path(workdir)
    wd.mkdir(parents=True, exist_ok=True)
    try:
        tag = f"{method}_n{n_side}_t{threads}" + ("_cubic" if kernel == "cubic" else "")
        cfg_path = wd / f"config_{tag}.json"
        out_path = wd / f"result_{tag}.json"
        if out_path.exists():
            out_path.unlink()
        cfg = {"method": method, "n_side": n_side, "sim_seconds": sim_seconds,
               "threads": threads, "max_error": max_error, "kernel": kernel,
               "workdir": str(wd / tag),
               "out": str(out_path)}
        cfg_path.write_text(json.dumps(cfg, indent=1))
        cmd = [py, os.path.abspath(__file__), "--child", str(cfg_path)]
        t0 = time.perf_counter()
        proc = subprocess.run(cmd, env=child_env(threads), capture_output=True, text=True,
                              timeout=timeout)
        elapsed = time.perf_counter() - t0
        if proc.returncode != 0 or not out_path.exists():
            tail = (proc.stdout[-3000:] + "\n" + proc.stderr[-3000:]).strip()
            if proc.returncode == 3 and "PeerNotInstalledError" in proc.stderr:
                raise PeerNotInstalledError(INSTALL_HINT.format(py=py))
            raise RuntimeError(f"SPlisHSPlasH child failed (rc={proc.returncode}, "
                               f"{' '.join(cmd)}):\n{tail}")
        res = json.loads(out_path.read_text())
        res["process_wall_s"] = elapsed
        res["python"] = py
        return res
    finally:
        if cleanup:
            shutil.rmtree(wd, ignore_errors=True)


# --------------------------------------------------------------------------- child

def find_unit_box() -> str:
    """UnitBox.obj shipped by the pysplishsplash wheel (its data/models folder).

    The wheel installs data to <prefix>/bin/data/models (next to the
    interpreter); look there, in the wheel's RECORD, and in site-packages.
    """
    cands = []
    try:
        import importlib.metadata as md
        for dist_name in ("pysplishsplash", "pySPlisHSPlasH"):
            try:
                files = md.files(dist_name) or []
            except md.PackageNotFoundError:
                continue
            cands += [Path(f.locate()) for f in files if f.name == "UnitBox.obj"]
    except Exception:  # pragma: no cover - metadata quirks
        pass
    import sysconfig
    for base in {sys.prefix, os.path.dirname(sys.executable), sysconfig.get_paths()["scripts"]}:
        cands += [Path(base) / "data" / "models" / "UnitBox.obj",
                  Path(base) / "bin" / "data" / "models" / "UnitBox.obj"]
    for sp in {sysconfig.get_paths()["purelib"], sysconfig.get_paths()["platlib"]}:
        cands += [Path(sp) / d / "data" / "models" / "UnitBox.obj"
                  for d in ("pysplishsplash", "pySPlisHSPlasH")]
    for c in cands:
        if c.is_file():
            return str(c.resolve())
    for sp in {sysconfig.get_paths()["purelib"], sys.prefix}:
        for hit in Path(sp).rglob("UnitBox.obj"):
            return str(hit.resolve())
    raise FileNotFoundError("UnitBox.obj not found in the pysplishsplash installation "
                            f"(looked in {sys.prefix} and site-packages)")


def _cpu_snapshot():
    """(host busy jiffies, host total jiffies, this process's CPU seconds)."""
    busy = total = None
    try:
        with open("/proc/stat") as f:
            vals = [int(x) for x in f.readline().split()[1:]]
        idle = vals[3] + (vals[4] if len(vals) > 4 else 0)
        total = sum(vals[:8])
        busy = total - idle
    except (OSError, ValueError, IndexError):
        pass
    t = os.times()
    return busy, total, t.user + t.system


def _param(obj, name, getter):
    """Read a SPlisHSPlasH parameter by its class constant, or None."""
    pid = getattr(type(obj), name, None)
    if pid is None:
        return None
    try:
        return getattr(obj, getter)(pid)
    except Exception:
        return None


def child_main(cfg_path: str) -> int:
    cfg = json.loads(Path(cfg_path).read_text())
    try:
        import importlib.util
        if importlib.util.find_spec("pysplishsplash") is None:
            raise ImportError
    except ImportError:
        print("PeerNotInstalledError: " + INSTALL_HINT.format(py=sys.executable), file=sys.stderr)
        return 3
    import numpy as np
    import pysplishsplash as sph

    method, n_side = cfg["method"], int(cfg["n_side"])
    wd = Path(cfg["workdir"])
    wd.mkdir(parents=True, exist_ok=True)
    scene = build_scene(method, n_side, find_unit_box(), cfg["max_error"])
    scene_path = wd / "scene.json"
    scene_path.write_text(json.dumps(scene, indent=1))

    t_init0 = time.perf_counter()
    base = sph.Exec.SimulatorBase()
    base.init(sceneFile=str(scene_path), useGui=False, outputDir=str(wd / "out"),
              stopAt=float(cfg["sim_seconds"]), initialPause=False)
    base.initSimulation()
    init_s = time.perf_counter() - t_init0

    sim = sph.Simulation.getCurrent()
    tm = sph.TimeManager.getCurrent()
    fm = sim.getFluidModel(0)
    ts = sim.getTimeStep()
    rho0 = fm.getDensity0()
    nparts = fm.numActiveParticles()

    notes = []
    S = sph.Simulation
    if cfg.get("kernel", "default") == "cubic":
        sim.setValueInt(S.KERNEL_METHOD, S.ENUM_KERNEL_CUBIC)
        sim.setValueInt(S.GRAD_KERNEL_METHOD, S.ENUM_GRADKERNEL_CUBIC)
    has_iter = hasattr(ts, "getNumIterations")
    if not has_iter:
        notes.append(f"{type(ts).__name__} exposes no getNumIterations(); iterations not read")
    # Read back the solver settings the simulator actually uses.
    settings = {k: _param(ts, k, g) for k, g in (
        ("MIN_ITERATIONS", "getValueUInt"), ("MAX_ITERATIONS", "getValueUInt"),
        ("MAX_ERROR", "getValueFloat"), ("MAX_ITERATIONS_V", "getValueUInt"),
        ("MAX_ERROR_V", "getValueFloat"), ("USE_DIVERGENCE_SOLVER", "getValueBool"))}
    settings = {k: v for k, v in settings.items() if v is not None}
    settings["simulationMethod"] = sim.getSimulationMethod()
    settings["cflMethod"] = _param(sim, "CFL_METHOD", "getValueInt")
    settings["particleRadius"] = sim.getParticleRadius()
    settings["timeStepClass"] = type(ts).__name__
    kernel_names = {e.id: e.name for e in sim.getEnumValues(S.KERNEL_METHOD)}
    grad_names = {e.id: e.name for e in sim.getEnumValues(S.GRAD_KERNEL_METHOD)}
    settings["kernel"] = kernel_names.get(sim.getValueInt(S.KERNEL_METHOD))
    settings["gradKernel"] = grad_names.get(sim.getValueInt(S.GRAD_KERNEL_METHOD))

    rec = {"t_step": [], "dt": [], "iters": [], "iters_v": [], "err_mean": [], "err_max": []}
    state = {"last": None, "t_sim": 0.0}
    has_iter_v = hasattr(type(ts), "SOLVER_ITERATIONS_V")

    def cb():
        now = time.perf_counter()
        if state["last"] is not None:
            rec["t_step"].append(now - state["last"])
        else:
            rec["t_step"].append(now - state["start"])
        # dt of the step just taken, from the simulated clock (PBF updates the CFL step
        # size at the end of its step, so getTimeStepSize() would be the next one).
        t_sim = tm.getTime()
        rec["dt"].append(t_sim - state["t_sim"])
        state["t_sim"] = t_sim
        if has_iter:
            rec["iters"].append(ts.getNumIterations())
        if has_iter_v:
            rec["iters_v"].append(ts.getValueInt(type(ts).SOLVER_ITERATIONS_V))
        n = fm.numActiveParticles()
        rho = np.asarray(fm.getFieldBuffer("density"))[:n]
        rel = rho / rho0 - 1.0
        comp = np.maximum(rel, 0.0)
        rec["err_mean"].append(float(comp.mean()))
        rec["err_max"].append(float(comp.max()))
        state["last"] = time.perf_counter()  # exclude this callback's own time

    base.setTimeStepCB(cb)
    cpu0 = _cpu_snapshot()
    state["t_sim"] = tm.getTime()
    state["start"] = time.perf_counter()
    base.runSimulation()
    run_wall = time.perf_counter() - state["start"]
    cpu1 = _cpu_snapshot()
    ncpu = os.cpu_count() or 1
    self_cores = (cpu1[2] - cpu0[2]) / run_wall if run_wall > 0 else None
    host_cores = None
    if cpu0[0] is not None and cpu1[0] is not None and cpu1[1] > cpu0[1]:
        host_cores = ncpu * (cpu1[0] - cpu0[0]) / (cpu1[1] - cpu0[1])
    if host_cores is not None and self_cores is not None and host_cores - self_cores > 0.25:
        notes.append(f"CPU contention: host busy {host_cores:.2f} of {ncpu} cores during the run, "
                     f"this process {self_cores:.2f}; timings are pessimistic")
    sim_time = tm.getTime()

    pos = np.asarray(fm.getFieldBuffer("position"))[:nparts]
    finite = bool(np.isfinite(pos).all())
    lo, hi = pos.min(axis=0), pos.max(axis=0)
    escaped = int((~((pos > -0.05) & (pos < np.array([3.05, 2.05, 1.05])))).any(axis=1).sum())
    with contextlib.suppress(Exception):
        base.cleanup()

    steps = len(rec["t_step"])
    t = np.array(rec["t_step"][1:]) if steps > 1 else np.array(rec["t_step"])
    dts = np.array(rec["dt"])
    wall = float(t.sum())
    sim_excl = float(dts[1:].sum()) if steps > 1 else float(dts.sum())
    iters = np.array(rec["iters"], dtype=float)
    res = {
        "peer": "SPlisHSPlasH",
        "version": _version(),
        "method": method,
        "method_id": METHOD_IDS[method],
        "n_side": n_side,
        "particles": int(nparts),
        "threads": int(cfg["threads"]),
        "sim_seconds_requested": float(cfg["sim_seconds"]),
        "sim_seconds": float(sim_time),
        "steps": steps,
        "init_s": init_s,
        "run_wall_s": run_wall,
        # includes the boundary sampling, which SPlisHSPlasH does lazily in runSimulation
        "first_step_s": float(rec["t_step"][0]) if steps else None,
        "wall_s": wall,  # sum over steps 2..N (first step excluded)
        "ms_per_step_median": float(np.median(t) * 1e3) if steps else None,
        "ms_per_step_mean": float(t.mean() * 1e3) if steps else None,
        "iterations_per_step": float(iters.mean()) if has_iter and steps else None,
        "steps_at_max_iterations": (int((iters >= settings.get("MAX_ITERATIONS", 100)).sum())
                                    if has_iter else None),
        "iterations_source": (f"{type(ts).__name__}.getNumIterations() after each step"
                              if has_iter else None),
        "ms_per_iteration": (float(t.mean() * 1e3 / iters[1:].mean())
                             if has_iter and steps > 1 and iters[1:].mean() > 0 else None),
        "divergence_iterations_per_step": (float(np.mean(rec["iters_v"]))
                                           if rec["iters_v"] else None),
        "mean_dt_ms": float(dts.mean() * 1e3) if steps else None,
        "wall_s_per_sim_s": wall / sim_excl if sim_excl > 0 else None,
        "density_error_mean": float(np.mean(rec["err_mean"])) if steps else None,
        "density_error_final": rec["err_mean"][-1] if steps else None,
        "density_error_max_mean": float(np.mean(rec["err_max"])) if steps else None,
        "density_error_definition": (
            "mean over particles of max(rho/rho0 - 1, 0), rho = getFieldBuffer('density') "
            "read after every step, then averaged over steps. That field comes from "
            "TimeStep::computeDensities, which in this (AVX) build always uses the cubic "
            "spline kernel. PBF: recomputed at the end-of-step positions, but PBF's own "
            "constraint uses settings_read_back.kernel (Poly6 by default), so by default the "
            "PBF figure is a cubic-kernel measurement of a Poly6-constrained state (its solver "
            "error is not exposed). DFSPH: the field holds the densities computed at the "
            "start of the step (the previous step's final positions), one step lagged."),
        "max_error_fraction": float(cfg["max_error"]),
        "kernel_option": cfg.get("kernel", "default"),
        "settings_read_back": settings,
        "host_cpus": os.cpu_count(),
        "host_busy_cores": host_cores,  # all processes on the host, averaged over the run
        "self_cpu_cores": self_cores,   # this process (CPU time / wall)
        "positions_finite": finite,
        "particles_outside_tank": escaped,
        "bbox_min": lo.tolist(),
        "bbox_max": hi.tolist(),
        "notes": notes,
    }
    Path(cfg["out"]).write_text(json.dumps(res, indent=1))
    return 0


def _version() -> str | None:
    try:
        import importlib.metadata as md
        return md.version("pysplishsplash")
    except Exception:
        return None


# --------------------------------------------------------------------------- CLI

def _fmt(v, spec):
    return "n/a" if v is None else format(v, spec)


def markdown_table(results: list[dict]) -> str:
    head = ("| method | kernel | particles | steps | sim s | wall s (excl. 1st) | median ms/step "
            "| solver iters/step | ms/iteration | mean dt ms | wall s / sim s "
            "| mean density error |")
    lines = [head, "|" + "---|" * 12]
    for r in results:
        lines.append("| " + " | ".join([
            r["method"].upper(), str(r["settings_read_back"].get("kernel")),
            f"{r['particles']:,}", str(r["steps"]),
            _fmt(r["sim_seconds"], ".3f"), _fmt(r["wall_s"], ".1f"),
            _fmt(r["ms_per_step_median"], ".0f"), _fmt(r["iterations_per_step"], ".1f"),
            _fmt(r["ms_per_iteration"], ".2f"), _fmt(r["mean_dt_ms"], ".2f"),
            _fmt(r["wall_s_per_sim_s"], ".0f"),
            _fmt(None if r["density_error_mean"] is None else 100 * r["density_error_mean"],
                 ".2f") + " %",
        ]) + " |")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--child", metavar="CONFIG", help=argparse.SUPPRESS)
    ap.add_argument("--method", nargs="+", default=["pbf", "dfsph"], choices=sorted(METHOD_IDS))
    ap.add_argument("--n-side", nargs="+", type=int, default=[32])
    ap.add_argument("--sim-seconds", type=float, default=0.5)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--max-error", type=float, default=0.01,
                    help="density tolerance as a fraction of rho0 (0.01 = 1 %%)")
    ap.add_argument("--kernel", choices=["default", "cubic"], default="default",
                    help="'cubic' forces the cubic spline (PBF defaults to Poly6/Spiky)")
    ap.add_argument("--workdir", default=None)
    ap.add_argument("--python", default=None,
                    help="interpreter with pysplishsplash (default $VIPFLUID_PEER_PYTHON or this one)")
    ap.add_argument("--repeat", type=int, default=1,
                    help="run each measurement N times and keep the fastest (least contended)")
    ap.add_argument("--timeout", type=float, default=None, help="seconds per measurement")
    ap.add_argument("--json", metavar="PATH", help="write all results to PATH")
    args = ap.parse_args(argv)
    if args.child:
        return child_main(args.child)
    results = []
    try:
        for n in args.n_side:
            for m in args.method:
                reps = []
                for _ in range(max(1, args.repeat)):
                    reps.append(run_peer(m, n, args.sim_seconds, args.threads, args.workdir,
                                         max_error=args.max_error, kernel=args.kernel,
                                         python=args.python, timeout=args.timeout))
                # Keep the least disturbed repeat (shared machines): lowest median ms/step.
                r = min(reps, key=lambda x: x["ms_per_step_median"] or float("inf"))
                r["repeat_medians_ms"] = [x["ms_per_step_median"] for x in reps]
                results.append(r)
                print(f"done {m} n={n}: {r['steps']} steps, {r['wall_s']:.1f} s", file=sys.stderr)
                for note in r.get("notes", []):
                    print(f"  note: {note}", file=sys.stderr)
    except PeerNotInstalledError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    finally:
        if args.json and results:
            Path(args.json).write_text(json.dumps(results, indent=1))
    print(markdown_table(results))
    print(f"\nSPlisHSPlasH {results[0]['version'] if results else ''}, OMP_NUM_THREADS="
          f"{args.threads}, max_error {100 * args.max_error:g} % (mean compression), CFL dt; "
          "density error = mean max(rho/rho0-1, 0) over particles and steps.")
    return 0


if __name__ == "__main__":
    sys.exit(main())
