"""Multi-level particles (§3.3): Alg. 1 split, Alg. 2 merge with rollback, compaction.

Usage, once per frame before the solver::

    ad = Adaptivity(particles, table, AdaptivityConfig(seed=1), capacity=8 * n_star)
    stats = ad.update(target_levels, particles.n)   # target: i32 field or array, shape (n,)

The history is registered in ``particles.fields`` (docs/decisions/field-registry.md), so the
solver's sort moves it; code that permutes the particle arrays itself calls
``ad.reorder(order, n)``, or the history is remapped by pid on the host.
"""
from .config import AdaptivityConfig
from .split_merge import SINCE_MAX, Adaptivity

__all__ = ["Adaptivity", "AdaptivityConfig", "SINCE_MAX"]
