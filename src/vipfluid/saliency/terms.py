"""Numpy reference twins of every saliency term (paper Sec. 3.2, Eq. 1-9).

These are the readable definitions; :mod:`vipfluid.saliency.kernels` computes the same in Taichi
and the tests check that both agree. Shapes: n particles, images (H, W) indexed [y, x] with y
down (the renderer's G-buffer). Units: metres, seconds, kg/m^3, degrees for angles.
The readings of ambiguous formulas are in docs/decisions/saliency-*.md.
"""
from __future__ import annotations

import math

import numpy as np

from ..solver.kernels import spiky_grad_np

FAR_T = 1.0e29            # the renderer's "no surface" threshold (render.kernels.FAR_T)
N_DIRS = 8                # ring samples of the normal-buffer gradient (Eq. 5)
HIST_BINS = 1024          # log-spaced bins of the percentile histogram
HIST_DECADES = 6.0        # the histogram spans [F_max 1e-6, F_max]


# ----------------------------------------------------------------------------------------------
# f_a (Eq. 3-4)
def eccentricity_deg(x, eye, g) -> np.ndarray:
    """Angle (deg) between the gaze direction ``g`` (3,) and the eye-particle vector x - eye,
    for x (n, 3). atan2(|c x g|, c . g) keeps precision near 0 where acos would not."""
    c = np.asarray(x, np.float64).reshape(-1, 3) - np.asarray(eye, np.float64)
    g = np.asarray(g, np.float64) / np.linalg.norm(g)
    return np.degrees(np.arctan2(np.linalg.norm(np.cross(c, g), axis=1), c @ g))


def mar_floor_deg(focal_px: float | None, mar0_deg: float) -> float:
    """Smallest MAR (deg) that counts: the display's pixel angle atan(1 / f_px) when it is larger
    than the eye's ω0 (display-limited fovea), else ω0. ``focal_px`` None: ω0."""
    if focal_px is None:
        return float(mar0_deg)
    return max(float(mar0_deg), math.degrees(math.atan(1.0 / float(focal_px))))


def fovea_mar_deg(mar0_deg: float, slope: float, fovea_deg: float) -> float:
    """MAR (deg) at the edge of the foveated area: the floor that makes e(.) = 1 over it
    (``acuity = "fovea"``, docs/decisions/saliency-absolute.md)."""
    return float(mar0_deg) + float(slope) * float(fovea_deg)


def acuity_in_levels(e, n_levels: int) -> np.ndarray:
    """e(.) of the ``level`` acuity (docs/decisions/saliency-absolute.md): the s that Eq. 9 maps to
    the level whose radius (Eq. 10, r* 2^(l/3)) grows with the MAR, 1 - (3 / N) log2(MAR / MAR_f),
    from the ratio e = MAR_f / MAR; clamped to [0, 1]."""
    return np.clip(1.0 + (3.0 / n_levels) * np.log2(np.asarray(e, np.float64)), 0.0, 1.0)


def relative_acuity(theta_deg, mar0_deg: float, slope: float, floor_deg: float) -> np.ndarray:
    """e(.) of Eq. 3: relative acuity A(θ) = MAR_min / max(MAR(θ), MAR_min) with the linear
    minimum-angle-of-resolution model MAR(θ) = ω0 + m θ (Guenter et al. 2012, as used by
    Stengel et al. 2016 [35]) and MAR_min = ``floor_deg`` >= ω0. 1 at the gaze point (and over the
    display-limited fovea), falling smoothly as ~1/θ into the periphery. Dimensionless, (n,)."""
    mar = mar0_deg + slope * np.asarray(theta_deg, np.float64)
    return floor_deg / np.maximum(mar, floor_deg)


def gamma_d(x, eye, forward, plane_distance: float, near: float = 1e-6) -> np.ndarray:
    """Eq. 4: γ_d = d / ||ints_Π(x - p_v) - p_v||. The ray from the eye through x meets the image
    plane Π (normal = optical axis, at ``plane_distance`` from the eye) at distance
    plane_distance / cos φ, and d cos φ is the particle's depth on the optical axis, so
    γ_d = depth / plane_distance (the paper's "optic axis depth"). (n,); inf at or behind ``near``."""
    c = np.asarray(x, np.float64).reshape(-1, 3) - np.asarray(eye, np.float64)
    z = c @ np.asarray(forward, np.float64)
    return np.where(z > near, z / plane_distance, np.inf)


def acuity_feature(e, gd) -> np.ndarray:
    """Eq. 3: f_a = clamp(e / γ_d, 0, 1), (n,)."""
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.clip(np.where(np.isfinite(gd), np.asarray(e) / gd, 0.0), 0.0, 1.0)


# ----------------------------------------------------------------------------------------------
# projection onto the G-buffer (the kernels' formulas, in float32)
def project_px(cam_rows: np.ndarray, x) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Pixel coordinates (px, py) float32 (n,) each and eye depth z (n,) of x (n, 3), with the
    renderer's camera rows (``Camera.uniforms(eye)``: eye, right, up, forward, (f, cx, cy), ...)."""
    cam = np.asarray(cam_rows, np.float32)
    d = np.asarray(x, np.float32).reshape(-1, 3) - cam[0]
    xr, yu, z = d @ cam[1], d @ cam[2], d @ cam[3]
    f, cx, cy = cam[4]
    safe = np.where(np.abs(z) > 1e-12, z, np.float32(1e-12)).astype(np.float32)
    return (cx + f * xr / safe).astype(np.float32), (cy - f * yu / safe).astype(np.float32), z.astype(np.float32)


def ring_offsets(radius_px: int) -> np.ndarray:
    """Integer pixel offsets (N_DIRS, 2) (dx, dy) of the ring of radius ``radius_px``."""
    a = 2.0 * np.pi * np.arange(N_DIRS) / N_DIRS
    c = np.cos(a).astype(np.float32)
    s = np.sin(a).astype(np.float32)
    return np.stack([np.round(radius_px * c), np.round(radius_px * s)], 1).astype(np.int64)


def normal_gradient(normal, ix: int, iy: int, radius_px: int) -> float:
    """||∇Φ_n|| of Eq. 5 at pixel (ix, iy): the least-squares gradient of the normal buffer on a
    ring of ``radius_px`` pixels, times that radius, i.e. the change of the unit normal across the
    neighbourhood (dimensionless, <= 4). For a linear field n(q) = n0 + J (q - p) the ring sum
    Σ_k (n_k - n0) ⊗ u_k equals (K/2) ρ J, hence |J| ρ = (2/K) |Σ_k (n_k - n0) ⊗ u_k|.
    Ring samples without fluid (or outside the image) count as no change; 0 where (ix, iy) has
    no fluid. ``normal``: (H, W, 3)."""
    H, W, _ = normal.shape
    if not (0 <= ix < W and 0 <= iy < H):
        return 0.0
    n0 = normal[iy, ix].astype(np.float64)
    if not np.any(n0):
        return 0.0
    a = 2.0 * np.pi * np.arange(N_DIRS) / N_DIRS
    acc = np.zeros((3, 2))
    for k, (dx, dy) in enumerate(ring_offsets(radius_px)):
        qx, qy = ix + dx, iy + dy
        if 0 <= qx < W and 0 <= qy < H:
            nk = normal[qy, qx].astype(np.float64)
            if np.any(nk):
                acc += np.outer(nk - n0, [math.cos(a[k]), math.sin(a[k])])
    return float(2.0 / N_DIRS * np.linalg.norm(acc))


def manifold_radius_px(r, z, focal_px, radius_factor: float, max_px: int) -> np.ndarray:
    """The Eq. 5 neighbourhood (``radius_factor`` particle radii) projected to whole pixels,
    clamped to [1, max_px]; (n,) int."""
    rp = np.float32(radius_factor) * np.asarray(r, np.float32) * np.float32(focal_px) / np.maximum(
        np.asarray(z, np.float32), np.float32(1e-6))
    return np.clip(np.round(rp), 1, max_px).astype(np.int64)


def thickness_above(depth, ix, iy, z, r) -> np.ndarray:
    """Eq. 8 thickness d_i (m), (n,): the fluid depth between the visible surface Φ_z at the
    particle's pixel and the front of the particle, d_i = max(z_i - r_i - Φ_z(i), 0) in the
    renderer's forward-positive eye depth (the paper's Φ_z - x.z - r is the same in OpenGL's
    z-towards-the-viewer convention). 0 where the pixel is outside the image or shows no fluid."""
    H, W = depth.shape
    ix = np.asarray(ix); iy = np.asarray(iy)
    ok = (ix >= 0) & (ix < W) & (iy >= 0) & (iy < H)
    phi = np.full(len(ix), np.inf)
    phi[ok] = depth[iy[ok], ix[ok]]
    d = np.asarray(z, np.float64) - np.asarray(r, np.float64) - phi
    return np.where(ok & (phi < FAR_T), np.maximum(d, 0.0), 0.0)


def spatial_features(cam_rows, focal_px, x, r, eye_gaze, g, plane_distance, mar0, slope, floor_deg,
                     depth, normal, radius_factor=5.0, max_px=32, v=None, lead=0.0, n_levels=None, occlusion=0.0):
    """Twin of ``kernels._kernel_spatial``: (f_a, f_m, d, γ_d) for particles x (n, 3), radii r (n,).
    ``cam_rows``: the view eye's camera rows; ``eye_gaze``, ``g``: gaze eye and direction;
    ``depth`` (H, W) / ``normal`` (H, W, 3): the G-buffer (None: f_m = 0, d = 0); with ``v`` and
    ``lead`` (s) the eccentricity is the smaller of x's and x + v lead's; with ``n_levels`` e(.) is
    read in levels (:func:`acuity_in_levels`); ``occlusion`` > 0: f_m *= exp(-occlusion d)."""
    cam = np.asarray(cam_rows, np.float64)
    theta = eccentricity_deg(x, eye_gaze, g)
    if v is not None and lead > 0:
        theta = np.minimum(theta, eccentricity_deg(np.asarray(x, np.float64) + lead * np.asarray(v, np.float64),
                                                   eye_gaze, g))
    e = relative_acuity(theta, mar0, slope, floor_deg)
    if n_levels:
        e = acuity_in_levels(e, n_levels)
    gd = gamma_d(x, cam[0], cam[3], plane_distance, near=float(cam[5][2]))
    fa = acuity_feature(e, gd)
    px, py, z = project_px(cam_rows, x)
    n = len(fa)
    fm = np.zeros(n)
    d = np.zeros(n)
    if depth is not None:
        W, H = int(cam[5][0]), int(cam[5][1])
        ix = np.floor(px).astype(np.int64)
        iy = np.floor(py).astype(np.int64)
        vis = (z > cam[5][2]) & (ix >= 0) & (ix < W) & (iy >= 0) & (iy < H)
        rad = manifold_radius_px(r, z, focal_px, radius_factor, max_px)
        for i in np.nonzero(vis)[0]:
            fm[i] = normal_gradient(normal, ix[i], iy[i], int(rad[i])) / gd[i]   # Eq. 5
        d = np.where(vis, thickness_above(depth, ix, iy, z, r), 0.0)
        if occlusion > 0:
            fm = fm * np.exp(-occlusion * d)
    return fa, fm, d, gd


# ----------------------------------------------------------------------------------------------
# f_T (Eq. 6-8)
def temporal_raw(x, v, m, rho, h, support=2.0, eps_rho=1.0, eps_v=0.1, length=1.0, rho_floor=0.0,
                 velocity_time: float | None = None) -> np.ndarray:
    """Eq. 6 without the trim: length * (||∇ρ̃_i|| / (ρ_i + ε_ρ) + ||∇v_i||_F / (||v_i|| + ε_v)),
    or with ``velocity_time`` t (the ``frame`` reading) length ||∇ρ̃_i|| / (ρ_i + ε_ρ) + t ||∇v_i||_F,
    ρ̃ = max(ρ, rho_floor) (saliency-temporal.md: compression only with rho_floor = ρ0),
    dimensionless, (n,). Gradients are SPH difference estimates with the spiky kernel over
    H = support * h_i (paper: 2 h_i): ∇A_i = Σ_j (m_j / ρ_j) (A_j - A_i) ∇_i W(x_i - x_j, H),
    which vanish for uniform fields. O(n^2): tests only."""
    x = np.asarray(x, np.float64); v = np.asarray(v, np.float64)
    m = np.asarray(m, np.float64); rho = np.asarray(rho, np.float64); h = np.asarray(h, np.float64)
    out = np.zeros(len(x))
    for i in range(len(x)):
        H = support * h[i]
        xij = x[i] - x
        rr = np.linalg.norm(xij, axis=1)
        sel = (rr < H) & (rr > 1e-12)
        if not np.any(sel):
            continue
        gw = spiky_grad_np(xij[sel], H)                        # (k, 3) ∇_i W
        vol = (m[sel] / rho[sel])[:, None]
        c = np.maximum(rho, rho_floor)
        grho = np.sum(vol * (c[sel] - c[i])[:, None] * gw, axis=0)
        gv = np.einsum("ka,kb->ab", vol * (v[sel] - v[i]), gw)  # ∇v as (3, 3)
        vel = (velocity_time * np.linalg.norm(gv) if velocity_time is not None
               else length * np.linalg.norm(gv) / (np.linalg.norm(v[i]) + eps_v))
        out[i] = length * np.linalg.norm(grho) / (rho[i] + eps_rho) + vel
    return out


# ----------------------------------------------------------------------------------------------
# Eq. 1-2, normalisation, Eq. 9
def combine(fa, fm, ft, alpha: float) -> np.ndarray:
    """Eq. 1-2: F = (1 - α) (f_a + f_m) + α f_T, (n,)."""
    return (1.0 - alpha) * (np.asarray(fa) + np.asarray(fm)) + alpha * np.asarray(ft)


def hist_bin(F, fmax: float) -> np.ndarray:
    """Log-spaced bin of each F in [0, fmax] (bin 0 also takes everything below fmax 1e-6)."""
    F = np.asarray(F, np.float64)
    with np.errstate(divide="ignore"):
        q = np.log(np.maximum(F, 1e-38) / fmax) / math.log(10.0 ** HIST_DECADES) + 1.0
    return np.clip(np.floor(HIST_BINS * q), 0, HIST_BINS - 1).astype(np.int64)


def percentile_from_hist(hist, fmax: float, q: float) -> float:
    """The q-quantile of the values binned in ``hist`` (HIST_BINS,), interpolated geometrically
    inside its bin (linearly in bin 0, which starts at 0)."""
    hist = np.asarray(hist, np.float64)
    n = hist.sum()
    if n <= 0 or fmax <= 0:
        return 0.0
    cum = np.cumsum(hist)
    target = q * n
    b = int(np.searchsorted(cum, target, side="left"))
    b = min(b, HIST_BINS - 1)
    before = cum[b - 1] if b > 0 else 0.0
    w = (target - before) / max(hist[b], 1.0)
    edge = lambda k: fmax * 10.0 ** (HIST_DECADES * (k / HIST_BINS - 1.0))  # noqa: E731
    hi = edge(b + 1)
    if b == 0:
        return float(w * hi)
    lo = edge(b)
    return float(lo * (hi / lo) ** w)


def robust_scale(F, q: float) -> float:
    """The histogram q-quantile of F (what the kernels compute); compare with np.quantile."""
    F = np.asarray(F, np.float64)
    fmax = float(F.max()) if len(F) else 0.0
    if fmax <= 0:
        return 0.0
    hist = np.bincount(hist_bin(F, fmax), minlength=HIST_BINS)
    return percentile_from_hist(hist, fmax, q)


def absolute_scale(alpha: float) -> float:
    """S of the ``absolute`` normalisation: the F of a particle at the gaze point on Π with no other
    feature, (1 - α) f_a with f_a = 1, so that it gets s = 1; 1 where α = 1 (no spatial term)."""
    return 1.0 - float(alpha) if alpha < 1.0 else 1.0


def normalise(F, scale: float) -> np.ndarray:
    """s = clamp(F / S, 0, 1) (docs/decisions/saliency-normalisation.md)."""
    return np.clip(np.asarray(F, np.float64) / max(scale, 1e-30), 0.0, 1.0)


def target_level(s, n_levels: int) -> np.ndarray:
    """Eq. 9: l = floor(N (1 - s)), clamped to [0, N - 1]; 0 is the finest level."""
    return np.clip(np.floor(n_levels * (1.0 - np.asarray(s, np.float64))), 0, n_levels - 1).astype(np.int32)
