"""Energy-neutral adaptivity (issue 12): consistent mixed-level density, neutral events, bounded churn.

The density estimate is a solver property: a rest lattice must read rest density in its
interior, also across level interfaces (docs/decisions/density-kernel.md). A split or merge
must leave every particle reading the constraint it read before (docs/decisions/
adaptivity-blending.md), and no event may raise the kinetic energy. The churn gate bounds how
often material changes level (docs/decisions/adaptivity-churn.md).
"""
import numpy as np
import pytest
import taichi as ti

from conftest import fresh_taichi
from vipfluid import Simulation
from vipfluid.adaptivity import Adaptivity, AdaptivityConfig
from vipfluid.solver.kernels import (cubic_np, cubic_wall_fraction_grad_ti, cubic_wall_fraction_np,
                                     cubic_wall_fraction_ti, density_terms_ti)
from vipfluid.solver.particles import LevelTable, Particles

FRESH_RUNTIME_PER_TEST = True   # a fresh Taichi runtime per test: kernels from the offline cache (conftest)

R_STAR = 0.01


# ---------------------------------------------------------------- the density kernel
@pytest.mark.parametrize("h", [0.05, 1.0])
def test_cubic_kernel_integrates_to_one_and_its_wall_fraction_is_the_half_space_integral(h):
    n = 100
    g = (np.arange(n) + 0.5) / n * 2 * h - h
    X = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    dv = (2 * h / n) ** 3
    W = cubic_np(np.linalg.norm(X, axis=1), h)
    assert abs(W.sum() * dv - 1.0) < 2e-3
    for d in [0.0, 0.1 * h, 0.3 * h, 0.5 * h, 0.8 * h, -0.3 * h]:
        assert abs(cubic_wall_fraction_np(d, h) - W[X[:, 2] > d].sum() * dv) < 3e-3, d
    assert cubic_wall_fraction_np(0.0, h) == pytest.approx(0.5)
    assert cubic_wall_fraction_np(h, h) == pytest.approx(0.0, abs=1e-12)


def test_cubic_taichi_twins_match_numpy():
    h = 0.1
    d = np.array([[0.01, 0.02, -0.03], [0.05, 0.0, 0.0], [0.2, 0, 0], [0.0, 0.0, 0.0], [0.06, 0.01, 0]], np.float32)
    dd = np.array([0.0, 0.03, -0.02, 0.2, 0.07], np.float32)
    n = len(d)
    D = ti.Vector.field(3, ti.f32, n); D.from_numpy(d)
    DD = ti.field(ti.f32, n); DD.from_numpy(dd)
    W = ti.field(ti.f32, n); P = ti.field(ti.f32, n); PG = ti.field(ti.f32, n)

    @ti.kernel
    def k(h: ti.f32):
        for i in range(n):
            w, _g = density_terms_ti(D[i], D[i].dot(D[i]), 1.0 / h)
            W[i] = w
            P[i] = cubic_wall_fraction_ti(DD[i], h)
            PG[i] = cubic_wall_fraction_grad_ti(DD[i], h)

    k(h)
    np.testing.assert_allclose(W.to_numpy(), cubic_np(np.linalg.norm(d, axis=1), h), rtol=1e-4, atol=1e-3)
    np.testing.assert_allclose(P.to_numpy(), cubic_wall_fraction_np(dd, h), rtol=1e-5, atol=1e-6)
    e = 1e-4
    fd = (cubic_wall_fraction_np(dd + e, h) - cubic_wall_fraction_np(dd - e, h)) / (2 * e)
    np.testing.assert_allclose(PG.to_numpy(), fd, rtol=1e-3, atol=1e-3)


def _interface_lattice(la, lb, half=0.22):
    """Level la fills x < 0, level lb fills x > 0, each lattice tiling its half from the plane."""
    t = LevelTable(4, R_STAR, 1000.0, 4.2)
    xs, lv = [], []
    for L, sgn in ((la, -1), (lb, 1)):
        dx = float(t.spacing(L))
        k = int(half / dx)
        ax = (np.arange(k) + 0.5) * dx * sgn
        yz = (np.arange(-k, k) + 0.5) * dx
        X = np.stack(np.meshgrid(ax, yz, yz, indexing="ij"), -1).reshape(-1, 3)
        xs.append(X); lv.append(np.full(len(X), L))
    return t, np.concatenate(xs) + 0.5, np.concatenate(lv)


LATTICE_CAPACITY = 10700    # the largest lattice, two halves at level 0, is 10648 particles


def _lattice_density(la, lb):
    """ρ/ρ0 - 1 from the solver's own density pass, for the particles within 2 h_max of the
    interface and 1.5 h_max of the lattice's centre line (its interior)."""
    from vipfluid.config import SolverConfig
    from vipfluid.solver.boundary import Boundary
    from vipfluid.solver.pbf import PBFSolver
    t, x, lv = _interface_lattice(la, lb)
    fresh_taichi()          # first in its runtime and of one capacity: kernels from the offline cache
    p = Particles(LATTICE_CAPACITY)
    p.set(x, np.zeros_like(x), lv, t)
    sv = PBFSolver(p, Boundary((0, 0, 0), (1, 1, 1), [], []), t, SolverConfig(max_neighbors=256))
    sv.set_level_range(int(lv.min()), int(lv.max()))
    sv.measure_density(project=False)
    d = p.numpy()
    rho = sv.rho.to_numpy()[: p.n] / 1000.0 - 1.0
    hmax = float(t.support(max(la, lb)))
    c = d["x"] - 0.5
    inner = (np.abs(c[:, 0]) < 2 * hmax) & (np.abs(c[:, 1]) < 1.5 * hmax) & (np.abs(c[:, 2]) < 1.5 * hmax)
    return rho[inner], d["level"][inner], c[inner, 0]


def test_uniform_rest_lattice_reads_rest_density():
    for L in (0, 2):
        rho, _, _ = _lattice_density(L, L)
        assert np.abs(rho).max() <= 0.005, (L, rho.min(), rho.max())


@pytest.mark.parametrize("la,lb", [(0, 1), pytest.param(1, 2, marks=pytest.mark.slow), pytest.param(2, 3, marks=pytest.mark.slow)])
def test_one_level_interface_reads_rest_density(la, lb):
    rho, _, _ = _lattice_density(la, lb)
    assert np.abs(rho).max() <= 0.01, (rho.min(), rho.max())


@pytest.mark.parametrize("la,lb,floor", [pytest.param(0, 2, -0.025, marks=pytest.mark.slow), (0, 3, -0.04)])
def test_wider_interfaces_never_over_read(la, lb, floor):
    """Two and three levels apart (which the churn gate does not let neighbours be) the
    quadrature of coarse samples under a fine kernel under-reads by up to 2-4 %; what matters
    for the compression-only constraint is that no particle over-reads (it would be pushed)."""
    rho, _, _ = _lattice_density(la, lb)
    assert rho.max() <= 0.005, rho.max()
    assert rho.min() >= floor, rho.min()


# ---------------------------------------------------------------- neutral events
def _vip(n_star=250, **adapt):
    return Simulation("single-dam", n_star=n_star, method="vip", adaptivity=adapt or None)


def test_events_leave_every_particle_reading_its_old_constraint():
    sim = _vip()
    for _ in range(6):
        sim.step()
    rho0 = sim.table.rest_density
    checked = 0
    for _ in range(6):
        sim.solver.measure_density()
        n = sim.particles.n
        pid0 = sim.particles.pid.to_numpy()[:n].copy()
        c0 = sim.solver.rho.to_numpy()[:n] / rho0 - 1 - sim.solver.rho_off.to_numpy()[:n]
        st = sim._adapt_frame()
        sim.solver.measure_density()       # completes the events' blend (deferred to the next density pass)
        n1 = sim.particles.n
        pid1 = sim.particles.pid.to_numpy()[:n1]
        c1 = sim.solver.rho.to_numpy()[:n1] / rho0 - 1 - sim.solver.rho_off.to_numpy()[:n1]
        old = {p: i for i, p in enumerate(pid0.tolist())}
        idx = np.array([old.get(p, -1) for p in pid1.tolist()])
        if st["splits"] or st["merges"]:
            sim.solver.measure_density()
            c2 = sim.solver.rho.to_numpy()[:n1] / rho0 - 1 - sim.solver.rho_off.to_numpy()[:n1]
            np.testing.assert_allclose(c2, c1, atol=1e-5)          # what the next substep reads
            keep = idx >= 0
            np.testing.assert_allclose(c1[keep], c0[idx[keep]], atol=1e-5)
            checked += 1
        sim.solver.set_active(None)
        sim._adapt_frame = lambda: {}
        sim.step()
        del sim._adapt_frame
    assert checked > 0


@pytest.mark.slow
def test_the_deferred_blend_in_the_first_substep_matches_a_pass_of_its_own():
    """After events the blend (δ_i from ρ at x) waits for the first substep, which measures ρ at x
    on the lists it builds at x* (pbf.defer_blend): the offsets it leaves are those of a sort,
    build and density pass of their own, decayed by one substep, for every particle by pid, and
    the first λ reads them (docs/decisions/adaptivity-deferred-blend.md)."""
    sims = [_vip(), _vip()]
    for s in sims:
        for _ in range(6):
            s.step()
    a, b = sims
    checked = 0
    for _ in range(6):
        sta, stb = a._adapt_frame(), b._adapt_frame()
        assert (sta["splits"], sta["merges"]) == (stb["splits"], stb["merges"])
        if not (sta["splits"] or sta["merges"]):
            for s in sims:
                s._adapt_frame = lambda: {}
                s.step()
                del s._adapt_frame
            continue
        assert a.solver._pending_blend is not None
        a.solver.measure_density()                       # the eager pass: completes the blend now
        assert a.solver._pending_blend is None
        n = a.particles.n
        eager = dict(zip(a.particles.pid.to_numpy()[:n].tolist(), a.solver.rho_off.to_numpy()[:n], strict=True))
        dt = 1e-3
        decay = float(np.exp(-dt / b.solver.blend_time))
        k = b.solver.deferred_blends
        b.solver.substep(dt)
        assert b.solver.deferred_blends == k + 1 and b.solver._pending_blend is None
        n = b.particles.n
        deferred = dict(zip(b.particles.pid.to_numpy()[:n].tolist(), b.solver.rho_off.to_numpy()[:n], strict=True))
        assert deferred.keys() == eager.keys()
        err = max(abs(deferred[p] - eager[p] * decay) for p in eager)
        assert err < 2e-3, err
        assert max(abs(v) for v in eager.values()) > 1e-3     # the events did leave offsets
        checked += 1
        break                          # (the two runs differ in their bits from here)
    assert checked > 0


@pytest.mark.slow
def test_the_pre_pass_reuses_the_last_lists_only_while_they_hold():
    """The adaptivity's density pre-pass takes the last substep's neighbour lists when no particle
    was added, removed or reordered since (pbf.measure_density(reuse=True)): the same densities
    as a fresh sort and build, and a fresh build whenever the particles changed."""
    sim = _vip()
    for _ in range(8):
        sim.step()
    s, p = sim.solver, sim.particles
    rho0 = sim.table.rest_density
    before = s.reused_lists
    s.measure_density(reuse=True)
    assert s.reused_lists == before + 1
    light = dict(zip(p.pid.to_numpy()[:p.n].tolist(), s.rho.to_numpy()[:p.n] / rho0, strict=True))
    s.measure_density()                                     # sort + build at x
    full = dict(zip(p.pid.to_numpy()[:p.n].tolist(), s.rho.to_numpy()[:p.n] / rho0, strict=True))
    assert light.keys() == full.keys()
    assert max(abs(light[k] - full[k]) for k in full) < 1e-4
    for change in (lambda: p.truncate(p.n - 1), lambda: p.grow(1), lambda: p.fields.permuted(p.n)):
        s.measure_density()                                 # lists of the present particles
        change()
        k = s.reused_lists
        s.measure_density(reuse=True)
        assert s.reused_lists == k                          # refused: built again


def test_no_event_raises_the_kinetic_energy(rng):
    t = LevelTable(4, R_STAR, 1000.0, 4.2)
    dx = float(t.spacing(1))
    g = np.arange(8) * dx + 0.3
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    x += rng.uniform(-1e-3, 1e-3, x.shape) * dx
    n = len(x)
    p = Particles(8 * n)
    p.set(x, rng.normal(size=(n, 3)), rng.integers(0, 4, n), t)
    ad = Adaptivity(p, t, AdaptivityConfig.paper(merge_guard_frames=1))
    for _ in range(6):
        d = p.numpy()
        ke0 = 0.5 * np.sum(d["m"].astype(np.float64) * np.sum(d["v"].astype(np.float64) ** 2, 1))
        s = ad.update(rng.integers(0, 4, p.n).astype(np.int32), p.n)
        d = p.numpy()
        ke1 = 0.5 * np.sum(d["m"].astype(np.float64) * np.sum(d["v"].astype(np.float64) ** 2, 1))
        assert ke1 <= ke0 * (1 + 1e-6), (s["splits"], s["merges"], ke0, ke1)


# ---------------------------------------------------------------- churn gate
def _pair(levels, **cfg):
    t = LevelTable(4, R_STAR, 1000.0, 4.2)
    x = np.array([[0.5, 0.5, 0.5], [0.5 + float(t.spacing(levels[0])), 0.5, 0.5]])[: len(levels)]
    p = Particles(64)
    p.set(x, np.zeros_like(x), np.asarray(levels), t)
    return p, Adaptivity(p, t, AdaptivityConfig(**cfg))


def test_split_waits_for_persistent_target_and_takes_one_level():
    p, ad = _pair([3], persist_refine=3, alternate=False)
    s = [ad.update(np.zeros(p.n, np.int32), p.n)["splits"] for _ in range(4)]
    assert s == [0, 0, 1, 0]                      # 3 frames of the same wish, then one event
    assert sorted(p.numpy()["level"].tolist()) == [2, 2]


@pytest.mark.slow   # not one of the physics checks the brief names (docs/decisions/test-suite-time.md)
def test_no_reversal_within_the_guard_and_cascade_after_its_guard():
    p, ad = _pair([3], persist_refine=0, persist_coarsen=0, change_guard_frames=10, cascade_guard_frames=2,
                  alternate=False, merge_guard_frames=0)
    ad.update(np.full(p.n, 2, np.int32), p.n)        # split 3 -> 2
    assert p.n == 2
    merged_at = None
    for f in range(1, 15):
        s = ad.update(np.full(p.n, 3, np.int32), p.n)
        if s["merges"]:
            merged_at = f
            break
    assert merged_at is not None and merged_at > 10
    # a split after that merge: at once by default (refinement is prompt), after its own guard if set
    for guard, want in ((0, 1), (5, 6)):
        p, ad = _pair([3], persist_refine=0, persist_coarsen=0, change_guard_frames=0, split_guard_frames=guard,
                      cascade_guard_frames=0, alternate=False, merge_guard_frames=0)
        ad.update(np.full(p.n, 2, np.int32), p.n)                  # split 3 -> 2
        ad.update(np.full(p.n, 3, np.int32), p.n)                  # merge 2 -> 3
        assert p.n == 1
        f = next((k for k in range(1, 10) if ad.update(np.full(p.n, 2, np.int32), p.n)["splits"]), None)
        assert f == want, (guard, f)
    # the same way again: 3 -> 2 at once, then 2 -> 1 only after the cascade guard
    p, ad = _pair([3], persist_refine=0, cascade_guard_frames=2, alternate=False)
    levels = []
    for _ in range(5):
        ad.update(np.zeros(p.n, np.int32), p.n)
        levels.append(int(p.numpy()["level"].min()))
    assert levels == [2, 2, 2, 1, 1]


def test_alternate_frames_split_then_merge():
    p, ad = _pair([2, 2], persist_refine=0, persist_coarsen=0, alternate=True)
    s0 = ad.update(np.full(p.n, 3, np.int32), p.n)      # frame 0: splits only
    assert s0["merges"] == 0
    s1 = ad.update(np.full(p.n, 3, np.int32), p.n)      # frame 1: merges
    assert s1["merges"] == 1


def _pair_level_gaps(d):
    """Level differences of the neighbour pairs (the solver's relation, |x_ij| < max(h_ij, h_ji))."""
    from scipy.spatial import cKDTree

    from vipfluid.solver.kernels import pair_reach_np
    pairs = cKDTree(d["x"]).query_pairs(float(d["h"].max()), output_type="ndarray")
    i, j = pairs[:, 0], pairs[:, 1]
    near = np.linalg.norm(d["x"][i] - d["x"][j], axis=1) < pair_reach_np(d["h"][i], d["h"][j])
    return np.abs(d["level"][i] - d["level"][j])[near]


def _wide_pairs(d):
    """Number of neighbour pairs more than one level apart."""
    return int(np.sum(_pair_level_gaps(d) > 1))


@pytest.mark.slow   # not one of the physics checks the brief names (docs/decisions/test-suite-time.md)
def test_level_gap_keeps_neighbours_within_one_level():
    """Events do not open a gap of two levels between listed neighbours; the flow can still
    carry fine material next to coarse. Measured (single-dam, n* = 2000, frames 20-120): 0.7-2.7 %
    of the neighbour pairs, mostly level 0 against 2 at 0.85 of the pair reach
    (docs/decisions/adaptivity-balance.md; benchmarks/adaptivity.py reports the largest gap and
    the share of particles with such a neighbour)."""
    sim = _vip(n_star=250, persist_refine=0, cascade_guard_frames=0)
    bad = total = 0
    for f in range(24):
        sim.step()
        if f % 6 == 5:
            gap = _pair_level_gaps(sim.state())
            bad += int(np.sum(gap > 1)); total += len(gap)
            assert gap.max() <= 2
    assert len(set(sim.state()["level"].tolist())) >= 3     # the test refines at all
    assert bad <= 0.01 * total, (bad, total)
    # the same run with the gate off opens wider gaps (the test can tell the difference)
    del sim
    fresh_taichi()               # first in its runtime: kernels from the offline cache
    sim = _vip(n_star=250, persist_refine=0, cascade_guard_frames=0, level_gap=0, max_split_levels=3)
    for _ in range(6):
        sim.step()
    assert _pair_level_gaps(sim.state()).max() >= 2


@pytest.mark.parametrize("balance", [True, False])
@pytest.mark.slow   # not one of the physics checks the brief names (docs/decisions/test-suite-time.md)
def test_balance_splits_a_particle_next_to_one_two_levels_finer(balance):
    """What flow does (level 0 against level 2, as a jet carries fine material into a coarse
    pool): with the 2:1 balance the coarse side of the interface splits one level at the next
    split frame although its own target is its level; without it the gap stays."""
    from vipfluid.config import SolverConfig
    from vipfluid.solver.boundary import Boundary
    from vipfluid.solver.pbf import PBFSolver
    t, x, lv = _interface_lattice(0, 2)
    p = Particles(4 * len(x))
    p.set(x, np.zeros_like(x), lv, t)
    ad = Adaptivity(p, t, AdaptivityConfig(balance=balance))
    sv = PBFSolver(p, Boundary((0, 0, 0), (1, 1, 1), [], []), t, SolverConfig(max_neighbors=256))
    sv.set_level_range(0, 2)
    sv.measure_density(project=False)                        # sorts and builds the neighbour lists
    before = p.numpy()
    wide0 = _wide_pairs(before)
    assert wide0 > 0
    s = ad.update(p.level, p.n, neighbors=sv.grid)            # frame 0: a split frame; target = own level
    d = p.numpy()
    assert np.float64(d["m"].astype(np.float64).sum()) == np.float64(before["m"].astype(np.float64).sum())
    if balance:
        assert s["balance_splits"] > 0 and s["splits"] == s["balance_splits"] and s["merges"] == 0
        assert np.all(np.isin(d["level"], (0, 1, 2)))
        assert _wide_pairs(d) <= 0.05 * wide0, (wide0, _wide_pairs(d))
    else:
        assert s["balance_splits"] == s["splits"] == 0 and _wide_pairs(d) == wide0


@pytest.mark.slow
def test_cli_sets_adaptivity_and_writes_it_to_the_manifest(tmp_path):
    import json
    import subprocess
    import sys
    out = tmp_path / "run"
    base = [sys.executable, "-m", "vipfluid.cli", "run", "--scene", "single-dam", "--method", "vip", "--n-star", "100",
            "--frames", "2", "--out", str(out)]
    r = subprocess.run(base + ["--set", "adaptivity.persist_coarsen=7", "--set", "adaptivity.level_hysteresis=1.0"],
                       capture_output=True, text=True)
    assert r.returncode == 0, r.stderr[-2000:]
    m = json.loads((out / "manifest.json").read_text())
    ad = m["config"]["adaptivity"] if "config" in m else m["adaptivity"]
    assert ad["persist_coarsen"] == 7 and ad["level_hysteresis"] == 1.0
    bad = subprocess.run(base[:-1] + [str(tmp_path / "bad"), "--set", "adaptivity.persist_coarsen=-1"],
                         capture_output=True, text=True)
    assert bad.returncode == 2 and "persist_coarsen" in bad.stderr and "Traceback" not in bad.stderr
    assert not (tmp_path / "bad").exists() or not any((tmp_path / "bad").iterdir())


def test_reference_survives_the_history_remap_of_new_particles():
    """Emitted particles arrive without history (the pid check remaps it on the host); the
    reference constraint and vip-tsp's carried saliency, written just before the update, must
    stay theirs, not become 0."""
    t = LevelTable(4, R_STAR, 1000.0, 4.2)
    x = np.array([[0.3 + 0.1 * k, 0.5, 0.5] for k in range(6)])
    p = Particles(64)
    p.set(x[:4], np.zeros((4, 3)), [2] * 4, t)
    ad = Adaptivity(p, t, AdaptivityConfig())
    ad.update(np.full(4, 2, np.int32), p.n)              # history written for pids 0-3
    p.set(x, np.zeros((6, 3)), [2] * 6, t)               # two new pids (as if emitted)
    p.pid.from_numpy(np.r_[[0, 1, 2, 3, 10, 11], np.zeros(58)].astype(np.int32))
    ref = np.zeros(64, np.float32); ref[:6] = [0.1, 0.2, 0.3, 0.4, -0.5, 0.6]
    ad.ref.from_numpy(ref)
    ad.carry.from_numpy(ref * 2)                         # vip-tsp's saliency, written the same way
    ad.update(np.full(6, 2, np.int32), p.n)              # no events, but a remap
    np.testing.assert_allclose(ad.ref.to_numpy()[:6], ref[:6])
    np.testing.assert_allclose(ad.carry.to_numpy()[:6], 2 * ref[:6])
