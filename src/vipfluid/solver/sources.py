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


# a layer spacing below this fraction of the particle spacing makes consecutive layers overlap:
# the solver then pushes them apart within one substep (up to 30 m/s at n* = 250 on jet-impact,
# docs/decisions/emitters.md), so such a disc is not used
MIN_LAYER_RATIO = 0.8
PACKINGS = ((0.0, 0.0), (0.5, 0.0), (0.5, 0.5))    # lattice offsets (in dx) tried for a disc


def disc_points(direction, radius: float, dx: float, offset=(0.0, 0.0)) -> np.ndarray:
    """Square-lattice points of spacing dx in the disc of ``radius`` perpendicular to ``direction``,
    the lattice shifted by ``offset`` (in units of dx) from the disc's centre."""
    d = np.asarray(direction, np.float64); d = d / np.linalg.norm(d)
    a = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    u = np.cross(d, a); u /= np.linalg.norm(u)
    w = np.cross(d, u)
    k = int(math.ceil(radius / dx)) + 1
    ou, ow = offset
    pts = []
    for i in range(-k, k + 1):
        for j in range(-k, k + 1):
            a_, b_ = (i + ou) * dx, (j + ow) * dx
            if a_ * a_ + b_ * b_ <= radius * radius:
                pts.append(a_ * u + b_ * w)
    if not pts:
        pts = [np.zeros(3)]
    return np.asarray(pts)


def layer_spacing(k: int, dx: float, radius: float) -> float:
    """Distance between layers of a k-point disc that emits exactly the nozzle's volume rate."""
    return k * dx**3 / (math.pi * radius**2)


def best_disc(direction, radius: float, dx: float) -> tuple[np.ndarray, float]:
    """The disc of spacing ``dx`` for a nozzle of ``radius``, and its layer spacing.

    Among the centred and the half-shifted lattices (PACKINGS), the one whose layers lie at least
    dx apart, nearest dx (no layer overlaps the one before: nothing for the solver to push apart,
    whose push Δx/dt grows as the substep shrinks, docs/decisions/solver-timestep.md); if none
    does, the one nearest dx among those at least MIN_LAYER_RATIO dx apart. If none qualifies the
    centred one is returned and the caller decides (``layer_spacing`` / dx < MIN_LAYER_RATIO)."""
    cands = []
    for off in PACKINGS:
        disc = disc_points(direction, radius, dx, off)
        cands.append((disc, layer_spacing(len(disc), dx, radius)))
    for floor in (1.0 - 1e-9, MIN_LAYER_RATIO):
        ok = [c for c in cands if c[1] >= floor * dx]
        if ok:
            return min(ok, key=lambda c: abs(c[1] / dx - 1.0))
    return cands[0]


class EmitterState:
    """Emits one disc layer each time the inflow has advanced one layer spacing.

    The layer spacing is k dx^3 / (π R^2) for a disc of k particles, so the emitted volume
    rate equals the nozzle's π R^2 speed exactly even when the disc is coarse (a nozzle a few
    particles wide would otherwise emit up to 50 % too much or too little).

    ``levels`` ({level: dx}) gives the emitter one disc per level (adaptive methods): it emits at
    ``level``, and :meth:`set_level` switches the disc; the first layer after a switch leaves
    once the last one is their mean particle spacing away. A level whose disc's
    layers would overlap (spacing < MIN_LAYER_RATIO dx: a nozzle narrower than about two of its
    particles) is not emitted at: the next finer one is (``skipped`` lists them). The discs lie one after
    the other in the solver's disc buffer from ``offset`` on (:meth:`all_discs`)."""

    def __init__(self, spec, dx: float, level: int, offset: int, levels: dict | None = None):
        self.spec = spec
        self.dir = np.asarray(spec.direction, np.float64) / np.linalg.norm(spec.direction)
        self._discs: dict[int, tuple[np.ndarray, int, float, float]] = {}
        cands = {int(lv): best_disc(self.dir, spec.radius, d) + (d,) for lv, d in sorted((levels or {level: dx}).items())}
        # a level whose layers would overlap is not emitted at (the adaptivity coarsens later);
        # if every level would, the finest is kept and the run says so
        ok = [lv for lv, (_, sp, d) in cands.items() if sp >= MIN_LAYER_RATIO * d] or [min(cands)]
        self.skipped = sorted(set(cands) - set(ok))
        off = offset
        for lv in ok:
            disc, sp, d = cands[lv]
            if sp < MIN_LAYER_RATIO * d:
                log.warning("emitter at %s: the nozzle (radius %.3g m) is narrower than this level's particles "
                            "(spacing %.3g m); its layers overlap (%.2f dx apart), raise n* or the radius",
                            list(spec.center), spec.radius, d, sp / d)
            self._discs[lv] = (disc, off, sp, d)     # points, buffer offset, layer spacing, particle spacing
            off += len(disc)
        self.size = off - offset          # disc slots used in the buffer
        self.level = self._allowed(level)
        self.travel = self.dx  # emit the first layer at the start time
        self.due = self.dx     # travel at which the next layer leaves (> dx once after a switch)
        self.emitted = 0
        self.refused = 0
        self.recent: list[tuple[int, int]] = []   # (first pid, count) of the last layers emitted

    _STATE = ("level", "travel", "due", "emitted", "refused")

    def state_dict(self) -> dict:
        return {**{k: getattr(self, k) for k in self._STATE}, "recent": [list(r) for r in self.recent]}

    def load_state_dict(self, d: dict) -> None:
        for k in self._STATE:
            setattr(self, k, d[k])
        self.recent = [tuple(int(v) for v in r) for r in d["recent"]]

    def _allowed(self, level: int) -> int:
        """The coarsest emitting level not coarser than ``level`` (else the finest there is)."""
        finer = [lv for lv in self._discs if lv <= level]
        return max(finer) if finer else min(self._discs)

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
        """Emit at ``level`` from the next layer on, or at the nearest finer level whose layers do
        not overlap (docs/decisions/emitters.md)."""
        level = self._allowed(int(level))
        if level != self.level:
            # travel stays the distance the last layer has moved (the old rule rescaled it by the
            # ratio of the layer spacings and could emit the new level's first layer into the
            # old one's last: a 2 -> 1 switch at n* = 250 sent such a pair off at 12 m/s); the
            # first layer of the new level leaves once the last one is their mean spacing away (no
            # overlap, best_disc), which emits up to that much less flow per switch than the nozzle's
            gap = 0.5 * (self._discs[self.level][3] + self._discs[level][3])
            self.level = level
            self.due = max(self.dx, gap)

    def layers_due(self, t: float, dt: float) -> list[float]:
        """Offsets along the direction of the layers to emit in the substep [t, t+dt)."""
        s = self.spec
        if t + dt <= s.start or t >= s.stop:
            return []
        self.travel += s.speed * dt
        out = []
        while self.travel >= self.due:
            self.travel -= self.due
            self.due = self.dx
            out.append(self.travel)  # distance the layer has moved since it left the nozzle
        return out
