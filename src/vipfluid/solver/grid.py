"""Uniform-grid neighbour search with counting sort (spatial reordering) and neighbour lists.

The cell size is the largest support radius present divided by ``reach`` (2 by default), so
the (2 reach + 1)^3 cells around a particle hold every j within the pair reach max(h_ij, h_ji)
<= h_max (kernels.pair_reach_ti). Cells are linearised x-fastest, so the cells x-reach..x+reach of a row
are one contiguous range of the sorted arrays: a query scans (2 reach + 1)^2 ranges and skips
the rows that lie beyond h_max.

Determinism (docs/pitfalls.md): the scatter of the counting sort is serial on CPU (stable: the order
within a cell is the previous order), the scan is a blocked two-level scan that gives the
same integers on every backend. On GPUs the scatter uses atomics (``stable=False``).
"""

import math

import numpy as np
import taichi as ti

from .kernels import PAIR_EXP, pair_reach_np, pair_reach_ti
from .scan import SCAN_BLOCK, BlockScan


@ti.func
def query_cell(p, ox: ti.f32, oy: ti.f32, oz: ti.f32, inv: ti.f32, R: ti.template(), nx: ti.i32, ny: ti.i32,
               nz: ti.i32):
    """Fractional cell coordinates (fx, fy, fz) of p and its cell (ix, iy, iz), clamped so that
    the R cells on every side exist (the guard cells)."""
    fx = (p[0] - ox) * inv
    fy = (p[1] - oy) * inv
    fz = (p[2] - oz) * inv
    ix = ti.min(ti.max(ti.cast(ti.floor(fx), ti.i32), R), nx - 1 - R)
    iy = ti.min(ti.max(ti.cast(ti.floor(fy), ti.i32), R), ny - 1 - R)
    iz = ti.min(ti.max(ti.cast(ti.floor(fz), ti.i32), R), nz - 1 - R)
    return fx, fy, fz, ix, iy, iz


# for_all_in_reach's ``unroll``: the rows as a compile-time loop where the caller asks for it. False
# (set by backend.init under VIPFLUID_FAST_COMPILE, the test suite) makes every walk the runtime
# loop: the same cells in the same order, so the same bits (tests/test_grid.py), for shorter
# kernels to compile (the suite's time; docs/decisions/test-suite-time.md).
UNROLL_ROWS = True


@ti.func
def row_gap2(fy: ti.f32, fz: ti.f32, iy: ti.i32, iz: ti.i32, dy: ti.template(), dz: ti.template(), cs: ti.f32):
    """Squared distance (m^2) in y and z from a query point to the cell row (iy+dy, iz+dz): a
    row farther than the support holds no neighbour and is skipped."""
    gy = 0.0
    gz = 0.0
    if ti.static(dy > 0):
        gy = ti.max((iy + dy) - fy, 0.0) * cs
    if ti.static(dy < 0):
        gy = ti.max(fy - (iy + dy + 1), 0.0) * cs
    if ti.static(dz > 0):
        gz = ti.max((iz + dz) - fz, 0.0) * cs
    if ti.static(dz < 0):
        gz = ti.max(fz - (iz + dz + 1), 0.0) * cs
    return gy * gy + gz * gz


# the grid's cell geometry as kernels take it (origin, 1 / cell size, cells per axis, and the
# first slot of its cells in ``start``: 0, or a level's in level_lists.py's one array of all levels)
Cells = ti.types.struct(ox=ti.f32, oy=ti.f32, oz=ti.f32, inv=ti.f32, nx=ti.i32, ny=ti.i32, nz=ti.i32, base=ti.i32)


@ti.func
def for_all_neighbors(nbr: ti.template(), n_nbr: ti.template(), i, task: ti.template(), ret: ti.template()):
    """The one list walk (Genesis' ``for_all_neighbors``): ``task(i, j, ret)`` for every j of
    i's list (``nbr``, ``n_nbr``: a NeighborGrid's lists), in list order. ``ret``: the caller's
    struct of per-particle values and sums, which the task reads and updates."""
    for k in range(n_nbr[i]):
        task(i, nbr[i, k], ret)


@ti.func
def for_all_in_reach(p, reach, start: ti.template(), cg: ti.template(), R: ti.template(), unroll: ti.template(),
                     task: ti.template(), ret: ti.template(), data: ti.template()):
    """The one cell walk: ``task(s, ret, data)`` for every sorted slot s of the cells within
    ``reach`` (m, at most R cells) of p, rows (z, then y) in order and x ascending within a row
    (x-fastest cells: a row's cells are one range of slots). Rows and cells entirely beyond the
    reach are skipped; the task makes its own distance test. A point outside the grid (its cell
    clamped into the guard cells, where the sort clamps particles too) scans the whole (2R+1)^3
    cube. ``unroll``: the rows as a compile-time loop (R = reach cells) or a runtime one (the
    wide support's guard cells, few particles: unrolled, 49 rows only lengthen the compile), and
    only where ``UNROLL_ROWS`` is on (above).
    ``data``: a tuple of fields the task reads (kernel arguments it cannot capture)."""
    cs = 1.0 / cg.inv
    fx, fy, fz, ix, iy, iz = query_cell(p, cg.ox, cg.oy, cg.oz, cg.inv, R, cg.nx, cg.ny, cg.nz)
    r2 = reach * reach
    xlo = ti.max(ti.cast(ti.floor(fx - reach * cg.inv), ti.i32), ix - R)
    xhi = ti.min(ti.cast(ti.floor(fx + reach * cg.inv), ti.i32), ix + R)
    if (ti.cast(ti.floor(fx), ti.i32) != ix or ti.cast(ti.floor(fy), ti.i32) != iy  # noqa: SIM114
            or ti.cast(ti.floor(fz), ti.i32) != iz):
        r2 = 3.0e38
        xlo = ix - R
        xhi = ix + R
    if ti.static(unroll and UNROLL_ROWS):
        for dz, dy in ti.static(ti.ndrange((-R, R + 1), (-R, R + 1))):
            if row_gap2(fy, fz, iy, iz, dy, dz, cs) < r2:
                row = cg.base + ((iz + dz) * cg.ny + (iy + dy)) * cg.nx
                for s in range(start[row + xlo], start[row + xhi + 1]):
                    task(s, ret, data)
    else:
        for dz in range(-R, R + 1):
            cz = iz + dz
            gz = ti.max(ti.max(cz - fz, fz - (cz + 1)), 0.0) * cs
            for dy in range(-R, R + 1):
                cy = iy + dy
                gy = ti.max(ti.max(cy - fy, fy - (cy + 1)), 0.0) * cs
                if gy * gy + gz * gz < r2:
                    row = cg.base + (cz * cg.ny + cy) * cg.nx
                    for s in range(start[row + xlo], start[row + xhi + 1]):
                        task(s, ret, data)


@ti.kernel
def scatter_serial(key: ti.template(), cursor: ti.template(), order: ti.template(), n: ti.i32):
    """The counting sort's scatter, in particle order (the same order whatever the threads):
    ``order[cursor[key[i]]++] = i``, cursors starting at each key's first slot."""
    ti.loop_config(serialize=True)
    for i in range(n):
        k = key[i]
        d = cursor[k]
        cursor[k] = d + 1
        order[d] = i


@ti.data_oriented
class NeighborGrid:
    def __init__(self, lo, hi, cell_size: float, capacity: int, max_neighbors: int, reach: int = 2,
                 min_cell_size: float | None = None, guard: int | None = None):
        """``cell_size``: the largest support radius now; ``min_cell_size``: the smallest it may
        ever be set to (the cell arrays are allocated once, for that size: Taichi kernels keep
        the fields they were compiled with, so reallocating later would leave them stale).
        ``guard`` (>= reach, default reach): cells of margin on every side; with guard > reach
        the grid can serve a few particles of a support wider than its cells' (``set_cell_size``'s
        ``wide``, up to guard / reach times the cells' support)."""
        self.reach = int(reach)  # cells per support radius: a query scans (2 reach + 1)^2 rows
        self.guard = max(int(guard or reach), self.reach)
        self.capacity = int(capacity)
        self.max_neighbors = int(max_neighbors)
        self._all = None                          # all-ones mask for build() without one
        self._hq = self._ihq = None               # h^±a for build() without them
        self.lo = np.asarray(lo, dtype=np.float64)
        self.hi = np.asarray(hi, dtype=np.float64)
        self.min_cell_size = float(min(cell_size, min_cell_size or cell_size))
        self.set_cell_size(self.min_cell_size, wide=self.min_cell_size * self.guard / self.reach)
        self._cell_cap = self.ncells + 1       # room for the guard cells of a wide support
        self.set_cell_size(cell_size)
        c = self.capacity
        self.cell = ti.field(ti.i32, c)          # cell id per particle (ncells = removed)
        self.order = ti.field(ti.i32, c)         # sorted position -> old index
        self.nbr = ti.field(ti.i32, (c, self.max_neighbors))
        self.n_nbr = ti.field(ti.i32, c)
        self.n_raw = ti.field(ti.i32, c)         # neighbour count before truncation to max_neighbors
        self.overflow = ti.field(ti.i32, ())     # largest neighbour count seen (incl. dropped)
        self._alloc_cells()

    def set_cell_size(self, cell_size: float, wide: float | None = None) -> None:
        """Choose the cell size (>= the largest support radius of most particles, >=
        ``min_cell_size``). ``wide``: the largest support present where it exceeds ``cell_size``
        (a sparse coarsest level): the particles within reach of one scan ``guard`` cells with
        that support, every other particle ``reach`` cells (``build``; the same lists)."""
        if cell_size < self.min_cell_size * (1 - 1e-9):
            raise ValueError(f"cell size {cell_size} is below the allocated minimum {self.min_cell_size}")
        wide = float(wide) if wide is not None and wide > cell_size else float(cell_size)
        if wide > cell_size * self.guard / self.reach * (1 + 1e-9):
            raise ValueError(f"wide support {wide} exceeds {self.guard}/{self.reach} of the cells' {cell_size}")
        ext = self.hi - self.lo
        self.support = float(cell_size)
        self.wide = wide
        self.cell_size = float(cell_size) / self.reach
        # guard cells: ``guard`` only while a wide support needs them (the allocation allows
        # for them always); otherwise ``reach``, so that a grid without one puts every particle
        # in the cell it always did (the same float32 cell coordinates: HiRes's bits unchanged)
        g = self.guard if wide > cell_size else self.reach
        dims = np.maximum(np.ceil(ext / self.cell_size).astype(int), 1) + 2 * g
        self.dims = tuple(int(d) for d in dims)
        self.origin = self.lo - g * self.cell_size
        self.ncells = int(np.prod(self.dims))
        assert self.ncells + 1 <= getattr(self, "_cell_cap", self.ncells + 1)

    def _alloc_cells(self) -> None:
        cap = self._cell_cap
        self._scan = BlockScan(cap)
        self.count = self._scan.count      # particles per cell
        self.start = self._scan.offset     # first sorted index of each cell (exclusive scan)
        self.cursor = ti.field(ti.i32, cap)
        # cells within reach of a particle of the wide support (set_cell_size(wide=...))
        self.near_wide = ti.field(ti.i32, cap) if self.guard > self.reach else None

    # ------------------------------------------------------------------ sort
    def sort(self, pos, alive, n: int, stable: bool = True) -> int:
        """Counting sort of the first n particles by cell of ``pos``; fills ``order``.

        ``alive`` (i32 field) marks particles to keep; removed ones go to the end.
        Returns the number of live particles.
        """
        o = self.origin.astype(np.float32)
        nx, ny, nz = self.dims
        self._k_count(pos, alive, n, o[0], o[1], o[2], 1.0 / self.cell_size, nx, ny, nz, self.ncells)
        self.scan(self.ncells + 1)
        if stable:
            self._k_scatter_serial(n)
        else:
            self._k_scatter_atomic(n)
        return int(self.start[self.ncells])

    @ti.kernel
    def _k_count(self, pos: ti.template(), alive: ti.template(), n: ti.i32, ox: ti.f32, oy: ti.f32, oz: ti.f32,
                 inv: ti.f32, nx: ti.i32, ny: ti.i32, nz: ti.i32, ncells: ti.i32):
        for c in range(ncells + 1):
            self.count[c] = 0
        for i in range(n):
            c = ncells
            if alive[i] != 0:
                p = pos[i]
                ix = ti.min(ti.max(ti.cast(ti.floor((p[0] - ox) * inv), ti.i32), 0), nx - 1)
                iy = ti.min(ti.max(ti.cast(ti.floor((p[1] - oy) * inv), ti.i32), 0), ny - 1)
                iz = ti.min(ti.max(ti.cast(ti.floor((p[2] - oz) * inv), ti.i32), 0), nz - 1)
                c = (iz * ny + iy) * nx + ix
            self.cell[i] = c
            ti.atomic_add(self.count[c], 1)

    def scan(self, m: int) -> None:
        """Exclusive scan of count[0:m] into start[0:m+1]; the scatter cursors start there."""
        self._scan.run(m)
        self._k_cursor(m)

    @ti.kernel
    def _k_cursor(self, m: ti.i32):
        for i in range(m):
            self.cursor[i] = self.start[i]

    def _k_scatter_serial(self, n: int) -> None:
        scatter_serial(self.cell, self.cursor, self.order, n)

    @ti.kernel
    def _k_scatter_atomic(self, n: ti.i32):
        for i in range(n):
            d = ti.atomic_add(self.cursor[self.cell[i]], 1)
            self.order[d] = i

    # ------------------------------------------------------------------ neighbour lists
    def build(self, pos, h, n: int, active=None, hq=None, ihq=None) -> int:
        """Neighbour lists of sorted particles: all j != i with |x_ij| < max(h_ij, h_ji) (the pair
        reach of kernels.py, h_i when equal), for the
        particles with ``active[i] != 0`` (an i32 field, default all; the others get an empty
        list but are still found as neighbours: Alg. 3's inactive particles).

        Requires ``pos`` sorted by the last :meth:`sort` (i.e. after the gather) and
        ``h.max()`` <= the support set by :meth:`set_cell_size` (its ``wide`` one where given).
        ``hq`` / ``ihq``: h^a and h^-a per particle (a = kernels.PAIR_EXP; the solver keeps them),
        so a mixed pair's reach costs two products, not a pow; computed here when not given.
        Returns the largest neighbour count (> max_neighbors means some neighbours were dropped).

        With a wide support, the cells within reach of a particle of support above the cells'
        are marked first; a particle in a marked cell scans ``guard`` cells each side with the
        wide support, every other one ``reach`` cells with the cells' support: no particle of
        the wide support is within its reach (benchmarks/NOTES.md §17).
        """
        o = self.origin.astype(np.float32)
        nx, ny, nz = self.dims
        self.overflow[None] = 0
        if active is None:
            active = self._all_ones()
        if hq is None:
            if self._hq is None:
                self._hq = ti.field(ti.f32, self.capacity)
                self._ihq = ti.field(ti.f32, self.capacity)
            self._k_hpow(h, n)
            hq, ihq = self._hq, self._ihq
        wide = int(self.wide > self.support * (1 + 1e-9))
        if wide:
            self._k_mark_wide(pos, h, n, o[0], o[1], o[2], 1.0 / self.cell_size, nx, ny, nz, self.ncells,
                              self.support * (1 + 1e-6))
        self._k_build(pos, h, hq, ihq, active, n, o[0], o[1], o[2], 1.0 / self.cell_size, nx, ny, nz, wide,
                      self.wide)
        self._k_max_raw(n, (n + SCAN_BLOCK - 1) // SCAN_BLOCK)
        return int(self.overflow[None])

    def _all_ones(self):
        """An all-ones i32 mask of the capacity (build() without ``active``)."""
        if self._all is None:
            self._all = ti.field(ti.i32, self.capacity)
            self._all.fill(1)
        return self._all

    @ti.kernel
    def _k_hpow(self, h: ti.template(), n: ti.i32):
        for i in range(n):
            q = ti.pow(h[i], PAIR_EXP)
            self._hq[i] = q
            self._ihq[i] = 1.0 / q

    @ti.kernel
    def _k_mark_wide(self, pos: ti.template(), h: ti.template(), n: ti.i32, ox: ti.f32, oy: ti.f32, oz: ti.f32,
                     inv: ti.f32, nx: ti.i32, ny: ti.i32, nz: ti.i32, ncells: ti.i32, h_cells: ti.f32):
        for c in range(ncells):
            self.near_wide[c] = 0
        for i in range(n):
            hi = h[i]
            if hi > h_cells:
                # every j a pair reach of i finds lies within h_i of it (pair reach <= max(h_i, h_j))
                p = pos[i]
                r = hi * (1.0 + 1e-5)
                x0 = ti.max(ti.cast(ti.floor((p[0] - r - ox) * inv), ti.i32), 0)
                x1 = ti.min(ti.cast(ti.floor((p[0] + r - ox) * inv), ti.i32), nx - 1)
                y0 = ti.max(ti.cast(ti.floor((p[1] - r - oy) * inv), ti.i32), 0)
                y1 = ti.min(ti.cast(ti.floor((p[1] + r - oy) * inv), ti.i32), ny - 1)
                z0 = ti.max(ti.cast(ti.floor((p[2] - r - oz) * inv), ti.i32), 0)
                z1 = ti.min(ti.cast(ti.floor((p[2] + r - oz) * inv), ti.i32), nz - 1)
                fx = (p[0] - ox) * inv
                fy = (p[1] - oy) * inv
                fz = (p[2] - oz) * inv
                rc2 = (r * inv) * (r * inv)
                for cz in range(z0, z1 + 1):
                    gz = ti.max(ti.max(cz - fz, fz - (cz + 1)), 0.0)
                    for cy in range(y0, y1 + 1):
                        gy = ti.max(ti.max(cy - fy, fy - (cy + 1)), 0.0)
                        for cx in range(x0, x1 + 1):
                            gx = ti.max(ti.max(cx - fx, fx - (cx + 1)), 0.0)
                            if gx * gx + gy * gy + gz * gz < rc2:    # the cells the sphere touches
                                self.near_wide[(cz * ny + cy) * nx + cx] = 1

    @ti.func
    def for_all_neighbors(self, i, task: ti.template(), ret: ti.template()):
        """:func:`for_all_neighbors` over this grid's lists."""
        for_all_neighbors(self.nbr, self.n_nbr, i, task, ret)

    @ti.func
    def _task_list(self, j, ret: ti.template(), data: ti.template()):
        """Append j to i's list if it is within their pair reach (entries beyond max_neighbors
        counted, not stored); data = (pos, h, hq, ihq), sorted."""
        if j != ret.i:
            d = ret.p - data[0][j]
            d2 = d.dot(d)
            if d2 < ret.ri2:
                hj = data[1][j]
                hi = ret.hi
                hij = hi                  # pair_reach_ti without its pow
                if hj > hi:
                    hij = hj * ret.hqi * data[3][j]
                elif hj < hi:
                    hij = hi * data[2][j] * ret.ihqi
                if d2 < hij * hij:
                    if ret.cnt < ti.static(self.max_neighbors):
                        self.nbr[ret.i, ret.cnt] = j
                    ret.cnt += 1

    @ti.func
    def _list_of(self, i, p, hi, hmax, cg: ti.template(), R: ti.template(), unroll: ti.template(),
                 data: ti.template()):
        """i's neighbours from the cells within its largest pair reach, for supports up to
        ``hmax`` (<= R cells); returns the count (entries beyond max_neighbors dropped)."""
        # the farthest any j can reach i: its pair reach with the largest support the cells
        # allow (monotone in h_j), so a fine particle among coarse ones scans only the rows and
        # cells within that, not within h_max (benchmarks/NOTES.md §8)
        ri = hi
        if hmax > hi:
            ri = pair_reach_ti(hi, hmax)
        ret = ti.Struct(i=i, p=p, hi=hi, hqi=data[2][i], ihqi=data[3][i], ri2=ri * ri, cnt=0)
        for_all_in_reach(p, ri, self.start, cg, R, unroll, self._task_list, ret, data)
        return ret.cnt

    @ti.kernel
    def _k_build(self, pos: ti.template(), h: ti.template(), hq: ti.template(), ihq: ti.template(),
                 active: ti.template(), n: ti.i32, ox: ti.f32,
                 oy: ti.f32, oz: ti.f32, inv: ti.f32, nx: ti.i32, ny: ti.i32, nz: ti.i32, wide: ti.i32,
                 h_wide: ti.f32):
        R = ti.static(self.reach)
        G = ti.static(self.guard)
        hmax = R / inv
        cg = Cells(ox, oy, oz, inv, nx, ny, nz, 0)
        for i in range(n):
            cnt = 0
            if active[i] != 0:
                p = pos[i]
                hi = h[i]
                near = 0
                if ti.static(G > R):  # noqa: SIM102 - a compile-time branch; `wide` is a runtime one
                    if wide != 0:
                        cx = ti.min(ti.max(ti.cast(ti.floor((p[0] - ox) * inv), ti.i32), 0), nx - 1)
                        cy = ti.min(ti.max(ti.cast(ti.floor((p[1] - oy) * inv), ti.i32), 0), ny - 1)
                        cz = ti.min(ti.max(ti.cast(ti.floor((p[2] - oz) * inv), ti.i32), 0), nz - 1)
                        near = self.near_wide[(cz * ny + cy) * nx + cx]
                if near == 0:
                    cnt = self._list_of(i, p, hi, hmax, cg, R, True, (pos, h, hq, ihq))
                else:
                    if ti.static(G > R):
                        cnt = self._list_of(i, p, hi, h_wide, cg, G, False, (pos, h, hq, ihq))
            self.n_nbr[i] = ti.min(cnt, self.max_neighbors)
            self.n_raw[i] = cnt

    @ti.kernel
    def _k_max_raw(self, n: ti.i32, nb: ti.i32):
        # block maxima, then one atomic per block (one per particle contended on a cache line)
        for b in range(nb):
            mx = 0
            for k in range(SCAN_BLOCK):
                i = b * SCAN_BLOCK + k
                if i < n:
                    mx = ti.max(mx, self.n_raw[i])
            ti.atomic_max(self.overflow[None], mx)


def brute_force_neighbors(x: np.ndarray, h: np.ndarray) -> list[set[int]]:
    """Reference: j != i with |x_i - x_j| < max(h_ij, h_ji) (kernels.pair_reach_np), O(n^2) (tests only)."""
    x = np.asarray(x, dtype=np.float64)
    h = np.asarray(h, dtype=np.float64)
    out = []
    for i in range(len(x)):
        # the kernel works in float32: compare with the same precision
        d2f = np.sum((x.astype(np.float32) - x[i].astype(np.float32)) ** 2, axis=1, dtype=np.float32)
        hijf = pair_reach_np(np.float32(h[i]), h.astype(np.float32))
        ok = d2f < hijf * hijf
        ok[i] = False
        out.append(set(np.nonzero(ok)[0].tolist()))
    return out


def cell_size_for(h_max: float) -> float:
    return float(h_max) * (1.0 + 1e-6)


__all__ = ["Cells", "NeighborGrid", "for_all_in_reach", "for_all_neighbors", "brute_force_neighbors", "cell_size_for", "math",
           "scatter_serial"]
