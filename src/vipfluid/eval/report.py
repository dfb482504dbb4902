"""Tables 1 and 2, the figures and report.md from the finished jobs of an evaluation."""
from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import numpy as np

from ..metrics import display_name, image_grid, plot_series, ptpe_heatmap, write_table1, write_table2
from ..config import ConfigError
from .config import EvalConfig


def _rate(ms, a: float, b: float) -> dict:
    from ..temporal import frame_rate_stats
    return frame_rate_stats(ms, a, b)


def run_temporal(res: dict):
    """The TemporalConfig a run ran with; a run recorded before the model clock had timing noise
    (no ``clock_noise_*`` in its settings) gets none."""
    from ..temporal import TemporalConfig
    return TemporalConfig.model_validate({"clock_noise_sd0": 0.0, "clock_noise_sd_per_ms": 0.0, **res["temporal"]})


def model_ms(res: dict, rows, tc=None) -> np.ndarray:
    """The model clock's time of recorded frames of a run, its timing noise from the run's seed and
    the frames' numbers, as the run's own clock drew it (``tc``: its :func:`run_temporal`, if at hand)."""
    tc = tc or run_temporal(res)
    return tc.frames_ms([r["particles"] for r in rows], [r["active_fraction"] for r in rows],
                        [int(r["frame"]) for r in rows], int(res.get("seed", 0)))


def perf_row(res: dict) -> dict:
    """Table 2 quantities of one run: frame 1 (JIT compilation) is left out of every timing, and so
    is the wall time of the first frame of a resumed segment (compiled again); the wall time is
    the median (robust to a shared machine's stalls), the model time the mean."""
    tc = run_temporal(res)
    rows = res["rows"][1:] or res["rows"]
    n = np.array([r["particles"] for r in rows], float)
    resumed = set(res.get("resumed_before_frames") or ())
    wall = np.array([r["wall_ms"] for r in rows if int(r["frame"]) not in resumed] or [r["wall_ms"] for r in rows], float)
    model = model_ms(res, rows, tc)
    w, m = _rate(wall, tc.ptpe_a, tc.ptpe_b), _rate(model, tc.ptpe_a, tc.ptpe_b)
    tau = np.array([r["tau"] if r.get("tau") is not None else np.nan for r in rows], float)
    tau = tau[np.isfinite(tau)]                     # the first window's frames have no τ yet
    # kinetic energy over the last quarter of the frames (151-200 of 200), where the runs recorded it
    last = res["rows"][len(res["rows"]) * 3 // 4:]
    ke = [r["kinetic_energy"] for r in last if r.get("kinetic_energy") is not None]
    return {"scene": res["scene"], "n_star": res["n_star"], "method": res["method"],
            "particles_mean": float(n.mean()), "particles_std": float(n.std()),
            "ms_wall": float(np.median(wall)), "ms_model": float(model.mean()),
            "fps_std_wall": w["fps_std"], "fps_std_model": m["fps_std"], "tau_wall": w["tau"], "tau_model": m["tau"],
            "tau_neg_share": float((tau < 0).mean()) if len(tau) else None,
            "active_mean": float(np.mean([r["active_fraction"] for r in rows])), "_fps_model": m["fps_mean"],
            "_ke_mean": float(np.mean(ke)) if ke and len(ke) == len(last) else None}


def energy_ratio(row: dict, ref: dict) -> float | None:
    """A run's mean kinetic energy over the last quarter of the frames over HiRes's (same scene, n*,
    seed): neither heated (> 1) nor damped (< 1); None where either run recorded none."""
    a, b = row.get("_ke_mean"), ref.get("_ke_mean")
    return a / b if a is not None and b else None


def over_recorded(per_seed: dict[int, dict], key: str) -> dict:
    """A Table 2 quantity over the seeds that have it, where some do not (their cell stays empty:
    every cell is over all its seeds): the energy ratio of seeds made before it was recorded, the
    wall-clock speed-up of seeds whose runs were not on one machine (machines).
    ``KEY_recorded`` (mean, _ci_low, _ci_high) and ``KEY_recorded_seeds``; {} where none has it.
    paper.md reads them."""
    from ..metrics.stats import mean_ci
    have = sorted(s for s, r in per_seed.items() if r.get(key) is not None)
    if not have:
        return {}
    mean, lo, hi = mean_ci([per_seed[s][key] for s in have])
    return {f"{key}_recorded": mean, f"{key}_recorded_ci_low": lo, f"{key}_recorded_ci_high": hi,
            f"{key}_recorded_seeds": have}


def machines(runs) -> int:
    """How many machines a seed's runs ran on, as far as they recorded it: distinct (host, CPU,
    boot id). Every VM here has the same host name and CPU model, so a wall-clock speed-up is a
    ratio within one boot of one machine (docs/decisions/eval-one-machine.md). A run made before
    boot ids were recorded has none: such runs count as one machine where host and CPU agree."""
    return len({(r.get("host"), r.get("cpu"), r.get("boot_id")) for r in runs})


def machines_note(runs) -> str:
    """Table 2's words on where the wall clock was measured, from what the runs recorded (host, CPU,
    boot id): nothing where they all ran on one machine, else how many machines and CPU models, so
    that a reader of a merged evaluation knows its ms columns average over machines (each seed's
    speed-up stays a ratio within one machine, or is left out: machines())."""
    runs = list(runs)
    n = machines(runs)
    if n <= 1:
        return ""
    cpus = sorted({r.get("cpu") or "CPU not recorded" for r in runs})
    return (f" Runs on {n} machines (host, CPU and boot id as recorded; machines()), CPUs as recorded: {'; '.join(cpus)}."
            " The ms, fps and τ columns average over them; a seed's wall-clock speed-up is a ratio within one"
            " machine (docs/decisions/eval-one-machine.md).")


def table1_quality(cfg: EvalConfig, out: Path, scene: str, n: int, seed: int, res: dict) -> dict:
    """Table 1's PSNRs, FLIPs and SSIM-static of every method for one seed, recomputed from the
    compared frames kept as PNG (runs/.../compare.png, HiRes reference.png) and the reference's
    regions, so the table always follows the current masks; the masks are written to
    compare/SCENE@N/seedS/mask-*.png (white = in). FLIP's error map is taken on the whole image
    and averaged over each region (docs/decisions/eval-flip.md)."""
    from ..metrics import camera_ppd, flip_map, fovea_radius_px, masked_mean, read_png
    from ..render.io import write_png
    from .layout import compare_dir, job_dir
    from .job import quality, quality_masks, salient_rank
    ref_dir = job_dir(out, scene, n, seed, "hires")
    ref = read_png(ref_dir / "reference.png")
    meta = json.loads((ref_dir / "reference.json").read_text())
    H, W = ref.shape[:2]
    gaze_px = (meta["gaze_uv"][0] * W, meta["gaze_uv"][1] * H)
    from ..scenes import load_scene
    fov_y = load_scene(scene).camera.fov_y_deg
    fovea_px = fovea_radius_px(fov_y, H, cfg.fovea_deg)   # as the job's camera_for
    ppd = camera_ppd(fov_y, H)
    rank, rank_name = salient_rank(ref_dir)
    cdir = compare_dir(out, scene, n, seed)
    cdir.mkdir(parents=True, exist_ok=True)
    masks = quality_masks((H, W), rank, gaze_px, fovea_px)
    for k, m in masks.items():
        if m is not None:
            write_png(cdir / f"mask-{k}.png", np.repeat((m * 255).astype(np.uint8)[..., None], 3, axis=-1))
    q = {}
    for m in res:
        img = read_png(job_dir(out, scene, n, seed, m) / "compare.png")
        q[m] = quality(ref, img, rank, gaze_px, fovea_px)
        err = flip_map(ref, img, ppd)
        q[m].update({f"flip_{k}": masked_mean(err, mask) for k, mask in masks.items()})
        q[m]["salient_rank"] = rank_name
        q[m]["flip_ppd"] = ppd
    q["hires"]["shift"] = shift_check(cfg, ref_dir, ref, rank, gaze_px, fovea_px, ppd, masks)
    return q


SHIFT_FRAMES = (2, 5, 10)
SHIFT_METRICS = ("psnr_fovea", "psnr_salient", "psnr_overall", "flip_fovea", "flip_salient", "flip_overall",
                 "ssim_static")


def shift_check(cfg: EvalConfig, ref_dir: Path, ref: np.ndarray, rank: np.ndarray, gaze_px, fovea_px: float,
                ppd: float, masks: dict) -> dict | None:
    """The shift check (docs/decisions/eval-shift-floor.md): HiRes's own frames k = SHIFT_FRAMES after
    the reference, from its frames.npy, scored against the reference in Table 1's regions with
    Table 1's metrics: what the flow's own motion over k frames costs a perfect simulation. {k:
    {metric: value}} (keys as strings, as JSON keeps them); None where frames.npy is gone or its
    frame at the reference is not the reference (then the frames are not this reference's)."""
    from ..metrics import flip_map, masked_mean
    from .job import quality
    p = ref_dir / "frames.npy"
    if not p.exists():
        return None
    frames = np.load(p, mmap_mode="r")
    i0 = cfg.compare_frame - 1
    if i0 >= len(frames) or not np.array_equal(np.asarray(frames[i0]), ref):
        return None
    out = {}
    for k in SHIFT_FRAMES:
        if i0 + k >= len(frames):
            continue
        img = np.ascontiguousarray(frames[i0 + k])
        q = quality(ref, img, rank, gaze_px, fovea_px)
        err = flip_map(ref, img, ppd)
        q.update({f"flip_{r}": masked_mean(err, mask) for r, mask in masks.items()})
        out[str(k)] = {m: q.get(m) for m in SHIFT_METRICS}
    return out or None


def shift_rows(scene: str, n: int, per_seed: dict[int, dict | None]) -> list[dict]:
    """The shift check's rows of one (scene, n*) over the seeds that have one (a group made before
    the check has none): one row per k, as Table 1's (mean and 95 % interval, n_seeds, seeds), and
    a row ``k`` = "spread": each metric's largest minus smallest score over the k of a seed, over
    the seeds (the yardstick of paper.fineness; a seed with fewer than two k has none)."""
    have = {s: v for s, v in per_seed.items() if v}
    rows = []
    for k in SHIFT_FRAMES:
        got = {s: {"scene": scene, "n_star": n, "method": f"hires+{k}", **v[str(k)]} for s, v in have.items()
               if str(k) in v}
        if got:
            rows.append({**over_seeds(got, SHIFT_METRICS), "k": k})
    spreads = {}
    for s, v in have.items():
        if len(v) < 2:
            continue
        row = {"scene": scene, "n_star": n, "method": "hires-shift-spread"}
        for m in SHIFT_METRICS:
            xs = [q.get(m) for q in v.values()]
            row[m] = None if any(x is None for x in xs) else max(xs) - min(xs)
        spreads[s] = row
    if spreads:
        rows.append({**over_seeds(spreads, SHIFT_METRICS), "k": "spread"})
    return rows


T1_METRICS = ("psnr_fovea", "psnr_salient", "psnr_overall", "flip_fovea", "flip_salient", "flip_overall",
              "ssim_static", "ssim_cumul")
T2_METRICS = ("particles_mean", "particles_std", "ms_wall", "ms_model", "fps_std_wall", "fps_std_model",
              "tau_wall", "tau_model", "speedup_wall", "speedup_model", "tau_neg_share", "active_mean", "ke_ratio")


def over_seeds(per_seed: dict[int, dict], metrics) -> dict:
    """One table row from the rows of each seed (same scene, n*, method): every metric's mean and
    95 % interval over the seeds (metrics/stats.py), n_seeds and the seeds."""
    from ..metrics.stats import mean_ci
    seeds = sorted(per_seed)
    first = per_seed[seeds[0]]
    row = {"scene": first["scene"], "n_star": first["n_star"], "method": first["method"],
           "n_seeds": len(seeds), "seeds": seeds}
    for k in metrics:
        row[k], row[f"{k}_ci_low"], row[f"{k}_ci_high"] = mean_ci([per_seed[s].get(k) for s in seeds])
    if "capped" in first:
        row["capped"] = sorted(set().union(*(per_seed[s]["capped"] for s in seeds)))
    return row


def _figures(cfg: EvalConfig, out: Path, scene: str, n: int, seed: int, res: dict, rows: dict, figs: Path) -> list:
    """The series plot and the Figure 6/7/8-like images of one (scene, n*) from one seed's runs."""
    from .layout import compare_dir, job_dir
    tag = f"{scene}@{n}"
    cdir = compare_dir(out, scene, n, seed)
    of_seed = f" (seed {seed})" if len(cfg.seeds_for(n)) > 1 else ""
    series = {}
    for m, r in res.items():
        rr = r["rows"]
        series[m] = {"particles": np.array([x["particles"] for x in rr], float),
                     "ms_wall": np.array([x["wall_ms"] for x in rr], float),
                     "ms_model": model_ms(r, rr),
                     "tau": np.array([x["tau"] if x["tau"] is not None and math.isfinite(x["tau"]) else np.nan
                                      for x in rr], float)}
        series[m]["ms_wall"][0] = np.nan      # JIT compilation (and again where a segment resumed)
        for f in r.get("resumed_before_frames") or ():
            series[m]["ms_wall"][int(f) - 1] = np.nan
    p_series = plot_series(series, figs / f"{tag}-series.png", keys=("particles", "ms_wall", "ms_model", "tau"),
                           title=f"{scene}, n* = {n}{of_seed}: particles, frame time (wall, model clock), PTPE tau "
                                 f"(window of {cfg.temporal.get('window', 30)} frames, {res['hires']['temporal']['clock']} clock)")
    # ---- Figure 7-like: methods x frames, shaded rows then saliency rows
    import imageio.v3 as iio
    frames = list(range(cfg.figure_every, cfg.frames + 1, cfg.figure_every))
    cells, labels = [], []
    for m in cfg.methods:
        d = job_dir(out, scene, n, seed, m)
        cells.append([iio.imread(d / f"shaded_{k:05d}.png") for k in frames])
        labels.append(display_name(m))
    for m in cfg.methods:
        d = job_dir(out, scene, n, seed, m)
        if (d / f"saliency_{frames[0]:05d}.png").exists():
            cells.append([iio.imread(d / f"saliency_{k:05d}.png") for k in frames])
            labels.append(f"{display_name(m)} saliency")
        elif m == "fovfluid":
            cells.append([iio.imread(d / f"level_{k:05d}.png") for k in frames])
            labels.append("FovFluid levels")
    p7 = image_grid(cells, figs / f"{tag}-figure7.png", row_labels=labels, col_labels=[f"frame {k}" for k in frames],
                    title=f"{scene}, n* = {n}{of_seed}: rendering and saliency every {cfg.figure_every} frames")
    # ---- Figure 8-like: the compared frame, and the difference to the reference
    refimg = iio.imread(cdir / "reference.png").astype(float)
    row_img, row_diff = [refimg.astype(np.uint8)], [np.zeros(refimg.shape[:2])]
    for m in cfg.methods:
        img = iio.imread(cdir / f"{m}.png").astype(float)
        row_img.append(img.astype(np.uint8))
        row_diff.append(np.clip(np.abs(img - refimg).mean(-1) / 64.0, 0, 1))
    cols = ["HiRes reference"] + [f"{display_name(m)} ({q['psnr_overall']:.1f} dB)" for m, q in
                                  ((m, res[m]["quality"]) for m in cfg.methods)]
    grid, row_labels = [row_img, row_diff], ["frame", "|difference| x4"]
    for view, label in (("level", "levels"), ("saliency", "saliency s")):
        # the compared frame's own views (runs before they were kept: none); HiRes's reference saliency
        views = [iio.imread(cdir / "reference-saliency.png") if view == "saliency" and
                 (cdir / "reference-saliency.png").exists() else None]
        views += [iio.imread(p) if (p := job_dir(out, scene, n, seed, m) / f"compare-{view}.png").exists() else None
                  for m in cfg.methods]
        if any(v is not None for v in views[1:]):
            grid.append(views)
            row_labels.append(label)
    p8 = image_grid(grid, figs / f"{tag}-figure8.png", row_labels=row_labels,
                    col_labels=cols, title=f"{scene}, n* = {n}{of_seed}: frame {cfg.compare_frame}, "
                                           f"{cfg.compare_after} frames after the HiRes checkpoint"
                                           + ("; levels white (finest) to blue, saliency of HiRes: the reference's"
                                              if len(grid) > 2 else ""))
    # ---- Figure 6: the model with the methods' (mu, delta) on the model clock
    pts = {display_name(m): (row["_fps_model"], row["fps_std_model"]) for m, row in rows.items()
           if row["_fps_model"] is not None}
    tc = res["hires"]["temporal"]
    p6 = ptpe_heatmap(figs / f"{tag}-figure6.png", a=tc["ptpe_a"], b=tc["ptpe_b"], points=pts,
                      title=f"{scene}, n* = {n}{of_seed}: PTPE model (Eq. 11) and the methods on the model clock")
    return [p_series, p7, p8, p6]


def _seeds_text(cfg: EvalConfig, t1: list[dict]) -> str:
    """What a table cell is: the mean over how many seeds (per n* where seeds_at gives an n* fewer)."""
    def over(seeds, done) -> str:
        if len(seeds) == 1:
            return f"one seed ({seeds[0]}): no interval (n/a)"
        return (f"the mean over {len(seeds)} seeds ({', '.join(map(str, seeds))}; each with its own HiRes reference) "
                "and [its 95 % interval] (Student t, k - 1 degrees of freedom; eval-seeds.md)"
                + (f"; finished so far: {'-'.join(map(str, done))} seed(s)" if done and done != [len(seeds)] else ""))
    stars = [n for n in cfg.n_stars if any(r["n_star"] == n for r in t1)] or cfg.n_stars
    parts = {n: over(cfg.seeds_for(n), sorted({r["n_seeds"] for r in t1 if r["n_star"] == n})) for n in stars}
    if len(set(parts.values())) == 1:
        text = "Each cell: " + next(iter(parts.values())) + "."
    else:
        text = "Each cell: " + "; ".join(f"at n* = {n}, {t}" for n, t in parts.items()) + "."
    if all(len(cfg.seeds_for(n)) == 1 for n in stars):
        text += " `--seeds K` gives the mean over K seeds and its 95 % interval."
    return text


def aggregate(cfg: EvalConfig, out: Path, command: str = "", wall_s: float | None = None, ran: int = 0,
              executor: str | None = None) -> dict:
    """Tables 1 and 2 (mean and interval over the seeds finished so far), the compared frames,
    the figures (first finished seed), paper.md and report.md."""
    from ..io.output import machine_info, write_atomic
    from .groups import merged, merged_figures, write_group
    from .job import current
    from .layout import compare_dir, job_dir
    info = json.loads((out / "eval.json").read_text()).get("machine") or machine_info()
    t1, t2, tshift = [], [], []
    recorded: dict[tuple, dict] = {}            # (scene, n*, method) -> paper.md's over_recorded quantities
    split: list[str] = []                       # the seeds whose runs were on more than one machine
    figs = out / "figures"
    figs.mkdir(exist_ok=True)
    fig_links = []
    missing = []
    old_refs, ppds, counted, clock = [], set(), [], None      # counted: every finished run in the tables
    codes, merged_in = set(), []
    for scene in cfg.scenes:
        for n in cfg.n_stars:
            tag = f"{scene}@{n}"
            s1: dict[str, dict[int, dict]] = {m: {} for m in cfg.methods}     # method -> seed -> row
            s2: dict[str, dict[int, dict]] = {m: {} for m in cfg.methods}
            shifts: dict[int, dict | None] = {}                                # seed -> shift check
            for seed in cfg.seeds_for(n):
                if not all(current(job_dir(out, scene, n, seed, m) / "result.json", m) for m in cfg.methods):
                    g = merged(out, scene, n, seed)
                    if g is None:
                        missing.append(f"{tag} seed {seed}")     # not finished yet (--report on a partial evaluation)
                        continue
                    # ---- a group merged from another evaluation (eval/groups.py): its rows as they are
                    runs = g.get("runs") or {}
                    kept = [r for m, r in runs.items() if m in cfg.methods]
                    apart = machines(kept) > 1
                    for m in cfg.methods:
                        s1[m][seed] = g["table1"][m]
                        s2[m][seed] = {**g["table2"][m], "speedup_wall": None} if apart else g["table2"][m]
                    if apart:
                        split.append(f"{tag} seed {seed}")
                    shifts[seed] = g.get("shift")
                    counted += kept
                    clock = clock or g.get("temporal")
                    if g.get("flip_ppd"):
                        ppds.add(round(g["flip_ppd"], 2))
                    codes.add(g.get("code") or "?")
                    merged_in.append(f"{tag} seed {seed}")
                    continue
                res = {m: json.loads((job_dir(out, scene, n, seed, m) / "result.json").read_text())
                       for m in cfg.methods}
                counted += res.values()
                clock = clock or res["hires"]["temporal"]
                # ---- Table 1: from the kept PNGs and the reference's masks (written beside them)
                qual = table1_quality(cfg, out, scene, n, seed, res)
                for m, r in res.items():
                    q = qual[m]
                    s1[m][seed] = {"scene": scene, "n_star": n, "method": m,
                                   **{k: q[k] for k in T1_METRICS if k != "ssim_cumul"},
                                   "ssim_cumul": r["quality"]["ssim_cumul"], "capped": q["capped"]}
                    ppds.add(round(q["flip_ppd"], 2))
                shifts[seed] = qual["hires"]["shift"]
                if qual["hires"]["salient_rank"] == "s":
                    old_refs.append(f"{tag} seed {seed}")
                # ---- Table 2
                rows = {m: perf_row(r) for m, r in res.items()}
                ref = rows["hires"]
                apart = machines(res.values()) > 1
                if apart:
                    split.append(f"{tag} seed {seed}")
                for m, row in rows.items():
                    row["speedup_wall"] = ref["ms_wall"] / row["ms_wall"] if m != "hires" and not apart else None
                    row["speedup_model"] = ref["ms_model"] / row["ms_model"] if m != "hires" else None
                    row["ke_ratio"] = energy_ratio(row, ref)
                    s2[m][seed] = {k: v for k, v in row.items() if not k.startswith("_")}
                # ---- compared frames, beside the tables
                cdir = compare_dir(out, scene, n, seed)
                cdir.mkdir(parents=True, exist_ok=True)
                shutil.copyfile(job_dir(out, scene, n, seed, "hires") / "reference.png", cdir / "reference.png")
                shutil.copyfile(job_dir(out, scene, n, seed, "hires") / "saliency.png", cdir / "reference-saliency.png")
                for m in res:
                    shutil.copyfile(job_dir(out, scene, n, seed, m) / "compare.png", cdir / f"{m}.png")
                if not any(t == tag for t, _ in fig_links):          # the figures: the first finished seed
                    fig_links.append((tag, _figures(cfg, out, scene, n, seed, res, rows, figs)))
                code = res["hires"].get("code") or info.get("git_commit")
                codes.add(code or "?")
                write_group(cfg, out, scene, n, seed, seed_rows(s1, seed), seed_rows(s2, seed),
                            {m: {"run_s": r.get("run_s"), "host": r.get("host"),
                                 "cpu": r.get("cpu") or _cpu_txt(job_dir(out, scene, n, seed, m)),
                                 **({"boot_id": r["boot_id"]} if r.get("boot_id") else {}),
                                 "code": r.get("code"), "compare_version": r.get("compare_version"),
                                 **({"paused_s": r["paused_s"]} if r.get("paused_s") else {}),
                                 **({"resumed_before_frames": r["resumed_before_frames"]}
                                    if r.get("resumed_before_frames") else {})}
                             for m, r in res.items()},
                            res["hires"]["temporal"], qual["hires"]["flip_ppd"], code, shift=shifts[seed])
            if not s1["hires"]:
                continue
            if not any(t == tag for t, _ in fig_links):
                came = merged_figures(out, tag)                      # no seed ran here: the merged figures
                if came:
                    fig_links.append((tag, came))
            t1.extend(over_seeds(s1[m], T1_METRICS) for m in cfg.methods)
            for m in cfg.methods:
                row = over_seeds(s2[m], T2_METRICS)
                for key in ("ke_ratio", "speedup_wall"):  # a seed made before the energy was recorded,
                    if row[key] is None:                  # or whose runs were on more than one machine
                        recorded.setdefault((scene, n, m), {}).update(over_recorded(s2[m], key))
                t2.append(row)
            tshift.extend(shift_rows(scene, n, shifts))
    if not t2:
        raise ConfigError(f"--out: no finished scene, n* and seed in {out} yet")
    ranked_by_s = f" (ranked by the clamped s for {', '.join(old_refs)}: reference made before F was kept)" if old_refs else ""
    machine = f"{info.get('cpu_model', '?')}, {info.get('cpu_count', '?')} CPUs, backend {cfg.arch}"
    seeds_text = _seeds_text(cfg, t1)
    ppd_text = ", ".join(f"{p:g}" for p in sorted(ppds))
    h1 = (f"Quality against HiRes (§5.2.1): {cfg.width}x{cfg.height} px, checkpoint frame {cfg.checkpoint_frame}, "
          f"compared {cfg.compare_after} frames later; PSNR fovea = {cfg.fovea_deg}° radius around the gaze, salient = "
          f"top quarter of the fluid pixels ranked by the HiRes saliency F (Eq. 1, before the clamp to s <= 1; "
          f"eval-masks.md){ranked_by_s}; FLIP: NVIDIA's FLIP (LDR) error map at {ppd_text} pixels per degree (the "
          f"camera's), mean over the same regions (eval-flip.md); SSIM-cumul over frames 1-{cfg.frames}. "
          f"{seeds_text} Machine: {machine}.")
    executed = f" Jobs run by: {executor}." if executor else ""
    on_hosts = machines_note(counted)
    run_s = sum(r.get("run_s") or 0.0 for r in counted)     # machine time of every finished run, whichever invocation ran it
    if split:
        on_hosts += (f" No wall-clock speed-up for {', '.join(split)}: its runs were on more than one machine "
                     "(another boot, or CPU; docs/decisions/eval-one-machine.md), so a cell over its seeds is "
                     "empty.")
    sd0, s1 = run_temporal({"temporal": clock}).noise_sd()
    noise = (f", times a seeded timing noise of log-sd {sd0:.4f} + {s1:.5f} per ms, common to the methods of a seed "
             f"(docs/decisions/temporal-clock-noise.md); μ = frames over their time" if sd0 or s1 else
             " (deterministic: no timing noise)")
    h2 = (f"Performance (§5.2.2) over {cfg.frames} frames (frame 1, JIT compilation, excluded), view "
          f"{cfg.width}x{cfg.height} px. Wall: median time "
          f"per frame measured on {machine} (fps δ and τ from every frame).{executed}{on_hosts} Model: the model "
          f"clock, {clock['clock_c0_ms']:.2f} ms + {clock['clock_c1_us']:.4f} us "
          f"per solved particle + {clock['clock_c2_us']:.4f} us per particle (docs/decisions/temporal-clock.md){noise}. "
          f"tau: Eq. 11 with a = {clock['ptpe_a']}, b = {clock['ptpe_b']} on the run's fps mean and std. {seeds_text}")
    p1 = write_table1(t1, out, h1)
    p2 = write_table2(t2, out, h2)
    from .paper import comparison_markdown
    t2_paper = [{**r, **recorded.get((r["scene"], r["n_star"], r["method"]), {})} for r in t2]
    paper_md = comparison_markdown(t1, t2_paper, resolution=f"{cfg.width}x{cfg.height}", shift=tshift)
    write_atomic(out / "paper.md", lambda tmp: Path(tmp).write_text(paper_md))
    lines = ["# vipfluid eval", "", f"Command: `{command}`" if command else "", "",
             f"Machine: {machine}; {ran} run(s) computed in this invocation"
             + (f", {wall_s:.0f} s wall" if wall_s is not None else "")
             + (f" ({executor})" if executor else "") + "."
             + f" The finished runs took {run_s:.0f} s ({run_s / 3600:.2f} h) in all (sum of their run_s).", "",
             "- [Table 1 (quality)](table1.md) ([csv](table1.csv), [json](table1.json))",
             "- [Table 2 (performance)](table2.md) ([csv](table2.csv), [json](table2.json))",
             "- [Against the paper](paper.md): each row beside the paper's, with the methods' ordering",
             "- Compared frames: `compare/SCENE@N/seedS/reference.png` and `METHOD.png` (recompute the metrics with any tool)",
             "- Configuration and machine: [eval.json](eval.json); each run's full configuration and per-frame "
             "statistics: `runs/SCENE@N/seedS/METHOD/result.json`", ""]
    if merged_in:
        lines += [f"**Merged:** {len(merged_in)} group(s) were run elsewhere and merged in (`--merge`; their "
                  f"rows as they were, no compared frames here): {', '.join(merged_in)}. Code versions of all "
                  f"groups: {', '.join(sorted(codes))}.", ""]
    if missing:
        lines += [f"**Partial evaluation:** not finished yet: {', '.join(missing)} (rerun the command to resume).", ""]
    lines.append(Path(p1["md"]).read_text())
    lines.append(Path(p2["md"]).read_text())
    for tag, paths in fig_links:
        lines += [f"## {tag}", ""] + [f"![{p.stem}](figures/{p.name})" for p in paths] + [""]
    report = "\n".join(lines)
    write_atomic(out / "report.md", lambda tmp: Path(tmp).write_text(report))
    return {"table1": t1, "table2": t2, "report": str(out / "report.md"), "missing": missing, "merged": merged_in}


def seed_rows(per_method: dict, seed: int) -> dict:
    """One seed's row of every method (a group file's table1 / table2)."""
    return {m: rows[seed] for m, rows in per_method.items() if seed in rows}


def _cpu_txt(d: Path) -> str | None:
    """The CPU model a session wrote beside a run made before result.json had one."""
    p = d / "cpu.txt"
    return p.read_text().split(";")[0].strip() or None if p.exists() else None
