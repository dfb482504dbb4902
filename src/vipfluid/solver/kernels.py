"""SPH smoothing kernels (Müller et al. 2003, as used by PBF [18]) and the analytic wall term.

Taichi functions (``*_ti``) are used in the solver; numpy twins (``*_np``) are for tests and
host-side set-up. All kernels have compact support of radius ``h`` (metres) and are normalised
so that ``∫ W dV = 1`` in 3D.

* ``poly6``: ``W(r,h) = 315/(64 π h^9) (h^2 - r^2)^3``: XSPH, vorticity and s_corr weights.
* ``cubic`` (M4 spline, support h): the density estimate. On a rest lattice with h = 2.1 dx it
  reads +0.3 % where poly6 reads +1.5 % (docs/decisions/density-kernel.md).
* ``spiky``: gradient for the constraint and s_corr, ``∇W = -45/(π h^6) (h - r)^2 x/r``.
* ``wall_fraction``: ``Φ(d,h) = ∫_{z>d} W_poly6 dV``, the part of a particle's poly6 support
  that lies beyond a plane at distance ``d``; ``ρ0 Φ`` is the density a planar solid boundary
  contributes (see docs/decisions/boundary-density.md). ``Φ(0) = 1/2``, ``Φ(h) = 0``,
  ``Φ(-d) = 1 - Φ(d)``. ``cubic_wall_fraction`` is the same for the cubic density kernel.
* ``pair support``: constraint i reads neighbour j with ``h_ij = h_i^(1-a) h_j^a`` (a =
  ``PAIR_EXP``), not the mean: the mean over-reads the fine side of a level interface
  (docs/decisions/density-kernel.md). Neighbour lists hold every j with
  ``|x_ij| < max(h_ij, h_ji)``.
"""

import math

import numpy as np
import taichi as ti

PI = math.pi
POLY6 = 315.0 / (64.0 * PI)
SPIKY_GRAD = -45.0 / PI
# Φ(q) = 315/256 ∫_q^1 (1 - s^2)^4 ds; F is the antiderivative of (1 - s^2)^4.
_WALL = 315.0 / 256.0
_F1 = 1.0 - 4.0 / 3.0 + 6.0 / 5.0 - 4.0 / 7.0 + 1.0 / 9.0  # F(1) = 128/315
CUBIC = 8.0 / PI          # M4 spline normalisation with support h: W = CUBIC/h^3 w(q)
PAIR_EXP = 0.3            # h_ij = h_i^(1-a) h_j^a for the density of i (a = 0.3)


@ti.func
def spiky_grad_ti(xij, r: ti.f32, h: ti.f32):
    """∇_i W_spiky(x_i - x_j); zero at r = 0 and r >= h."""
    g = ti.Vector([0.0, 0.0, 0.0])
    if 1e-12 < r < h:
        d = h - r
        g = (SPIKY_GRAD / (h * h * h * h * h * h) * d * d / r) * xij
    return g


@ti.func
def pair_terms_ti(d, r2: ti.f32, ih: ti.f32):
    """Fused pair terms for one neighbour at offset d = x_i - x_j (|d|^2 = r2), ih = 1/h_ij.

    Returns (poly6 W, spiky ∇_i W, poly6 (1 - q^2) factor) with one rsqrt per pair instead of
    the divisions of the textbook forms (benchmarks/NOTES.md)."""
    ih2 = ih * ih
    q2 = r2 * ih2
    # branch-free: outside the support both factors clamp to zero; at r = 0, d = 0 gives g = 0
    s = ti.max(1.0 - q2, 0.0)
    w = POLY6 * ih2 * ih * s * s * s
    inv_r = ti.rsqrt(ti.max(r2, 1e-30))
    t = ti.max(1.0 - r2 * inv_r * ih, 0.0)   # 1 - r/h
    g = (SPIKY_GRAD * ih2 * ih2 * t * t * inv_r) * d
    return w, g, s


@ti.func
def inv_pair_support(hi: ti.f32, ihi: ti.f32, hj: ti.f32) -> ti.f32:
    """1 / h_ij with h_ij = (h_i + h_j)/2; no division when both supports are equal."""
    ih = ihi
    if hj != hi:
        ih = 2.0 / (hi + hj)
    return ih


@ti.func
def cubic_w(q: ti.f32) -> ti.f32:
    """M4 shape w(q), q = r/h in [0, 1]: 6(q^3 - q^2) + 1 below 1/2, 2(1 - q)^3 above, 0 beyond."""
    t = ti.max(1.0 - q, 0.0)
    w = 2.0 * t * t * t
    if q < 0.5:
        w = 6.0 * q * q * (q - 1.0) + 1.0
    return w


@ti.func
def density_terms_ti(d, r2: ti.f32, ih: ti.f32):
    """Density pair terms at offset d = x_i - x_j (|d|^2 = r2), ih = 1/h_ij: (cubic W, spiky ∇_i W)."""
    ih2 = ih * ih
    inv_r = ti.rsqrt(ti.max(r2, 1e-30))
    r = r2 * inv_r
    q = r * ih
    w = CUBIC * ih2 * ih * cubic_w(q)
    t = ti.max(1.0 - q, 0.0)
    g = (SPIKY_GRAD * ih2 * ih2 * t * t * inv_r) * d
    return w, g


@ti.func
def density_pair_ih(hi: ti.f32, ihi: ti.f32, hj: ti.f32) -> ti.f32:
    """1 / h_ij for the density of i with h_ij = h_i (h_j/h_i)^PAIR_EXP; no pow when equal."""
    ih = ihi
    if hj != hi:
        ih = ihi * ti.pow(hi / hj, PAIR_EXP)
    return ih


@ti.func
def density_pair_ih_q(hi: ti.f32, ihi: ti.f32, hj: ti.f32, hqi: ti.f32, ihqj: ti.f32) -> ti.f32:
    """:func:`density_pair_ih` from the particles' h^a (``hqi``, of i) and h^-a (``ihqj``, of j):
    (1/h_i) h_i^a h_j^-a, two products instead of a pow (the same formula from j's side gives
    the same bits, so the per-constraint gradients stay exactly opposite)."""
    ih = ihi
    if hj != hi:
        ih = ihi * hqi * ihqj
    return ih


@ti.func
def pair_reach_ti(hi: ti.f32, hj: ti.f32) -> ti.f32:
    """Neighbour-list radius of a pair: max(h_ij, h_ji) = h_max^(1-a) h_min^a (>= (h_i + h_j)/2)."""
    r = hi
    if hj != hi:
        hmx = ti.max(hi, hj)
        r = hmx * ti.pow(ti.min(hi, hj) / hmx, PAIR_EXP)
    return r


@ti.func
def cubic_wall_fraction_ti(d: ti.f32, h: ti.f32) -> ti.f32:
    """Φ(d, h) of the cubic kernel: the part of its support beyond a plane at signed distance d."""
    q = ti.min(ti.abs(d) / h, 1.0)
    i1, i2 = _cubic_tail(q)
    phi = 16.0 * (i2 - q * i1)
    if d < 0.0:
        phi = 1.0 - phi
    return phi


@ti.func
def cubic_wall_fraction_grad_ti(d: ti.f32, h: ti.f32) -> ti.f32:
    """dΦ/dd (<= 0) of the cubic kernel's wall fraction: -16 ∫_|q|^1 w(s) s ds / h."""
    q = ti.min(ti.abs(d) / h, 1.0)
    i1, _i2 = _cubic_tail(q)
    return -16.0 * i1 / h


@ti.func
def _cubic_tail(q: ti.f32):
    """(∫_q^1 w(s) s ds, ∫_q^1 w(s) s^2 ds) for the M4 shape, q in [0, 1]."""
    qb = ti.max(q, 0.5)
    i1 = _cubic_F1B(1.0) - _cubic_F1B(qb)
    i2 = _cubic_F2B(1.0) - _cubic_F2B(qb)
    if q < 0.5:
        i1 += _cubic_F1A(0.5) - _cubic_F1A(q)
        i2 += _cubic_F2A(0.5) - _cubic_F2A(q)
    return i1, i2


@ti.func
def _cubic_F1A(q):
    return q * q * (0.5 + q * q * (-1.5 + 1.2 * q))


@ti.func
def _cubic_F2A(q):
    return q * q * q * (1.0 / 3.0 + q * q * (-1.2 + q))


@ti.func
def _cubic_F1B(q):
    return 2.0 * q * q * (0.5 + q * (-1.0 + q * (0.75 - 0.2 * q)))


@ti.func
def _cubic_F2B(q):
    return 2.0 * q * q * q * (1.0 / 3.0 + q * (-0.75 + q * (0.6 - q / 6.0)))


@ti.func
def _wall_F(q: ti.f32) -> ti.f32:
    q2 = q * q
    return q * (1.0 + q2 * (-4.0 / 3.0 + q2 * (6.0 / 5.0 + q2 * (-4.0 / 7.0 + q2 / 9.0))))


@ti.func
def wall_fraction_ti(d: ti.f32, h: ti.f32) -> ti.f32:
    """Φ(d,h) for signed distance d (d < 0: the particle is beyond the wall)."""
    q = ti.min(ti.abs(d) / h, 1.0)
    phi = _WALL * (_F1 - _wall_F(q))
    if d < 0.0:
        phi = 1.0 - phi
    return phi


@ti.func
def wall_fraction_grad_ti(d: ti.f32, h: ti.f32) -> ti.f32:
    """dΦ/dd (<= 0): Φ falls as the particle moves away from the wall."""
    q = ti.min(ti.abs(d) / h, 1.0)
    s = 1.0 - q * q
    return -_WALL * s * s * s * s / h


# ---------------------------------------------------------------- numpy twins (tests, set-up)

def poly6_np(r: np.ndarray, h: float) -> np.ndarray:
    r = np.asarray(r, dtype=np.float64)
    d = np.clip(h * h - r * r, 0.0, None)
    return POLY6 / h**9 * d**3


def spiky_grad_np(xij: np.ndarray, h: float) -> np.ndarray:
    xij = np.asarray(xij, dtype=np.float64)
    r = np.linalg.norm(xij, axis=-1, keepdims=True)
    ok = (r > 1e-12) & (r < h)
    d = np.where(ok, h - r, 0.0)
    return np.where(ok, SPIKY_GRAD / h**6 * d**2 / np.where(ok, r, 1.0) * xij, 0.0)


def spiky_np(r: np.ndarray, h: float) -> np.ndarray:
    """The spiky kernel itself, 15/(π h^6) (h - r)^3 (only its gradient is used by the solver)."""
    r = np.asarray(r, dtype=np.float64)
    return np.where(r < h, 15.0 / (PI * h**6) * np.clip(h - r, 0, None) ** 3, 0.0)


def cubic_np(r: np.ndarray, h) -> np.ndarray:
    """The M4 cubic spline with support h (the density kernel), ∫ W dV = 1."""
    q = np.asarray(r, dtype=np.float64) / h
    w = np.where(q < 0.5, 6.0 * q * q * (q - 1.0) + 1.0, 2.0 * np.clip(1.0 - q, 0.0, None) ** 3)
    return CUBIC / np.asarray(h, dtype=np.float64) ** 3 * w


def pair_reach_np(hi, hj):
    """Neighbour-list radius of a pair, max(h_ij, h_ji), float32 like the kernel."""
    hi = np.asarray(hi, np.float32); hj = np.asarray(hj, np.float32)
    hmx = np.maximum(hi, hj)
    r = hmx * np.power(np.minimum(hi, hj) / hmx, np.float32(PAIR_EXP), dtype=np.float32)
    return np.where(hi == hj, hi, r).astype(np.float32)


def cubic_wall_fraction_np(d, h) -> np.ndarray:
    """Φ(d, h) of the cubic kernel, by the same closed form as the Taichi twin."""
    d = np.asarray(d, dtype=np.float64)
    q = np.minimum(np.abs(d) / h, 1.0)
    F1A = lambda x: x * x * (0.5 + x * x * (-1.5 + 1.2 * x))
    F2A = lambda x: x**3 * (1 / 3 + x * x * (-1.2 + x))
    F1B = lambda x: 2 * x * x * (0.5 + x * (-1 + x * (0.75 - 0.2 * x)))
    F2B = lambda x: 2 * x**3 * (1 / 3 + x * (-0.75 + x * (0.6 - x / 6)))
    qb = np.maximum(q, 0.5)
    i1 = F1B(1.0) - F1B(qb) + np.where(q < 0.5, F1A(0.5) - F1A(q), 0.0)
    i2 = F2B(1.0) - F2B(qb) + np.where(q < 0.5, F2A(0.5) - F2A(q), 0.0)
    phi = 16.0 * (i2 - q * i1)
    return np.where(d < 0, 1.0 - phi, phi)


def wall_fraction_np(d: np.ndarray, h: float) -> np.ndarray:
    d = np.asarray(d, dtype=np.float64)
    q = np.minimum(np.abs(d) / h, 1.0)
    q2 = q * q
    F = q * (1 + q2 * (-4 / 3 + q2 * (6 / 5 + q2 * (-4 / 7 + q2 / 9))))
    phi = _WALL * (_F1 - F)
    return np.where(d < 0, 1.0 - phi, phi)
