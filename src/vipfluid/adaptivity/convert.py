"""Convert a particle set to coarser levels on the host: the evaluation's checkpoint conversion
(§5.2.1, "a static checkpoint frame of the HiRes run is converted into each method's particle
set").

Level by level, particles whose target is coarser than their level are paired with their mutual
nearest same-level neighbour within the merge distance (twice the diameter of the merged particle),
round after round, and each pair merges at its centre of mass with the mean momentum (Alg. 2's
merge without its rollbacks). Mass is exact (levels keep m_l = 2^l m*), momentum is kept to
float rounding.

A mutual-nearest matching leaves particles whose neighbours have all been paired: 3-5 % of the mass
of a HiRes frame converted to LoRes, most of them inside the bulk (docs/decisions/eval-conversion.md).
Kept at their level they are fine particles among coarse ones, which costs the compared frame 1.4-3
dB. So the merge distance then doubles, round after round, up to ``reach`` times the radius of the
particle's target (8: about two smoothing lengths of that level, the detail it cannot resolve
anyway); only a particle with no same-level partner within that stays finer.
"""
from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree


def _mutual_nearest(x: np.ndarray, radius: float, rounds: int = 16) -> np.ndarray:
    """(k, 2) disjoint index pairs: mutual nearest neighbours within ``radius``, repeated on the
    particles still unpaired."""
    free = np.arange(len(x))
    out = []
    for _ in range(rounds):
        if len(free) < 2:
            break
        d, j = cKDTree(x[free]).query(x[free], k=2, distance_upper_bound=radius)
        nb = j[:, 1]
        ok = np.isfinite(d[:, 1])
        i = np.flatnonzero(ok)
        mutual = i[(nb[i] < len(free)) & (nb[np.minimum(nb[i], len(free) - 1)] == i) & (i < nb[i])]
        if len(mutual) == 0:
            break
        out.append(np.stack([free[mutual], free[nb[mutual]]], axis=1))
        taken = np.zeros(len(free), bool)
        taken[mutual] = taken[nb[mutual]] = True
        free = free[~taken]
    return np.concatenate(out) if out else np.zeros((0, 2), np.int64)


def coarsen(x, v, level, target, radius, reach: float = 8.0, merged: bool = False):
    """Merge particles towards ``target`` (an int, or one per particle); ``radius(l)`` is the
    particle radius of level l; ``reach``: the largest merge distance in radii of the particle's
    target (0: only the first distance, twice the merged diameter, as before the leftovers were
    paired). Returns (x, v, level), float64 positions and velocities, and with ``merged`` also
    a bool array: the particles a merge made."""
    x = np.asarray(x, np.float64).copy()
    v = np.asarray(v, np.float64).copy()
    level = np.asarray(level, np.int64).copy()
    target = np.broadcast_to(np.asarray(target, np.int64), level.shape).copy()
    made = np.zeros(len(level), bool)
    if len(level) == 0:
        return (x, v, level, made) if merged else (x, v, level)
    r = np.array([float(radius(k)) for k in range(int(target.max()) + 1)])
    for L in range(int(level.min()), int(target.max())):
        dist = 4.0 * r[L + 1]
        far = max(reach * r[int(target[(level == L) & (target > L)].max(initial=L))], dist)
        while True:
            # past the first distance, a particle is paired only within reach radii of its own target
            idx = np.flatnonzero((level == L) & (target > L) & ((dist <= 4.0 * r[L + 1]) | (reach * r[target] >= dist)))
            if len(idx) < 2:
                break
            pairs = idx[_mutual_nearest(x[idx], dist)]
            if len(pairs):
                i, j = pairs[:, 0], pairs[:, 1]
                x[i] = 0.5 * (x[i] + x[j])          # equal masses: the centre of mass
                v[i] = 0.5 * (v[i] + v[j])          # and the mean momentum
                level[i] = L + 1
                target[i] = np.maximum(target[i], target[j])
                made[i] = True
                keep = np.ones(len(x), bool)
                keep[j] = False
                x, v, level, target, made = x[keep], v[keep], level[keep], target[keep], made[keep]
            if dist >= far:
                break
            dist = min(2.0 * dist, far)                # the leftovers: a longer merge distance
    return (x, v, level, made) if merged else (x, v, level)
