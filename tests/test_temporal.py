"""Temporal acceleration (§4): PTPE (Eq. 11), coarse grids (§4.3), F_pim (Eq. 12-14), Alg. 3."""
import math

import numpy as np
import pytest
import taichi as ti
from conftest import fresh_taichi

from vipfluid import Simulation
from vipfluid.config import ConfigError
from vipfluid.temporal import PAPER_A, PAPER_B, FrameRateWindow, TemporalConfig, beta, contour_mu, frame_rate_stats, tau
from vipfluid.temporal.importance import activation_probability, cell_importance, sample_active

# two threads even under an xdist worker: the bit-for-bit test below is what caught a
# thread-order race in the split fit (tests/conftest.py)
TAICHI_THREADS = 2


def test_beta_matches_the_papers_worked_values():
    assert round(beta(-1.0), 2) == 0.96 and round(beta(-10.0), 2) == 0.67
    assert beta(0.0) == 1.0 and beta(5.0) == 1.0
    np.testing.assert_allclose(beta(np.array([-1.0, 2.0])), [math.exp(-0.04), 1.0])


def test_tau_and_its_contour():
    assert tau(30.0, 0.0) == pytest.approx(30.0 - 23.68)
    assert tau(contour_mu(12.0), 12.0) == pytest.approx(0.0, abs=1e-12)
    # Table 2, SingleDam@16k LoRes: 18.1 ms (55.2 fps), delta 6.4 -> tau 28.34
    assert tau(1000 / 18.1, 6.4) == pytest.approx(28.34, abs=0.05)


def test_frame_rate_window():
    w = FrameRateWindow(window=4)
    assert w.state().tau == math.inf
    for ms in (10.0, 20.0, 10.0, 20.0, 40.0):
        w.push(ms)
    fps = np.array([50.0, 100.0, 50.0, 25.0])     # the last four frames
    st = w.state()
    mu = 4 / ((20.0 + 10.0 + 20.0 + 40.0) / 1000.0)   # frames over their time, not the rates' mean (56.25)
    assert mu == pytest.approx(44.444, abs=1e-3)
    assert st.frames == 4 and st.mu == pytest.approx(mu) and st.delta == pytest.approx(fps.std())
    assert st.tau == pytest.approx(tau(mu, fps.std()))
    with pytest.raises(ValueError, match="frame time"):
        w.push(0.0)


def test_the_mean_frame_rate_is_the_papers_frames_over_time():
    """Table 2's tau is Eq. 11 at mu = 1000 / (mean ms): HiRes SingleDam 16k, 36.6 ms, 7.2 fps -> -0.03."""
    from vipfluid.eval.paper import TABLE2
    for row in TABLE2.values():
        for ms, d, t in zip(row["ms"], row["fps_std"], row["tau"], strict=True):
            assert tau(1000.0 / ms, d) == pytest.approx(t, abs=0.02)
    st = frame_rate_stats([36.6] * 10, PAPER_A, PAPER_B)
    assert st["fps_mean"] == pytest.approx(1000 / 36.6)


def test_the_model_clock_s_noise_reproduces_the_papers_constant_count_runs():
    """The timing noise (docs/decisions/temporal-clock-noise.md), fitted to the fps deltas of the
    paper's LoRes and HiRes runs: over 3000 frames at each of their 12 frame times it gives their
    delta within 4.5 fps (the largest gap is 4.0, Faucet 16k HiRes: 6.4 against the paper's 10.4) and
    the sign of their tau but where the paper's is within 1 fps of 0; mean-preserving; seeded by
    (seed, frame) alone; off at 0 it is the deterministic line."""
    from vipfluid.eval.paper import TABLE2
    tc = TemporalConfig()
    frames = np.arange(1, 3001)
    deltas = []
    for row in TABLE2.values():
        for j in (0, 4):                      # LoRes, HiRes: constant counts
            ms = row["ms"][j]
            n = (ms - tc.clock_c0_ms) / (1e-3 * (tc.clock_c1_us + tc.clock_c2_us))
            t = tc.frames_ms(np.full(len(frames), n), np.ones(len(frames)), frames, 0)
            assert t.mean() == pytest.approx(ms, rel=0.01)
            st = frame_rate_stats(t, tc.ptpe_a, tc.ptpe_b)
            assert abs(st["fps_std"] - row["fps_std"][j]) < 4.5
            deltas.append((st["fps_std"], row["fps_std"][j]))
            if abs(row["tau"][j]) > 1.0:
                assert np.sign(st["tau"]) == np.sign(row["tau"][j])
    ours, paper = np.array(deltas).T
    assert abs(ours.mean() - paper.mean()) < 0.5
    # seeded: the same (seed, frame) the same factor, another seed another sequence
    a = tc.frames_ms([1e5] * 50, [1.0] * 50, np.arange(50), 3)
    assert np.array_equal(a, tc.frames_ms([1e5] * 50, [1.0] * 50, np.arange(50), 3))
    assert not np.allclose(a, tc.frames_ms([1e5] * 50, [1.0] * 50, np.arange(50), 4))
    assert tc.clock_ms(1e5, 1e5, 7, 3) == pytest.approx(a[7])
    quiet = TemporalConfig(clock_noise_sd0=0.0, clock_noise_sd_per_ms=0.0)
    assert np.array_equal(quiet.frames_ms([1e5] * 5, [1.0] * 5, np.arange(5), 3), quiet.frames_ms([1e5] * 5, [1.0] * 5))
    assert quiet.clock_ms(1e5, 1e5, 7, 3) == tc.clock_ms(1e5, 1e5)
    # the fitted noise is the paper's machine's: another cost line has none unless it says so
    cpu = TemporalConfig(clock_c0_ms=0.0, clock_c1_us=10.4, clock_c2_us=5.2)
    assert cpu.noise_sd() == (0.0, 0.0) and cpu.clock_ms(1e5, 1e5, 7, 3) == cpu.clock_ms(1e5, 1e5)
    assert TemporalConfig(clock_c0_ms=0.0, clock_noise_sd0=0.1).noise_sd() == (0.1, 0.0)
    assert tc.noise_sd() == (0.0915, 0.00329)


def test_config_errors_are_one_line():
    for bad, field in [({"window": 1}, "window"), ({"clock": "gpu"}, "clock"), ({"grid": [10, 0, 10]}, "grid"),
                       ({"ptpe_b": -1}, "ptpe_b"), ({"nope": 1}, "nope")]:
        with pytest.raises(ConfigError) as e:
            TemporalConfig.from_dict(bad)
        assert field in str(e.value) and "\n" not in str(e.value)


def test_grid_down_and_upsampling_of_a_uniform_field_is_exact(rng):
    import taichi as ti
    from vipfluid.temporal.grids import CoarseGrid
    g = CoarseGrid((0, 0, 0), (1, 2, 1), (4, 5, 3), 4)
    n = 2000
    x = ti.Vector.field(3, ti.f32, n); v = ti.Vector.field(3, ti.f32, n)
    m = ti.field(ti.f32, n); lv = ti.field(ti.i32, n); act = ti.field(ti.i32, n)
    L = rng.integers(0, 4, n)
    x.from_numpy((rng.random((n, 3)) * [1, 2, 1]).astype(np.float32))
    u = np.array([0.3, -1.7, 0.05], np.float32)
    v.from_numpy(np.tile(u, (n, 1)))
    m.from_numpy((2.0 ** L * 1.3e-3).astype(np.float32)); lv.from_numpy(L.astype(np.int32))
    act.from_numpy((rng.random(n) < 0.5).astype(np.int32))
    g.splat(n, x, v, m, lv, act, 1)
    q = rng.random((500, 3)) * [1.4, 2.4, 1.4] - 0.2       # inside, on faces and outside
    out, ok = g.sample_numpy(q, rng.integers(0, 4, 500))
    assert ok.all()
    np.testing.assert_allclose(out, np.tile(u, (500, 1)), rtol=1e-6, atol=1e-7)   # f32 rounding only
    d = g.numpy()
    ek = 0.5 * m.to_numpy().astype(np.float64) * float(u @ u)
    assert d["Ek"].sum() == pytest.approx(ek.sum(), rel=1e-5)       # E_k from every particle
    # V from the solved particles only: a cell whose solved particles all move differs
    v2 = np.tile(u, (n, 1)); v2[act.to_numpy() == 0] = 0.0
    v.from_numpy(v2)
    g.splat(n, x, v, m, lv, act, 1)
    out, _ = g.sample_numpy(q, rng.integers(0, 4, 500))
    np.testing.assert_allclose(out, np.tile(u, (500, 1)), rtol=1e-6, atol=1e-7)
    # an empty grid has nothing to give
    g.splat(0, x, v, m, lv, act, 1)
    assert not g.sample_numpy(q[:5], np.zeros(5, int))[1].any()


def test_a_cell_of_one_solved_particle_does_not_drive_its_unsolved_neighbours(rng):
    """faucet, n* = 250: an unsolved level-2 particle took the level-2 velocity of a cell whose
    only solved level-2 particle was the one it overlapped; it followed it, and the pair pushed
    each other to 43 m/s. sample_confident weighs a cell by its solved mass (full from
    PASSIVE_MIN_SAMPLES particles on) and gives the rest to the all-level mean, then to the
    particle's own velocity."""
    import taichi as ti
    from vipfluid.solver.pbf import PASSIVE_MIN_SAMPLES
    from vipfluid.temporal.grids import CoarseGrid
    g = CoarseGrid((0, 0, 0), (1, 1, 1), (4, 4, 4), 4)
    n = 401
    x = ti.Vector.field(3, ti.f32, n); v = ti.Vector.field(3, ti.f32, n)
    m = ti.field(ti.f32, n); lv = ti.field(ti.i32, n); act = ti.field(ti.i32, n)
    xs = np.full((n, 3), 0.375, np.float32)                     # all in one cell's centre
    xs[1:] += (rng.random((n - 1, 3)) - 0.5).astype(np.float32) * 0.2
    L = np.zeros(n, np.int32); L[0] = 2
    vs = np.zeros((n, 3), np.float32); vs[0] = (0, 20.0, 0)      # one fast solved level-2 particle
    x.from_numpy(xs); v.from_numpy(vs); lv.from_numpy(L)
    m.from_numpy((2.0 ** L).astype(np.float32)); act.from_numpy(np.ones(n, np.int32))
    g.splat(n, x, v, m, lv, act, 1)
    q = np.array([[0.375, 0.375, 0.375]])
    old, ok = g.sample_numpy(q, [2])
    assert ok[0] == 1 and old[0, 1] == pytest.approx(20.0)      # the old upsample: that particle's velocity
    V, beta = g.sample_confident_numpy(q, [2], PASSIVE_MIN_SAMPLES * 4.0)
    assert beta[0] == pytest.approx(1.0)                        # the cell is full of level-0 mass
    assert V[0, 1] == pytest.approx(20.0 / PASSIVE_MIN_SAMPLES + (1 - 1 / PASSIVE_MIN_SAMPLES) * 20.0 * 4 / (4 + 400), rel=1e-4)
    assert V[0, 1] < 6.0
    # alone in the grid: a quarter of the way to the grid's velocity, the rest its own
    act.from_numpy(np.r_[1, np.zeros(n - 1, np.int32)].astype(np.int32))
    g.splat(n, x, v, m, lv, act, 1)
    V, beta = g.sample_confident_numpy(q, [2], PASSIVE_MIN_SAMPLES * 4.0)
    assert beta[0] == pytest.approx(1 / PASSIVE_MIN_SAMPLES) and V[0, 1] == pytest.approx(20.0)
    # a dense uniform field is taken whole, as by sample()
    v.from_numpy(np.tile(np.float32([0.3, -1.7, 0.05]), (n, 1))); act.from_numpy(np.ones(n, np.int32))
    g.splat(n, x, v, m, lv, act, 1)
    V, beta = g.sample_confident_numpy(q, [0], PASSIVE_MIN_SAMPLES * 1.0)
    assert beta[0] == pytest.approx(1.0) and V[0] == pytest.approx([0.3, -1.7, 0.05], rel=1e-5)


def _grids(V):
    L, gz, gy, gx, _ = V.shape
    return {"V": V, "has": np.ones((L, gz, gy, gx), np.int32), "Vall": V.mean(0),
            "has_all": np.ones((gz, gy, gx), np.int32), "Ek": np.ones((gz, gy, gx))}


def test_importance_terms():
    L, g = 4, 6
    uniform = np.tile(np.array([1.0, 0.0, 0.0]), (L, g, g, g, 1))
    assert np.abs(cell_importance(_grids(uniform))).max() < 1e-12      # no variation at all
    shear = uniform.copy()
    shear[..., 0] = np.linspace(0, 2, g)[None, :, None, None]          # u_x varies along z
    f = cell_importance(_grids(shear))
    assert f.min() > 0
    cross = uniform.copy()
    cross[1] *= 3.0                                                    # level 1 disagrees
    fc = cell_importance(_grids(cross))
    assert fc[0].mean() > 0 and fc[0].mean() > 1e3 * abs(cell_importance(_grids(uniform))[0]).mean()
    empty = _grids(shear)
    empty["has_all"][0] = 0
    assert (cell_importance(empty)[:, 0] == 0).all()


def test_activation_probability_and_sampling():
    rng = np.random.default_rng(5)
    F = rng.exponential(size=20000)
    b = beta(-10.0)
    p = activation_probability(F, b)
    assert p.min() >= b - 1e-12 and p.max() <= 1.0 and (p == 1.0).mean() == pytest.approx(0.05, abs=0.01)
    act = sample_active(p, seed=3, frame=7)
    sigma = math.sqrt(np.sum(p * (1 - p))) / len(p)
    assert abs(act.mean() - p.mean()) < 4 * sigma
    np.testing.assert_array_equal(act, sample_active(p, seed=3, frame=7))      # seeded
    assert (activation_probability(np.zeros(10), b) == 1.0).all()


def _run(method, frames, temporal=None, n_star=250):
    sim = Simulation("single-dam", n_star=n_star, method=method, view_size=(160, 90), temporal=temporal)
    out = []
    by_restab = [0]        # lists the restabilisation reused (the pre-pass's of the same frame)
    if sim.tsp is not None:
        restabilise = sim.tsp.restabilise

        def counted():
            r0 = sim.solver.reused_lists
            it = restabilise()
            by_restab[0] += sim.solver.reused_lists - r0
            return it
        sim.tsp.restabilise = counted
    for _ in range(frames):
        s = sim.step()
        n = sim.particles.n
        d = sim.particles.numpy()
        out.append((s, dict(sim.tsp.last) if sim.tsp else None, int(sim.solver.grid.n_nbr.to_numpy()[:n].sum()),
                    {"pid": d["pid"], "level": d["level"], "active": sim.solver.active.to_numpy()[:n].copy(),
                     "reused": sim.solver.reused_lists - by_restab[0]}))
    return sim, out


@pytest.mark.slow
def test_the_pre_pass_reuses_lists_only_after_a_frame_that_solved_every_particle(runs):
    """An unsolved particle gets no neighbour list (Alg. 3), so the adaptivity's density pre-pass
    of the next frame must sort and build again (pbf.measure_density(reuse=True))."""
    vip = [r[3] for r in runs["vip"][1]]
    assert vip[-1]["reused"] - vip[0]["reused"] >= len(vip) - 3      # no emitter: nearly every frame
    on = [r[3] for r in runs["on"][1]]
    refused = 0
    for a, b in zip(on, on[1:], strict=False):
        if b["reused"] > a["reused"]:
            assert a["active"].all()
        refused += b["reused"] == a["reused"]
    assert refused > 400


@pytest.mark.slow
def test_unsolved_particles_do_not_split_in_the_next_frame(runs):
    """Alg. 3 l. 16: a particle unsolved in frame f keeps at least its level through frame f+1's
    events (its pid survives a split as child 0's, so a split would show as a finer level)."""
    rows = runs["on"][1]
    checked = 0
    for (_, _, _, a), (_, _, _, b) in zip(rows[2:], rows[3:], strict=False):
        unsolved = dict(zip(a["pid"][a["active"] == 0].tolist(), a["level"][a["active"] == 0].tolist(), strict=True))
        after = dict(zip(b["pid"].tolist(), b["level"].tolist(), strict=True))
        both = [q for q in unsolved if q in after]
        assert all(after[q] >= unsolved[q] for q in both), [(q, unsolved[q], after[q]) for q in both if after[q] < unsolved[q]][:5]
        checked += len(both)
    assert checked > 1000


@pytest.fixture(scope="module")
def runs():
    """vip, vip-tsp with the controller off, and vip-tsp under a 200 ms model clock (5 fps:
    tau ~ -18.7 from the second frame on, beta ~ 0.47), all from the same start."""
    out = {}
    for name, method, frames, temporal in (("vip", "vip", 25, None),
                                           ("off", "vip-tsp", 25, {"controller": "off", "clock_c0_ms": 200.0}),
                                           ("on", "vip-tsp", 500, {"clock_c0_ms": 200.0})):
        fresh_taichi(TAICHI_THREADS)        # each run first in its runtime: cached kernels
        sim, rows = _run(method, frames, temporal)
        out[name] = (sim if name == "on" else _Kept(sim.state()), rows)
    return out


class _Kept:
    """What the tests read of a run whose runtime is gone: its final state."""

    def __init__(self, state):
        self._state = state

    def state(self):
        return self._state


@pytest.mark.slow
def test_vip_tsp_with_the_controller_off_is_vip_bit_for_bit(runs):
    (a, _), (b, rows) = runs["vip"], runs["off"]
    assert all(r[0].tau < 0 for r in rows[3:]) and all(r[0].active_fraction == 1.0 for r in rows)
    sa, sb = a.state(), b.state()
    for k in ("x", "v", "m", "level", "pid"):
        np.testing.assert_array_equal(sa[k], sb[k])


@pytest.mark.slow
def test_vip_tsp_accelerates_when_tau_is_negative(runs):
    sim, rows = runs["on"]
    stats = [r[0] for r in rows]
    on = rows[2:]
    assert all(r[0].tau < 0 and r[0].beta == pytest.approx(beta(r[0].tau)) for r in on)
    # measured active fraction against the mean of p_i, over the run (binomial sampling error)
    act = np.array([r[1]["active_fraction"] for r in on]); pm = np.array([r[1]["p_mean"] for r in on])
    n = np.array([r[0].particles for r in on])
    assert abs(act.mean() - pm.mean()) < 4 * math.sqrt(np.mean(pm * (1 - pm) / n) / len(on))
    assert 0.45 < act.mean() < 0.95
    # the solver's work (neighbour pairs it processes, per particle) drops in proportion
    full, part = runs["off"][1][4:20], rows[4:20]
    per = lambda rs: np.mean([r[2] / r[0].particles for r in rs])
    frac = np.mean([r[1]["active_fraction"] for r in part])
    assert per(part) / per(full) == pytest.approx(frac, rel=0.2)
    masses = np.array([s.mass for s in stats])
    assert np.max(np.abs(masses - sim.initial_mass)) / sim.initial_mass < 1e-6
    st = sim.state()
    assert np.isfinite(st["x"]).all() and np.isfinite(st["v"]).all() and sim.outside_domain() == 0
    counts = np.array([s.particles for s in stats])
    n0 = round(sim.initial_mass / float(sim.table.mass(3)))
    assert counts.min() >= n0 and counts.max() <= 8 * n0
    # a blow-up guard, not a quality measure: the largest speed of a run this small is one spray
    # droplet (the 10,000-frame soak at this n*, scripts/soak.py, reports the largest speed of
    # each method and scene)
    assert max(s.max_speed for s in stats) < 50.0


@ti.data_oriented
class _NoGrid:
    """A passive velocity source with no data anywhere: an inactive particle keeps its own
    velocity (plus what its solved neighbours' constraints give it)."""

    def splat(self, *args):
        pass

    @ti.func
    def sample(self, x, level):
        return ti.Vector([0.0, 0.0, 0.0]), 0

    @ti.func
    def sample_confident(self, x, level, m_min):
        return ti.Vector([0.0, 0.0, 0.0]), 0.0


@pytest.mark.slow   # not one of the physics checks the brief names (docs/decisions/test-suite-time.md)
def test_unsolved_particles_take_the_reaction_of_their_solved_neighbours():
    """Alg. 3 with Newton's third law (docs/decisions/temporal-substeps.md): a compressed
    block, left half unsolved, no gravity: one substep's corrections leave the momentum at 0.
    Without the reaction the solved half pushes itself off the unsolved one (the energy that
    made vip-tsp take twice vip's CFL substeps)."""
    from vipfluid.config import SolverConfig
    from vipfluid.solver.boundary import Boundary
    from vipfluid.solver.particles import LevelTable, Particles
    from vipfluid.solver.pbf import PBFSolver
    t = LevelTable(4, 0.01, 1000.0, 4.2)
    xs, lv = [], []
    for L, x0, x1 in ((0, 0.40, 0.50), (1, 0.50, 0.60)):          # mixed masses across the cut
        dx = 0.85 * float(t.spacing(L))
        ax = np.arange(x0 + dx / 2, x1, dx)
        yz = np.arange(0.45 + dx / 2, 0.55, dx)
        X = np.stack(np.meshgrid(ax, yz, yz, indexing="ij"), -1).reshape(-1, 3)
        xs.append(X); lv.append(np.full(len(X), L))
    x, lv = np.concatenate(xs), np.concatenate(lv)
    p = Particles(len(x) + 16)
    p.set(x, np.zeros_like(x), lv, t)
    sv = PBFSolver(p, Boundary((0, 0, 0), (1, 1, 1), [], []), t, SolverConfig(max_neighbors=256, gravity=(0.0, 0.0, 0.0)))
    sv.set_level_range(0, 1)
    sv.passive = _NoGrid()
    sv.set_active(p.numpy()["x"][:, 0] > 0.47)            # the cut runs through the fine half
    sv.substep(1.0 / 600.0)
    d = p.numpy()
    mom = (d["m"][:, None].astype(np.float64) * d["v"]).sum(0)
    scale = (d["m"].astype(np.float64) * np.linalg.norm(d["v"], axis=1)).sum()
    assert scale > 0
    assert np.abs(mom).max() <= 1e-4 * scale, (mom, scale)


def test_an_unsolved_particle_takes_no_grid_velocity_into_a_solid():
    """Alg. 3 l. 15 near a wall (docs/decisions/temporal-no-inflow.md): a coarse cell's mean
    carries the surge past the far wall into it; an unsolved particle there took it, was projected
    back each substep and packed its solved neighbours against the wall (single-dam n* = 2000 under
    tau < 0: 18.4 m/s against vip's 10.7). Within its support of a solid the component into it goes;
    tangential motion and motion away from it stay, and farther than h nothing changes."""
    import taichi as ti
    from vipfluid.solver.boundary import Boundary
    b = Boundary((0, 0, 0), (1, 1, 1), boxes=[((0.4, 0.0, 0.4), (0.6, 0.5, 0.6))])
    out = ti.Vector.field(3, ti.f32, 5)

    @ti.kernel
    def k(h: ti.f32):
        xs = ti.Matrix([[0.98, 0.5, 0.5], [0.98, 0.5, 0.5], [0.5, 0.52, 0.5], [0.9, 0.5, 0.5], [0.38, 0.2, 0.5]])
        vs = ti.Matrix([[3.0, 1.0, 0.0], [-3.0, 1.0, 0.0], [0.0, -2.0, 0.5], [3.0, 0.0, 0.0], [2.0, -1.0, 0.0]])
        for i in ti.static(range(5)):
            out[i] = b.no_inflow(ti.Vector([xs[i, 0], xs[i, 1], xs[i, 2]]), ti.Vector([vs[i, 0], vs[i, 1], vs[i, 2]]),
                                 h, b.n_planes, b.n_boxes)

    k(0.05)
    v = out.to_numpy()
    assert v[0] == pytest.approx([0.0, 1.0, 0.0])       # into the x = 1 wall: gone, the slide kept
    assert v[1] == pytest.approx([-3.0, 1.0, 0.0])      # away from it: kept
    assert v[2] == pytest.approx([0.0, 0.0, 0.5])       # down onto the box's top: gone
    assert v[3] == pytest.approx([3.0, 0.0, 0.0])       # 0.1 from the wall, h = 0.05: untouched
    assert v[4] == pytest.approx([0.0, -1.0, 0.0])      # into the box's side face: gone; the floor is 0.2 away



def _ke_run(n_star, frames, method, temporal=None):
    sim = Simulation("single-dam", n_star=n_star, method=method, view_size=(160, 90), temporal=temporal)
    ke, vmax, restab = [], 0.0, []
    for _ in range(frames):
        s = sim.step()
        n = sim.particles.n
        v = sim.particles.v.to_numpy()[:n].astype(np.float64)
        ke.append(0.5 * float((sim.particles.m.to_numpy()[:n] * (v * v).sum(1)).sum()))
        vmax = max(vmax, s.max_speed)
        restab.append(s.restabilise_iterations)
    return np.array(ke), vmax, restab


@pytest.mark.slow
def test_unsolved_particles_neither_damp_nor_heat_the_flow():
    """Alg. 3 l. 15 (docs/decisions/temporal-passive-velocity.md): an unsolved particle keeps its
    own velocity, and the compression it gathers without a constraint of its own is taken out,
    position only, before the next frame. Under tau < 0 (a 100 ms model clock, ~72 % solved) the
    dam break keeps vip's energy (n* = 1000, frames 71-90: 0.96x when written). The paper's
    literal reading, the coarse grid's mean replacing the velocity at every substep, damps it
    (0.26x); the own velocity without the restabilisation blows up (232 m/s by frame 90)."""
    clock = {"clock_c0_ms": 100.0}
    vip, vmax_vip, _ = _ke_run(1000, 90, "vip")
    tsp, vmax_tsp, restab = _ke_run(1000, 90, "vip-tsp", clock)
    pic, _, _ = _ke_run(1000, 90, "vip-tsp", {**clock, "grid_share": 1.0, "restabilise": False})
    late = slice(70, 90)
    r_tsp, r_pic = tsp[late].mean() / vip[late].mean(), pic[late].mean() / vip[late].mean()
    assert 0.8 < r_tsp < 1.25, (r_tsp, r_pic)
    assert r_pic < 0.5, r_pic                       # the test tells the two readings apart
    assert vmax_tsp < 1.5 * vmax_vip, (vmax_tsp, vmax_vip)
    assert max(restab) > 0 and restab[0] == 0       # it ran, and only after a frame left some unsolved
    _, vmax_raw, _ = _ke_run(1000, 30, "vip-tsp", {**clock, "restabilise": False})
    assert vmax_raw > 2.0 * vmax_vip, (vmax_raw, vmax_vip)
