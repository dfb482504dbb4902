"""One evaluation run: a (scene, n*, seed, method) simulated from the initial state for ``frames``
frames (Table 2, SSIM-cumul), then, for every method but HiRes, from HiRes's checkpoint for
``compare_after`` frames (Table 1). Runs in its own process (``python -m vipfluid.eval.job
SPEC.json``) so that every run starts with a fresh Taichi and its memory is returned.

Writes into the job directory: result.json (last, atomically), figure frames (PNG), the compared
frame (compare.png); HiRes also writes frames.npy (its rendered frames, the SSIM-cumul
reference), checkpoint.npz, reference.png and saliency.npy/.png (the salient-region mask's source).

A job resumes where it was stopped (docs/decisions/eval-resume-mid-run.md): every
``RESUME_EVERY_S`` seconds, between two frames, it writes a resume point into ``resume/``: the
simulation's whole state (``Simulation.get_state``, the bits of the run that never stopped) and
the rows so far. A killed job, run again, goes on from its last resume point; result.json says
where it resumed (``resumed_before_frames``) and on which machines and code its segments ran.
"""
from __future__ import annotations

import json
import os
import sys
import time
from pathlib import Path

import numpy as np

from ..state import State
from .config import EvalConfig


PAUSE_ENV = "VIPFLUID_PAUSE_FILE"
"""The file whose presence holds a run between two frames (set by executors.run_job to OUT/PAUSE)."""
PAUSE_FILE = "PAUSE"
"""OUT/PAUSE's name: touch it to hold the evaluation between frames (docs/eval.md, *Pausable*)."""
RESUME_DIR = "resume"
"""The job directory's resume point (resume.json and the state file it names), removed at the end."""
RESUME_EVERY_S = 300.0
"""Seconds of running between two resume points (a spec's ``resume_every_s`` overrides it; 0: every frame)."""
_RESUME_KEYS = ("config", "scene", "n_star", "seed", "method", "adaptivity", "saliency")
"""The spec entries a resume point must share with the job resuming it."""


def hold_while_paused(pause_file: Path | None, poll_s: float = 1.0) -> float:
    """Wait while ``pause_file`` exists; the seconds waited (0 when it does not). Called between two
    frames, so no frame's wall_ms (Simulation.step's own timer, the wall clock of Table 2 and of
    Alg. 3's τ) holds any of the wait: unlike a SIGSTOP, which lands inside a frame."""
    if pause_file is None or not pause_file.exists():
        return 0.0
    t = time.perf_counter()
    print(f"paused: {pause_file} exists (remove it to go on)", flush=True)
    while pause_file.exists():
        time.sleep(poll_s)
    waited = time.perf_counter() - t
    print(f"resumed after {waited:.0f} s", flush=True)
    return waited


def _render(renderer, state, **kw) -> np.ndarray:
    return renderer.render(state["x"], state["r"], level=state.get("level"), **kw)


def reference_saliency(sim, width: int, height: int, gaze_sample) -> dict[str, np.ndarray]:
    """The HiRes state's saliency per pixel, (H, W) float32, NaN where no fluid is seen: the full
    model (Eq. 1-9) on the particles, looked up through the G-buffer's particle id. ``s`` is the
    normalised saliency (Eq. 9's input, clamped to [0, 1]: the figures), ``F`` the unclamped
    Eq. 1 value it comes from, which ranks the salient region without the ties of s = 1
    (docs/decisions/eval-masks.md)."""
    from ..saliency import saliency_of_state
    model, gb, _cam = saliency_of_state(sim, gaze_sample, width=width, height=height)
    n = sim.particles.n
    pid = gb.gbuffer.particle_id.to_numpy()
    idx = np.clip(pid, 0, max(n - 1, 0))
    return {k: np.where(pid >= 0, getattr(model, k).to_numpy()[:n][idx], np.nan).astype(np.float32) for k in ("s", "F")}


def salient_rank(ref_dir: Path) -> tuple[np.ndarray, str]:
    """The map that ranks Table 1's salient region and its name: the reference's F
    (saliency_rank.npy) or, for a reference made before that file existed, its clamped s."""
    if (ref_dir / "saliency_rank.npy").exists():
        return np.load(ref_dir / "saliency_rank.npy"), "F"
    return np.load(ref_dir / "saliency.npy"), "s"


def quality_masks(shape_hw, rank: np.ndarray, gaze_px, fovea_px: float) -> dict:
    """Table 1's regions: the foveal disc, the top quarter of the fluid by ``rank`` (the HiRes
    saliency; fluid = the pixels where it is finite), and everything (None)."""
    from ..metrics import foveal_mask, salient_mask
    return {"fovea": foveal_mask(shape_hw, gaze_px, fovea_px),
            "salient": salient_mask(rank, fluid_mask=np.isfinite(rank)), "overall": None}


def quality(ref: np.ndarray, img: np.ndarray, saliency: np.ndarray, gaze_px, fovea_px: float) -> dict:
    """Table 1's metrics of ``img`` against ``ref`` (uint8 RGB)."""
    from ..metrics import psnr, ssim
    out, capped = {}, []
    masks = quality_masks(ref.shape[:2], saliency, gaze_px, fovea_px)
    for k, m in masks.items():
        r = psnr(ref, img, mask=m)
        out[f"psnr_{k}"] = r.value
        if r.capped:
            capped.append(f"psnr_{k}")
    out["ssim_static"] = ssim(ref, img)
    out["capped"] = capped
    out["mask_pixels"] = {k: int(m.sum()) for k, m in masks.items() if m is not None}
    return out


def _resume_spec(spec: dict) -> dict:
    return {k: spec.get(k) for k in _RESUME_KEYS}


def load_resume_point(out: Path, spec: dict) -> tuple[dict, object] | None:
    """The job directory's resume point for this spec: (its resume.json, its State), or None
    where there is none, it is unreadable, or it belongs to another configuration (said in one
    line: the job then starts from frame 1)."""
    from ..config import ConfigError
    from ..state import State
    f = out / RESUME_DIR / "resume.json"
    if not f.exists():
        return None
    try:
        point = json.loads(f.read_text())
        if point.get("spec") != _resume_spec(spec):
            print(f"resume point {f} is another configuration's: starting from frame 1", flush=True)
            return None
        return point, State.load(out / RESUME_DIR / point["state"])
    except (ValueError, KeyError, OSError, ConfigError) as err:
        print(f"resume point {f} unreadable ({err.__class__.__name__}): starting from frame 1", flush=True)
        return None


def has_resume_point(out: Path) -> bool:
    """Whether a job directory holds a resume point (executors.run_job keeps such a directory)."""
    return (Path(out) / RESUME_DIR / "resume.json").exists()


def _write_resume_point(out: Path, spec: dict, sim, k: int, book: dict, ref_frames) -> None:
    """Frames 1..k done: flush HiRes's frames, write the state, then resume.json naming it (both
    atomically, so a kill at any instant leaves the previous point or this one), then drop the
    previous state file. The seconds it takes go to ``book["resume_save_s"]`` (left out of run_s),
    the state's before resume.json is written."""
    from ..io.output import write_json_atomic
    t = time.perf_counter()
    d = out / RESUME_DIR
    if ref_frames is not None:
        ref_frames.flush()
    name = f"state-{k:05d}.npz"
    sim.get_state().save(d / name)
    t1 = time.perf_counter()
    book["resume_save_s"] += t1 - t
    write_json_atomic(d / "resume.json", {"spec": _resume_spec(spec), "frame": k, "state": name, **book})
    for old in d.glob("state-*.npz"):
        if old.name != name:
            old.unlink()
    book["resume_save_s"] += time.perf_counter() - t1


def _joined(values) -> str | None:
    """The distinct values of the run's segments, in order, joined by '+' (one value: itself)."""
    out = []
    for v in values:
        if v is not None and v not in out:
            out.append(v)
    return "+".join(str(v) for v in out) if out else None


def make_spec(cfg: EvalConfig, scene: str, n_star: int, seed: int, method: str, out_dir, reference_dir,
              adaptivity: dict | None = None, saliency: dict | None = None) -> dict:
    """The job description :func:`run` reads: the evaluation's settings, the run, its output
    directory and its HiRes reference's directory; ``adaptivity`` and ``saliency`` (optional)
    AdaptivityConfig and SaliencyConfig overrides of the adaptive runs, in the run from the initial
    state and in Table 1's comparison (benchmarks/quality.py, scripts/eval_reading_check.py; the
    harness sets none, so its specs are unchanged)."""
    spec = {"config": cfg.model_dump(mode="json"), "scene": scene, "n_star": int(n_star), "seed": int(seed),
            "method": method, "dir": str(out_dir), "reference_dir": str(reference_dir)}
    if adaptivity:
        spec["adaptivity"] = dict(adaptivity)
    if saliency:
        spec["saliency"] = dict(saliency)
    return spec


def run(spec: dict) -> dict:
    from .. import backend
    from ..gaze import gaze_from_spec
    from ..io.output import write_json_atomic
    from ..metrics import ssim
    from ..render.io import write_png
    from ..render.scene_view import camera_for, renderer_for
    from ..simulation import Simulation

    cfg = EvalConfig.model_validate(spec["config"])
    scene, n_star, method = spec["scene"], int(spec["n_star"]), spec["method"]
    seed = int(spec.get("seed", cfg.seed))
    out, ref_dir = Path(spec["dir"]), Path(spec["reference_dir"])
    out.mkdir(parents=True, exist_ok=True)
    backend.init(cfg.arch)
    is_ref = method == "hires"
    W, H = cfg.width, cfg.height
    capacity = None
    if not is_ref:
        capacity = int(State.load(ref_dir / "checkpoint.npz").n * 1.25) + 1024
    sim = Simulation(scene, n_star=n_star, method=method, seed=seed, arch=cfg.arch, gaze=cfg.gaze,
                     view_size=(W, H), temporal=cfg.temporal, capacity=capacity,
                     adaptivity=spec.get("adaptivity") if not is_ref else None,
                     saliency=spec.get("saliency") if not is_ref else None)
    sim.keep_saliency = sim.method.policy == "vip"
    N = sim.cfg.n_levels
    shaded = renderer_for(sim.scene, "shaded", False, W, H, N)
    level_r = renderer_for(sim.scene, "level", False, W, H, N)
    scalar_r = renderer_for(sim.scene, "scalar", False, W, H, N, scalar_range=(0.0, 1.0))
    cam = camera_for(sim.scene, W, H)
    gaze = gaze_from_spec(cfg.gaze, cam)
    fig_frames = set(range(cfg.figure_every, cfg.frames + 1, cfg.figure_every))
    from ..io.output import machine_info
    info = machine_info()
    cpu = info.get("cpu_model")
    if info.get("cpu_detail"):            # runs.md: a VM's "AMD EPYC" may be any generation
        cpu = f"{cpu or '?'} ({info['cpu_detail']})"
    segment = {"from_frame": 1, "host": info["hostname"], "cpu": cpu, "boot_id": info.get("boot_id"),
               "code": info.get("git_commit")}
    book = {"rows": [], "ssims": [], "paused_s": 0.0, "paused_at": [], "run_s": 0.0, "resume_save_s": 0.0,
            "resumed_at": [], "segments": []}
    point = load_resume_point(out, spec)
    if point is not None:
        p, state = point
        sim.set_state(state)
        book = {k: p[k] for k in book}
        book["resumed_at"].append(int(p["frame"]) + 1)
        segment["from_frame"] = int(p["frame"]) + 1
        print(f"resumed from frame {p['frame']} (resume point of {p['segments'][-1]['boot_id'] if p['segments'] else '?'})", flush=True)
    k0 = sim.frame
    book["segments"].append(segment)
    if is_ref:
        f = out / "frames.npy"
        ref_frames = (np.lib.format.open_memmap(f, mode="r+") if point is not None else
                      np.lib.format.open_memmap(f, mode="w+", dtype=np.uint8, shape=(cfg.frames, H, W, 3)))
    else:
        ref_frames = np.load(ref_dir / "frames.npy", mmap_mode="r")
    rows, ssims = book["rows"], book["ssims"]
    every = float(spec.get("resume_every_s", RESUME_EVERY_S))
    pause = Path(os.environ[PAUSE_ENV]) if os.environ.get(PAUSE_ENV) else None
    t0 = last_point = time.perf_counter()
    run_s0, paused0, save0 = book["run_s"], book["paused_s"], book["resume_save_s"]
    for k in range(k0 + 1, cfg.frames + 1):
        waited = hold_while_paused(pause)
        if waited:
            book["paused_s"] += waited
            book["paused_at"].append(k)
        st = sim.step()
        state = sim.state()
        # the whole liquid's kinetic energy (J): Table 2's energy against HiRes (report.perf_row)
        rows.append({**st.row(), "kinetic_energy": 0.5 * float((state["m"] * (state["v"] ** 2).sum(axis=1)).sum())})
        img = _render(shaded, state)
        if is_ref:
            ref_frames[k - 1] = img
        else:
            ssims.append(ssim(ref_frames[k - 1], img))
        if k in fig_frames:
            write_png(out / f"shaded_{k:05d}.png", img)
            if sim.method.policy == "vip" and sim.last_saliency is not None:
                s = sim.last_saliency
                write_png(out / f"saliency_{k:05d}.png", scalar_r.render(s["x"], s["r"], scalar=s["s"]))
            write_png(out / f"level_{k:05d}.png", _render(level_r, state))
        if is_ref and k == cfg.checkpoint_frame:
            sim.get_state().save(out / "checkpoint.npz")        # HiRes's whole state (vipfluid/state.py)
        if is_ref and k == cfg.compare_frame:
            gs = gaze.sample(sim.time, cam)
            sal = reference_saliency(sim, W, H, gs)
            np.save(out / "saliency.npy", sal["s"])
            np.save(out / "saliency_rank.npy", sal["F"])
            write_png(out / "saliency.png", _saliency_png(sal["s"]))
            write_png(out / "reference.png", img)
            write_json_atomic(out / "reference.json", {"gaze_uv": [float(u) for u in gs.uv], "time": sim.time})
        now = time.perf_counter()
        if k == cfg.frames or now - last_point >= every:
            # this segment's running time so far, the pauses and earlier resume points left out
            book["run_s"] = run_s0 + (now - t0) - (book["paused_s"] - paused0) - (book["resume_save_s"] - save0)
            _write_resume_point(out, spec, sim, k, book, ref_frames if is_ref else None)
            last_point = time.perf_counter()
    segs = book["segments"]
    result = {"scene": scene, "n_star": n_star, "seed": seed, "method": method, "rows": rows, "ssim_per_frame": ssims,
              "run_s": book["run_s"], "paused_s": book["paused_s"], "paused_before_frames": book["paused_at"],
              "resumed_before_frames": book["resumed_at"], "resume_save_s": book["resume_save_s"], "segments": segs,
              "arch": sim.arch, "host": _joined(g["host"] for g in segs), "cpu": _joined(g["cpu"] for g in segs),
              "boot_id": _joined(g["boot_id"] for g in segs), "code": _joined(g["code"] for g in segs),
              "temporal": sim.temporal_cfg.model_dump(mode="json"), "config": sim.describe()}
    del sim
    result.update(compare(spec, cfg, is_ref))
    result["quality"]["ssim_cumul"] = 1.0 if is_ref else float(np.mean(ssims))
    write_json_atomic(out / "result.json", result)
    import shutil
    shutil.rmtree(out / RESUME_DIR, ignore_errors=True)     # the run is whole: its resume point goes
    return result


COMPARE_VERSION = 4
"""Version of Table 1's comparison in a result.json (``compare_version``; none: 1). 2: a fresh
Simulation per comparison, the emitters' phase taken from the checkpoint, the conversion's
leftovers paired and the conversion blended as an event (docs/decisions/eval-conversion.md). 3:
the conversion's targets and XSPH boost on the particles they belong to (the relaxation's sort had
moved them), no negative δ for under-dense particles. 4: the conversion's relaxation settles
s_corr's repulsion too (docs/decisions/conversion-settle.md). A run with an older comparison is compared
again (:func:`recompare`), its run from the initial state kept."""


def compare(spec: dict, cfg: EvalConfig, is_ref: bool) -> dict:
    """Table 1's part of a job: the HiRes checkpoint converted into the method's particles in a
    Simulation of its own (so the comparison depends on the checkpoint, method and seed only),
    ``compare_after`` frames on, rendered and compared with the reference frame. Writes
    compare.png; returns the result.json fields it sets."""
    from ..metrics import fovea_radius_px, read_png
    from ..render.io import write_png
    from ..render.scene_view import renderer_for
    from ..simulation import Simulation
    scene, n_star, method = spec["scene"], int(spec["n_star"]), spec["method"]
    seed = int(spec.get("seed", cfg.seed))
    out, ref_dir = Path(spec["dir"]), Path(spec["reference_dir"])
    W, H = cfg.width, cfg.height
    ref_img = read_png(ref_dir / "reference.png")
    ref_meta = json.loads((ref_dir / "reference.json").read_text())
    gaze_px = (ref_meta["gaze_uv"][0] * W, ref_meta["gaze_uv"][1] * H)
    sal, _ = salient_rank(ref_dir)
    conversion, compare_rows, saliency_cfg = None, [], None
    t0 = time.perf_counter()
    if is_ref:
        img = ref_img                     # HiRes against itself: the metric's sanity check (capped)
    else:
        ck = State.load(ref_dir / "checkpoint.npz")       # or an older x, v, level checkpoint
        sim = Simulation(scene, n_star=n_star, method=method, seed=seed, arch=cfg.arch, gaze=cfg.gaze,
                         view_size=(W, H), temporal=cfg.temporal, capacity=int(ck.n * 1.25) + 1024,
                         adaptivity=spec.get("adaptivity"), saliency=spec.get("saliency"))
        saliency_cfg = sim.saliency.cfg.model_dump(mode="json") if sim.method.policy == "vip" else None
        conversion = sim.load_state(ck)
        sim.keep_saliency = sim.method.policy == "vip"
        for _ in range(cfg.compare_after):
            compare_rows.append(sim.step().row())     # the frames after the conversion, for diagnosis
        N = sim.cfg.n_levels
        shaded = renderer_for(sim.scene, "shaded", False, W, H, N)
        state = sim.state()
        img = _render(shaded, state)
        # the compared frame's levels and (vip) saliency: Figure 8's views of where the particles went
        write_png(out / "compare-level.png", _render(renderer_for(sim.scene, "level", False, W, H, N), state))
        if sim.last_saliency is not None:
            s = sim.last_saliency
            scalar_r = renderer_for(sim.scene, "scalar", False, W, H, N, scalar_range=(0.0, 1.0))
            write_png(out / "compare-saliency.png", scalar_r.render(s["x"], s["r"], scalar=s["s"]))
    from ..scenes import load_scene
    fovea_px = fovea_radius_px(load_scene(scene).camera.fov_y_deg, H, cfg.fovea_deg)   # camera_for's field of view
    write_png(out / "compare.png", img)
    q = quality(ref_img, img, sal, gaze_px, fovea_px)
    return {"quality": q, "conversion": conversion, "compare_rows": compare_rows,
            "compare_version": COMPARE_VERSION, "compare_saliency": saliency_cfg,
            "compare_s": time.perf_counter() - t0}


def current(result_path: Path, method: str) -> bool:
    """Whether a job's result.json exists and holds this version's comparison (HiRes compares
    the reference with itself: any version)."""
    if not result_path.exists():
        return False
    if method == "hires":
        return True
    try:
        return json.loads(result_path.read_text()).get("compare_version", 1) == COMPARE_VERSION
    except ValueError:
        return False


def recompare(spec: dict) -> dict:
    """Compare a finished run again (an older ``compare_version``): its result.json keeps the run
    from the initial state and gets this version's Table 1 fields, written atomically."""
    from .. import backend
    from ..io.output import write_json_atomic
    cfg = EvalConfig.model_validate(spec["config"])
    out = Path(spec["dir"])
    result = json.loads((out / "result.json").read_text())
    backend.init(cfg.arch)
    ssim_cumul = result["quality"]["ssim_cumul"]
    result.update(compare(spec, cfg, spec["method"] == "hires"))
    result["quality"]["ssim_cumul"] = ssim_cumul
    write_json_atomic(out / "result.json", result)
    return result


def _saliency_png(sal: np.ndarray) -> np.ndarray:
    import matplotlib
    rgb = matplotlib.colormaps["inferno"](np.nan_to_num(sal, nan=0.0))[..., :3]
    rgb[~np.isfinite(sal)] = 0.0
    return (rgb * 255).astype(np.uint8)


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    spec = json.loads(Path(argv[0]).read_text())
    recompare(spec) if spec.get("compare_only") else run(spec)
    return 0


if __name__ == "__main__":
    sys.exit(main())
