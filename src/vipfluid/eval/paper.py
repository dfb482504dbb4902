"""The paper's Tables 1 and 2 as data, and a row-by-row comparison of an evaluation with them.

Values are copied from the paper (ViP-Fluid, "Visual Perception Driven Method for VR Fluid
Rendering", §5.2). The paper's Table 1 is at n* = 32k ("with a baseline particle count of
n* = 32k", §5.2.1); its Table 2 has n* = 16k and 32k. The
comparison is about *orderings*: absolute values cannot match (another renderer, resolution,
display and machine), but which method is better than which should. For every row it lists the
pairs of methods whose order differs from the paper's, counting a pair only when the intervals of
our mean over seeds do not overlap (a tie otherwise); a pair the paper ties is not counted.
"""
from __future__ import annotations

import math

METHODS = ("lores", "fovfluid", "vip", "vip-tsp", "hires")

# Table 1 (n* = 32k): LoRes, FovFluid, Ours, Ours-TSp against HiRes.
TABLE1_N_STAR = 32000
TABLE1 = {
    "single-dam": {"psnr_fovea": (27.91, 29.51, 29.88, 29.84), "psnr_salient": (28.07, 29.45, 30.16, 29.73),
                   "psnr_overall": (33.44, 33.47, 34.19, 34.11), "ssim_static": (0.72, 0.73, 0.76, 0.76),
                   "ssim_cumul": (0.62, 0.68, 0.71, 0.70)},
    "jet-impact": {"psnr_fovea": (29.28, 33.63, 33.04, 32.42), "psnr_salient": (30.46, 30.70, 31.19, 31.05),
                   "psnr_overall": (32.60, 32.93, 33.86, 33.49), "ssim_static": (0.66, 0.69, 0.78, 0.76),
                   "ssim_cumul": (0.29, 0.53, 0.57, 0.42)},
    "faucet": {"psnr_fovea": (31.89, 32.86, 32.90, 32.72), "psnr_salient": (29.19, 29.24, 29.37, 29.35),
               "psnr_overall": (34.03, 34.18, 34.36, 34.33), "ssim_static": (0.73, 0.74, 0.76, 0.75),
               "ssim_cumul": (0.34, 0.47, 0.54, 0.51)},
}

# Table 2: (scene, n*) -> row -> LoRes, FovFluid, Ours, Ours-TSp, HiRes (None: no value).
# particles_std is the ± of "runtime num."; speed-up is HiRes time / the method's.
TABLE2 = {
    ("single-dam", 16000): {"particles_mean": (16e3, 53.2e3, 72.6e3, 71.8e3, 128e3),
                            "particles_std": (0, 18.1e3, 27.7e3, 27.0e3, 0),
                            "ms": (18.1, 30.6, 31.2, 30.9, 36.6), "fps_std": (6.4, 11.2, 13.2, 11.0, 7.2),
                            "tau": (28.34, 3.05, 1.22, 2.86, -0.03), "speedup": (2.02, 1.20, 1.17, 1.18, None)},
    ("single-dam", 32000): {"particles_mean": (32e3, 80.6e3, 111.5e3, 109.8e3, 256e3),
                            "particles_std": (0, 42.6e3, 52.1e3, 48.6e3, 0),
                            "ms": (19.8, 31.3, 39.7, 33.4, 52.1), "fps_std": (7.9, 10.6, 14.1, 9.6, 4.5),
                            "tau": (22.77, 2.68, -6.21, 1.25, -6.72), "speedup": (2.63, 1.66, 1.31, 1.56, None)},
    ("jet-impact", 16000): {"particles_mean": (16e3, 51.2e3, 88.4e3, 84.8e3, 128e3),
                            "particles_std": (0, 18.8e3, 21.3e3, 18.1e3, 0),
                            "ms": (18.2, 25.8, 32.4, 31.2, 40.1), "fps_std": (7.6, 9.6, 8.8, 8.6, 6.3),
                            "tau": (27.38, 10.07, 2.63, 3.93, -1.92), "speedup": (2.20, 1.55, 1.24, 1.29, None)},
    ("jet-impact", 32000): {"particles_mean": (32e3, 93.5e3, 159.6e3, 153.0e3, 256e3),
                            "particles_std": (0, 31.0e3, 38.0e3, 31.1e3, 0),
                            "ms": (19.7, 33.6, 48.6, 44.7, 59.7), "fps_std": (8.6, 9.1, 7.3, 6.8, 4.8),
                            "tau": (22.64, 1.36, -6.83, -4.76, -9.32), "speedup": (3.03, 1.78, 1.23, 1.34, None)},
    ("faucet", 16000): {"particles_mean": (16e3, 24.8e3, 38.5e3, 36.5e3, 128e3),
                        "particles_std": (0, 5.4e3, 4.5e3, 4.6e3, 0),
                        "ms": (17.6, 20.3, 22.2, 20.5, 31.3), "fps_std": (5.7, 8.1, 9.2, 7.2, 10.4),
                        "tau": (30.28, 21.42, 16.58, 21.43, 2.79), "speedup": (1.78, 1.54, 1.41, 1.53, None)},
    ("faucet", 32000): {"particles_mean": (32e3, 44.7e3, 61.6e3, 62.0e3, 256e3),
                        "particles_std": (0, 10.3e3, 6.3e3, 5.9e3, 0),
                        "ms": (18.9, 20.8, 23.7, 22.7, 48.8), "fps_std": (9.3, 10.1, 11.9, 10.2, 5.8),
                        "tau": (24.39, 19.10, 12.15, 15.01, -6.10), "speedup": (2.58, 2.35, 2.06, 2.15, None)},
}

TABLE1_ROWS = {"psnr_fovea": "PSNR@fov", "psnr_salient": "PSNR@salient", "psnr_overall": "PSNR@overall",
               "ssim_static": "SSIM-static", "ssim_cumul": "SSIM-cumul"}
# our Table 2 field -> (the paper's row, its label)
TABLE2_ROWS = {"particles_mean": ("particles_mean", "runtime num."),
               "ms_wall": ("ms", "time (ms): ours wall"), "ms_model": ("ms", "time (ms): ours model clock"),
               "fps_std_wall": ("fps_std", "fps δ: ours wall"), "fps_std_model": ("fps_std", "fps δ: ours model clock"),
               "tau_wall": ("tau", "τ: ours wall"), "tau_model": ("tau", "τ: ours model clock"),
               "speedup_wall": ("speedup", "speed-up: ours wall"), "speedup_model": ("speedup", "speed-up: ours model clock")}


def _num(v) -> float | None:
    if v is None:
        return None
    v = float(v)
    return v if math.isfinite(v) else None


def _interval(v) -> tuple[float, float] | None:
    """(low, high) of a value: a (mean, low, high) triple with an interval, else the point value."""
    if isinstance(v, (tuple, list)):
        mean, lo, hi = (list(v) + [None, None])[:3]
        mean, lo, hi = _num(mean), _num(lo), _num(hi)
        if mean is None:
            return None
        return (lo, hi) if lo is not None and hi is not None else (mean, mean)
    x = _num(v)
    return None if x is None else (x, x)


def order_compare(ours: dict, paper: dict, tol: float = 1e-9) -> dict[str, list[str]]:
    """The pairs of methods (in METHODS order) that both tables have, sorted into ``agree``,
    ``differ`` and ``tie``. ``ours``: method -> value or (mean, ci_low, ci_high) (None: no
    value); ``paper``: method -> value. Ours ranks a pair only when the two intervals do not
    overlap (a value without an interval, one seed, is its own point; relative differences below
    ``tol`` overlap); otherwise the pair is a ``tie``. A pair the paper ties is not counted."""
    from ..metrics import display_name
    out = {"agree": [], "differ": [], "tie": []}
    ms = [m for m in METHODS if _interval(ours.get(m)) is not None and _num(paper.get(m)) is not None]
    for i, a in enumerate(ms):
        for b in ms[i + 1:]:
            (alo, ahi), (blo, bhi) = _interval(ours[a]), _interval(ours[b])
            eps = tol * max(abs(alo), abs(ahi), abs(blo), abs(bhi), 1e-30)
            s = 1 if alo > bhi + eps else -1 if ahi < blo - eps else 0
            x, y = _num(paper[a]), _num(paper[b])
            p = 0 if abs(x - y) <= tol * max(abs(x), abs(y), 1e-30) else (1 if x > y else -1)
            if not p:
                continue
            prel = ">" if p > 0 else "<"
            if not s:
                out["tie"].append(f"{display_name(a)} ~ {display_name(b)} (paper {prel})")
            elif s == p:
                out["agree"].append(f"{display_name(a)} {prel} {display_name(b)}")
            else:
                rel = ">" if s > 0 else "<"
                out["differ"].append(f"{display_name(a)} {rel} {display_name(b)} (paper {prel})")
    return out


def order_diff(ours: dict, paper: dict, tol: float = 1e-9) -> list[str]:
    """The pairs ranked the other way round from the paper (order_compare's ``differ``)."""
    return order_compare(ours, paper, tol)["differ"]


def verdict(c: dict[str, list[str]]) -> str:
    """A row's ordering verdict: "agrees", "differs: ...", with "tie: ..." for the pairs whose
    intervals overlap; "–" when there is no pair to compare."""
    parts = []
    if c["differ"]:
        parts.append("differs: " + "; ".join(c["differ"]))
    elif c["agree"]:
        parts.append("agrees")
    if c["tie"]:
        parts.append("tie: " + "; ".join(c["tie"]))
    return "; ".join(parts) if parts else "–"


def _groups(rows: list[dict]) -> list[tuple[str, int]]:
    """The (scene, n*) pairs of ``rows`` in paper.md's order: by n*, then the tables' scene order."""
    from ..metrics.tables import SCENE_ORDER
    rank = {s: i for i, s in enumerate(SCENE_ORDER)}
    return sorted({(r["scene"], r["n_star"]) for r in rows}, key=lambda k: (k[1], rank.get(k[0], len(rank)), k[0]))


def _nstar_head(first: str, n: int, cs: list[dict]) -> tuple[list[str], list[str]]:
    """The scenes of ``cs`` at n* ``n`` (in their order) and the head of its table: the n* heading
    and a column per scene after ``first``."""
    from ..metrics.tables import scene_name
    scenes = list(dict.fromkeys(c["scene"] for c in cs if c["n_star"] == n))
    return scenes, [f"### n* = {_nstar(n)}", "", f"| {first} | " + " | ".join(scene_name(s) for s in scenes) + " |",
                    "|---|" + "---|" * len(scenes)]


# What the method claims (issue 16): (metric, better method, worse method, higher is better).
CLAIMS_T1 = tuple((k, a, b, k != "flip_salient") for k in ("psnr_salient", "psnr_overall", "flip_salient")
                  for a, b in (("vip", "fovfluid"), ("fovfluid", "lores"))) + (("ssim_static", "vip", "fovfluid", True),)
CLAIMS_T2 = tuple((k, m) for m in ("vip-tsp", "vip") for k in ("speedup_wall", "speedup_model"))
CLAIM_LABELS = {"psnr_salient": "PSNR@salient", "psnr_overall": "PSNR@overall", "flip_salient": "FLIP@salient",
                "ssim_static": "SSIM-static", "speedup_wall": "speed-up, wall", "speedup_model": "speed-up, model clock"}


def pair_verdict(a, b, higher_better: bool = True, tol: float = 1e-9) -> str:
    """"holds" where ``a`` is better than ``b`` with the two intervals apart, "fails" where it is
    worse with them apart, "tie" where they overlap, "–" where one is missing; a value without an
    interval (one seed) is its own point. ``a``, ``b``: value or (mean, ci_low, ci_high)."""
    ia, ib = _interval(a), _interval(b)
    if ia is None or ib is None:
        return "–"
    (alo, ahi), (blo, bhi) = ia, ib
    if not higher_better:
        (alo, ahi), (blo, bhi) = (-ahi, -alo), (-bhi, -blo)
    eps = tol * max(abs(alo), abs(ahi), abs(blo), abs(bhi), 1e-30)
    return "holds" if alo > bhi + eps else "fails" if ahi < blo - eps else "tie"


def claims(t1: list[dict], t2: list[dict]) -> list[dict]:
    """Each of the method's claims checked on every (scene, n*): Table 1's orderings (Ours >=
    FovFluid >= LoRes in PSNR@salient, PSNR@overall and FLIP@salient, lower FLIP being better;
    Ours >= FovFluid in SSIM-static) and Table 2's speed-ups (Ours-TSp and Ours faster than
    HiRes, speed-up > 1, on both clocks), each "holds", "fails" or "tie" (pair_verdict); plus,
    per (scene, n*), how often Ours-TSp's τ was < 0 and its solved share."""
    out = []
    for (scene, n) in _groups(t1 + t2):
        r1 = {r["method"]: r for r in t1 if r["scene"] == scene and r["n_star"] == n}
        r2 = {r["method"]: r for r in t2 if r["scene"] == scene and r["n_star"] == n}
        for key, a, b, up in CLAIMS_T1:
            if a in r1 and b in r1:
                out.append({"scene": scene, "n_star": n, "table": 1, "metric": key, "a": a, "b": b,
                            "a_value": _triple(r1[a], key), "b_value": _triple(r1[b], key),
                            "verdict": pair_verdict(_triple(r1[a], key), _triple(r1[b], key), up)})
        for key, m in CLAIMS_T2:
            if m in r2:
                a, seeds = _triple(r2[m], key), None
                if _num(a[0]) is None and _num(r2[m].get(f"{key}_recorded")) is not None:
                    # some seeds' runs were on more than one machine (report.machines): the others
                    a, seeds = _triple(r2[m], f"{key}_recorded"), r2[m].get(f"{key}_recorded_seeds")
                out.append({"scene": scene, "n_star": n, "table": 2, "metric": key, "a": m, "b": "hires",
                            "a_value": a, "b_value": 1.0, "verdict": pair_verdict(a, 1.0),
                            **({"seeds": seeds} if seeds else {})})
        if "vip-tsp" in r2:
            t = r2["vip-tsp"]
            out.append({"scene": scene, "n_star": n, "table": 2, "metric": "tsp", "a": "vip-tsp", "b": "vip",
                        "a_value": _triple(t, "tau_neg_share"), "b_value": _triple(t, "active_mean"),
                        "verdict": _tsp_verdict(_num(t.get("tau_neg_share")), _num(t.get("active_mean")))})
    return out


def _tsp_verdict(neg: float | None, active: float | None) -> str:
    """Whether Ours-TSp differs from Ours (Alg. 3 acted: some particles not solved), and whether
    that agrees with τ: Alg. 3 acts exactly where τ < 0."""
    if active is None:
        return "–"
    if active < 1 - 1e-12:
        return "differs from Ours"
    return "same as Ours: τ never < 0" if not neg else "same as Ours although τ < 0 (Alg. 3 did not act)"


def claims_markdown(t1: list[dict], t2: list[dict]) -> list[str]:
    """The "claims" section of paper.md: one table per n*, a claim a row, a scene a column."""
    from ..metrics import display_name
    cs = claims(t1, t2)
    if not cs:
        return []
    lines = ["## The method's claims", "",
             "Each claim on each scene: *holds* where the better method's interval lies wholly on the better "
             "side of the other's, *fails* where it lies wholly on the worse side, *tie* where they overlap "
             "(one seed: the single values, no interval). Table 2: a speed-up's interval against 1. Last row: "
             "the share of Ours-TSp's frames whose τ (Eq. 11, on the clock Alg. 3 ran on) was < 0, and its mean "
             "share of solved particles (1: Alg. 3 never acted, so Ours-TSp is Ours).", ""]
    for n in sorted({c["n_star"] for c in cs}):
        scenes, head = _nstar_head("claim", n, cs)
        lines += head
        rows = {}
        for c in cs:
            if c["n_star"] != n:
                continue
            if c["metric"] == "tsp":
                label = "Ours-TSp: frames with τ < 0; solved share"
                cell = f"{_ours(c['a_value'], 'tau')} ; {_ours(c['b_value'], 'share')} ({c['verdict']})"
            elif c["table"] == 1:
                rel = "≤" if c["metric"] == "flip_salient" else "≥"
                label = f"{CLAIM_LABELS[c['metric']]}: {display_name(c['a'])} {rel} {display_name(c['b'])}"
                cell = f"{c['verdict']} ({_ours(c['a_value'], c['metric'])} vs {_ours(c['b_value'], c['metric'])})"
            else:
                label = f"{CLAIM_LABELS[c['metric']]}: {display_name(c['a'])} faster than HiRes"
                cell = f"{c['verdict']} ({_ours(c['a_value'], 'speedup')}"
                if c.get("seeds"):
                    cell += f"; seed(s) {', '.join(map(str, c['seeds']))}, the others' runs were on more than one machine"
                cell += ")"
                if c["verdict"] == "–" and c["metric"] == "speedup_wall":
                    cell = "– (no seed's runs were on one machine)"
            rows.setdefault(label, {})[c["scene"]] = cell
        for label, cells in rows.items():
            lines.append(f"| {label} | " + " | ".join(cells.get(s, "–") for s in scenes) + " |")
        k = _count(cs, n)
        none = sum(c["verdict"] == "–" for c in cs if c["n_star"] == n and c["metric"] != "tsp")
        lines += ["", f"At n* = {_nstar(n)}: {k['holds']} claims hold, {k['fails']} fail, {k['tie']} tie"
                  + (f"; {none} without a value (–), not counted." if none else "."), ""]
    counts = _count(cs)
    lines += [f"Over all scenes and n*: {counts['holds']} claims hold, {counts['fails']} fail, {counts['tie']} tie.", ""]
    return lines


# The rerun's own criteria beyond the paper's claims (issue 35, items 1-3): (key, label).
FURTHER = (("fovea", "Ours's PSNR@fovea within FovFluid's interval or above"),
           ("ssim_cumul", "SSIM-cumul: Ours ≥ FovFluid"),
           ("particles", "particles: Ours ≥ FovFluid"),
           ("ke", "kinetic energy, frames 151-200: Ours 0.8-1.1x HiRes's"),
           ("tsp_model", "where τ < 0 for Ours (model clock): Ours-TSp faster than Ours"))
KE_BAND = (0.8, 1.1)


def further_checks(t1: list[dict], t2: list[dict]) -> list[dict]:
    """The rerun's criteria beyond the claims, on every (scene, n*): Ours's PSNR@fovea at least the
    low end of FovFluid's interval (one seed: FovFluid's value); Ours >= FovFluid in SSIM-cumul
    and in mean particle count (pair_verdict: a tie where the intervals overlap); Ours's kinetic
    energy over frames 151-200 / HiRes's inside KE_BAND (its interval wholly inside: holds, wholly
    outside: fails, else tie); and, only where Ours's τ on the model clock was < 0 in some frame,
    Ours-TSp's model-clock speed-up above Ours's. A check with a value missing is "–"."""
    out = []
    for (scene, n) in _groups(t1 + t2):
        r1 = {r["method"]: r for r in t1 if r["scene"] == scene and r["n_star"] == n}
        r2 = {r["method"]: r for r in t2 if r["scene"] == scene and r["n_star"] == n}

        def add(key, a, b, v, scene=scene, n=n):
            out.append({"scene": scene, "n_star": n, "metric": key, "a_value": a, "b_value": b, "verdict": v})

        if "vip" in r1 and "fovfluid" in r1:
            a, b = _triple(r1["vip"], "psnr_fovea"), _triple(r1["fovfluid"], "psnr_fovea")
            ib = _interval(b)
            add("fovea", a, b, "–" if _num(a[0]) is None or ib is None else
                "holds" if _num(a[0]) >= ib[0] - 1e-9 * abs(ib[0]) else "fails")
            a, b = _triple(r1["vip"], "ssim_cumul"), _triple(r1["fovfluid"], "ssim_cumul")
            add("ssim_cumul", a, b, pair_verdict(a, b))
        if "vip" in r2 and "fovfluid" in r2:
            a, b = _triple(r2["vip"], "particles_mean"), _triple(r2["fovfluid"], "particles_mean")
            add("particles", a, b, pair_verdict(a, b))
        if "vip" in r2:
            key = "ke_ratio" if _num(r2["vip"].get("ke_ratio")) is not None else "ke_ratio_recorded"
            a, iv = _triple(r2["vip"], key), _interval(_triple(r2["vip"], key))
            if key == "ke_ratio_recorded" and iv is not None:     # over the seeds that recorded it
                a = (*a, r2["vip"].get("ke_ratio_recorded_seeds"))
            lo, hi = KE_BAND
            add("ke", a, KE_BAND, "–" if iv is None else "holds" if lo <= iv[0] and iv[1] <= hi else
                "fails" if iv[1] < lo or iv[0] > hi else "tie")
        if "vip" in r2 and "vip-tsp" in r2:
            neg = _num(r2["vip"].get("tau_neg_share"))
            a, b = _triple(r2["vip-tsp"], "speedup_model"), _triple(r2["vip"], "speedup_model")
            add("tsp_model", a, b, "–" if neg is None else "n/a (τ ≥ 0)" if neg <= 0 else pair_verdict(a, b))
    return out


def further_markdown(t1: list[dict], t2: list[dict]) -> list[str]:
    """paper.md's section of further checks (further_checks): a table per n*, a check a row."""
    cs = further_checks(t1, t2)
    if not cs:
        return []
    # SSIM-cumul to 4 decimals (as FLIP): one seed's verdict can rest on the fourth
    fmt = {"fovea": "psnr_fovea", "ssim_cumul": "flip", "particles": "particles", "ke": "ke", "tsp_model": "speedup"}
    lines = ["## Further checks", "",
             "The rerun's criteria beyond the paper's claims: Ours's foveal PSNR at least the low end of "
             "FovFluid's interval (the paper: \"analogous to FovFluid, our method parallels HiRes in foveal "
             "detail\"), Ours ≥ FovFluid in SSIM-cumul and in particle count (a tie where the intervals overlap), "
             f"Ours's kinetic energy over frames 151-200 within {KE_BAND[0]}-{KE_BAND[1]}x HiRes's, and Ours-TSp "
             "faster than Ours on the model clock where Ours's τ there was < 0 (n/a elsewhere). Counted apart "
             "from the claims.", ""]
    for n in sorted({c["n_star"] for c in cs}):
        scenes, head = _nstar_head("check", n, cs)
        lines += head
        for key, label in FURTHER:
            cells = {}
            for c in cs:
                if c["n_star"] == n and c["metric"] == key:
                    if c["verdict"] == "–":
                        cells[c["scene"]] = "–"
                        continue
                    if key == "ke":
                        vs = _ours(c["a_value"][:3], "ke")
                        if len(c["a_value"]) > 3:
                            vs += f"; seed(s) {', '.join(map(str, c['a_value'][3]))}, the others did not record it"
                    else:
                        vs = f"{_ours(c['a_value'], fmt[key])} vs {_ours(c['b_value'], fmt[key])}"
                    cells[c["scene"]] = f"{c['verdict']} ({vs})"
            if cells:
                lines.append(f"| {label} | " + " | ".join(cells.get(s, "–") for s in scenes) + " |")
        k = {v: sum(c["verdict"] == v for c in cs if c["n_star"] == n) for v in VERDICTS}
        lines += ["", f"At n* = {_nstar(n)}: {k['holds']} checks hold, {k['fails']} fail, {k['tie']} tie.", ""]
    return lines


# The orderings held against the shift check (docs/decisions/eval-shift-floor.md): Table 1's claims
# and the fovea, (metric, a, b).
FINE_PAIRS = tuple((k, a, b) for k, a, b, _ in CLAIMS_T1) + (("psnr_fovea", "vip", "fovfluid"),)
SHIFT_LABELS = {"psnr_fovea": "PSNR@fov", "psnr_salient": "PSNR@salient", "psnr_overall": "PSNR@overall",
                "flip_salient": "FLIP@salient", "ssim_static": "SSIM-static"}


def shift_spread(shift: list[dict], scene: str, n: int, metric: str) -> float | None:
    """The shift check's spread in ``metric`` at (scene, n*): the largest minus the smallest of
    HiRes's scores k frames after its reference (k = 2, 5, 10) in each seed, the mean over the seeds
    (the ``k`` = "spread" row of report.shift_rows); None without one."""
    for r in shift:
        if r["scene"] == scene and r["n_star"] == n and r["k"] == "spread":
            return _num(r.get(metric))
    return None


def fineness(t1: list[dict], shift: list[dict]) -> list[dict]:
    """Each ordering of FINE_PAIRS on every (scene, n*): the gap between the two means against the
    shift check's spread in that metric; "finer" where the gap is below it (the two differ by less
    than a few frames of the reference's own motion change its score), "coarser" otherwise, "–"
    without a shift check."""
    out = []
    for (scene, n) in _groups(t1):
        r1 = {r["method"]: r for r in t1 if r["scene"] == scene and r["n_star"] == n}
        for key, a, b in FINE_PAIRS:
            if a not in r1 or b not in r1:
                continue
            x, y = _num(r1[a].get(key)), _num(r1[b].get(key))
            spread = shift_spread(shift, scene, n, key)
            if x is None or y is None:
                continue
            gap = abs(x - y)
            v = "–" if spread is None else "finer" if gap < spread else "coarser"
            out.append({"scene": scene, "n_star": n, "metric": key, "a": a, "b": b, "gap": gap, "spread": spread,
                        "verdict": v})
    return out


def shift_markdown(t1: list[dict], shift: list[dict]) -> list[str]:
    """paper.md's section on how fine Table 1's orderings are against the shift check."""
    from ..metrics import display_name
    fs = fineness(t1, shift)
    if not fs:
        return []
    lines = ["## How fine the orderings are: the shift check", "",
             "HiRes's own frames 2, 5 and 10 after its reference, scored against it in the same regions (each "
             "scene's section below): what the flow's own motion costs a perfect simulation. An ordering is "
             "*finer* than the shift check where the gap between the two methods' means is below the spread of "
             "those three scores (a seed's largest minus its smallest, the mean over the seeds with one), so a few frames of phase explain it as well as "
             "detail does; *coarser* otherwise; – where the group has no shift check (made before it, HiRes's "
             "frames gone). docs/decisions/eval-shift-floor.md.", ""]
    for n in sorted({f["n_star"] for f in fs}):
        scenes, head = _nstar_head("ordering", n, fs)
        lines += head
        rows = {}
        for f in fs:
            if f["n_star"] != n:
                continue
            rel = "≤" if f["metric"].startswith("flip") else "≥"
            label = f"{display_name(f['a'])} {rel} {display_name(f['b'])}, {SHIFT_LABELS[f['metric']]}"
            dig = 4 if f["metric"].startswith(("flip", "ssim")) else 2
            cell = "–" if f["verdict"] == "–" else f"{f['verdict']} (gap {f['gap']:.{dig}f}, spread {f['spread']:.{dig}f})"
            rows.setdefault(label, {})[f["scene"]] = cell
        for label, cells in rows.items():
            lines.append(f"| {label} | " + " | ".join(cells.get(s, "–") for s in scenes) + " |")
        here = [f for f in fs if f["n_star"] == n and f["verdict"] != "–"]
        finer = sum(f["verdict"] == "finer" for f in here)
        without = sum(f["verdict"] == "–" for f in fs if f["n_star"] == n)
        if not here:
            lines += ["", f"At n* = {_nstar(n)} no group has a shift check yet ({without} orderings).", ""]
            continue
        lines += ["", f"At n* = {_nstar(n)}, finer than the shift check: {finer} of the {len(here)} orderings with one"
                  + (f"; {without} without one." if without else "."), ""]
    return lines


def _shift_table(shift: list[dict], scene: str, n: int) -> list[str]:
    """A scene's shift-check table: one row per k, Table 1's metrics, and their spread."""
    rows = sorted((r for r in shift if r["scene"] == scene and r["n_star"] == n and r["k"] != "spread"),
                  key=lambda r: r["k"])
    if not rows:
        return []
    keys = list(SHIFT_LABELS)
    seeds = rows[0].get("seeds") or []
    lines = [f"Shift check: HiRes k frames after its reference, against it (seeds {', '.join(map(str, seeds))})", "",
             "| k | " + " | ".join(SHIFT_LABELS[k] for k in keys) + " |", "|---|" + "---|" * len(keys)]
    for r in rows:
        lines.append(f"| {r['k']} | " + " | ".join(_ours(_triple(r, k), k) for k in keys) + " |")
    sp = [shift_spread(shift, scene, n, k) for k in keys]
    lines.append("| spread (a seed's largest - smallest, mean over seeds) | " + " | ".join(
        "–" if v is None else f"{v:.4f}" if k.startswith(("flip", "ssim")) else f"{v:.2f}"
        for k, v in zip(keys, sp, strict=True)) + " |")
    return lines + [""]


VERDICTS = ("holds", "fails", "tie")


def _count(cs: list[dict], n_star: int | None = None, scenes=None) -> dict[str, int]:
    """How many of the claims ``cs`` (Ours-TSp's τ row aside), at ``n_star`` and on ``scenes`` where
    given, hold, fail and tie."""
    keep = [c for c in cs if c["metric"] != "tsp" and (n_star is None or c["n_star"] == n_star)
            and (scenes is None or c["scene"] in scenes)]
    return {v: sum(c["verdict"] == v for c in keep) for v in VERDICTS}


def previous_markdown(t1: list[dict], t2: list[dict], p1: list[dict], p2: list[dict], label: str) -> list[str]:
    """paper.md's counts beside an earlier evaluation's (its Table 1 and 2 rows ``p1``, ``p2``): per
    n*, the claims that hold / fail / tie here, there on the same scenes, and there on all its scenes."""
    from ..metrics.tables import scene_name
    now, before = claims(t1, t2), claims(p1, p2)
    if not now:
        return []

    def cell(k: dict) -> str:
        return f"{k['holds']} / {k['fails']} / {k['tie']}"
    lines = [f"## Beside the previous rerun ({label})", "",
             "Claims that hold / fail / tie at each n* (the table above), here and in the previous rerun: on the "
             "scenes run here, and on every scene it ran.", "",
             "| n* | scenes here | here | previous, same scenes | previous, all its scenes |", "|---|---|---|---|---|"]
    for n in sorted({c["n_star"] for c in now} | {c["n_star"] for c in before}):
        here = list(dict.fromkeys(c["scene"] for c in now if c["n_star"] == n))
        names = ", ".join(scene_name(s) for s in here) or "none yet"
        here_cell, same_cell = (cell(_count(now, n)), cell(_count(before, n, here))) if here else ("–", "–")
        lines.append(f"| {_nstar(n)} | {names} | {here_cell} | {same_cell} | {cell(_count(before, n))} |")
    return lines + [""]


def _fmt(v, key: str) -> str:
    v = _num(v)
    if v is None:
        return "–"
    if key.startswith("particles"):
        return f"{v / 1e3:.1f}k"
    if key.startswith("ssim"):
        return f"{v:.3f}"
    if key.startswith("flip"):
        return f"{v:.4f}"
    if key.startswith("speedup"):
        return f"×{v:.2f}"
    return f"{v:.2f}"


def _ours(v, key: str) -> str:
    if isinstance(v, (tuple, list)):
        mean, lo, hi = v
        text = _fmt(mean, key)
        if _num(mean) is not None and _num(lo) is not None and _num(hi) is not None:
            half = (_num(hi) - _num(lo)) / 2
            text += "±" + (f"{half / 1e3:.1f}k" if key.startswith("particles") else
                           f"{half:.3f}" if key.startswith("ssim") else
                           f"{half:.4f}" if key.startswith("flip") else f"{half:.2f}")
        return text
    return _fmt(v, key)


def _line(label: str, key: str, ours: dict, paper: dict, methods) -> str:
    o = " / ".join(_ours(ours.get(m), key) for m in methods)
    p = " / ".join(_fmt(paper.get(m), key) for m in methods)
    return f"| {label} | {o} | {p} | {verdict(order_compare(ours, paper))} |"


def _triple(r: dict, key: str):
    return (r.get(key), r.get(f"{key}_ci_low"), r.get(f"{key}_ci_high"))


def comparison_markdown(t1: list[dict], t2: list[dict], resolution: str | None = None,
                        shift: list[dict] | None = None) -> str:
    """paper.md: each row of our Tables 1 and 2 beside the paper's, with the ordering verdict;
    ``resolution`` ('WxH') of our compared frames, stated under every table; ``shift``: the shift
    check's rows (report.shift_rows), with how fine each ordering is against it."""
    shift = shift or []
    from ..metrics.tables import scene_name
    lines = ["# Against the paper's Tables 1 and 2", "",
             "Ours and the paper's values side by side, methods in the order LoRes / FovFluid / Ours / Ours-TSp "
             "(/ HiRes); ours is the mean over the seeds ± the half-width of its 95 % interval (Student t; no ± with "
             "one seed). *Ordering*: for each pair of methods the paper ranks, ours agrees or differs only where "
             "the two intervals do not overlap, and is a *tie* otherwise (with one seed there is no interval: the "
             "single values are compared); pairs the paper ties are not counted. \"differs\" lists the pairs ranked "
             "the other way round. Absolute values are not expected to match (renderer, resolution, "
             f"display and machine differ). The paper's Table 1 is at n* = {TABLE1_N_STAR // 1000}k only; ours "
             "is compared with it whatever our n*. Generated by `vipfluid eval` (src/vipfluid/eval/paper.py).", ""]
    lines += summary_markdown(t1, t2)
    lines += claims_markdown(t1, t2)
    lines += further_markdown(t1, t2)
    lines += shift_markdown(t1, shift)
    q_methods = METHODS[:4]
    res = f"; ours rendered at {resolution} px" if resolution else ""
    for (scene, n) in sorted({(r["scene"], r["n_star"]) for r in t1 + t2}, key=lambda k: (k[1], k[0])):
        lines += [f"## {scene_name(scene)}, n* = {_nstar(n)}", ""]
        rows1 = {r["method"]: r for r in t1 if r["scene"] == scene and r["n_star"] == n}
        if rows1 and scene in TABLE1:
            lines += [f"Table 1 (paper: n* = {TABLE1_N_STAR // 1000}k){res}", "",
                      "| row | ours | paper | ordering |", "|---|---|---|---|"]
            for key, label in TABLE1_ROWS.items():
                ours = {m: _triple(r, key) for m, r in rows1.items() if m in q_methods}
                paper = dict(zip(q_methods, TABLE1[scene][key], strict=True))
                lines.append(_line(label, key, ours, paper, q_methods))
            lines.append("")
            lines += _shift_table(shift, scene, n)
        rows2 = {r["method"]: r for r in t2 if r["scene"] == scene and r["n_star"] == n}
        if rows2 and (scene, n) in TABLE2:
            ref = TABLE2[(scene, n)]
            lines += [f"Table 2 (paper: n* = {_nstar(n)}){res}", "",
                      "| row | ours | paper | ordering |", "|---|---|---|---|"]
            for key, (pkey, label) in TABLE2_ROWS.items():
                ours = {m: _triple(r, key) for m, r in rows2.items()}
                paper = dict(zip(METHODS, ref[pkey], strict=True))
                lines.append(_line(label, key, ours, paper, METHODS))
            lines.append("")
        elif rows2:
            lines += [f"(the paper's Table 2 has no n* = {_nstar(n)})", ""]
    return "\n".join(lines)


def summary_markdown(t1: list[dict], t2: list[dict]) -> list[str]:
    """paper.md's "In short" table (the README's results table): for each scene and n*, Table 1's
    PSNR@salient of LoRes / FovFluid / Ours, Ours's speed-up over HiRes on both clocks and the
    particle counts of FovFluid / Ours, each the mean over the seeds, the paper's in brackets."""
    from ..metrics.tables import scene_name
    order = list(TABLE1)                        # the paper's: SingleDam, JetImpact, Faucet
    keys = sorted({(r["scene"], r["n_star"]) for r in t1 + t2},
                  key=lambda k: (k[1], order.index(k[0]) if k[0] in order else len(order), k[0]))
    if not keys:
        return []
    lines = ["## In short", "",
             "Means over the seeds; the paper's values in brackets (its Table 1 is at "
             f"n* = {TABLE1_N_STAR // 1000}k only). The tables below give the intervals.", "",
             f"| scene, n* | seeds | Table 1: PSNR@salient (dB), LoRes / FovFluid / Ours (paper, "
             f"{TABLE1_N_STAR // 1000}k) | Table 2: Ours's speed-up over HiRes, wall / model clock (paper) "
             "| particles, FovFluid / Ours (paper) |", "|---|---:|---|---|---|"]
    for scene, n in keys:
        r1 = {r["method"]: r for r in t1 if r["scene"] == scene and r["n_star"] == n}
        r2 = {r["method"]: r for r in t2 if r["scene"] == scene and r["n_star"] == n}
        seeds = max((r.get("n_seeds") or 0 for r in (*r1.values(), *r2.values())), default=0)
        psnr = " / ".join(_fmt((r1.get(m) or {}).get("psnr_salient"), "psnr") for m in ("lores", "fovfluid", "vip"))
        if scene in TABLE1:
            psnr += " (" + " / ".join(_fmt(v, "psnr") for v in TABLE1[scene]["psnr_salient"][:3]) + ")"
        vip = r2.get("vip") or {}
        ref = TABLE2.get((scene, n))
        speed = f"{_fmt(vip.get('speedup_wall'), 'speedup')} / {_fmt(vip.get('speedup_model'), 'speedup')}"
        parts = " / ".join(_fmt((r2.get(m) or {}).get("particles_mean"), "particles") for m in ("fovfluid", "vip"))
        if ref:
            speed += f" ({_fmt(ref['speedup'][2], 'speedup')})"
            parts += " (" + " / ".join(_fmt(v, "particles") for v in ref["particles_mean"][1:3]) + ")"
        lines.append(f"| {scene_name(scene)} {_nstar(n)} | {seeds or '–'} | {psnr} | {speed} | {parts} |")
    return lines + [""]


def _nstar(n: int) -> str:
    """n* as the paper writes it (16k), exact below a thousand or off the thousands (500, 2500)."""
    return f"{n // 1000}k" if n >= 1000 and n % 1000 == 0 else f"{n:,}"
