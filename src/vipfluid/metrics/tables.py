"""Tables 1 and 2 of §5.2 as Markdown (laid out like the paper), CSV and JSON.

Rows are plain dicts, one per (scene, n*, method); every file is written atomically. With
several seeds each metric is the mean over the seeds, with its 95 % interval beside it (see
metrics/stats.py: Student t, k - 1 degrees of freedom; one seed: no interval).

Table 1 row (quality against the HiRes reference, §5.2.1)::

    {scene: str, n_star: int, method: str, n_seeds: int, seeds: list of int,
     psnr_fovea, psnr_salient, psnr_overall: float (dB),
     flip_fovea, flip_salient, flip_overall: float (mean FLIP error, 0 = identical),
     ssim_static, ssim_cumul: float,
     capped: set/list of the metric names whose value is (for some seed) a cap (PSNR of identical images)}

Table 2 row (performance, §5.2.2; each timing twice: measured wall clock and model clock)::

    {scene: str, n_star: int, method: str, n_seeds: int, seeds: list of int,
     particles_mean, particles_std: float (runtime particle count),
     ms_wall, ms_model: float (time per frame), fps_std_wall, fps_std_model: float (delta),
     tau_wall, tau_model: float (PTPE@4.0, Eq. 11), speedup_wall, speedup_model: float (vs HiRes),
     tau_neg_share: float (share of frames whose Eq. 11 τ, on the clock Alg. 3 ran on, was < 0),
     active_mean: float (mean share of the particles solved in a frame: < 1 only where Alg. 3 acted)}

and for every metric M above, ``M_ci_low`` and ``M_ci_high``: its interval (None with one seed).

Any value but scene, n_star and method may be missing or None (shown as "–"); unknown keys are
an error. Methods appear in the paper's column order LoRes, FovFluid, Ours, Ours-TSp, HiRes,
then any other method; scenes in the order SingleDam, JetImpact, Faucet, then any other.
"""
from __future__ import annotations

import csv
import io
import math
from pathlib import Path

from ..io.output import write_atomic, write_json_atomic

METHOD_ORDER = ("lores", "fovfluid", "vip", "vip-tsp", "hires")
DISPLAY_NAMES = {"lores": "LoRes", "fovfluid": "FovFluid", "vip": "Ours", "vip-tsp": "Ours-TSp", "hires": "HiRes"}
SCENE_ORDER = ("single-dam", "jet-impact", "faucet")
MISSING = "–"
CAP_MARK = "†"

KEYS = ("scene", "n_star", "method")
SEED_FIELDS = ("n_seeds", "seeds")
TABLE1_METRIC_FIELDS = ("psnr_fovea", "psnr_salient", "psnr_overall", "flip_fovea", "flip_salient", "flip_overall",
                        "ssim_static", "ssim_cumul")
TABLE2_METRIC_FIELDS = ("particles_mean", "particles_std", "ms_wall", "ms_model", "fps_std_wall", "fps_std_model",
                        "tau_wall", "tau_model", "speedup_wall", "speedup_model", "tau_neg_share", "active_mean", "ke_ratio")


def _with_ci(metrics) -> tuple[str, ...]:
    return tuple(x for f in metrics for x in (f, f"{f}_ci_low", f"{f}_ci_high"))


TABLE1_FIELDS = KEYS + SEED_FIELDS + _with_ci(TABLE1_METRIC_FIELDS) + ("capped",)
TABLE2_FIELDS = KEYS + SEED_FIELDS + _with_ci(TABLE2_METRIC_FIELDS)


def _num(fmt):
    return lambda r, k: MISSING if _missing(r.get(k)) else format(float(r[k]), fmt)


def _speedup(r, k):
    return MISSING if _missing(r.get(k)) else f"×{float(r[k]):.2f}"


def _count(r, _):
    return format_count(r.get("particles_mean"), r.get("particles_std"))


def _count_bound(v) -> str:
    v = float(v)
    return _trim(v / 1000) + "k" if abs(v) >= 1000 else f"{v:.0f}"


# (field, label, cell formatter, interval-bound formatter) per Markdown row, the paper's labels and arrows
TABLE1_METRICS = (("psnr_fovea", "PSNR@fov ↑", _num(".2f"), ".2f"), ("psnr_salient", "PSNR@salient ↑", _num(".2f"), ".2f"),
                  ("psnr_overall", "PSNR@overall ↑", _num(".2f"), ".2f"),
                  ("flip_fovea", "FLIP@fov ↓", _num(".4f"), ".4f"), ("flip_salient", "FLIP@salient ↓", _num(".4f"), ".4f"),
                  ("flip_overall", "FLIP@overall ↓", _num(".4f"), ".4f"),
                  ("ssim_static", "SSIM-static ↑", _num(".3f"), ".3f"), ("ssim_cumul", "SSIM-cumul ↑", _num(".3f"), ".3f"))
TABLE2_METRICS = (("particles_mean", "runtime num. ↓", _count, _count_bound),
                  ("ms_wall", "time (ms, wall) ↓", _num(".1f"), ".1f"), ("ms_model", "time (ms, model) ↓", _num(".1f"), ".1f"),
                  ("fps_std_wall", "fps stddev. δ (wall) ↓", _num(".1f"), ".1f"),
                  ("fps_std_model", "fps stddev. δ (model) ↓", _num(".1f"), ".1f"),
                  ("tau_wall", "PTPE@4.0 τ (wall) ↑", _num(".2f"), ".2f"),
                  ("tau_model", "PTPE@4.0 τ (model) ↑", _num(".2f"), ".2f"),
                  ("speedup_wall", "speed-up (wall) ↑", _speedup, ".2f"),
                  ("speedup_model", "speed-up (model) ↑", _speedup, ".2f"),
                  ("tau_neg_share", "frames with τ < 0 (Alg. 3's clock)", _num(".2f"), ".2f"),
                  ("active_mean", "solved share (Alg. 3)", _num(".3f"), ".3f"),
                  ("ke_ratio", "kinetic energy / HiRes's (last quarter of the frames)", _num(".2f"), ".2f"))
NO_CI = "n/a"


def _interval(r, field, bound, show_na: bool) -> str:
    """" [low, high]" of a cell, " [n/a]" for a one-seed value among several-seed ones, or ""."""
    lo, hi = r.get(f"{field}_ci_low"), r.get(f"{field}_ci_high")
    if not _missing(lo) and not _missing(hi):
        f = bound if callable(bound) else (lambda v: format(float(v), bound))
        return f" [{f(lo)}, {f(hi)}]"
    return f" [{NO_CI}]" if show_na else ""


def display_name(method: str) -> str:
    """The paper's name of a method id (vip -> Ours); unknown ids unchanged."""
    return DISPLAY_NAMES.get(method, method)


def scene_name(scene: str) -> str:
    """The paper's spelling of a scene id: single-dam -> SingleDam."""
    return "".join(p[:1].upper() + p[1:] for p in scene.replace("_", "-").split("-"))


def _missing(v) -> bool:
    if v is None or (isinstance(v, str) and not v):
        return True
    try:
        return math.isnan(float(v))
    except (TypeError, ValueError):
        return False


def _trim(x: float) -> str:
    return f"{x:.1f}".removesuffix(".0")


def _k(n) -> str:
    return _trim(n / 1000) + "k" if n >= 1000 else str(n)


def format_count(mean, std=None) -> str:
    """A runtime particle count as in Table 2: "53.2±18.1k"; "16k" when constant (std rounds to
    0); plain numbers below 1000 ("512±40"); "–" when missing."""
    if _missing(mean):
        return MISSING
    mean = float(mean)
    scale, unit, fmt = (1000.0, "k", ".1f") if mean >= 1000 else (1.0, "", ".0f")
    if _missing(std) or round(float(std) / scale, 1 if unit else 0) == 0:
        return (_trim(mean / scale) if unit else f"{mean:.0f}") + unit
    return f"{mean / scale:{fmt}}±{float(std) / scale:{fmt}}{unit}"


def _order(values, canonical):
    return [v for v in canonical if v in values] + [v for v in dict.fromkeys(values) if v not in canonical]


def _check(rows, fields) -> list[dict]:
    out, seen = [], set()
    for r in rows:
        r = dict(r)
        unknown = set(r) - set(fields)
        if unknown:
            raise ValueError(f"table row: unknown field(s) {sorted(unknown)}; expected {list(fields)}")
        if any(_missing(r.get(k)) for k in KEYS):
            raise ValueError(f"table row: scene, n_star and method are required, got {r}")
        key = (r["scene"], int(r["n_star"]), r["method"])
        if key in seen:
            raise ValueError(f"table row: duplicate (scene, n_star, method) {key}")
        seen.add(key)
        r["n_star"] = key[1]
        if "capped" in fields:
            r["capped"] = sorted(r.get("capped") or ())
        if r.get("seeds") is not None:
            r["seeds"] = [int(x) for x in r["seeds"]]
        out.append(r)
    scenes = _order([r["scene"] for r in out], SCENE_ORDER)
    methods = _order([r["method"] for r in out], METHOD_ORDER)
    return sorted(out, key=lambda r: (scenes.index(r["scene"]), r["n_star"], methods.index(r["method"])))


def _seeds_note(rows) -> str:
    ks = sorted({int(r["n_seeds"]) for r in rows if not _missing(r.get("n_seeds"))})
    if not ks:
        return ""
    text = f"{ks[0]}-{ks[-1]}" if len(ks) > 1 else str(ks[0])
    return f" ({text} seed{'s' if ks[-1] > 1 else ''})"


def _markdown(rows, metrics, title: str, header: str, notes: list[str]) -> str:
    methods = _order([r["method"] for r in rows] + list(METHOD_ORDER), METHOD_ORDER)
    index = {(r["scene"], r["n_star"], r["method"]): r for r in rows}
    lines, capped_seen, na_seen = [f"# {title}", "", header, ""], False, False
    for scene in dict.fromkeys(r["scene"] for r in rows):
        block = [r for r in rows if r["scene"] == scene]
        stars = sorted({r["n_star"] for r in block})
        cols = [(n, m) for n in stars for m in methods]
        many = len(stars) > 1
        # an interval is shown where there are several seeds; a one-seed value beside them says n/a
        show_na = any(not _missing(r.get("n_seeds")) and int(r["n_seeds"]) > 1 for r in block)
        heads = [display_name(m) + (f" @{_k(n)}" if many else "") for n, m in cols]
        lines += [f"## {scene_name(scene)}" + ("" if many else f", n* = {_k(stars[0])}") + _seeds_note(block), "",
                  "| method | " + " | ".join(heads) + " |", "|---|" + "---:|" * len(cols)]
        for field, label, cell, bound in metrics:
            cells = []
            for n, m in cols:
                r = index.get((scene, n, m), {})
                text = cell(r, field)
                if text != MISSING:
                    if field in r.get("capped", ()):
                        text, capped_seen = text + CAP_MARK, True
                    ci = _interval(r, field, bound, show_na)
                    na_seen |= ci == f" [{NO_CI}]"
                    text += ci
                cells.append(text)
            lines.append(f"| {label} | " + " | ".join(cells) + " |")
        lines.append("")
    foot = ([f"{CAP_MARK} capped: the image equals the HiRes reference (MSE 0) in at least one seed, so its PSNR "
             "is infinite; the cap enters the mean."] if capped_seen else []) \
        + ([f"[{NO_CI}]: one seed only, no interval."] if na_seen else []) + notes + [f"{MISSING} no value."]
    return "\n".join(lines) + "\n" + "\n\n".join(foot) + "\n"


def _json_value(v):
    if isinstance(v, (list, tuple, set)):
        return [_json_value(x) for x in v]
    if isinstance(v, str) or v is None:
        return v
    if isinstance(v, bool):
        return v
    if isinstance(v, int) or (hasattr(v, "dtype") and v.dtype.kind in "iu"):
        return int(v)
    v = float(v)
    return v if math.isfinite(v) else None


def _csv_value(v):
    if isinstance(v, list):
        return ";".join(str(x) for x in v)
    return "" if _missing(v) else _json_value(v)


def _write(rows, out_dir, name: str, fields, metrics, title: str, header: str, notes: list[str]) -> dict[str, Path]:
    rows = _check(rows, fields)
    out = Path(out_dir)
    paths = {ext: out / f"{name}.{ext}" for ext in ("md", "csv", "json")}
    text = _markdown(rows, metrics, title, header, notes)
    write_atomic(paths["md"], lambda tmp: Path(tmp).write_text(text, encoding="utf-8"))
    buf = io.StringIO()
    w = csv.DictWriter(buf, fieldnames=list(fields), lineterminator="\n")
    w.writeheader()
    w.writerows({k: _csv_value(r.get(k)) for k in fields} for r in rows)
    write_atomic(paths["csv"], lambda tmp: Path(tmp).write_text(buf.getvalue(), encoding="utf-8"))
    write_json_atomic(paths["json"], {"table": name, "title": title, "header": header, "fields": list(fields),
                                      "rows": [{k: _json_value(r.get(k)) for k in fields} for r in rows]})
    return paths


def write_table1(rows, out_dir, header: str) -> dict[str, Path]:
    """Table 1 (quality, §5.2.1): writes table1.md/.csv/.json under ``out_dir`` and returns their
    paths. ``header`` (e.g. the checkpoint frame, resolution and gaze) goes under the title.
    Markdown: one block per scene, rows = metrics, columns = methods (several n* side by side)."""
    return _write(rows, out_dir, "table1", TABLE1_FIELDS, TABLE1_METRICS,
                  "Table 1: Quality comparison (reference: HiRes)", header, [])


def write_table2(rows, out_dir, header: str) -> dict[str, Path]:
    """Table 2 (performance, §5.2.2): writes table2.md/.csv/.json under ``out_dir`` and returns
    their paths. ``header`` should name the machine and backend the timings come from. Markdown:
    one block per scene, columns = methods for each n* side by side as in the paper."""
    notes = ["wall: measured wall-clock time; model: the model clock. τ: Eq. 11 (PTPE@4.0) from the fps mean μ "
             "and standard deviation δ; speed-up: HiRes time per frame / the method's. Kinetic energy: the liquid's "
             "½ Σ m |v|² averaged over the last quarter of the frames, over HiRes's of the same seed (neither heated "
             "nor damped: 1; – where a run recorded none)."]
    return _write(rows, out_dir, "table2", TABLE2_FIELDS, TABLE2_METRICS,
                  "Table 2: Performance comparison", header, notes)
