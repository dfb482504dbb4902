"""FovFluid's level policy (ref. [42], re-implemented from its description): two levels only,
the finest inside the fovea, the coarsest outside, with a transition band in which a particle
keeps its level (hysteresis, so particles at the fovea's edge do not split and merge every
frame). Eccentricity only: no physics, no distance (docs/decisions/fovfluid.md)."""
import math

import numpy as np
import taichi as ti


@ti.kernel
def _kernel_fovea_levels(n: ti.i32, cos_in: ti.f32, cos_out: ti.f32, th_in: ti.f32, th_out: ti.f32, graded: ti.i32,
                         coarse: ti.i32, ex: ti.f32, ey: ti.f32,
                         ez: ti.f32, gx: ti.f32, gy: ti.f32, gz: ti.f32, lead: ti.f32, x: ti.template(),
                         v: ti.template(), level_in: ti.template(), target_out: ti.template()):
    eye = ti.Vector([ex, ey, ez])
    g = ti.Vector([gx, gy, gz])
    for i in range(n):
        d = x[i] - eye
        c = d.dot(g) / ti.max(d.norm(), 1e-12)      # cos of the eccentricity angle
        if lead > 0.0:                              # or of where it will be (gaze lead)
            dl = d + lead * v[i]
            c = ti.max(c, dl.dot(g) / ti.max(dl.norm(), 1e-12))
        t = coarse
        if c >= cos_in:
            t = 0
        elif c > cos_out:                           # the transition band
            if graded != 0 and coarse >= 2:
                # graded: levels 1 .. N-2 from the fovea's edge out (so the level gap of one
                # level a neighbour falls outside the fovea); a finer particle keeps its level
                th = ti.acos(ti.min(ti.max(c, -1.0), 1.0))
                u = (th - th_in) / ti.max(th_out - th_in, 1e-9)
                lg = 1 + ti.cast(ti.floor(u * (coarse - 1)), ti.i32)
                t = ti.min(level_in[i], ti.min(ti.max(lg, 1), coarse - 1))
            elif level_in[i] == 0:                  # keep: fine particles stay fine
                t = 0
        target_out[i] = t


def fovea_levels(n: int, x, level_in, target_out, eye, direction, fovea_deg: float, band_deg: float,
                 n_levels: int, v=None, lead: float = 0.0, band: str = "graded") -> None:
    """Target levels: 0 within ``fovea_deg`` of the gaze, N-1 beyond ``fovea_deg + band_deg``; in
    the band (``band``) ``graded`` levels 1 .. N-2 outwards, or ``keep`` (level 0 stays, the
    rest N-1; docs/decisions/fovfluid.md);
    with ``lead`` (s) and velocities ``v``, at x or at x + v lead, whichever is nearer the gaze
    (docs/decisions/adaptivity-gaze-lead.md)."""
    d = np.asarray(direction, np.float64)
    d = d / np.linalg.norm(d)
    if n > 0:
        _kernel_fovea_levels(n, math.cos(math.radians(fovea_deg)), math.cos(math.radians(fovea_deg + band_deg)),
                             math.radians(fovea_deg), math.radians(fovea_deg + band_deg), int(band == "graded"),
                             n_levels - 1, *np.asarray(eye, np.float32), *d.astype(np.float32),
                             float(lead) if v is not None else 0.0, x, x if v is None else v, level_in, target_out)


def fovea_levels_np(x, level_in, eye, direction, fovea_deg, band_deg, n_levels, v=None, lead=0.0, band="graded"):
    """numpy twin (tests)."""
    d = np.asarray(direction, float) / np.linalg.norm(direction)
    r = np.asarray(x, float) - eye
    c = r @ d / np.maximum(np.linalg.norm(r, axis=1), 1e-12)
    if v is not None and lead > 0:
        rl = r + lead * np.asarray(v, float)
        c = np.maximum(c, rl @ d / np.maximum(np.linalg.norm(rl, axis=1), 1e-12))
    t = np.full(len(r), n_levels - 1, np.int32)
    t[c >= math.cos(math.radians(fovea_deg))] = 0
    level_in = np.asarray(level_in)
    inb = (c < math.cos(math.radians(fovea_deg))) & (c > math.cos(math.radians(fovea_deg + band_deg)))
    if band == "graded" and n_levels >= 3:
        u = (np.arccos(np.clip(c, -1, 1)) - math.radians(fovea_deg)) / max(math.radians(band_deg), 1e-9)
        g = np.clip(1 + np.floor(u * (n_levels - 2)).astype(np.int32), 1, n_levels - 2)
        t[inb] = np.minimum(level_in, g)[inb]
    else:
        t[inb & (level_in == 0)] = 0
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
