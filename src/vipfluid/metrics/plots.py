"""Figures of the evaluation (§4.2, §5.2): per-frame series, image grids like Figures 7 and 8, and
the PTPE model heatmap of Figure 6.

Drawn with matplotlib's object API on the Agg canvas (no pyplot), so nothing touches pyplot's
global figure list or backend; every function writes one PNG of a stated pixel size.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from ..temporal.ptpe import PAPER_A, PAPER_B, contour_mu, tau
from .tables import METHOD_ORDER, display_name

DPI = 100
_COLOURS = {"lores": "tab:blue", "fovfluid": "tab:orange", "vip": "tab:green", "vip-tsp": "tab:red",
            "hires": "tab:purple"}
_SERIES_LABELS = {"particles": "particles", "ms": "frame time (ms)", "ms_wall": "frame time, wall (ms)",
                  "ms_model": "frame time, model (ms)", "tau": "PTPE@4.0 τ", "tau_wall": "PTPE@4.0 τ, wall",
                  "tau_model": "PTPE@4.0 τ, model"}


def _figure(width_px: int, height_px: int):
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    fig = Figure(figsize=(width_px / DPI, height_px / DPI), dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def _text_px(text: str, fontsize: float) -> int:
    """Width in px of ``text`` as the Agg renderer draws it at ``fontsize`` points (at DPI)."""
    fig = _figure(10, 10)
    t = fig.text(0, 0, str(text), fontsize=fontsize)
    return int(math.ceil(t.get_window_extent(fig.canvas.get_renderer()).width))


def _save(fig, out_png) -> Path:
    out = Path(out_png)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=DPI, format="png")
    return out


def _methods(names):
    return [m for m in METHOD_ORDER if m in names] + [m for m in names if m not in METHOD_ORDER]


def plot_series(per_method: dict[str, dict[str, np.ndarray]], out_png, keys=("particles", "ms", "tau"),
                title: str | None = None) -> Path:
    """One panel per key (stacked, shared frame axis), one line per method, frame index on x.

    ``per_method[method][key]`` is a 1-D array over frames (NaN for frames without a value); a
    method lacking a key is left out of that panel. τ panels get the τ = 0 threshold line.
    The PNG is 900 x (80 + 220 len(keys)) px.
    """
    fig = _figure(900, 80 + 220 * len(keys))
    fig.set_layout_engine("constrained")       # room for the title above and the legend below the panels
    axes = fig.subplots(len(keys), 1, sharex=True, squeeze=False)[:, 0]
    for ax, key in zip(axes, keys, strict=True):
        for m in _methods(list(per_method)):
            if key in per_method[m]:
                y = np.asarray(per_method[m][key], dtype=float)
                ax.plot(np.arange(len(y)), y, lw=1.2, color=_COLOURS.get(m), label=display_name(m),
                        ls="--" if m == "vip-tsp" else "-")   # dashed: visible where it equals vip
        if key.startswith("tau"):
            ax.axhline(0.0, color="k", lw=0.8, ls="--")
        ax.set_ylabel(_SERIES_LABELS.get(key, key))
        ax.grid(alpha=0.3)
    if title:
        fig.suptitle(title, x=0.01, ha="left", fontsize=10, wrap=True)
    handles, labels = axes[0].get_legend_handles_labels()
    if handles:
        fig.legend(handles, labels, loc="outside lower center", ncols=max(1, len(labels)), fontsize=8, frameon=False)
    axes[-1].set_xlabel("frame")
    return _save(fig, out_png)


def _rgb(img) -> np.ndarray:
    """An (H, W, 3) float image in [0, 1]: RGB as is (uint8 scaled), (H, W) scalars in [0, 1]
    through inferno with NaN (background) black."""
    a = np.asarray(img)
    if a.dtype == np.uint8:
        a = a / 255.0
    a = np.asarray(a, dtype=float)
    if a.ndim == 2:
        from matplotlib import colormaps
        rgb = colormaps["inferno"](np.clip(np.nan_to_num(a, nan=0.0), 0.0, 1.0))[..., :3]
        rgb[~np.isfinite(a)] = 0.0
        return rgb
    if a.ndim != 3 or a.shape[2] not in (3, 4):
        raise ValueError(f"image_grid: expected (H, W), (H, W, 3) or (H, W, 4) images, got shape {a.shape}")
    return np.clip(a[..., :3], 0.0, 1.0)


def image_grid(cells, out_png, row_labels=None, col_labels=None, title: str | None = None,
               cell_width: int = 256) -> Path:
    """A grid of images like Figures 7 and 8 (e.g. rows = methods, or a scene's shaded and saliency
    rows; columns = frames).

    ``cells`` is either ``{row: {column: image}}`` (labels from the keys, method ids shown by
    their paper names, columns in first-seen order) or a list of rows of images; None or a missing
    key leaves a cell blank. ``row_labels``/``col_labels`` override the labels. Images are RGB
    (float in [0, 1] or uint8) or (H, W) saliency maps in [0, 1] (inferno, NaN background black);
    all must have the same H x W. Each cell is ``cell_width`` px wide at the images' aspect; the PNG
    is (L + ncols (cell_width + 4) + 4) x (T + nrows (cell_h + 4) + 4) px with L = 120 if there
    are row labels (more where the longest label needs it; else 0) and T = 24 per title and
    column-label line.
    """
    from matplotlib.patches import Rectangle
    if isinstance(cells, dict):
        cols = list(dict.fromkeys(c for row in cells.values() for c in row))
        grid = [[row.get(c) for c in cols] for row in cells.values()]
        row_labels = row_labels or [display_name(r) for r in cells]
        col_labels = col_labels or [str(c) for c in cols]
    else:
        grid = [list(row) for row in cells]
    nrows, ncols = len(grid), max((len(r) for r in grid), default=0)
    imgs = [_rgb(x) for row in grid for x in row if x is not None]
    if not imgs:
        raise ValueError("image_grid: no images")
    shapes = {x.shape[:2] for x in imgs}
    if len(shapes) > 1:
        raise ValueError(f"image_grid: images differ in size: {sorted(shapes)}")
    (h, w), gap = shapes.pop(), 4
    cw, ch = int(cell_width), max(1, round(cell_width * h / w))
    label_pt = 10                                   # the row and column labels' size; the margin fits it
    left = max(120, 12 + max(_text_px(t, label_pt) for t in row_labels)) if row_labels else 0
    top = 24 * (bool(title) + bool(col_labels))
    W, H = left + ncols * (cw + gap) + gap, top + nrows * (ch + gap) + gap
    fig = _figure(W, H)
    fig.patch.set_facecolor("white")
    for i, row in enumerate(grid):
        y0 = H - top - gap - (i + 1) * ch - i * gap
        for j in range(ncols):
            x0 = left + gap + j * (cw + gap)
            ax = fig.add_axes((x0 / W, y0 / H, cw / W, ch / H))
            ax.set_axis_off()
            img = row[j] if j < len(row) else None
            if img is None:
                ax.add_patch(Rectangle((0, 0), 1, 1, transform=ax.transAxes, color="0.85"))
                ax.text(0.5, 0.5, "–", transform=ax.transAxes, ha="center", va="center")
            else:
                ax.imshow(_rgb(img), interpolation="antialiased", aspect="auto")
        if row_labels:
            fig.text((left - 6) / W, (y0 + ch / 2) / H, row_labels[i], ha="right", va="center", fontsize=label_pt)
    if col_labels:
        for j, label in enumerate(col_labels[:ncols]):
            fig.text((left + gap + j * (cw + gap) + cw / 2) / W, (H - top + 6) / H, label,
                     ha="center", va="bottom", fontsize=label_pt)
    if title:
        fig.text(0.5, (H - 6) / H, title, ha="center", va="top", fontsize=11)
    return _save(fig, out_png)


def ptpe_heatmap(out_png, a: float = PAPER_A, b: float = PAPER_B, mu_range=(10.0, 50.0), delta_range=(0.0, 20.0),
                 points: dict[str, tuple[float, float]] | None = None, title: str | None = None) -> Path:
    """Figure 6 from the model: the switching tolerance τ = μ − a exp(b δ) (Eq. 11, fps) as a
    colour map over the fps standard deviation δ (x) and mean μ (y), with the τ = 0 curve, which is
    the PTPE@4.0 contour the paper fitted a and b to (§4.2), drawn and labelled.

    This is the model, not the users' PTPE scores (those are not published as numbers); τ > 0
    (blue) is where the paper's viewers scored above 4. Grey dots mark the pilot study's 21
    configurations. ``points`` maps labels to measured (mu, delta) (e.g. a method's frame rate),
    marked and labelled; the ranges grow to include them. The PNG is 760 x 560 px.
    """
    from matplotlib.colors import TwoSlopeNorm
    from matplotlib.transforms import ScaledTranslation
    pts = dict(points or {})
    (m0, m1), (d0, d1) = mu_range, delta_range
    for mu, delta in pts.values():
        m0, m1 = min(m0, max(0.0, mu - 2.0)), max(m1, mu + 2.0)
        d0, d1 = min(d0, max(0.0, delta - 1.0)), max(d1, delta + 1.0)
    delta, mu = np.meshgrid(np.linspace(d0, d1, 241), np.linspace(m0, m1, 241))
    t = tau(mu, delta, a, b)
    fig = _figure(760, 560)
    ax = fig.add_subplot()
    lim = float(np.abs(t).max()) or 1.0
    im = ax.pcolormesh(delta, mu, t, cmap="RdBu", norm=TwoSlopeNorm(0.0, -lim, lim), shading="auto")
    fig.colorbar(im, ax=ax, label="model τ = μ − a·exp(bδ) (fps)")
    dd = np.linspace(d0, d1, 200)
    ax.plot(dd, contour_mu(dd, a, b), color="k", lw=2.0, label=f"PTPE@4.0: μ = {a:g}·exp({b:g}δ)")
    dl = d0 + 0.72 * (d1 - d0)
    ax.text(dl, contour_mu(dl, a, b), "PTPE@4.0 (τ = 0)", rotation=np.degrees(np.arctan(a * b * np.exp(b * dl))),
            transform_rotates_text=True, rotation_mode="anchor", ha="center", va="bottom", fontsize=10,
            transform=ax.transData + ScaledTranslation(0, 4 / DPI, fig.dpi_scale_trans))
    sd, sm = np.meshgrid(np.arange(0, 21, 5), np.arange(10, 51, 10))
    ax.scatter(sd, sm, s=10, color="0.35", zorder=3, clip_on=False, label="pilot-study configurations")
    groups: dict[tuple[float, float], list[str]] = {}    # methods on the same point share one label
    for label, (mu_p, delta_p) in pts.items():
        groups.setdefault((round(mu_p, 1), round(delta_p, 1)), []).append(label)
    for (mu_p, delta_p), labels in groups.items():
        label = ", ".join(labels)
        ax.scatter([delta_p], [mu_p], s=50, marker="o", edgecolor="k", facecolor="yellow", zorder=4)
        ax.annotate(label, (delta_p, mu_p), xytext=(5, 5), textcoords="offset points", fontsize=8,
                    bbox=dict(boxstyle="round,pad=0.15", fc="white", ec="none", alpha=0.7))
    ax.set_xlim(d0, d1)
    ax.set_ylim(m0, m1)
    ax.set_xlabel("fps standard deviation δ")
    ax.set_ylabel("fps mean μ")
    ax.set_title(title or f"PTPE model (Eq. 11), a = {a:g}, b = {b:g}", fontsize=9)
    ax.legend(loc="lower right", fontsize=8, framealpha=0.85)
    fig.tight_layout()
    return _save(fig, out_png)
