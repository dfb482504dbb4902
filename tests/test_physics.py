"""Physics checks of the PBF solver: rest density, dam break vs experiment, conservation,
stability, determinism, momentum of the constraint projection."""
import math
from pathlib import Path

import numpy as np
import pytest

from conftest import box_scene, fresh_taichi, n_star_for
from vipfluid import Simulation

FRESH_RUNTIME_PER_TEST = True   # a fresh Taichi runtime per test: kernels from the offline cache (conftest)

VALIDATION = Path(__file__).resolve().parent / "data" / "dam_break_koshizuka_oka_1996.csv"   # source: data/README.md


def test_resting_column_reaches_rest_density():
    sc = box_scene(((0, 0, 0), (0.3, 0.8, 0.3)), [((0, 0, 0), (0.3, 0.5, 0.3))])
    sim = Simulation(sc, n_star=n_star_for(0.3 * 0.5 * 0.3, 0.02), method="hires")
    for _ in range(120):  # 2 s
        s = sim.step()
    st = sim.state()
    rho = sim.solver.rho.to_numpy()[: sim.particles.n]
    h = float(sim.table.support(0))
    top = st["x"][:, 1].max()
    inner = st["x"][:, 1] < top - h            # away from the free surface
    assert abs(rho[inner].mean() / 1000.0 - 1.0) < 0.01
    assert sim.outside_domain() == 0
    assert s.mass == pytest.approx(sim.initial_mass, rel=0, abs=0)
    speed = np.linalg.norm(st["v"], axis=1)
    assert speed.mean() < 0.05                 # settled (m/s)
    assert np.isfinite(st["x"]).all()


def _koshizuka_oka():
    rows = [l for l in VALIDATION.read_text().splitlines() if l and not l.startswith("#")][1:]
    return np.array([[float(a) for a in r.split(",")] for r in rows])


def test_dam_break_front_matches_koshizuka_oka():
    """Column L wide, 2L high (a thin 3D slab); surge front Z = x/L vs T = t sqrt(2g/L).

    The front is the x reached by the leading 0.2 % of the particles, so that a single
    droplet thrown ahead does not count as the surge (docs/decisions/wall-friction.md)."""
    L, res = 0.2, 25
    D = 6 * L / res
    sc = box_scene(((0, 0, 0), (4 * L, 2.2 * L, D)), [((0, 0, 0), (L, 2 * L, D))])
    sim = Simulation(sc, n_star=n_star_for(L * 2 * L * D, L / res), method="hires")
    g = 9.81
    scale = math.sqrt(2 * g / L)
    T, Z = [0.0], [1.0]
    while sim.time * scale < 3.0:
        sim.step()
        T.append(sim.time * scale)
        Z.append(np.percentile(sim.state()["x"][:, 0], 99.8) / L)
    exp = _koshizuka_oka()
    for Te, Ze in exp[(exp[:, 0] > 0) & (exp[:, 0] <= 3.0)]:
        Zs = np.interp(Te, T, Z)
        assert abs(Zs - Ze) / Ze < 0.10, f"T={Te}: simulated Z={Zs:.3f}, experiment {Ze:.3f}"
    assert sim.outside_domain() == 0


def test_single_dam_is_stable_over_2000_steps():
    sim = Simulation("single-dam", n_star=400, method="hires")
    steps = 0
    masses = []
    while steps < 2000:
        s = sim.step()
        steps += s.substeps
        masses.append(s.mass)
        assert math.isfinite(s.max_speed)
    st = sim.state()
    assert np.isfinite(st["x"]).all() and np.isfinite(st["v"]).all()
    assert sim.outside_domain() == 0
    assert np.ptp(masses) == 0.0                       # no emitters: mass is constant
    assert s.max_speed < 20.0                          # a dam of 1.6 m: nothing near blow-up speeds


def test_same_seed_same_bits_different_seed_differs():
    def run(seed):
        fresh_taichi()           # each run first in its runtime: one compilation, then the cache
        sim = Simulation("single-dam", n_star=300, method="lores", seed=seed)
        for _ in range(15):
            sim.step()
        return sim.state()
    a, b, c = run(7), run(7), run(8)
    for k in ("x", "v", "pid"):
        np.testing.assert_array_equal(a[k], b[k])
    assert not np.array_equal(a["x"], c["x"])


def test_constraint_projection_conserves_momentum():
    """Σ m_i Δx_i = 0 for the density + s_corr correction of a mixed-mass blob away from walls."""
    sc = box_scene(((0, 0, 0), (1, 1, 1)), [((0.4, 0.4, 0.4), (0.6, 0.6, 0.6))],
                   solver={"gravity": [0, 0, 0], "max_neighbors": 512})
    sim = Simulation(sc, n_star=40, method="hires")
    rng = np.random.default_rng(3)
    p, sv = sim.particles, sim.solver
    n = p.n
    lv = rng.integers(0, 4, n)
    x = 0.5 + (p.x.to_numpy()[:n] - 0.5) * 0.9 + rng.normal(0, 0.002, (n, 3))  # compressed: C > 0
    p.set(x, np.zeros((n, 3)), lv, sim.table)
    sv.set_level_range(0, 3)
    sv._k_predict(n, 0.0, 0.0, 0.0, 0.0, 0, 1.0)
    sv.grid.sort(sv.xp, sv.alive, n)
    sv._k_gather(n); sv._k_scatter_back(n)
    assert sv.grid.build(sv.xp, p.h, n) <= 512  # complete, hence symmetric, neighbour lists
    sv._k_lambda(n, 1000.0, sv.s_ref0, sv.h0, sv.cfg.relaxation, 0, 0)
    sv._k_delta(n, 1000.0, sv.cfg.scorr_k * sv.lam_ref0, sv.h0, sv.cfg.scorr_dq, 0, 0)
    m = p.m.to_numpy()[:n].astype(np.float64)
    dx = sv.dx.to_numpy()[:n].astype(np.float64)
    assert np.abs(dx).max() > 1e-5                       # there is a correction
    mom = np.abs((m[:, None] * dx).sum(0)).max()
    assert mom < 1e-4 * (m[:, None] * np.abs(dx)).sum(0).max()


def test_a_particle_under_a_pillar_leaves_through_its_side():
    """A particle inside a floor-standing box, just above the floor, goes out sideways (the face
    on the floor is no exit: the floor would push it back in)."""
    import taichi as ti
    from vipfluid.solver.boundary import Boundary
    b = Boundary((0, 0, 0), (1, 1, 1), boxes=[((0.4, 0.0, 0.4), (0.6, 0.5, 0.6))])
    xs = ti.Vector.field(3, ti.f32, 2)
    xs.from_numpy(np.array([[0.45, 1e-5, 0.5], [0.5, 0.49, 0.5]], np.float32))

    @ti.kernel
    def proj():
        for i in range(2):
            xs[i] = b.project(xs[i], 1e-5, b.n_planes, b.n_boxes)
    proj()
    x = xs.to_numpy()
    assert not b.outside(x.astype(np.float64), tol=1e-6).any()
    assert x[0, 0] < 0.4 and x[0, 1] > 0 and x[1, 1] > 0.5      # out through the nearest open face


def test_no_particle_leaves_through_corners_and_edges():
    """Particles fired into a corner at speed stay inside and do not pile onto one point."""
    sc = box_scene(((0, 0, 0), (0.2, 0.2, 0.2)), [((0.0, 0.0, 0.0), (0.06, 0.06, 0.06))])
    sim = Simulation(sc, n_star=20, method="hires")
    p = sim.particles
    n = p.n
    v = np.tile([-3.0, -3.0, -3.0], (n, 1))
    p.v.from_numpy(np.concatenate([v, np.zeros((p.capacity - n, 3))]).astype(np.float32))
    for _ in range(10):
        sim.step()
    x = sim.state()["x"]
    assert sim.outside_domain() == 0
    assert len(np.unique(np.round(x / 1e-7).astype(np.int64), axis=0)) == n
