"""The coarse grids of §4.3: per level l the mean velocity V(l, x), and the kinetic energy E_k(x).

A uniform grid of ``dims`` cells over the domain (10 x 10 x 10 by default). ``splat`` is Alg. 3's
downsample (l. 4-5, 13, 17): V(l, c) = Σ m_i v_i / Σ m_i over the solved particles of level l in
cell c (all particles when ``solved_only`` is 0), V(c) the same over every level, E_k(c) =
Σ ½ m_i |v_i|² over every particle. ``sample`` is the upsample (l. 15): trilinear interpolation
between cell centres, over the corner cells that hold level-l data (weights renormalised, so a
uniform field is reproduced exactly up to f32 rounding); the all-level V where no corner has
level-l data; ``ok = 0`` where no corner has any.
"""

import numpy as np
import taichi as ti


@ti.data_oriented
class CoarseGrid:
    def __init__(self, lo, hi, dims=(10, 10, 10), n_levels: int = 4):
        self.lo = np.asarray(lo, np.float64)
        self.hi = np.asarray(hi, np.float64)
        self.dims = tuple(int(d) for d in dims)
        self.n_levels = int(n_levels)
        self.cell = (self.hi - self.lo) / np.asarray(self.dims, np.float64)
        nc = int(np.prod(self.dims))
        L = self.n_levels
        self.msum = ti.field(ti.f32, (L, nc))
        self.psum = ti.Vector.field(3, ti.f32, (L, nc))
        self.V = ti.Vector.field(3, ti.f32, (L, nc))
        self.has = ti.field(ti.i32, (L, nc))
        self.mall = ti.field(ti.f32, nc)
        self.pall = ti.Vector.field(3, ti.f32, nc)
        self.Vall = ti.Vector.field(3, ti.f32, nc)
        self.has_all = ti.field(ti.i32, nc)
        self.Ek = ti.field(ti.f32, nc)
        self._geo = ti.Vector.field(3, ti.f32, 2)       # lo, 1 / cell
        self._geo.from_numpy(np.stack([self.lo, 1.0 / self.cell]).astype(np.float32))
        self._gx, self._gy, self._gz = self.dims
        self._serial = ti.lang.impl.current_cfg().arch in (ti.x64, ti.arm64)

    @ti.func
    def _cell_of(self, x):
        u = (x - self._geo[0]) * self._geo[1]
        cx = ti.min(ti.max(ti.cast(ti.floor(u[0]), ti.i32), 0), self._gx - 1)
        cy = ti.min(ti.max(ti.cast(ti.floor(u[1]), ti.i32), 0), self._gy - 1)
        cz = ti.min(ti.max(ti.cast(ti.floor(u[2]), ti.i32), 0), self._gz - 1)
        return (cz * self._gy + cy) * self._gx + cx

    def splat(self, n: int, x, v, m, level, active, solved_only: int = 1) -> None:
        """Downsample: V(l, .) and V(.) from the particles with active != 0 (all if solved_only
        is 0), E_k from every particle."""
        self._k_splat(n, x, v, m, level, active, int(solved_only))

    @ti.kernel
    def _k_splat(self, n: ti.i32, x: ti.template(), v: ti.template(), m: ti.template(), level: ti.template(),
                 active: ti.template(), solved_only: ti.i32):
        for l, c in self.msum:
            self.msum[l, c] = 0.0
            self.psum[l, c] = ti.Vector([0.0, 0.0, 0.0])
        for c in self.mall:
            self.mall[c] = 0.0
            self.pall[c] = ti.Vector([0.0, 0.0, 0.0])
            self.Ek[c] = 0.0
        # the sums in particle order on the CPU: parallel float atomics add in a different order
        # each run, and the unsolved particles read these sums (a run's bits, tests/test_state.py)
        ti.loop_config(serialize=self._serial)
        for i in range(n):
            c = self._cell_of(x[i])
            mi = m[i]
            vi = v[i]
            self.Ek[c] += 0.5 * mi * vi.dot(vi)
            if solved_only == 0 or active[i] != 0:
                l = level[i]
                self.msum[l, c] += mi
                self.psum[l, c] += mi * vi
                self.mall[c] += mi
                self.pall[c] += mi * vi
        for l, c in self.msum:
            ms = self.msum[l, c]
            self.has[l, c] = 0
            if ms > 0.0:
                self.V[l, c] = self.psum[l, c] / ms
                self.has[l, c] = 1
        for c in self.mall:
            self.has_all[c] = 0
            if self.mall[c] > 0.0:
                self.Vall[c] = self.pall[c] / self.mall[c]
                self.has_all[c] = 1

    @ti.func
    def _lower_corner(self, x):
        """Trilinear setup between cell centres: the lower corner cell and the fractions."""
        u = (x - self._geo[0]) * self._geo[1] - 0.5
        i0 = ti.Vector([0, 0, 0])
        f = ti.Vector([0.0, 0.0, 0.0])
        for k in ti.static(range(3)):
            fl = ti.floor(u[k])
            i0[k] = ti.cast(fl, ti.i32)
            f[k] = ti.min(ti.max(u[k] - fl, 0.0), 1.0)
        return i0, f

    @ti.func
    def _corner(self, i0, f, dx, dy, dz):
        """Flat index (clamped to the grid) and trilinear weight of corner (dx, dy, dz)."""
        cx = ti.min(ti.max(i0[0] + dx, 0), self._gx - 1)
        cy = ti.min(ti.max(i0[1] + dy, 0), self._gy - 1)
        cz = ti.min(ti.max(i0[2] + dz, 0), self._gz - 1)
        w = (dx * f[0] + (1 - dx) * (1.0 - f[0])) * (dy * f[1] + (1 - dy) * (1.0 - f[1])) \
            * (dz * f[2] + (1 - dz) * (1.0 - f[2]))
        return (cz * self._gy + cy) * self._gx + cx, w

    @ti.func
    def sample(self, x, l):
        """Upsample: (velocity, ok) at x for level l (trilinear between cell centres)."""
        i0, f = self._lower_corner(x)
        acc = ti.Vector([0.0, 0.0, 0.0])
        wsum = 0.0
        acc_all = ti.Vector([0.0, 0.0, 0.0])
        wsum_all = 0.0
        for dz, dy, dx in ti.static(ti.ndrange(2, 2, 2)):
            c, w = self._corner(i0, f, dx, dy, dz)
            if self.has[l, c] != 0:
                acc += w * self.V[l, c]
                wsum += w
            if self.has_all[c] != 0:
                acc_all += w * self.Vall[c]
                wsum_all += w
        out = ti.Vector([0.0, 0.0, 0.0])
        ok = 0
        if wsum > 1e-12:
            out = acc / wsum
            ok = 1
        elif wsum_all > 1e-12:
            out = acc_all / wsum_all
            ok = 1
        return out, ok

    @ti.func
    def sample_confident(self, x, l, m_min):
        """Upsample for a particle that keeps its own velocity where the grid knows too little:
        (V, beta) with V the trilinear mean of the corner cells weighted by w_c q_c, where
        q_c = min(1, M_c / m_min) is how much of a flow average cell c's solved mass M_c makes,
        and beta in [0, 1] the share of the grid in the particle's new velocity: Σ w_c q_c over
        all solved mass, of which level l's mean takes its own Σ w_c q_c and the all-level mean
        the rest (docs/decisions/temporal-substeps.md).
        A cell holding one solved particle is that particle's velocity, not the flow's: an
        unsolved neighbour that took it whole followed it, and the two pushed each other to
        43 m/s (faucet, n* = 250)."""
        i0, f = self._lower_corner(x)
        acc = ti.Vector([0.0, 0.0, 0.0])
        bl = 0.0
        acc_all = ti.Vector([0.0, 0.0, 0.0])
        ba = 0.0
        for dz, dy, dx in ti.static(ti.ndrange(2, 2, 2)):
            c, w = self._corner(i0, f, dx, dy, dz)
            if self.has[l, c] != 0:
                q = w * ti.min(1.0, self.msum[l, c] / m_min)
                acc += q * self.V[l, c]
                bl += q
            if self.has_all[c] != 0:
                q = w * ti.min(1.0, self.mall[c] / m_min)
                acc_all += q * self.Vall[c]
                ba += q
        # the share beta is the confidence of all the solved mass (the level's is part of it); of
        # it, level l's own mean takes bl and the all-level mean the rest
        beta = ti.max(ba, bl)
        out = ti.Vector([0.0, 0.0, 0.0])
        if beta > 1e-12:
            if bl > 1e-12:
                out += acc                       # bl * (acc / bl)
            if beta > bl:
                out += (beta - bl) * (acc_all / ba)
            out /= beta
        return out, beta

    @ti.kernel
    def _k_sample(self, n: ti.i32, x: ti.types.ndarray(), lv: ti.types.ndarray(), out: ti.types.ndarray(),
                  ok: ti.types.ndarray()):
        for i in range(n):
            p = ti.Vector([x[i, 0], x[i, 1], x[i, 2]])
            v, good = self.sample(p, lv[i])
            for k in ti.static(range(3)):
                out[i, k] = v[k]
            ok[i] = good

    def sample_numpy(self, x: np.ndarray, level: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Host access to :meth:`sample` (tests, plots): velocities (n, 3) and ok (n,)."""
        x = np.ascontiguousarray(x, np.float32).reshape(-1, 3)
        lv = np.ascontiguousarray(level, np.int32).reshape(-1)
        out = np.zeros((len(x), 3), np.float32)
        ok = np.zeros(len(x), np.int32)
        if len(x):
            self._k_sample(len(x), x, lv, out, ok)
        return out, ok

    @ti.kernel
    def _k_sample_confident(self, n: ti.i32, x: ti.types.ndarray(), lv: ti.types.ndarray(), mmin: ti.types.ndarray(),
                            out: ti.types.ndarray(), beta: ti.types.ndarray()):
        for i in range(n):
            p = ti.Vector([x[i, 0], x[i, 1], x[i, 2]])
            v, b = self.sample_confident(p, lv[i], mmin[i])
            for k in ti.static(range(3)):
                out[i, k] = v[k]
            beta[i] = b

    def sample_confident_numpy(self, x: np.ndarray, level: np.ndarray, m_min) -> tuple[np.ndarray, np.ndarray]:
        """Host access to :meth:`sample_confident` (tests): V (n, 3) and beta (n,)."""
        x = np.ascontiguousarray(x, np.float32).reshape(-1, 3)
        lv = np.ascontiguousarray(level, np.int32).reshape(-1)
        mm = np.ascontiguousarray(np.broadcast_to(np.asarray(m_min, np.float32), lv.shape))
        out = np.zeros((len(x), 3), np.float32)
        beta = np.zeros(len(x), np.float32)
        if len(x):
            self._k_sample_confident(len(x), x, lv, mm, out, beta)
        return out, beta

    def numpy(self) -> dict[str, np.ndarray]:
        """V (L, gz, gy, gx, 3), has (L, gz, gy, gx), Vall, has_all, Ek (gz, gy, gx): z-major."""
        gx, gy, gz = self.dims
        L = self.n_levels
        return {"V": self.V.to_numpy().reshape(L, gz, gy, gx, 3), "has": self.has.to_numpy().reshape(L, gz, gy, gx),
                "Vall": self.Vall.to_numpy().reshape(gz, gy, gx, 3), "has_all": self.has_all.to_numpy().reshape(gz, gy, gx),
                "Ek": self.Ek.to_numpy().reshape(gz, gy, gx)}

    def cell_index(self, x: np.ndarray) -> np.ndarray:
        """Flat cell index (z-major, as the fields) of positions x (n, 3), on the host."""
        u = np.floor((np.asarray(x, np.float64) - self.lo) / self.cell).astype(np.int64)
        u = np.clip(u, 0, np.asarray(self.dims) - 1)
        return (u[:, 2] * self.dims[1] + u[:, 1]) * self.dims[0] + u[:, 0]
