"""Convert a particle set to coarser levels on the host: the evaluation's checkpoint conversion
(§5.2.1, "a static checkpoint frame of the HiRes run is converted into each method's particle
set").

Level by level, particles whose target is coarser than their level are paired with their mutual
nearest same-level neighbour within the merge distance (twice the diameter of the merged particle),
round after round, and each pair merges at its centre of mass with the mean momentum (Alg. 2's
merge without its rollbacks). Mass is exact (levels keep m_l = 2^l m*), momentum is kept to
float rounding; particles that find no partner stay at their level.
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


def coarsen(x, v, level, target, radius) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Merge particles towards ``target`` (an int, or one per particle); ``radius(l)`` is the
    particle radius of level l. Returns (x, v, level), float64 positions and velocities."""
    x = np.asarray(x, np.float64).copy()
    v = np.asarray(v, np.float64).copy()
    level = np.asarray(level, np.int64).copy()
    target = np.broadcast_to(np.asarray(target, np.int64), level.shape).copy()
    for L in range(int(level.min()), int(target.max())):
        idx = np.flatnonzero((level == L) & (target > L))
        if len(idx) < 2:
            continue
        pairs = idx[_mutual_nearest(x[idx], 4.0 * float(radius(L + 1)))]
        if len(pairs) == 0:
            continue
        i, j = pairs[:, 0], pairs[:, 1]
        x[i] = 0.5 * (x[i] + x[j])          # equal masses: the centre of mass
        v[i] = 0.5 * (v[i] + v[j])          # and the mean momentum
        level[i] = L + 1
        target[i] = np.maximum(target[i], target[j])
        keep = np.ones(len(x), bool)
        keep[j] = False
        x, v, level, target = x[keep], v[keep], level[keep], target[keep]
    return x, v, level
