"""FovFluid's level policy (ref. [42], re-implemented from its description): two levels only,
the finest inside the fovea, the coarsest outside, with a transition band in which a particle
keeps its level (hysteresis, so particles at the fovea's edge do not split and merge every
frame). Eccentricity only: no physics, no distance (docs/decisions/fovfluid.md)."""
import math

import numpy as np
import taichi as ti


@ti.kernel
def _kernel_fovea_levels(n: ti.i32, cos_in: ti.f32, cos_out: ti.f32, coarse: ti.i32, ex: ti.f32, ey: ti.f32,
                         ez: ti.f32, gx: ti.f32, gy: ti.f32, gz: ti.f32, x: ti.template(), level_in: ti.template(),
                         target_out: ti.template()):
    eye = ti.Vector([ex, ey, ez])
    g = ti.Vector([gx, gy, gz])
    for i in range(n):
        d = x[i] - eye
        c = d.dot(g) / ti.max(d.norm(), 1e-12)      # cos of the eccentricity angle
        t = coarse
        if c >= cos_in:  # noqa: SIM114 - the fovea and the band are the policy's two cases
            t = 0
        elif c > cos_out and level_in[i] == 0:    # transition band: keep fine particles fine
            t = 0
        target_out[i] = t


def fovea_levels(n: int, x, level_in, target_out, eye, direction, fovea_deg: float, band_deg: float,
                 n_levels: int) -> None:
    """Target levels: 0 within ``fovea_deg`` of the gaze, N-1 beyond ``fovea_deg + band_deg``."""
    d = np.asarray(direction, np.float64)
    d = d / np.linalg.norm(d)
    if n > 0:
        _kernel_fovea_levels(n, math.cos(math.radians(fovea_deg)), math.cos(math.radians(fovea_deg + band_deg)),
                             n_levels - 1, *np.asarray(eye, np.float32), *d.astype(np.float32), x, level_in,
                             target_out)


def fovea_levels_np(x, level_in, eye, direction, fovea_deg, band_deg, n_levels):
    """numpy twin (tests)."""
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    v = np.asarray(x, float) - eye
    c = v @ d / np.maximum(np.linalg.norm(v, axis=1), 1e-12)
    t = np.full(len(v), n_levels - 1, np.int32)
    t[c >= math.cos(math.radians(fovea_deg))] = 0
    band = (c > math.cos(math.radians(fovea_deg + band_deg))) & (np.asarray(level_in) == 0)
    t[band] = 0
    return t


@ti.kernel
def _kernel_hysteresis(n: ti.i32, n_levels: ti.i32, margin: ti.f32, s: ti.template(), level_in: ti.template(),
                       target_out: ti.template()):
    for i in range(n):
        q = n_levels * (1.0 - s[i])                # Eq. 9 before the floor
        cur = level_in[i]
        t = ti.min(ti.max(ti.cast(ti.floor(q), ti.i32), 0), n_levels - 1)
        if t > cur:
            # coarsen only when q has cleared the next level's boundary by `margin` levels
            t = cur
            if q >= cur + 1 + margin:
                t = ti.min(ti.max(ti.cast(ti.floor(q - margin), ti.i32), cur), n_levels - 1)
        target_out[i] = t


def hysteresis_levels(n: int, n_levels: int, margin: float, s, level_in, target_out) -> None:
    """Eq. 9 with hysteresis: refine as soon as l = floor(N (1 - s)) is finer than the current
    level, coarsen only once N (1 - s) exceeds the boundary by ``margin`` levels, so that a
    saliency hovering near a level boundary does not split and merge a particle every frame
    (docs/decisions/adaptivity-hysteresis.md)."""
    if n > 0:
        _kernel_hysteresis(n, n_levels, margin, s, level_in, target_out)
