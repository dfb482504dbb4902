"""The paper's Tables 1 and 2 as data, and a row-by-row comparison of an evaluation with them.

Values are copied from the paper (ViP-Fluid, "Visual Perception Driven Method for VR Fluid
Rendering", §5.2). The paper's Table 1 is at n* = 32k ("with a baseline particle count of
n* = 32k", §5.2.1); its Table 2 has n* = 16k and 32k. The
comparison is about *orderings*: absolute values cannot match (another renderer, resolution,
display and machine), but which method is better than which should. For every row it lists the
pairs of methods whose order differs from the paper's; a pair tied on one side is a tie, not a
disagreement.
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


def order_diff(ours: dict, paper: dict, tol: float = 1e-9) -> list[str]:
    """Pairs of methods (in METHODS order) that both tables rank, ranked the other way round here.
    ``ours``/``paper``: method -> value (None: no value). Relative differences below ``tol`` are
    ties and never count as a disagreement."""
    from ..metrics import display_name
    out = []
    ms = [m for m in METHODS if _num(ours.get(m)) is not None and _num(paper.get(m)) is not None]
    for i, a in enumerate(ms):
        for b in ms[i + 1:]:
            def sign(t):
                x, y = _num(t[a]), _num(t[b])
                if abs(x - y) <= tol * max(abs(x), abs(y), 1e-30):
                    return 0
                return 1 if x > y else -1
            s, p = sign(ours), sign(paper)
            if s and p and s != p:
                rel = ">" if s > 0 else "<"
                prel = ">" if p > 0 else "<"
                out.append(f"{display_name(a)} {rel} {display_name(b)} (paper {prel})")
    return out


def _fmt(v, key: str) -> str:
    v = _num(v)
    if v is None:
        return "–"
    if key.startswith("particles"):
        return f"{v / 1e3:.1f}k"
    if key.startswith("ssim"):
        return f"{v:.3f}"
    if key.startswith("speedup"):
        return f"×{v:.2f}"
    return f"{v:.2f}"


def _line(label: str, key: str, ours: dict, paper: dict, methods) -> str:
    diff = order_diff(ours, paper)
    verdict = "agrees" if not diff else "differs: " + "; ".join(diff)
    o = " / ".join(_fmt(ours.get(m), key) for m in methods)
    p = " / ".join(_fmt(paper.get(m), key) for m in methods)
    return f"| {label} | {o} | {p} | {verdict} |"


def comparison_markdown(t1: list[dict], t2: list[dict], resolution: str | None = None) -> str:
    """paper.md: each row of our Tables 1 and 2 beside the paper's, with the ordering verdict;
    ``resolution`` ('WxH') of our compared frames, stated under every table."""
    from ..metrics.tables import scene_name
    lines = ["# Against the paper's Tables 1 and 2", "",
             "Ours and the paper's values side by side, methods in the order LoRes / FovFluid / Ours / Ours-TSp "
             "(/ HiRes). *Ordering*: the pairs of methods ranked the other way round from the paper (a tie on "
             "either side is not counted). Absolute values are not expected to match (renderer, resolution, "
             f"display and machine differ). The paper's Table 1 is at n* = {TABLE1_N_STAR // 1000}k only; ours "
             "is compared with it whatever our n*. Generated by `vipfluid eval` (src/vipfluid/eval/paper.py).", ""]
    q_methods = METHODS[:4]
    res = f"; ours rendered at {resolution} px" if resolution else ""
    for (scene, n) in sorted({(r["scene"], r["n_star"]) for r in t1 + t2}, key=lambda k: (k[1], k[0])):
        lines += [f"## {scene_name(scene)}, n* = {n // 1000}k", ""]
        rows1 = {r["method"]: r for r in t1 if r["scene"] == scene and r["n_star"] == n}
        if rows1 and scene in TABLE1:
            lines += [f"Table 1 (paper: n* = {TABLE1_N_STAR // 1000}k){res}", "",
                      "| row | ours | paper | ordering |", "|---|---|---|---|"]
            for key, label in TABLE1_ROWS.items():
                ours = {m: r.get(key) for m, r in rows1.items() if m in q_methods}
                paper = dict(zip(q_methods, TABLE1[scene][key]))
                lines.append(_line(label, key, ours, paper, q_methods))
            lines.append("")
        rows2 = {r["method"]: r for r in t2 if r["scene"] == scene and r["n_star"] == n}
        if rows2 and (scene, n) in TABLE2:
            ref = TABLE2[(scene, n)]
            lines += [f"Table 2 (paper: n* = {n // 1000}k){res}", "",
                      "| row | ours | paper | ordering |", "|---|---|---|---|"]
            for key, (pkey, label) in TABLE2_ROWS.items():
                ours = {m: r.get(key) for m, r in rows2.items()}
                paper = dict(zip(METHODS, ref[pkey]))
                lines.append(_line(label, key, ours, paper, METHODS))
            lines.append("")
        elif rows2:
            lines += [f"(the paper's Table 2 has no n* = {n // 1000}k)", ""]
    return "\n".join(lines)
