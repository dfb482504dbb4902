"""Physical importance F_pim (Eq. 12-14) and the activation probabilities of Alg. 3 l. 8-9.

Everything here is on the host with numpy: the grids are small (10^3 cells x N levels), and the
per-particle part is a gather, a product and one quantile. Units (docs/decisions/temporal-importance.md):
gradients are differences per cell, every ratio is dimensionless.
"""
from __future__ import annotations

import numpy as np


def _grad_norm(f: np.ndarray) -> np.ndarray:
    """Frobenius norm of the per-cell gradient of a field (gz, gy, gx[, 3]) (central differences,
    one-sided at the faces; 0 along an axis of a single cell)."""
    comps = f[..., None] if f.ndim == 3 else f
    sq = np.zeros(comps.shape[:3])
    for axis in range(3):
        if comps.shape[axis] < 2:
            continue
        g = np.gradient(comps, axis=axis)
        sq += np.sum(g * g, axis=-1)
    return np.sqrt(sq)


def cell_importance(grids: dict, eps_v: float = 0.1, eps_e: float = 0.01) -> np.ndarray:
    """f_in + f_cr (Eq. 13 + 14) per level and cell, shape (L, gz, gy, gx); 0 in empty cells.

    grids: :meth:`CoarseGrid.numpy` (V, has, Vall, has_all, Ek). A level absent from a cell takes
    the cell's all-level velocity, so gradients across it stay finite.
    """
    V, has, Vall, has_all, Ek = (grids[k] for k in ("V", "has", "Vall", "has_all", "Ek"))
    L = V.shape[0]
    Vf = np.where(has[..., None] != 0, V, np.where(has_all[None, ..., None] != 0, Vall[None], 0.0)).astype(np.float64)
    speed = np.linalg.norm(Vf, axis=-1)
    # Eq. 13: intra-level variation, of the particle's level and of the sum over all levels
    vsum = np.sum(np.where(has[..., None] != 0, V, 0.0), axis=0).astype(np.float64)
    f_in = np.stack([_grad_norm(Vf[l]) for l in range(L)]) / (speed + eps_v) \
        + (_grad_norm(vsum) / (np.linalg.norm(vsum, axis=-1) + eps_v))[None]
    # Eq. 14: cross-level variation (central difference over levels) and the energy term
    dVdl = np.gradient(Vf, axis=0) if L > 1 else np.zeros_like(Vf)
    occupied = has_all != 0
    e_eps = eps_e * (float(Ek[occupied].mean()) if occupied.any() else 1.0) + 1e-30
    f_cr = np.linalg.norm(dVdl, axis=-1) / (speed + eps_v) + (_grad_norm(Ek.astype(np.float64)) / (Ek + e_eps))[None]
    return np.where(occupied[None], f_in + f_cr, 0.0)


def activation_probability(F: np.ndarray, beta: float, percentile: float = 0.95) -> np.ndarray:
    """Alg. 3 l. 8: p = beta + (1 - beta) normalize(F), normalize = F over its ``percentile``
    quantile, clamped to [0, 1] (all ones where F is 0 everywhere: nothing to rank by)."""
    F = np.asarray(F, np.float64)
    if F.size == 0:
        return F
    q = float(np.quantile(F, percentile))
    if not q > 0:
        q = float(F.max())
    norm = np.clip(F / q, 0.0, 1.0) if q > 0 else np.ones_like(F)
    return beta + (1.0 - beta) * norm


def importance(x, level, m, s, m_star: float, grid, cell_imp: np.ndarray) -> np.ndarray:
    """Eq. 12: F_pim = (m_i / m*) exp(s_i) (f_in + f_cr)(l_i, cell of x_i)."""
    c = grid.cell_index(x)
    flat = cell_imp.reshape(cell_imp.shape[0], -1)
    return (np.asarray(m, np.float64) / m_star) * np.exp(np.asarray(s, np.float64)) * flat[np.asarray(level), c]


def sample_active(p: np.ndarray, seed: int, frame: int) -> np.ndarray:
    """Alg. 3 l. 9: particle i is active with probability p_i; a generator seeded by (seed, frame)."""
    u = np.random.default_rng([int(seed), int(frame), 0x7453]).random(len(p))
    return u < p
