"""The one wall-clock timer helper for per-phase timings (milliseconds).

``ms_since(t0)`` is the time since a ``time.perf_counter()`` reading; a :class:`PhaseTimer` keeps
the time of named phases, each lap measured from the previous one. Device work is asynchronous,
so pass ``sync=ti.sync`` where the phases launch Taichi kernels.
"""
from __future__ import annotations

import time
from collections.abc import Callable


def ms_since(t0: float) -> float:
    """Milliseconds since ``t0`` (a ``time.perf_counter()`` value)."""
    return (time.perf_counter() - t0) * 1e3


class PhaseTimer:
    """Per-phase wall time (ms): ``lap(name)`` adds the time since the previous lap (or since
    construction / :meth:`restart`) to ``times[name]``. ``sync`` runs before each reading; with
    ``enabled=False`` laps cost nothing and record nothing."""

    def __init__(self, sync: Callable[[], None] | None = None, enabled: bool = True):
        self.sync = sync
        self.enabled = enabled
        self.times: dict[str, float] = {}
        self._t = time.perf_counter()

    def restart(self) -> None:
        """Start the next lap now (the time since the last lap is not counted)."""
        if self.enabled and self.sync is not None:
            self.sync()
        self._t = time.perf_counter()

    def lap(self, name: str) -> float:
        """Add the time since the previous lap to phase ``name``; returns that lap's ms."""
        if not self.enabled:
            return 0.0
        if self.sync is not None:
            self.sync()
        t = time.perf_counter()
        ms = (t - self._t) * 1e3
        self.times[name] = self.times.get(name, 0.0) + ms
        self._t = t
        return ms
