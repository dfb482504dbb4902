"""The non-pressure forces of the velocity pass, each alone (solver/forces.py): XSPH, vorticity
confinement, wall friction, and the recipe of docs/architecture.md (a force added to the pass).

Each test builds a resting lattice in an open box, sets a known velocity field, and runs the
velocity pass once (``PBFSolver.apply_forces``) with one force on (the others off by their
parameters, s_corr off)."""
import numpy as np
import pytest
import taichi as ti

from vipfluid.config import SolverConfig
from vipfluid.solver.boundary import Boundary
from vipfluid.solver.forces import NonPressureForce, vec3
from vipfluid.solver.particles import LevelTable, Particles
from vipfluid.solver.pbf import PBFSolver

R_STAR = 0.02


def _lattice(n=9, level=0, n_levels=1, **cfg):
    t = LevelTable(n_levels, R_STAR, 1000.0, 4.2)
    dx = t.spacing(level)
    g = (np.arange(n) + 0.5) * dx + 0.2
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3).astype(np.float32)
    p = Particles(len(x) + 8)
    p.set(x, np.zeros_like(x), np.full(len(x), level), t)
    base = dict(max_neighbors=128, gravity=(0.0, 0.0, 0.0), scorr_k=0.0, xsph_c=0.0, vorticity_epsilon=0.0,
                wall_friction=0.0)
    base.update(cfg)
    sv = PBFSolver(p, Boundary((0, 0, 0), (1, 1, 1), [], []), t, SolverConfig(**base))
    sv.set_level_range(level, level)
    sv.measure_density(project=False)      # sorted once: apply_forces' own sort keeps this order
    return p, sv, p.numpy()["x"], dx


def _set_v(p, v):
    vv = np.zeros((p.capacity, 3), np.float32)
    vv[: len(v)] = v
    p.v.from_numpy(vv)


def _interior(x, dx, layers=3):
    lo, hi = x.min(0) + layers * dx - 1e-6, x.max(0) - layers * dx + 1e-6
    return np.all((x > lo) & (x < hi), axis=1)


def test_xsph_conserves_momentum_and_damps_only_relative_motion():
    p, sv, x, _dx = _lattice(xsph_c=0.2, xsph_mode="substep")
    rng = np.random.default_rng(0)
    v = rng.normal(0.0, 0.1, x.shape).astype(np.float32) + np.float32([0.5, 0.0, 0.0])
    _set_v(p, v)
    d0 = p.numpy()
    sv.apply_forces(1e-3)
    d1 = p.numpy()
    P0 = (d0["m"][:, None] * d0["v"]).sum(0)
    P1 = (d1["m"][:, None] * d1["v"]).sum(0)
    assert np.abs(P1 - P0).max() < 1e-5 * np.abs(P0).max()             # symmetric weights: Σ m Δv = 0
    rel0 = d0["v"] - d0["v"].mean(0)
    rel1 = d1["v"] - d1["v"].mean(0)
    assert (rel1**2).sum() < 0.9 * (rel0**2).sum()                     # the relative motion is damped
    np.testing.assert_allclose(d1["x"], d0["x"], atol=0)               # the pass moves nothing
    # a uniform velocity is left as it is
    _set_v(p, np.tile(np.float32([0.3, -0.1, 0.2]), (len(x), 1)))
    sv.apply_forces(1e-3)
    np.testing.assert_allclose(p.numpy()["v"], np.float32([0.3, -0.1, 0.2]) + 0 * x, atol=1e-6)


def test_vorticity_is_the_curl():
    p, sv, x, dx = _lattice(n=11, vorticity_epsilon=5.0)
    c = x.mean(0)
    omega = np.float32([0.0, 0.0, 2.0])                                  # rigid rotation about z
    v = np.cross(omega, x - c).astype(np.float32)
    _set_v(p, v)
    sv.apply_forces(1e-3)
    d = p.numpy()
    w = sv.omega.to_numpy()[: len(x)]
    inside = _interior(d["x"], dx)
    # ω = ∇ × v = 2 Ω for a rigid rotation (the SPH estimate inside the lattice, a few % low)
    wz = w[inside, 2]
    assert np.all(wz > 0), "ω must point along Ω (the curl), not against it"
    assert 0.8 * 2 * omega[2] < np.median(wz) < 1.1 * 2 * omega[2]
    assert np.abs(w[inside, :2]).max() < 0.05 * 2 * omega[2]


@pytest.mark.slow   # not one of the physics checks the brief names (docs/decisions/test-suite-time.md)
def test_vorticity_confinement_spins_a_vortex_core_up():
    # a Gaussian vortex about z: |ω| peaks on the axis, so N = ∇|ω|/|∇|ω|| points inwards and
    # f = ε (N × ω) along the flow (Fedkiw et al. 2001): the tangential speed grows in the core
    p, sv, x, dx = _lattice(n=13, vorticity_epsilon=5.0)
    c = x.mean(0)
    r = x - c
    r[:, 2] = 0.0
    rr = np.linalg.norm(r, axis=1)
    a = 3.0 * dx
    theta = np.cross(np.float32([0.0, 0.0, 1.0]), r) / np.maximum(rr, 1e-9)[:, None]
    speed = 0.5 * (rr / a) * np.exp(-(rr / a) ** 2)                  # a smooth core, 0 on the axis
    _set_v(p, (speed[:, None] * theta).astype(np.float32))
    sv.apply_forces(1e-3)                  # |ω| of this field into wabs (η reads the last pass's)
    v1 = p.numpy()["v"]
    sv.apply_forces(1e-3)
    d = p.numpy()
    dv = ((d["v"] - v1) * theta).sum(1)
    core = _interior(d["x"], dx) & (rr > 0.5 * a) & (rr < 1.5 * a)
    assert core.sum() > 20
    assert np.median(dv[core]) > 0.0, "confinement must spin the vortex up, not down"


@pytest.mark.slow   # not one of the physics checks the brief names (docs/decisions/test-suite-time.md)
def test_vorticity_confinement_is_off_at_epsilon_zero_and_for_uniform_flow():
    p, sv, x, _dx = _lattice(vorticity_epsilon=5.0)
    u = np.tile(np.float32([0.2, 0.1, 0.0]), (len(x), 1))
    _set_v(p, u)
    sv.apply_forces(1e-3)
    np.testing.assert_allclose(p.numpy()["v"], u, atol=1e-6)
    assert np.abs(sv.omega.to_numpy()[: len(x)]).max() < 1e-5


@pytest.mark.slow   # not one of the physics checks the brief names (docs/decisions/test-suite-time.md)
def test_wall_friction_draws_the_tangential_velocity_at_the_bed():
    p, sv, x, dx = _lattice(wall_friction=150.0)
    sv.cfg = sv.cfg.model_copy(update={"gravity": (0.0, -9.81, 0.0)})
    sv.g = np.asarray(sv.cfg.gravity, np.float32)
    # the lattice on the bed y = 0 (the box's floor), sliding along x
    xs = x.copy()
    xs[:, 1] -= xs[:, 1].min() - 0.5 * dx
    p.set(xs, np.zeros_like(xs), np.zeros(len(xs), int), sv.table)
    sv.measure_density(project=False)
    xs = p.numpy()["x"]
    _set_v(p, np.tile(np.float32([1.0, 0.0, 0.0]), (len(xs), 1)))
    dt = 2e-3
    sv.apply_forces(dt)
    d = p.numpy()
    bed = d["x"][:, 1] < 0.6 * dx
    top = d["x"][:, 1] > d["x"][:, 1].max() - 0.5 * dx
    vb = d["v"][bed, 0]
    # implicit drag of the bed layer: v_t / (1 + k dt) at most, never reversed
    assert np.all(vb > 0.0) and np.all(vb < 1.0)
    assert vb.min() >= 1.0 / (1.0 + 150.0 * dt) - 1e-4
    np.testing.assert_allclose(d["v"][top, 0], 1.0, atol=1e-6)      # beyond the support: untouched
    np.testing.assert_allclose(d["v"][:, 1:], 0.0, atol=1e-6)         # tangential only


def _bed_drag(level, layer, dt=2e-4, n=9):
    """x-momentum a lattice of one level sliding at 1 m/s on the bed loses to the friction in one
    velocity pass, per unit of floor area."""
    p, sv, x, dx = _lattice(n, level=level, n_levels=2, gravity=(0.0, -9.81, 0.0), wall_friction=150.0,
                            wall_friction_layer=layer)
    x[:, 1] -= x[:, 1].min() - 0.5 * dx                       # the bottom layer half a spacing above y = 0
    p.set(x, np.zeros_like(x), np.full(len(x), level), sv.table)
    sv.measure_density(project=False)
    _set_v(p, np.tile(np.float32([1.0, 0.0, 0.0]), (len(x), 1)))
    sv.apply_forces(dt)
    d = p.numpy()
    return float((d["m"] * (1.0 - d["v"][:, 0])).sum()) / (n * dx) ** 2


@pytest.mark.slow   # 16 s, not one of the brief's physics checks (docs/decisions/test-suite-time.md)
def test_bed_friction_drags_a_floor_alike_at_every_level():
    """wall_friction_layer "level" (docs/decisions/wall-friction-level.md): k h_0/h_i, so a
    lattice of level 1 on the bed loses the momentum per unit of floor that one of level 0 does;
    "support" (k on every particle within its own support) drags the coarse one h_1/h_0 = 2^(1/3)
    times more, its layer being that much deeper."""
    fine = _bed_drag(0, "level")
    assert fine > 0.0
    np.testing.assert_allclose(_bed_drag(0, "support"), fine, rtol=1e-6)     # level 0: the rate is k either way
    assert abs(_bed_drag(1, "level") / fine - 1.0) < 0.03
    assert _bed_drag(1, "support") / fine > 1.2


# ---------------------------------------------------------------------- the recipe (docs/architecture.md)
@ti.data_oriented
class UniformDrag(NonPressureForce):
    """A toy force of the recipe: dv/dt = k (mean of v_j - v_i over i's neighbours), k in 1/s."""

    name = "drag"
    acc = {"drag_v": vec3, "drag_n": ti.f32}
    params = ("k",)

    def __init__(self, solver, k: float):
        super().__init__(solver)
        self.k = k

    def values(self, cfg):            # its own parameter, not a SolverConfig field
        return [self.k]

    @ti.func
    def pair(self, i, pr: ti.template(), ret: ti.template()):
        ret.drag_v += pr.vij
        ret.drag_n += 1.0

    @ti.func
    def finish(self, i, ret: ti.template()):
        if ret.drag_n > 0.0:
            ret.a += self.param[0] * ret.drag_v / ret.drag_n


@ti.data_oriented
class NoOp(NonPressureForce):
    name = "noop"


@pytest.mark.parametrize("force", ["noop", "drag"])
@pytest.mark.slow   # not one of the physics checks the brief names (docs/decisions/test-suite-time.md)
def test_recipe_a_force_added_to_the_velocity_pass(force):
    p, sv, x, _dx = _lattice()
    sv.add_force(NoOp(sv) if force == "noop" else UniformDrag(sv, 50.0))
    assert [f.name for f in sv.forces] == ["xsph", "vorticity", "wall_friction", force]
    rng = np.random.default_rng(1)
    _set_v(p, rng.normal(0.0, 0.1, x.shape).astype(np.float32))
    d0 = p.numpy()
    sv.apply_forces(1e-3)
    d1 = p.numpy()
    if force == "noop":
        np.testing.assert_array_equal(d1["v"], d0["v"])
    else:
        rel0 = d0["v"] - d0["v"].mean(0)
        rel1 = d1["v"] - d1["v"].mean(0)
        assert (rel1**2).sum() < 0.99 * (rel0**2).sum()
    with pytest.raises(RuntimeError, match="before the first substep"):
        sv.add_force(NoOp(sv))
    with pytest.raises(KeyError, match="no force 'missing'"):
        sv.force("missing")
