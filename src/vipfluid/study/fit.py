"""Calibrating Eq. 11 from the pilot study's ratings (§4.2, Figure 6).

1. the mean rating of every (mu, delta) cell of the condition grid;
2. the bilinear interpolant of those means; along each delta (sampled finely) the PTPE@L contour
   is the lowest mu at which it rises through the level L (4.0: neutral, the paper's choice; 5.0 is
   drawn as well);
3. ``mu_c(delta) = a exp(b delta)`` fitted to the contour by nonlinear least squares
   (scipy.optimize.least_squares, started from the log-linear fit), which is Eq. 11 with tau = 0 on it.

:func:`synthetic_rows` makes responses of simulated participants whose mean rating is
``4 + slope * tau(mu, delta; a, b)``, so a fit of them should give back a and b (tests, docs).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..config import ConfigError
from ..temporal.ptpe import PAPER_A, PAPER_B, tau
from .present import parse_float, parse_int, parse_text, read_csv, save_figure, stable_seed
from .ptpe_study import LIKERT_POINTS, grid

FIT_COLUMNS = ["participant", "mu", "delta", "rating"]


@dataclass
class CellMeans:
    """Mean rating per grid cell: ``mean[i, j]`` for ``deltas[i]``, ``mus[j]`` (NaN: no ratings)."""
    mus: np.ndarray
    deltas: np.ndarray
    mean: np.ndarray
    count: np.ndarray
    participants: int

    def at(self, mu, delta):
        """The bilinear interpolant of the cell means (NaN next to an empty cell or off the grid)."""
        from scipy.interpolate import RegularGridInterpolator
        f = RegularGridInterpolator((self.deltas, self.mus), self.mean, bounds_error=False, fill_value=np.nan)
        mu, delta = np.broadcast_arrays(np.asarray(mu, float), np.asarray(delta, float))
        return f(np.stack([delta.ravel(), mu.ravel()], -1)).reshape(mu.shape)


def read_responses(path) -> list[tuple[str, float, float, int]]:
    """(participant, mu, delta, rating) of every row, each checked (errors name line and field)."""
    out = []
    for line, row in read_csv(path, FIT_COLUMNS):
        out.append((parse_text(row, "participant", path, line), parse_float(row, "mu", path, line, lo=0, lo_open=True),
                    parse_float(row, "delta", path, line, lo=0), parse_int(row, "rating", path, line, 1, LIKERT_POINTS)))
    if not out:
        raise ConfigError(f"{path}: no responses (only a header)")
    return out


def cell_means(responses) -> CellMeans:
    mus = np.unique([r[1] for r in responses])
    deltas = np.unique([r[2] for r in responses])
    if len(mus) < 2 or len(deltas) < 2:
        raise ConfigError(f"responses: the fit needs at least 2 distinct mu and 2 distinct delta values, "
                          f"got mu {mus.tolist()} and delta {deltas.tolist()}")
    s = np.zeros((len(deltas), len(mus)))
    c = np.zeros_like(s, dtype=int)
    for _, mu, delta, rating in responses:
        i, j = np.searchsorted(deltas, delta), np.searchsorted(mus, mu)
        s[i, j] += rating
        c[i, j] += 1
    with np.errstate(invalid="ignore"):
        mean = np.where(c > 0, s / np.maximum(c, 1), np.nan)
    return CellMeans(mus, deltas, mean, c, len({r[0] for r in responses}))


def contour(cm: CellMeans, level: float, samples: int = 81) -> np.ndarray:
    """PTPE@level points (delta, mu): for each of ``samples`` deltas, the lowest mu at which the
    bilinear interpolant rises through ``level`` (rows that start above it or never reach it
    give no point). Along a line of constant delta the interpolant is piecewise linear in mu (the
    blend of the two neighbouring grid rows), so the crossing is exact."""
    pts = []
    for d in np.linspace(cm.deltas[0], cm.deltas[-1], samples):
        i = min(int(np.searchsorted(cm.deltas, d, side="right")) - 1, len(cm.deltas) - 2)
        w = (d - cm.deltas[i]) / (cm.deltas[i + 1] - cm.deltas[i])
        row = cm.mean[i] if w == 0 else cm.mean[i + 1] if w == 1 else (1 - w) * cm.mean[i] + w * cm.mean[i + 1]
        for j in range(len(cm.mus) - 1):
            r0, r1 = row[j], row[j + 1]
            if np.isfinite(r0) and np.isfinite(r1) and r0 < level <= r1:
                pts.append((d, cm.mus[j] + (level - r0) / (r1 - r0) * (cm.mus[j + 1] - cm.mus[j])))
                break
    return np.asarray(pts).reshape(-1, 2)


def fit_exponential(points: np.ndarray) -> dict:
    """a, b of mu = a exp(b delta) by nonlinear least squares in mu (scipy.optimize.least_squares,
    started from the log-linear fit), and the RMSE of the fit in fps."""
    from scipy.optimize import least_squares
    d, m = points[:, 0], points[:, 1]
    if len(np.unique(d)) < 2:
        raise ConfigError("fit: the contour has fewer than 2 points; the ratings never cross the level within the grid")
    b0, ln_a0 = np.polyfit(d, np.log(m), 1)
    a, b = least_squares(lambda p: p[0] * np.exp(p[1] * d) - m, (np.exp(ln_a0), b0), xtol=1e-12).x
    rmse = float(np.sqrt(np.mean((a * np.exp(b * d) - m) ** 2)))
    return {"a": float(a), "b": float(b), "rmse_fps": rmse, "points": len(d)}


def fit_ptpe(cm: CellMeans, level: float = 4.0, levels=(4.0, 5.0)) -> dict:
    """The §4.2 calibration: contours at ``levels``, Eq. 11's a, b from the one at ``level``."""
    contours = {f"{lv:.1f}": contour(cm, lv) for lv in sorted({*levels, level})}
    fits = {k: fit_exponential(c) if len(np.unique(c[:, 0])) >= 2 else None for k, c in contours.items()}
    main = fits[f"{level:.1f}"]
    if main is None:
        raise ConfigError(f"fit: the mean ratings do not cross {level:g} within the grid for two or more deltas; "
                          "no PTPE contour to fit")
    return {"level": level, "a": main["a"], "b": main["b"], "fits": fits,
            "contours": {k: c.tolist() for k, c in contours.items()},
            "grid": {"mu": cm.mus.tolist(), "delta": cm.deltas.tolist(), "mean": _nan_none(cm.mean),
                     "count": cm.count.tolist()},
            "participants": cm.participants, "ratings": int(cm.count.sum())}


def _nan_none(a: np.ndarray) -> list:
    return [[None if not np.isfinite(v) else round(float(v), 4) for v in row] for row in a]


def bootstrap(responses, level: float = 4.0, n: int = 200, seed: int = 0) -> dict:
    """95 % intervals of a and b from ``n`` resamples of the participants (with replacement);
    resamples whose ratings do not cross ``level`` twice are dropped and counted."""
    by: dict = {}
    for r in responses:
        by.setdefault(r[0], []).append(r)
    ids = sorted(by)
    rng = np.random.default_rng(seed)
    ab = []
    for _ in range(n):
        pick = [r for k, i in enumerate(rng.integers(len(ids), size=len(ids)))
                for r in ((f"{ids[i]}#{k}",) + t[1:] for t in by[ids[i]])]
        c = contour(cell_means(pick), level)
        if len(np.unique(c[:, 0])) >= 2:
            f = fit_exponential(c)
            ab.append((f["a"], f["b"]))
    ab = np.asarray(ab).reshape(-1, 2)
    ci = np.percentile(ab, [2.5, 97.5], axis=0) if len(ab) else np.full((2, 2), np.nan)
    return {"resamples": n, "failed": n - len(ab), "a_95": ci[:, 0].tolist(), "b_95": ci[:, 1].tolist()}


def toml_snippet(result: dict, source: str) -> str:
    """The fitted Eq. 11 constants as a ``[temporal]`` table for ``vip-tsp``."""
    return (f"# PTPE@{result['level']:.1f} fit of Eq. 11, tau = mu - ptpe_a * exp(ptpe_b * delta)\n"
            f"# from {source}: {result['participants']} participants, {result['ratings']} ratings "
            f"(vipfluid study fit)\n[temporal]\nptpe_a = {result['a']:.4f}\nptpe_b = {result['b']:.5f}\n")


def heatmap(cm: CellMeans, result: dict, path, title: str = "PTPE heatmap") -> None:
    """Figure 6: the bilinear interpolant of the mean ratings over (delta, mu) with the cell means,
    the PTPE@4.0 and @5.0 contours, the fitted curve and the paper's. The colour is continued
    half a cell past the grid (clamped) so the edge cells' labels sit inside the plot."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.colors import Normalize
    from matplotlib.lines import Line2D

    pd, pm = 0.5 * np.diff(cm.deltas).min(), 0.5 * np.diff(cm.mus).min()
    d = np.linspace(cm.deltas[0] - pd, cm.deltas[-1] + pd, 241)
    m = np.linspace(cm.mus[0] - pm, cm.mus[-1] + pm, 241)
    D, M = np.meshgrid(d, m)
    Z = cm.at(np.clip(M, cm.mus[0], cm.mus[-1]), np.clip(D, cm.deltas[0], cm.deltas[-1]))
    fig, ax = plt.subplots(figsize=(6.4, 5.6), dpi=150)
    cmap = plt.get_cmap("RdYlGn").with_extremes(bad="0.85")
    im = ax.imshow(np.ma.masked_invalid(Z), origin="lower", aspect="auto", cmap=cmap,
                   norm=Normalize(1, LIKERT_POINTS), extent=(d[0], d[-1], m[0], m[-1]), interpolation="nearest")
    fig.colorbar(im, ax=ax, label="mean PTPE rating (7-point Likert)")
    # noqa below: D, M are the meshgrid arrays (the axes' names), not constants
    inside = (D >= cm.deltas[0]) & (D <= cm.deltas[-1]) & (M >= cm.mus[0]) & (M <= cm.mus[-1])  # noqa: SIM300
    handles = []
    for lv, ls, lw in ((4.0, "-", 1.4), (5.0, "--", 1.4)):
        if np.nanmin(Z) < lv < np.nanmax(Z):
            ax.contour(D, M, np.where(inside, Z, np.nan), levels=[lv], colors="k", linestyles=ls, linewidths=lw,
                       zorder=3)
            handles.append(Line2D([], [], color="k", ls=ls, lw=lw, label=f"PTPE@{lv:.1f} contour (bilinear)"))
    for i, dv in enumerate(cm.deltas):
        for j, mv in enumerate(cm.mus):
            if np.isfinite(cm.mean[i, j]):
                ax.text(dv, mv, f"{cm.mean[i, j]:.2f}", ha="center", va="center", fontsize=7,
                        bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.7))
    a, b = result["a"], result["b"]
    dd = np.linspace(cm.deltas[0], cm.deltas[-1], 101)
    handles += ax.plot(dd, a * np.exp(b * dd), color="navy", lw=3.5, alpha=0.6, zorder=2,
                       label=f"fit to PTPE@{result['level']:.1f}: $\\mu = {a:.2f}\\,e^{{{b:.4f}\\,\\delta}}$")
    handles += ax.plot(dd, PAPER_A * np.exp(PAPER_B * dd), color="navy", lw=1.2, ls=":",
                       label=f"paper: $\\mu = {PAPER_A}\\,e^{{{PAPER_B}\\,\\delta}}$")
    ax.set_xlabel("fps standard deviation $\\delta$")
    ax.set_ylabel("mean fps $\\mu$")
    ax.set_xticks(cm.deltas)
    ax.set_yticks(cm.mus)
    ax.set_title(f"{title}\n{result['participants']} participants, {result['ratings']} ratings", fontsize=9)
    fig.legend(handles=handles, loc="lower center", ncol=2, fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    save_figure(fig, path)


def write_fit(out, responses_path, level: float = 4.0, n_bootstrap: int = 200, title: str = "PTPE heatmap") -> dict:
    """`vipfluid study fit`: fit.json, ptpe.toml and figure6-ptpe-heatmap.png in ``out``."""
    from ..io.output import write_atomic, write_json_atomic
    responses = read_responses(responses_path)
    cm = cell_means(responses)
    result = fit_ptpe(cm, level)
    if n_bootstrap:
        result["bootstrap"] = bootstrap(responses, level, n_bootstrap)
    out = Path(out)
    write_json_atomic(out / "fit.json", {"source": str(responses_path), **result})
    text = toml_snippet(result, Path(responses_path).name)
    write_atomic(out / "ptpe.toml", lambda tmp: Path(tmp).write_text(text))
    heatmap(cm, result, out / "figure6-ptpe-heatmap.png", title)
    return result


def synthetic_rating(mu: float, delta: float, rng: np.random.Generator, bias: float = 0.0, a: float = PAPER_A,
                     b: float = PAPER_B, slope: float = 0.3, noise_sd: float = 0.75) -> int:
    """A simulated participant's rating: round(4 + slope * tau + bias + noise), clipped to 1..7.
    At tau = 0 the expected rating is exactly 4 (rounding and clipping are symmetric about 4)."""
    x = 4.0 + slope * tau(mu, delta, a, b) + bias + rng.normal(0.0, noise_sd)
    return int(np.clip(np.rint(x), 1, LIKERT_POINTS))


def synthetic_rows(participants: int = 16, a: float = PAPER_A, b: float = PAPER_B, seed: int = 0,
                   conditions=None, bias_sd: float = 0.5, **kw) -> list[dict]:
    """Rows in the PTPE responses format from simulated participants (each with a bias drawn
    from N(0, bias_sd^2)); timestamps are left empty and realised rates equal the nominal ones."""
    conditions = conditions or grid()
    rows = []
    for p in range(participants):
        pid = f"S{p + 1:02d}"
        rng = np.random.default_rng(stable_seed("synthetic", seed, pid))
        bias = rng.normal(0.0, bias_sd)
        for k, i in enumerate(rng.permutation(len(conditions)), 1):
            mu, delta = conditions[i]
            rows.append({"participant": pid, "session": "synthetic", "trial": k, "mu": mu, "delta": delta,
                         "rating": synthetic_rating(mu, delta, rng, bias, a, b, **kw), "started_utc": "",
                         "rated_utc": "", "frames": "", "realised_mu": mu, "realised_delta": delta, "realised_s": ""})
    return rows


def observer_responder(participant: str, seed: int = 0, a: float = PAPER_A, b: float = PAPER_B, **kw):
    """``--responder observer[:A,B]``: a simulated participant (as in :func:`synthetic_rows`) who
    rates each PTPE trial from its realised mu and delta."""
    rng = np.random.default_rng(stable_seed("observer", seed, participant))
    bias = rng.normal(0.0, kw.pop("bias_sd", 0.5))

    def respond(prompt, choices, context):
        if "realised_mu" not in context:
            raise ConfigError("--responder: 'observer' answers only the ptpe study")
        return synthetic_rating(context["realised_mu"], context["realised_delta"], rng, bias, a, b, **kw) - 1
    return respond
