"""The grid neighbour search equals brute force; the counting sort is a stable permutation."""
import numpy as np
import pytest
import taichi as ti

from vipfluid.solver.grid import NeighborGrid, brute_force_neighbors, cell_size_for


def _run(x, h, lo, hi, max_neighbors=256, stable=True):
    n = len(x)
    pos = ti.Vector.field(3, ti.f32, n); pos.from_numpy(x.astype(np.float32))
    hf = ti.field(ti.f32, n); hf.from_numpy(h.astype(np.float32))
    alive = ti.field(ti.i32, n); alive.fill(1)
    g = NeighborGrid(lo, hi, cell_size_for(h.max()), n, max_neighbors)
    kept = g.sort(pos, alive, n, stable=stable)
    order = g.order.to_numpy()[:n]
    pos.from_numpy(x[order].astype(np.float32)); hf.from_numpy(h[order].astype(np.float32))
    mx = g.build(pos, hf, n)
    nn = g.n_nbr.to_numpy()[:n]; nb = g.nbr.to_numpy()[:n]
    got = [set(order[nb[i, :nn[i]]].tolist()) for i in range(n)]
    inv = np.empty(n, int); inv[order] = np.arange(n)
    return kept, order, got, inv, mx, g


@pytest.mark.parametrize("mixed", [False, True])
def test_neighbours_equal_brute_force(mixed, rng):
    n = 1500
    lo, hi = np.zeros(3), np.array([1.0, 0.6, 0.8])
    x = rng.uniform(lo, hi, (n, 3))
    x[:50] = np.clip(x[:50], lo, lo + 0.01)        # crowd a corner
    x[50:80, 1] = hi[1]                            # particles on a wall
    h = np.full(n, 0.06)
    if mixed:  # levels 0..3: h grows by 2^(1/3) a level
        h = 0.06 * 2.0 ** (rng.integers(0, 4, n) / 3.0)
    kept, order, got, inv, mx, _ = _run(x, h, lo, hi)
    assert kept == n
    assert sorted(order.tolist()) == list(range(n))
    ref = brute_force_neighbors(x, h)
    for i in range(n):
        assert got[inv[i]] == ref[i], i
    assert mx == max(len(r) for r in ref)


def test_rows_unrolled_or_looped_give_the_same_lists_in_the_same_order(rng, monkeypatch):
    """for_all_in_reach walks a query's cell rows unrolled (users' runs) or as a runtime loop
    (VIPFLUID_FAST_COMPILE, this suite: shorter kernels to compile): the same slots in the same
    order, so every list, and every bit computed from the lists, is the same. Includes a crowded
    corner and particles above the domain (clamped into the guard cells, the whole cube scanned)."""
    from vipfluid.backend import fast_compile
    from vipfluid.solver import grid
    assert grid.UNROLL_ROWS is not fast_compile()
    n = 1500
    lo, hi = np.zeros(3), np.array([1.0, 0.6, 0.8])
    x = rng.uniform(lo, hi, (n, 3))
    x[:50] = np.clip(x[:50], lo, lo + 0.01)
    x[50:80, 1] = hi[1] + 0.03
    h = 0.06 * 2.0 ** (rng.integers(0, 4, n) / 3.0)
    lists = {}
    for unrolled in (True, False):
        monkeypatch.setattr(grid, "UNROLL_ROWS", unrolled)
        *_, g = _run(x, h, lo, hi)          # a new grid: its kernels compile with this setting
        nn, nb = g.n_nbr.to_numpy()[:n], g.nbr.to_numpy()[:n]
        lists[unrolled] = (nn, [nb[i, :nn[i]].tolist() for i in range(n)])
    np.testing.assert_array_equal(lists[True][0], lists[False][0])
    assert lists[True][1] == lists[False][1]
    assert lists[True][0].mean() > 10          # lists of tens of neighbours, not empty ones


@pytest.mark.parametrize("layout", ["sparse", "clustered", "none"])
def test_a_sparse_coarsest_level_as_wide_support_keeps_the_lists_of_brute_force(layout, rng):
    """Cells of level 2's support with level 3 as the grid's wide support (guard cells of 3):
    the particles near a level-3 one scan wider, the others the smaller cells; every list
    equals brute force, including near walls and corners (benchmarks/NOTES.md §17)."""
    n = 2000
    lo, hi = np.zeros(3), np.array([1.0, 0.6, 0.8])
    x = rng.uniform(lo, hi, (n, 3))
    x[:40] = np.clip(x[:40], lo, lo + 0.01)         # crowd a corner
    lev = rng.integers(0, 3, n)
    if layout == "sparse":
        lev[rng.choice(n, 30, replace=False)] = 3
    elif layout == "clustered":
        near = np.linalg.norm(x - np.array([0.9, 0.5, 0.05]), axis=1) < 0.12
        lev[near] = 3
        lev[:5] = 3                                    # and some in the corner
    h = 0.05 * 2.0 ** (lev / 3.0)
    h32 = h.astype(np.float32)
    pos = ti.Vector.field(3, ti.f32, n); pos.from_numpy(x.astype(np.float32))
    hf = ti.field(ti.f32, n); hf.from_numpy(h32)
    alive = ti.field(ti.i32, n); alive.fill(1)
    h2 = float(0.05 * 2.0 ** (2 / 3))
    g = NeighborGrid(lo, hi, cell_size_for(h2), n, 256, guard=3)
    g.set_cell_size(cell_size_for(h2), wide=cell_size_for(float(h32.max())))
    assert (g.wide > g.support) == (layout != "none")
    g.sort(pos, alive, n)
    order = g.order.to_numpy()[:n]
    pos.from_numpy(x[order].astype(np.float32)); hf.from_numpy(h32[order])
    g.build(pos, hf, n)
    nn = g.n_nbr.to_numpy()[:n]; nb = g.nbr.to_numpy()[:n]
    inv = np.empty(n, int); inv[order] = np.arange(n)
    ref = brute_force_neighbors(x, h)
    for i in range(n):
        assert set(order[nb[inv[i], :nn[inv[i]]]].tolist()) == ref[i], i
    if layout != "none":
        marked = g.near_wide.to_numpy()[: g.ncells]
        assert 0 < marked.mean() < 0.9          # only part of the domain scans wide
    with pytest.raises(ValueError, match="wide support"):
        g.set_cell_size(cell_size_for(h2), wide=2.0 * h2)


def test_sort_is_stable_and_groups_cells(rng):
    n = 800
    lo, hi = np.zeros(3), np.ones(3)
    x = rng.uniform(lo, hi, (n, 3)); h = np.full(n, 0.1)
    _, order, _, _, _, g = _run(x, h, lo, hi)
    cells = g.cell.to_numpy()[:n][order]
    assert np.all(np.diff(cells) >= 0)
    for c in np.unique(cells):  # stable: within a cell the old order is kept
        idx = order[cells == c]
        assert np.all(np.diff(idx) > 0)


def test_removed_particles_go_last(rng):
    n = 300
    x = rng.uniform(0, 1, (n, 3)).astype(np.float32)
    pos = ti.Vector.field(3, ti.f32, n); pos.from_numpy(x)
    alive = ti.field(ti.i32, n); a = np.ones(n, np.int32); a[::3] = 0; alive.from_numpy(a)
    g = NeighborGrid(np.zeros(3), np.ones(3), 0.1, n, 64)
    kept = g.sort(pos, alive, n)
    order = g.order.to_numpy()[:n]
    assert kept == a.sum()
    assert set(order[:kept].tolist()) == set(np.nonzero(a)[0].tolist())


def test_scan_matches_numpy(rng):
    g = NeighborGrid(np.zeros(3), np.ones(3) * 3, 0.05, 16, 8)   # ncells > 2 scan blocks
    m = g.ncells + 1
    c = rng.integers(0, 5, m).astype(np.int32)
    cnt = np.zeros(g.count.shape[0], np.int32); cnt[:m] = c
    g.count.from_numpy(cnt)
    g.scan(m)
    start = g.start.to_numpy()[: m + 1]
    np.testing.assert_array_equal(start, np.concatenate([[0], np.cumsum(c)]))


def test_overflow_is_reported(rng):
    n = 200
    x = rng.uniform(0, 0.05, (n, 3)); h = np.full(n, 0.2)
    *_, mx, g = _run(x, h, np.zeros(3), np.ones(3), max_neighbors=16)
    assert mx == n - 1
    assert g.n_nbr.to_numpy()[:n].max() == 16


@pytest.mark.parametrize("levels", [(0, 3), pytest.param((1, 2), marks=pytest.mark.slow), pytest.param((0, 0), marks=pytest.mark.slow)])
def test_per_level_lists_equal_brute_force(levels, rng):
    """One grid per level (level_lists.py): every list equals brute force (mixed levels, a
    crowded corner, particles on a wall and a few outside the domain), for a range of levels
    present, and only the active particles get a list."""
    from vipfluid.solver.kernels import PAIR_EXP
    from vipfluid.solver.level_lists import LevelLists
    n = 1800
    lo, hi = np.zeros(3), np.array([1.0, 0.6, 0.8])
    x = rng.uniform(lo, hi, (n, 3))
    x[:50] = np.clip(x[:50], lo, lo + 0.01)          # crowd a corner
    x[50:80, 1] = hi[1]                              # on a wall
    x[80:90] += np.array([0.0, 0.0, 0.15])           # above the domain's top (clamped cells)
    supports = [0.05 * 2.0 ** (k / 3.0) for k in range(4)]
    lev = rng.integers(levels[0], levels[1] + 1, n)
    h32 = np.asarray(supports, np.float32)[lev]
    g = NeighborGrid(lo, hi, cell_size_for(supports[-1]), n, 256, min_cell_size=cell_size_for(supports[0]), guard=3)
    ll = LevelLists(g, supports, n)
    pos = ti.Vector.field(3, ti.f32, n); pos.from_numpy(x.astype(np.float32))
    hf = ti.field(ti.f32, n); hf.from_numpy(h32)
    lf = ti.field(ti.i32, n); lf.from_numpy(lev.astype(np.int32))
    hq = ti.field(ti.f32, n); hq.from_numpy(h32 ** np.float32(PAIR_EXP))
    ihq = ti.field(ti.f32, n); ihq.from_numpy(np.float32(1.0) / h32 ** np.float32(PAIR_EXP))
    act = rng.integers(0, 4, n) > 0
    af = ti.field(ti.i32, n); af.from_numpy(act.astype(np.int32))
    mx = ll.build(pos, hf, lf, n, af, hq, ihq, *levels)
    nn = g.n_nbr.to_numpy()[:n]; nb = g.nbr.to_numpy()[:n]
    ref = brute_force_neighbors(x, h32.astype(np.float64))
    for i in range(n):
        assert set(nb[i, :nn[i]].tolist()) == (ref[i] if act[i] else set()), i
    assert mx == max(len(ref[i]) for i in range(n) if act[i])


@pytest.mark.slow
def test_rows_unrolled_or_looped_give_a_vip_run_the_same_bits(monkeypatch):
    """The whole pipeline (per-level lists, the merge search, the saliency's temporal walk) on
    either walk: 10 frames of vip, the same positions and velocities bit for bit."""
    from conftest import fresh_taichi
    from vipfluid import Simulation
    from vipfluid.solver import grid
    out = {}
    for unrolled in (True, False):
        fresh_taichi()
        monkeypatch.setattr(grid, "UNROLL_ROWS", unrolled)      # after init, which sets it
        sim = Simulation("single-dam", n_star=250, method="vip")
        for _ in range(10):
            sim.step()
        out[unrolled] = sim.state()
    for k in ("x", "v", "level"):
        np.testing.assert_array_equal(out[True][k], out[False][k])
