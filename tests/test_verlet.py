"""Verlet lists (SolverConfig.list_skin, docs/decisions/verlet-lists.md): lists built with a
skin hold every pair within reach while no particle has moved skin/2 of its support, the reuse
rule refuses as soon as one has, and a fast flow solved with reused lists finds every pair that
a fresh build would (checked against brute force at every substep that kept its lists)."""
import numpy as np
import pytest
import taichi as ti

from vipfluid import Simulation
from vipfluid.solver.grid import NeighborGrid, brute_force_neighbors, cell_size_for
from vipfluid.solver.kernels import pair_reach_np

FRESH_RUNTIME_PER_TEST = True   # a fresh Taichi runtime per test: kernels from the offline cache (conftest)


def _lists(g, n, order, cand=False):
    nn = (g.n_cand if cand else g.n_nbr).to_numpy()[:n]
    nb = (g.cand if cand else g.nbr).to_numpy()[:n]
    return [set(order[nb[i, :nn[i]]].tolist()) for i in range(n)]


@pytest.mark.parametrize("mixed", [False, True])
def test_grown_candidates_hold_brute_force_and_the_filtered_lists_equal_it(mixed, rng):
    n, grow = 1500, 1.3
    lo, hi = np.zeros(3), np.array([1.0, 0.6, 0.8])
    x = rng.uniform(lo, hi, (n, 3))
    x[:50] = np.clip(x[:50], lo, lo + 0.01)
    h = 0.05 * 2.0 ** (rng.integers(0, 4, n) / 3.0) if mixed else np.full(n, 0.05)
    pos = ti.Vector.field(3, ti.f32, n)
    pos.from_numpy(x.astype(np.float32))
    hf = ti.field(ti.f32, n)
    alive = ti.field(ti.i32, n)
    alive.fill(1)
    g = NeighborGrid(lo, hi, cell_size_for(h.max()) * grow, n, 256, min_cell_size=cell_size_for(h.min()), grow=grow)
    g.sort(pos, alive, n)
    order = g.order.to_numpy()[:n]
    pos.from_numpy(x[order].astype(np.float32))
    hf.from_numpy(h[order].astype(np.float32))
    g.build(pos, hf, n)
    cand, got = _lists(g, n, order, cand=True), _lists(g, n, order)
    inv = np.empty(n, int)
    inv[order] = np.arange(n)
    exact = brute_force_neighbors(x, h)
    wide = brute_force_neighbors(x, h * grow * (1 + 1e-5))
    for i in range(n):
        assert exact[i] <= cand[inv[i]] <= wide[i], i
        assert got[inv[i]] == exact[i], i
    assert sum(map(len, cand)) > 1.5 * sum(map(len, exact))      # the skin holds real candidates


def _sim(skin, n_star=500, **kw):
    return Simulation("single-dam", n_star=n_star, method="hires", solver={"list_skin": skin}, **kw)


def test_the_reuse_rule_holds_below_half_the_skin_and_refuses_above(rng):
    sim = _sim(0.3)
    sim.step()
    sv, p = sim.solver, sim.particles
    n = p.n
    sv.measure_density()                       # a fresh build at x* = x, every particle listed
    assert sv._lists_hold(n)                   # nothing moved
    x = sv.xp.to_numpy()[:n]
    h = p.h.to_numpy()[:n]
    u = rng.normal(size=(n, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    half = 0.5 * 0.3 * h                        # skin/2 of each particle's support
    moved = x + u * (half * rng.uniform(0.0, 0.98, n))[:, None]
    sv.xp.from_numpy(np.pad(moved, ((0, p.capacity - n), (0, 0))).astype(np.float32))
    assert sv._lists_hold(n)
    cand = _lists(sv.grid, n, np.arange(n), cand=True)
    ref = brute_force_neighbors(moved, h)
    assert all(ref[i] <= cand[i] for i in range(n))
    sv.grid.filter(sv.xp, p.h, n, sv.active, sv.hq, sv.ihq)
    lists = _lists(sv.grid, n, np.arange(n))
    assert all(ref[i] == lists[i] for i in range(n))
    far = moved.copy()
    far[n // 2, 0] += 1.02 * half[n // 2] + np.linalg.norm(moved[n // 2] - x[n // 2])
    sv.xp.from_numpy(np.pad(far, ((0, p.capacity - n), (0, 0))).astype(np.float32))
    assert not sv._lists_hold(n)
    sv.set_active(np.ones(n, bool))            # a new activation toggle: a new build
    sv.xp.from_numpy(np.pad(x, ((0, p.capacity - n), (0, 0))).astype(np.float32))
    assert not sv._lists_hold(n)


@pytest.mark.slow   # two simulations with a brute-force check per kept substep: make test-all
def test_a_dam_break_on_reused_lists_finds_every_pair_and_is_the_same_flow():
    """The fast phase of a dam break (the front at ~3 m/s, CFL substeps): every substep that
    keeps its lists has every brute-force pair at its x* in them; the flow stays that of lists
    built every substep (kinetic energy and front within 2 % after 40 frames)."""
    sim = _sim(0.4, n_star=300)
    sv = sim.solver
    checked = []
    hold = sv._lists_hold

    def checked_hold(n):
        ok = hold(n)
        if ok:             # every brute-force pair at x* among the candidates (vectorised)
            x = sv.xp.to_numpy()[:n].astype(np.float32)
            h = sim.particles.h.to_numpy()[:n].astype(np.float32)
            d2 = ((x[:, None, :] - x[None, :, :]) ** 2).sum(-1, dtype=np.float32)
            reach = pair_reach_np(h[:, None], h[None, :])
            mask = d2 < reach * reach
            np.fill_diagonal(mask, False)
            ii, jj = np.nonzero(mask)
            nc = sv.grid.n_cand.to_numpy()[:n]
            cand = sv.grid.cand.to_numpy()[:n]
            have = np.concatenate([i * n + cand[i, :nc[i]].astype(np.int64) for i in range(n)])
            missing = ~np.isin(ii.astype(np.int64) * n + jj, have)
            assert not missing.any(), list(zip(ii[missing][:5], jj[missing][:5], strict=True))
            checked.append(n)
        return ok

    sv._lists_hold = checked_hold
    base = _sim(0.0, n_star=300)
    for _ in range(40):
        a = sim.step()
        base.step()
        assert np.isfinite(a.max_speed)
    assert len(checked) > 20 and sv.lists_built > 20, (len(checked), sv.lists_built)
    ke = lambda s: 0.5 * float((s.particles.m.to_numpy()[:s.particles.n]
                                * (s.particles.v.to_numpy()[:s.particles.n] ** 2).sum(1)).sum())
    assert ke(sim) == pytest.approx(ke(base), rel=0.02)
    front = lambda s: float(s.particles.x.to_numpy()[:s.particles.n, 0].max())
    assert front(sim) == pytest.approx(front(base), rel=0.02)
    lo, hi = sim.boundary.domain_lo, sim.boundary.domain_hi
    x = sim.particles.x.to_numpy()[:sim.particles.n]
    assert (x >= lo - 1e-6).all() and (x <= hi + 1e-6).all()


def test_skin_zero_builds_every_substep():
    a = _sim(0.0, n_star=300)
    subs = sum(a.step().substeps for _ in range(5))
    assert a.solver.lists_kept == 0 and a.solver.xb is None and a.solver.lists_built >= subs
