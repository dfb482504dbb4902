"""Neighbour lists from one grid per level (issue 34, benchmarks/NOTES.md §21).

The solver's grid (grid.py) has cells of the coarsest support present, so a level-0 particle
among coarser ones scans about 25 cells of h_0^3 where HiRes scans about 11. Here every level L
has its own cells, of h_L / 2, and a particle scans each level's cells only out to its pair reach
with that level, max(h_iL, h_Li) (kernels.pair_reach_ti): a fine particle scans the fine cells
as far as HiRes does, the coarser levels' cells as far as the pair reach with them, and the
coarse cells hold few particles. The lists are the same set as grid.NeighborGrid.build's (every
j != i with |x_ij| < max(h_ij, h_ji)), in another order (level by level).

The solver's memory order stays the one of grid.NeighborGrid.sort (cells of the coarsest
support, which the saliency and the split/merge also walk); this builds its own counting sort of
slots by (level, cell), with the positions, supports and h^±a copied into slot order, and
writes the lists (particle indices) into the NeighborGrid's ``nbr`` / ``n_nbr``.
"""
import numpy as np
import taichi as ti

from .grid import Cells, NeighborGrid, cell_size_for, for_all_in_reach, scatter_serial
from .kernels import PAIR_EXP
from .scan import BlockScan

MAX_LEVELS = 8


@ti.data_oriented
class LevelLists:
    def __init__(self, grid: NeighborGrid, supports, capacity: int):
        """``supports``: h_L of every level the particles may have (the level table's);
        ``grid``: the solver's NeighborGrid, whose sorted order and list fields are used."""
        self.grid = grid
        sup = [float(s) for s in supports]
        if len(sup) > MAX_LEVELS:
            raise ValueError(f"at most {MAX_LEVELS} levels")
        # guard cells per side: the farthest a coarse particle reaches into the finest level's
        # cells, 2 (h_max/h_min)^(1-a) cells of h_min/2 (3.25 at four levels: 4)
        self.guard = max(2, int(np.ceil(2.0 * (max(sup) / min(sup)) ** (1.0 - PAIR_EXP) * (1 + 1e-4))))
        GUARD = self.guard
        ext = grid.hi - grid.lo
        self.geom = []          # per level: (origin, 1/cell, dims, first key)
        off = 0
        for h in sup:
            cs = cell_size_for(h) / 2.0          # reach 2: cells of half a support, as grid.py's
            dims = np.maximum(np.ceil(ext / cs).astype(int), 1) + 2 * GUARD
            origin = grid.lo - GUARD * cs
            self.geom.append((origin.astype(np.float32), np.float32(1.0 / cs), tuple(int(d) for d in dims), off))
            off += int(np.prod(dims))
        self.n_keys = off
        # blocks of the coarsest support: the levels present in each block and its 26 neighbours
        # (every j within any pair reach of i is in i's block or one next to it), so a particle
        # skips the grids of the levels absent around it
        bs = cell_size_for(max(sup))
        bd = np.maximum(np.ceil(ext / bs).astype(int), 1) + 2
        self.b_o = (grid.lo - bs).astype(np.float32)
        self.b_inv = np.float32(1.0 / bs)
        self.b_dims = tuple(int(d) for d in bd)
        nb = int(np.prod(bd))
        self.b_mask = ti.field(ti.i32, nb)
        self.b_near = ti.field(ti.i32, nb)
        self._scan = BlockScan(self.n_keys + 1)
        self.count = self._scan.count
        self.start = self._scan.offset
        self.cursor = ti.field(ti.i32, self.n_keys + 1)
        # per-level geometry as small fields (kernels index them by level at run time)
        self.g_o = ti.Vector.field(3, ti.f32, MAX_LEVELS)
        self.g_inv = ti.field(ti.f32, MAX_LEVELS)
        self.g_dims = ti.Vector.field(3, ti.i32, MAX_LEVELS)
        self.g_off = ti.field(ti.i32, MAX_LEVELS)
        self.g_h = ti.field(ti.f32, MAX_LEVELS)
        self.g_hq = ti.field(ti.f32, MAX_LEVELS)
        self.g_ihq = ti.field(ti.f32, MAX_LEVELS)
        for L, (o, inv, dims, k0) in enumerate(self.geom):
            self.g_o[L] = o
            self.g_inv[L] = inv
            self.g_dims[L] = dims
            self.g_off[L] = k0
            self.g_h[L] = sup[L]
            q = np.float32(sup[L]) ** np.float32(PAIR_EXP)
            self.g_hq[L] = q
            self.g_ihq[L] = 1.0 / q
        c = int(capacity)
        self.key = ti.field(ti.i32, c)
        self.slot_of = ti.field(ti.i32, c)       # slot -> particle (sorted index of the solver)
        self.sx = ti.Vector.field(3, ti.f32, c)  # positions, supports, h^±a in slot order
        self.sh = ti.field(ti.f32, c)
        self.shq = ti.field(ti.f32, c)
        self.sihq = ti.field(ti.f32, c)

    def build(self, pos, h, level, n: int, active, hq, ihq, lo: int, hi: int) -> int:
        """Lists of the first n (sorted, live) particles, levels ``lo``..``hi`` present, into the
        grid's ``nbr`` / ``n_nbr`` (only where ``active`` != 0); returns the largest count, as
        NeighborGrid.build does."""
        g = self.grid
        g.overflow[None] = 0
        self._k_count(pos, level, n)
        bo, bd = self.b_o, self.b_dims
        self._k_blocks(pos, level, n, bo[0], bo[1], bo[2], self.b_inv, bd[0], bd[1], bd[2])
        self._scan.run(self.n_keys + 1)
        self._scatter(pos, h, hq, ihq, n)
        self._k_build(pos, h, level, hq, ihq, active, n, int(lo), int(hi))
        g._k_max_raw(n, (n + 1023) // 1024)
        return int(g.overflow[None])

    @ti.func
    def _cell(self, p, L):
        o = self.g_o[L]
        inv = self.g_inv[L]
        d = self.g_dims[L]
        ix = ti.min(ti.max(ti.cast(ti.floor((p[0] - o[0]) * inv), ti.i32), 0), d[0] - 1)
        iy = ti.min(ti.max(ti.cast(ti.floor((p[1] - o[1]) * inv), ti.i32), 0), d[1] - 1)
        iz = ti.min(ti.max(ti.cast(ti.floor((p[2] - o[2]) * inv), ti.i32), 0), d[2] - 1)
        return self.g_off[L] + (iz * d[1] + iy) * d[0] + ix

    @ti.kernel
    def _k_count(self, pos: ti.template(), level: ti.template(), n: ti.i32):
        for c in range(self.n_keys + 1):
            self.count[c] = 0
        for i in range(n):
            k = self._cell(pos[i], level[i])
            self.key[i] = k
            ti.atomic_add(self.count[k], 1)

    @ti.func
    def _block(self, p, ox, oy, oz, inv, nx: ti.i32, ny: ti.i32, nz: ti.i32):
        bx = ti.min(ti.max(ti.cast(ti.floor((p[0] - ox) * inv), ti.i32), 0), nx - 1)
        by = ti.min(ti.max(ti.cast(ti.floor((p[1] - oy) * inv), ti.i32), 0), ny - 1)
        bz = ti.min(ti.max(ti.cast(ti.floor((p[2] - oz) * inv), ti.i32), 0), nz - 1)
        return bx, by, bz

    @ti.kernel
    def _k_blocks(self, pos: ti.template(), level: ti.template(), n: ti.i32, ox: ti.f32, oy: ti.f32, oz: ti.f32,
                  inv: ti.f32, nx: ti.i32, ny: ti.i32, nz: ti.i32):
        for b in range(nx * ny * nz):
            self.b_mask[b] = 0
        for i in range(n):
            bx, by, bz = self._block(pos[i], ox, oy, oz, inv, nx, ny, nz)
            ti.atomic_or(self.b_mask[(bz * ny + by) * nx + bx], 1 << level[i])
        for b in range(nx * ny * nz):
            bx = b % nx
            by = (b // nx) % ny
            bz = b // (nx * ny)
            m = 0
            for cz in range(ti.max(bz - 1, 0), ti.min(bz + 2, nz)):
                for cy in range(ti.max(by - 1, 0), ti.min(by + 2, ny)):
                    for cx in range(ti.max(bx - 1, 0), ti.min(bx + 2, nx)):
                        m |= self.b_mask[(cz * ny + cy) * nx + cx]
            self.b_near[b] = m

    def _scatter(self, pos, h, hq, ihq, n: int) -> None:
        # serial: a slot order (and so every list's order) that does not depend on the threads
        self._k_cursor()
        scatter_serial(self.key, self.cursor, self.slot_of, n)
        self._k_gather(pos, h, hq, ihq, n)

    @ti.kernel
    def _k_cursor(self):
        for c in range(self.n_keys + 1):
            self.cursor[c] = self.start[c]

    @ti.kernel
    def _k_gather(self, pos: ti.template(), h: ti.template(), hq: ti.template(), ihq: ti.template(), n: ti.i32):
        for s in range(n):
            i = self.slot_of[s]
            self.sx[s] = pos[i]
            self.sh[s] = h[i]
            self.shq[s] = hq[i]
            self.sihq[s] = ihq[i]

    @ti.func
    def _cells(self, L):
        """Level L's cells as the cell walk takes them (its slots from ``g_off[L]`` in ``start``)."""
        o = self.g_o[L]
        d = self.g_dims[L]
        return Cells(o[0], o[1], o[2], self.g_inv[L], d[0], d[1], d[2], self.g_off[L])

    @ti.func
    def _pair(self, s, ret: ti.template(), data: ti.template()):
        j = self.slot_of[s]
        if j != ret.i:
            dd = ret.p - self.sx[s]
            d2 = dd.dot(dd)
            if d2 < ret.ri2:
                hj = self.sh[s]
                hi = ret.hi
                hij = hi                  # pair_reach_ti without its pow (as grid._task_list)
                if hj > hi:
                    hij = hj * ret.hqi * self.sihq[s]
                elif hj < hi:
                    hij = hi * self.shq[s] * ret.ihqi
                if d2 < hij * hij:
                    if ret.cnt < ti.static(self.grid.max_neighbors):
                        self.grid.nbr[ret.i, ret.cnt] = j
                    ret.cnt += 1

    @ti.kernel
    def _k_build(self, pos: ti.template(), h: ti.template(), level: ti.template(), hq: ti.template(),
                 ihq: ti.template(), active: ti.template(), n: ti.i32, lo: ti.i32, hi: ti.i32):
        for i in range(n):
            cnt = 0
            if active[i] != 0:
                hi_ = h[i]
                li = level[i]
                bx, by, bz = self._block(pos[i], self.b_o[0], self.b_o[1], self.b_o[2], self.b_inv,
                                         self.b_dims[0], self.b_dims[1], self.b_dims[2])
                near = self.b_near[(bz * self.b_dims[1] + by) * self.b_dims[0] + bx]
                ret = ti.Struct(i=i, p=pos[i], hi=hi_, hqi=hq[i], ihqi=ihq[i], ri2=0.0, cnt=0)
                for L in range(lo, hi + 1):
                    if ((near >> L) & 1) == 0:   # level L absent around i
                        continue
                    hL = self.g_h[L]
                    # the farthest a level-L particle reaches i (a margin over the exact pair test)
                    r = hi_
                    if hL > hi_:
                        r = hL * ret.hqi * self.g_ihq[L]
                    elif hL < hi_:
                        r = hi_ * self.g_hq[L] * ret.ihqi
                    r *= 1.0 + 1e-5
                    ret.ri2 = r * r
                    if li <= L:     # reach <= h_L: two cells of h_L/2, rows unrolled
                        for_all_in_reach(ret.p, r, self.start, self._cells(L), 2, True, self._pair, ret, ())
                    else:           # a finer level's cells, up to `guard` a side: runtime rows
                        # (81 unrolled ones compile for tens of seconds; no faster at run time)
                        for_all_in_reach(ret.p, r, self.start, self._cells(L), ti.static(self.guard), False,
                                         self._pair, ret, ())
                cnt = ret.cnt
            self.grid.n_nbr[i] = ti.min(cnt, self.grid.max_neighbors)
            self.grid.n_raw[i] = cnt
