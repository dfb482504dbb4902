"""The mean over seeds and its confidence interval (docs/decisions/eval-seeds.md)."""
from __future__ import annotations

import math


def _value(v) -> float | None:
    if v is None or isinstance(v, bool):
        return None
    try:
        v = float(v)
    except (TypeError, ValueError):
        return None
    return v if math.isfinite(v) else None


def mean_ci(values, level: float = 0.95) -> tuple[float | None, float | None, float | None]:
    """(mean, ci_low, ci_high) of per-seed ``values``: the two-sided ``level`` interval of the mean
    from Student's t with k - 1 degrees of freedom, mean ± t s / sqrt(k) (s: the sample standard
    deviation). One value: its mean and no interval (None, None); never an invented one. Any
    missing or non-finite value: all three None (the cell has no value)."""
    xs = [_value(v) for v in values]
    if not xs or any(x is None for x in xs):
        return None, None, None
    k = len(xs)
    mean = math.fsum(xs) / k
    if k < 2:
        return mean, None, None
    from scipy.stats import t
    s = math.sqrt(math.fsum((x - mean) ** 2 for x in xs) / (k - 1))
    half = float(t.ppf(0.5 + level / 2, k - 1)) * s / math.sqrt(k)
    return mean, mean - half, mean + half
