"""Taichi kernels of the saliency model (paper Sec. 3.2, Eq. 1-9); numpy twins in ``terms.py``.

One source for CPU, CUDA and Vulkan: f32 arithmetic, and only i32 atomics (max on the bit
pattern of non-negative floats, whose integer order is their float order; add on counters), so
nothing needs float or 64-bit atomics. Per-particle fields are ``ti.template()`` arguments and
live counts are ``ti.i32`` arguments, so nothing recompiles from frame to frame.
Argument order (docs/conventions.md 6): parameters, inputs (``_in``), outputs (``_out``).
Images are indexed [y, x] with y down (the renderer's G-buffer); the camera is the renderer's
(6,) vec3 row field (``Camera.uniforms``).
"""

import math

import taichi as ti

from ..solver.grid import Cells, for_all_in_reach
from ..solver.kernels import spiky_grad_ti
from .terms import FAR_T, HIST_BINS, HIST_DECADES, N_DIRS

RED_BLOCK = 1024
_DIRS = [(math.cos(2.0 * math.pi * k / N_DIRS), math.sin(2.0 * math.pi * k / N_DIRS)) for k in range(N_DIRS)]
_RAD2DEG = 180.0 / math.pi
_LOG_RANGE = math.log(10.0 ** HIST_DECADES)


@ti.func
def _pixel(cam: ti.template(), p: ti.math.vec3) -> ti.math.vec3:
    """(px, py, z): pixel coordinates and eye depth of world point p (same as Camera.project)."""
    d = p - cam[0]
    xr = d.dot(cam[1])
    yu = d.dot(cam[2])
    z = d.dot(cam[3])
    fc = cam[4]
    safe = z
    if ti.abs(z) <= 1e-12:
        safe = 1e-12
    return ti.math.vec3(fc[1] + fc[0] * xr / safe, fc[2] - fc[0] * yu / safe, z)


@ti.func
def _normal_gradient(normal_in: ti.template(), ix: ti.i32, iy: ti.i32, rad: ti.i32,
                     W: ti.i32, H: ti.i32) -> ti.f32:
    """||∇Φ_n|| of Eq. 5 on a ring of ``rad`` pixels around (ix, iy) (see terms.normal_gradient)."""
    n0 = normal_in[iy, ix]
    out = 0.0
    if n0.norm_sqr() > 0.0:
        gx = ti.math.vec3(0.0, 0.0, 0.0)
        gy = ti.math.vec3(0.0, 0.0, 0.0)
        for k in ti.static(range(N_DIRS)):
            c, s = ti.static(_DIRS[k])
            qx = ix + ti.cast(ti.round(rad * ti.cast(c, ti.f32)), ti.i32)
            qy = iy + ti.cast(ti.round(rad * ti.cast(s, ti.f32)), ti.i32)
            if 0 <= qx < W and 0 <= qy < H:
                nk = normal_in[qy, qx]
                if nk.norm_sqr() > 0.0:     # no fluid there: counts as no change
                    gx += (nk - n0) * c
                    gy += (nk - n0) * s
        out = (2.0 / N_DIRS) * ti.sqrt(gx.norm_sqr() + gy.norm_sqr())
    return out


@ti.kernel
def _kernel_spatial(n: ti.i32, mar0: ti.f32, slope: ti.f32, floor_deg: ti.f32, plane_dist: ti.f32,
                    radius_factor: ti.f32, max_px: ti.i32, has_gbuf: ti.i32, lead: ti.f32, e_log: ti.f32,
                    occlusion: ti.f32,
                    cam: ti.template(), gaze: ti.template(), x_in: ti.template(), v_in: ti.template(),
                    r_in: ti.template(), depth_in: ti.template(), normal_in: ti.template(),
                    fa_out: ti.template(), fm_out: ti.template(), d_out: ti.template(), gd_out: ti.template()):
    """Eq. 3-5 and Eq. 8 per particle: f_a, f_m, thickness d_i (m) and γ_d (1e30 behind the eye).
    ``gaze``: (2,) vec3 field, rows gaze eye and unit gaze direction g. ``lead`` (s): the
    eccentricity is the smaller of x's and x + v lead's (a particle about to enter the fovea is
    refined before it arrives; docs/decisions/adaptivity-gaze-lead.md). ``e_log`` > 0: e(.) in
    levels, 1 - e_log log2(MAR / floor) (acuity "level"); 0: the ratio floor / MAR.
    ``occlusion`` > 0: f_m *= exp(-occlusion d), the surface's detail fading with the fluid in
    front of the particle (Eq. 7's exponential)."""
    near = cam[5][2]
    W = ti.cast(cam[5][0], ti.i32)
    H = ti.cast(cam[5][1], ti.i32)
    f_px = cam[4][0]
    for i in range(n):
        p = x_in[i]
        r = r_in[i]
        # e(.): relative acuity of the linear MAR model at the eccentricity angle (Eq. 3, [35])
        c = p - gaze[0]
        theta = ti.atan2(c.cross(gaze[1]).norm(), c.dot(gaze[1])) * _RAD2DEG
        if lead > 0.0:
            cl = c + lead * v_in[i]
            theta = ti.min(theta, ti.atan2(cl.cross(gaze[1]).norm(), cl.dot(gaze[1])) * _RAD2DEG)
        e = floor_deg / ti.max(mar0 + slope * theta, floor_deg)
        if e_log > 0.0:
            e = ti.min(ti.max(1.0 + e_log * ti.log(e) / ti.log(2.0), 0.0), 1.0)
        q = _pixel(cam, p)
        z = q[2]
        fa = 0.0
        fm = 0.0
        d = 0.0
        gd = 1.0e30
        if z > near:
            gd = z / plane_dist                                   # Eq. 4 (optic-axis depth)
            fa = ti.min(ti.max(e / gd, 0.0), 1.0)                 # Eq. 3
            ix = ti.cast(ti.floor(q[0]), ti.i32)
            iy = ti.cast(ti.floor(q[1]), ti.i32)
            if has_gbuf != 0 and 0 <= ix < W and 0 <= iy < H:
                rp = radius_factor * r * f_px / ti.max(z, 1e-6)
                rad = ti.min(ti.max(ti.cast(ti.round(rp), ti.i32), 1), max_px)
                fm = _normal_gradient(normal_in, ix, iy, rad, W, H) / gd   # Eq. 5
                phi = depth_in[iy, ix]
                if phi < FAR_T:
                    d = ti.max(z - r - phi, 0.0)                  # Eq. 8, forward-positive depth
                if occlusion > 0.0:
                    fm *= ti.exp(-occlusion * d)
        fa_out[i] = fa
        fm_out[i] = fm
        d_out[i] = d
        gd_out[i] = gd


@ti.func
def _task_temporal(s, ret: ti.template(), data: ti.template()):
    """One neighbour's SPH differences of Eq. 6 (data = x, v, m, ρ, order; slots sorted, the
    particles not: ``order`` maps a slot to its particle)."""
    j = data[4][s]
    xij = ret.p - data[0][j]
    r2 = xij.norm_sqr()
    if j != ret.i and r2 < ret.Hs * ret.Hs:
        gw = spiky_grad_ti(xij, ti.sqrt(r2), ret.Hs)
        vol = data[2][j] / data[3][j]
        ret.grho += vol * (ti.max(data[3][j], ret.floor) - ret.ci) * gw
        ret.gv += vol * (data[1][j] - ret.vi).outer_product(gw)


@ti.kernel
def _kernel_temporal(n: ti.i32, support: ti.f32, eps_rho: ti.f32, v_w: ti.f32, v_rel: ti.f32, v_eps: ti.f32,
                     rho_floor: ti.f32, length: ti.f32,
                     unit: ti.f32, gamma_floor: ti.f32, reach: ti.template(),
                     ox: ti.f32, oy: ti.f32, oz: ti.f32, inv: ti.f32, nx: ti.i32, ny: ti.i32, nz: ti.i32,
                     x_in: ti.template(), v_in: ti.template(), m_in: ti.template(), rho_in: ti.template(),
                     h_in: ti.template(), d_in: ti.template(), start_in: ti.template(), order_in: ti.template(),
                     raw_out: ti.template(), ft_out: ti.template()):
    """Eq. 6-7: f_T = (l ||∇ρ||/(ρ+ε_ρ) + v_w ||∇v||_F/(v_rel |v| + v_eps)) / max(exp(d/(2 unit)), γ_floor),
    the density gradient taken of max(ρ, rho_floor) (compression only; rho_floor 0: raw ρ); the
    velocity term over one frame (v_w = t, v_rel = 0, v_eps = 1) or relative to the speed
    (v_w = l, v_rel = 1, v_eps = ε_v).

    Neighbours come from a NeighborGrid (``reach`` cells per support, support >= support * h_max)
    that was only sorted: ``order_in`` maps sorted slots to particle indices, so the particle
    arrays need not be reordered. Cells are x-fastest, so the 2 reach + 1 cells of a row are one
    range of slots; rows entirely beyond the support are skipped (as NeighborGrid.build does).
    Gradients: SPH differences with the spiky kernel of radius support * h_i (terms.temporal_raw)."""
    cg = Cells(ox, oy, oz, inv, nx, ny, nz, 0)
    for i in range(n):
        p = x_in[i]
        vi = v_in[i]
        rhoi = rho_in[i]
        Hs = support * h_in[i]
        ret = ti.Struct(i=i, p=p, vi=vi, ci=ti.max(rhoi, rho_floor), floor=rho_floor, Hs=Hs,
                        grho=ti.math.vec3(0.0, 0.0, 0.0), gv=ti.math.mat3(0.0))
        # only the cells within this particle's own support (cells fit the largest)
        for_all_in_reach(p, Hs, start_in, cg, reach, True, _task_temporal, ret,
                         (x_in, v_in, m_in, rho_in, order_in))
        grho = ret.grho
        gv = ret.gv
        gvn = ti.sqrt((gv * gv).sum())
        raw = length * grho.norm() / (rhoi + eps_rho) + v_w * gvn / (v_rel * vi.norm() + v_eps)
        gamma = ti.max(ti.exp(0.5 * d_in[i] / unit), gamma_floor)   # Eq. 7
        raw_out[i] = raw
        ft_out[i] = raw / gamma


@ti.kernel
def _kernel_combine(n: ti.i32, w_s: ti.f32, w_m: ti.f32, w_t: ti.f32, fa_in: ti.template(), fm_in: ti.template(),
                    ft_in: ti.template(), F_out: ti.template(), fmax_bits_out: ti.template(), bad_out: ti.template()):
    """Eq. 1-2: F = w_s (f_a + w_m f_m) + w_t f_T (w_s = 1 - α, w_t = α, each over its term's scale;
    w_m = 1 / manifold_scale in the fixed balance, else 1);
    max F as f32 bits; non-finite F counted and set to 0."""
    for i in range(n):
        F = w_s * (fa_in[i] + w_m * fm_in[i]) + w_t * ft_in[i]
        if not (F >= 0.0 and F < 3.0e38):     # NaN fails every comparison
            ti.atomic_add(bad_out[None], 1)
            F = 0.0
        F_out[i] = F
        ti.atomic_max(fmax_bits_out[None], ti.bit_cast(F, ti.i32))


@ti.kernel
def _kernel_hist(n: ti.i32, fmax: ti.f32, F_in: ti.template(), hist_out: ti.template()):
    """Log-spaced histogram of F over [fmax 1e-6, fmax] (terms.hist_bin)."""
    for b in range(HIST_BINS):
        hist_out[b] = 0
    for i in range(n):
        q = ti.log(ti.max(F_in[i], 1e-38) / fmax) / _LOG_RANGE + 1.0
        b = ti.min(ti.max(ti.cast(ti.floor(HIST_BINS * q), ti.i32), 0), HIST_BINS - 1)
        ti.atomic_add(hist_out[b], 1)


@ti.kernel
def _kernel_normalise(n: ti.i32, inv_scale: ti.f32, n_levels: ti.i32, F_in: ti.template(),
                      s_out: ti.template(), level_out: ti.template()):
    """s = clamp(F / S, 0, 1); Eq. 9: l = floor(N (1 - s)) clamped to [0, N - 1]."""
    for i in range(n):
        s = ti.min(ti.max(F_in[i] * inv_scale, 0.0), 1.0)
        s_out[i] = s
        l = ti.cast(ti.floor(n_levels * (1.0 - s)), ti.i32)
        level_out[i] = ti.min(ti.max(l, 0), n_levels - 1)


@ti.kernel
def _kernel_stats(n: ti.i32, nb: ti.i32, s_in: ti.template(), fa_in: ti.template(), fm_in: ti.template(),
                  ft_in: ti.template(), level_in: ti.template(),
                  block_out: ti.template(), minmax_out: ti.template(), level_hist_out: ti.template()):
    """Per-block sums of (s, f_a, f_m, f_T) (summed on the host in f64: deterministic), min / max s
    as bits, and the histogram of target levels."""
    for b in range(nb):
        acc = ti.math.vec4(0.0)
        lo = 0x7F7FFFFF
        hi = 0
        for k in range(RED_BLOCK):
            i = b * RED_BLOCK + k
            if i < n:
                s = s_in[i]
                acc += ti.math.vec4(s, fa_in[i], fm_in[i], ft_in[i])
                bits = ti.bit_cast(s, ti.i32)
                lo = ti.min(lo, bits)
                hi = ti.max(hi, bits)
                ti.atomic_add(level_hist_out[level_in[i]], 1)
        block_out[b] = acc
        ti.atomic_min(minmax_out[0], lo)
        ti.atomic_max(minmax_out[1], hi)


@ti.kernel
def _kernel_fill_i32(n: ti.i32, value: ti.i32, out: ti.template()):
    for i in range(n):
        out[i] = value
