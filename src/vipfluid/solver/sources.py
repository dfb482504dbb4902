"""Emitters (jets, faucet nozzles) and initial fluid blocks: where particles come from."""
from __future__ import annotations

import logging
import math

import numpy as np

log = logging.getLogger("vipfluid")


def fill_box(lo, hi, dx: float, rng: np.random.Generator, jitter: float) -> np.ndarray:
    """Cubic lattice of spacing dx inside the box [lo, hi], centred, seeded jitter.

    Every centre lies at least dx/2 inside the box, so a block against a wall starts at the
    wall's rest distance (a centre on the wall would start 50 % over-dense there)."""
    lo = np.asarray(lo, np.float64); hi = np.asarray(hi, np.float64)
    counts = np.maximum(np.floor((hi - lo) / dx + 1e-6).astype(int), 1)
    start = lo + 0.5 * ((hi - lo) - counts * dx)
    axes = [start[a] + (np.arange(counts[a]) + 0.5) * dx for a in range(3)]
    p = np.stack(np.meshgrid(*axes, indexing="ij"), -1).reshape(-1, 3)
    if jitter > 0:
        p += rng.uniform(-jitter * dx, jitter * dx, p.shape)
    return p


def disc_points(direction, radius: float, dx: float) -> np.ndarray:
    """Square-lattice points of spacing dx in the disc of ``radius`` perpendicular to ``direction``."""
    d = np.asarray(direction, np.float64); d = d / np.linalg.norm(d)
    a = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(d, a); u /= np.linalg.norm(u)
    w = np.cross(d, u)
    k = int(math.ceil(radius / dx)) + 1
    pts = []
    for i in range(-k, k + 1):
        for j in range(-k, k + 1):
            # offset half a cell when that packs the disc better (even count across)
            if (i * dx) ** 2 + (j * dx) ** 2 <= radius * radius:
                pts.append(i * dx * u + j * dx * w)
    if not pts:
        pts = [np.zeros(3)]
    return np.asarray(pts)


class EmitterState:
    """Emits one disc layer each time the inflow has advanced one layer spacing.

    The layer spacing is k dx^3 / (π R^2) for a disc of k particles, so the emitted volume
    rate equals the nozzle's π R^2 speed exactly even when the disc is coarse (a nozzle a few
    particles wide would otherwise emit up to 50 % too much or too little).

    ``levels`` ({level: dx}) gives the emitter one disc per level (adaptive methods): it emits at
    ``level``, and :meth:`set_level` switches the disc, keeping the fraction of the layer
    already travelled, so the volume rate stays exact across a switch. The discs lie one after
    the other in the solver's disc buffer from ``offset`` on (:meth:`all_discs`)."""

    def __init__(self, spec, dx: float, level: int, offset: int, levels: dict | None = None):
        self.spec = spec
        self.dir = np.asarray(spec.direction, np.float64) / np.linalg.norm(spec.direction)
        self._discs: dict[int, tuple[np.ndarray, int, float]] = {}
        off = offset
        for lv, d in sorted((levels or {level: dx}).items()):
            disc = disc_points(self.dir, spec.radius, d)
            self._discs[int(lv)] = (disc, off, len(disc) * d**3 / (math.pi * spec.radius**2))
            off += len(disc)
        self.size = off - offset          # disc slots used in the buffer
        self.level = int(level)
        self.travel = self.dx  # emit the first layer at the start time
        self.emitted = 0
        self.refused = 0
        self.recent: list[tuple[int, int]] = []   # (first pid, count) of the last layers emitted

    @property
    def disc(self) -> np.ndarray:
        return self._discs[self.level][0]

    @property
    def offset(self) -> int:
        return self._discs[self.level][1]

    @property
    def dx(self) -> float:
        """Layer spacing (m) at the current level."""
        return self._discs[self.level][2]

    @property
    def levels(self) -> list[int]:
        return sorted(self._discs)

    def all_discs(self) -> np.ndarray:
        return np.concatenate([self._discs[lv][0] for lv in self.levels])

    def set_level(self, level: int) -> None:
        level = int(min(max(level, self.levels[0]), self.levels[-1]))
        if level != self.level:
            frac = self.travel / self.dx
            self.level = level
            self.travel = frac * self.dx

    def layers_due(self, t: float, dt: float) -> list[float]:
        """Offsets along the direction of the layers to emit in the substep [t, t+dt)."""
        s = self.spec
        if t + dt <= s.start or t >= s.stop:
            return []
        self.travel += s.speed * dt
        out = []
        while self.travel >= self.dx:
            self.travel -= self.dx
            out.append(self.travel)  # distance the layer has moved since it left the nozzle
        return out
