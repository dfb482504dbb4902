"""Particle storage: struct-of-arrays Taichi fields of fixed capacity with a live count.

Multi-level particles (§3.3, Eq. 10): level l has radius r_l = 2^(l/3) r*, mass m_l = 2^l m*
and support radius h_l = support_factor * r_l. Level 0 is the finest. Every particle carries
its own m, r, h so that pair terms can use the symmetric h_ij = (h_i + h_j)/2.
"""

from dataclasses import dataclass

import numpy as np
import taichi as ti


@dataclass(frozen=True)
class LevelTable:
    """Per-level geometry: spacing dx, radius r = dx/2, mass m = ρ0 dx^3, support h."""

    n_levels: int
    r_star: float
    rest_density: float
    support_factor: float

    @classmethod
    def from_baseline(cls, reference_volume: float, n_star: int, n_levels: int, rest_density: float,
                      support_factor: float) -> "LevelTable":
        """n* particles of the coarsest level (l = N-1) fill ``reference_volume`` (§5.2.1)."""
        dx_coarse = (reference_volume / n_star) ** (1.0 / 3.0)
        dx0 = dx_coarse / 2.0 ** ((n_levels - 1) / 3.0)
        return cls(n_levels, dx0 / 2.0, rest_density, support_factor)

    def radius(self, level) -> np.ndarray:
        return self.r_star * 2.0 ** (np.asarray(level, dtype=np.float64) / 3.0)  # Eq. 10

    def spacing(self, level) -> np.ndarray:
        return 2.0 * self.radius(level)

    def mass(self, level) -> np.ndarray:
        return self.m_star * 2.0 ** np.asarray(level, dtype=np.float64)

    def support(self, level) -> np.ndarray:
        return self.support_factor * self.radius(level)

    @property
    def m_star(self) -> float:
        return self.rest_density * (2.0 * self.r_star) ** 3

    def as_dict(self) -> dict:
        lv = np.arange(self.n_levels)
        return {"r": self.radius(lv).tolist(), "m": self.mass(lv).tolist(), "h": self.support(lv).tolist(),
                "dx": self.spacing(lv).tolist()}


@ti.data_oriented
class Particles:
    """Fixed-capacity SoA particle arrays; ``n`` (host int) is the live count.

    Fields: x, v (m, m/s), m (kg), r, h (m), level, pid (persistent id). Solver scratch lives in
    the solver, not here (docs/conventions.md 3).
    """

    def __init__(self, capacity: int):
        self.capacity = int(capacity)
        c = self.capacity
        self.x = ti.Vector.field(3, ti.f32, c)
        self.v = ti.Vector.field(3, ti.f32, c)
        self.m = ti.field(ti.f32, c)
        self.r = ti.field(ti.f32, c)
        self.h = ti.field(ti.f32, c)
        self.level = ti.field(ti.i32, c)
        self.pid = ti.field(ti.i32, c)
        self.n = 0
        self.next_pid = 0

    # ------------------------------------------------------------------ host access
    def set(self, x: np.ndarray, v: np.ndarray, level: np.ndarray, table: LevelTable) -> None:
        """Replace the contents with ``len(x)`` particles at the given levels."""
        n = len(x)
        if n > self.capacity:
            raise ValueError(f"{n} particles exceed the capacity {self.capacity}")
        level = np.asarray(level, dtype=np.int32)
        pad = self.capacity - n

        def full(a, dtype):
            a = np.asarray(a, dtype=dtype)
            return np.concatenate([a, np.zeros((pad,) + a.shape[1:], dtype)]) if pad else a

        self.x.from_numpy(full(x, np.float32))
        self.v.from_numpy(full(v, np.float32))
        self.m.from_numpy(full(table.mass(level), np.float32))
        self.r.from_numpy(full(table.radius(level), np.float32))
        self.h.from_numpy(full(table.support(level), np.float32))
        self.level.from_numpy(full(level, np.int32))
        self.pid.from_numpy(full(np.arange(n, dtype=np.int32), np.int32))
        self.n = n
        self.next_pid = n

    def numpy(self) -> dict[str, np.ndarray]:
        """Copies of the live particles: x (n,3), v (n,3), m, r, h, level, pid (n,)."""
        n = self.n
        return {"x": self.x.to_numpy()[:n], "v": self.v.to_numpy()[:n], "m": self.m.to_numpy()[:n],
                "r": self.r.to_numpy()[:n], "h": self.h.to_numpy()[:n],
                "level": self.level.to_numpy()[:n], "pid": self.pid.to_numpy()[:n]}
