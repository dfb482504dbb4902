"""One flow at any time step: the solver's terms act per unit time, not per substep or per
iteration (docs/decisions/solver-timestep.md; benchmarks/timestep.py measures the full-size runs)."""
import numpy as np
import pytest
import taichi as ti

from conftest import box_scene, fresh_taichi
from vipfluid import Simulation

FRESH_RUNTIME_PER_TEST = True

G = 9.81


def _front(sim):
    return float(np.percentile(sim.state()["x"][:, 0], 99.8))


def _ke(sim):
    st = sim.state()
    return 0.5 * float(np.dot(st["m"].astype(np.float64), (st["v"].astype(np.float64) ** 2).sum(1)))


def test_a_dam_break_at_a_quarter_of_the_cfl_is_the_same_flow():
    """single-dam, hires, n* = 250: the default CFL against a quarter of it (3.5x the substeps):
    the surge front within 2 % of the tank at frames 5, 10, 12, the kinetic energy within 15 % at
    frames 10 and 12 (benchmarks/timestep.py holds the full-size runs to 1 % and 5 %). With s_corr
    added in every Jacobi iteration the small-step column rose instead of collapsing (its surge
    front at frame 10 was 0.7 m ahead)."""
    out = {}
    for name, solver in (("default", {}), ("quarter", {"cfl": 0.15, "max_dt": 0.00125})):
        fresh_taichi()
        sim = Simulation("single-dam", n_star=250, method="hires", solver=solver)
        y0 = float(sim.state()["x"][:, 1].mean())
        rows = []
        for _ in range(12):
            s = sim.step()
            rows.append((_front(sim), _ke(sim), s.substeps))
        out[name] = (rows, y0, float(sim.state()["x"][:, 1].mean()), sim.outside_domain())
    (a, ya0, ya, oa), (b, yb0, yb, ob) = out["default"], out["quarter"]
    assert oa == ob == 0
    assert np.mean([r[2] for r in b]) > 3.0 * np.mean([r[2] for r in a])      # the small step is small
    L = 3.2
    for f in (5, 10, 12):
        assert abs(b[f - 1][0] - a[f - 1][0]) < 0.02 * L, (f, a[f - 1][0], b[f - 1][0])
    for f in (10, 12):       # (the first frames' collapse is 24 % livelier at the small step at this n*)
        assert b[f - 1][1] == pytest.approx(a[f - 1][1], rel=0.15), (f, a[f - 1][1], b[f - 1][1])
    assert yb < yb0 and ya < ya0                                              # both columns fall


def _block(t, spacing_factor, level=0, lo=0.42, hi=0.58):
    dx = spacing_factor * float(t.spacing(level))
    ax = np.arange(lo + dx / 2, hi, dx)
    return np.stack(np.meshgrid(ax, ax, ax, indexing="ij"), -1).reshape(-1, 3)


@ti.data_oriented
class _NoGrid:
    """A passive velocity source with no data: an unsolved particle keeps its own velocity plus
    what its solved neighbours' constraints give it (tests/test_temporal.py)."""

    def splat(self, *args):
        pass

    @ti.func
    def sample(self, x, level):
        return ti.Vector([0.0, 0.0, 0.0]), 0

    @ti.func
    def sample_confident(self, x, level, m_min):
        return ti.Vector([0.0, 0.0, 0.0]), 0.0


def _solver(x, v, t, **cfg):
    from vipfluid.config import SolverConfig
    from vipfluid.solver.boundary import Boundary
    from vipfluid.solver.particles import Particles
    from vipfluid.solver.pbf import PBFSolver
    p = Particles(len(x) + 16)
    p.set(x, v, np.zeros(len(x), int), t)
    sv = PBFSolver(p, Boundary((0, 0, 0), (1, 1, 1), [], []), t, SolverConfig(max_neighbors=128, **cfg))
    sv.set_level_range(0, 0)
    return p, sv


def test_unsolved_and_solved_particles_take_dt_consistent_reactions():
    """The same state, one substep at dt and at dt/4: every particle's velocity change per unit
    time is the same (here: an under-dense block in free fall with one velocity, so the density
    constraint is inactive and XSPH and vorticity vanish; half of it unsolved, Alg. 3). A
    displacement per iteration (s_corr as printed) gives Δv/dt ∝ 1/dt^2, and the unsolved
    particles took it as v += corr/dt."""
    from vipfluid.solver.particles import LevelTable
    t = LevelTable(4, 0.01, 1000.0, 4.2)
    x = _block(t, 1.12)
    u = np.tile([0.3, -0.2, 0.1], (len(x), 1))
    acc = {}
    for dt in (1.0 / 240.0, 1.0 / 960.0):
        fresh_taichi()
        p, sv = _solver(x, u, t)
        sv.passive = _NoGrid()
        sv.set_active(x[:, 0] > 0.5)
        sv.substep(dt)
        d = p.numpy()
        order = np.argsort(d["pid"])
        acc[dt] = (d["v"][order].astype(np.float64) - u) / dt
    a1, a2 = acc[1.0 / 240.0], acc[1.0 / 960.0]
    g = np.array([0.0, -G, 0.0])
    # the block is under-dense: no constraint acts, and the acceleration is the same at both steps
    assert np.abs(a1 - a2).max() < 0.02 * G, np.abs(a1 - a2).max()
    assert np.abs(a1 - g).max() < 0.5 * G          # and close to free fall (s_corr as a force is small)


@pytest.mark.slow   # 12 s, not one of the brief's physics checks (docs/decisions/test-suite-time.md)
def test_xsph_blends_velocities_at_a_rate_per_second():
    """XSPH over one frame at 4 and at 16 substeps: the same smoothing of a random velocity field
    (a blend per substep smooths 4x more at 16 substeps)."""
    from vipfluid.solver.particles import LevelTable
    t = LevelTable(4, 0.01, 1000.0, 4.2)
    x = _block(t, 1.12)
    rng = np.random.default_rng(5)
    v0 = rng.normal(0.0, 0.05, x.shape)
    v0 -= v0.mean(0)
    out = {}
    for k in (4, 16):
        fresh_taichi()
        p, sv = _solver(x, v0, t, gravity=(0.0, 0.0, 0.0), scorr_k=0.0, vorticity_epsilon=0.0, xsph_c=0.05)
        for _ in range(k):
            sv.substep(1.0 / 60.0 / k)
        d = p.numpy()
        out[k] = d["v"][np.argsort(d["pid"])].astype(np.float64)
    smooth4 = np.linalg.norm(out[4] - v0)
    assert smooth4 > 0.05 * np.linalg.norm(v0)     # XSPH acts
    assert np.linalg.norm(out[16] - out[4]) < 0.1 * smooth4, (np.linalg.norm(out[16] - out[4]), smooth4)


@pytest.mark.slow   # 44 s; "the same flow at two time steps" stays in make test (docs/decisions/test-suite-time.md)
def test_a_resting_column_stays_at_rest_at_any_substep_count():
    """A settled column held at 1, 4 and 16 substeps a frame: kinetic energy below 1e-4 J per
    particle, no clumping at the free surface (nearest neighbour of the top layers >= 0.8 of the
    spacing). (It settles first at the default step: the fill leaves half a spacing at the floor;
    benchmarks/timestep.py holds it 300 frames.)"""
    from scipy.spatial import cKDTree
    sc = box_scene(((0, 0, 0), (0.2, 0.5, 0.2)), [((0, 0, 0), (0.2, 0.3, 0.2))])
    n_star = int(round(0.2 * 0.3 * 0.2 / 0.02**3 / 8))
    sim = Simulation(sc, n_star=n_star, method="hires")
    for _ in range(60):
        sim.step()
    st = {k: v.copy() for k, v in sim.state().items()}
    fdt = 1.0 / 60.0
    for substeps in (1, 4, 16):
        fresh_taichi()
        held = Simulation(sc, n_star=n_star, method="hires", solver={"cfl": 1.0, "max_dt": fdt / substeps * (1 + 1e-6)})
        held.load_state({k: st[k] for k in ("x", "v", "level")}, time=sim.time, frame=sim.frame, convert=False)
        spacing, h = float(held.table.spacing(0)), float(held.table.support(0))
        n = held.particles.n
        ke = []
        for _ in range(60):
            s = held.step()
            assert s.substeps == substeps
            ke.append(_ke(held) / n)
        x = held.state()["x"].astype(np.float64)
        d, _ = cKDTree(x).query(x, k=2)
        top = x[:, 1] > x[:, 1].max() - h
        assert max(ke) < 1e-4, (substeps, max(ke))
        assert d[top, 1].min() >= 0.8 * spacing, (substeps, d[top, 1].min() / spacing)
        assert held.outside_domain() == 0


@pytest.mark.slow
def test_a_converted_checkpoint_gains_no_energy():
    """§5.2.1's conversion (Simulation.load_state): HiRes's frame 100 of single-dam converted to
    LoRes, FovFluid and Ours, five frames on. With s_corr as a displacement per iteration each
    converted state heated up while HiRes's cooled (KE 1.5-2.7x HiRes's, n* = 500, the converted
    fluid rising); now none is above 1.10x HiRes's in any of the five frames. The merges take out
    the relative motion of the merged particles (LoRes keeps about 40 % of the KE at the merge),
    so the coarse methods sit below; none collapses (with s_corr off, LoRes fell to 0.14x).
    The conversion's relaxation settles s_corr's pair repulsion too (solver.convert_settle,
    docs/decisions/conversion-settle.md): stopped on compression alone, as after a frame's
    merges, the converted LoRes state reached 1.88x HiRes's KE in the third frame."""
    ref = Simulation("single-dam", n_star=500, method="hires")
    for _ in range(100):
        ref.step()
    st, t, cap = {k: v.copy() for k, v in ref.state().items()}, ref.time, ref.capacity
    k_ref = []
    for _ in range(5):
        ref.step()
        k_ref.append(_ke(ref))
    assert k_ref[-1] < k_ref[0]                          # HiRes's flow loses energy here
    for method in ("lores", "fovfluid", "vip"):
        fresh_taichi()
        sim = Simulation("single-dam", n_star=500, method=method, capacity=cap, view_size=(320, 180))
        sim.load_state({k: st[k] for k in ("x", "v", "level")}, time=t, frame=100)
        ratios = []
        for k in k_ref:
            sim.step()
            ratios.append(_ke(sim) / k)
        assert max(ratios) <= 1.10, (method, ratios)
        assert min(ratios) >= 0.35, (method, ratios)
        assert sim.outside_domain() == 0
    fresh_taichi()
    sim = Simulation("single-dam", n_star=500, method="lores", capacity=cap, solver={"convert_settle": 0.0})
    sim.load_state({k: st[k] for k in ("x", "v", "level")}, time=t, frame=100)
    for _ in range(3):
        sim.step()
    assert _ke(sim) / k_ref[2] > 1.3                      # compression alone: s_corr's release heats
