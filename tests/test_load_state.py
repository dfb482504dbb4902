"""Simulation.load_state, Table 1's checkpoint conversion (docs/decisions/eval-conversion.md): a
loaded state goes on as the run it came from (the emitter's phase, no stale solver state) and the
conversion to LoRes does not spray."""
import pytest

from vipfluid.simulation import Simulation

pytestmark = pytest.mark.slow   # the §5.2.1 conversion of a loaded state (the eval's checkpoints): make test-all


@pytest.fixture(scope="module")
def jet():
    sim = Simulation("jet-impact", n_star=1000, method="hires", seed=0)
    sim.run(24)
    st = sim.state()
    return sim, {k: st[k] for k in ("x", "v", "level")}, sim.time, sim.frame


def test_a_loaded_state_goes_on_like_the_run_it_came_from(jet):
    """Loaded into a fresh HiRes run, a jet's state takes the same next frames as the run that
    made it: the emitter continues its phase (before, its first layer was emitted into the
    last one, which shot off at several times the jet's speed)."""
    sim, state, t, f = jet
    ref = [sim.step() for _ in range(3)]
    other = Simulation("jet-impact", n_star=1000, method="hires", seed=0)
    other.run(3)                                   # a run of its own first: its emitter phase, δ, boost
    other.load_state(state, t, f, convert=False)
    got = [other.step() for _ in range(3)]
    for a, b in zip(ref, got, strict=True):
        assert b.max_speed <= 1.1 * a.max_speed + 0.1, (a.max_speed, b.max_speed)
        assert abs(b.particles - a.particles) <= 0.01 * a.particles
        assert b.substeps <= a.substeps + 2


def test_the_conversion_to_lores_does_not_spray(jet):
    """HiRes -> LoRes: almost every particle reaches LoRes's level, and the frames after the
    conversion move no faster than HiRes's own."""
    sim, state, t, f = jet
    hi = Simulation("jet-impact", n_star=1000, method="hires", seed=0)
    hi.load_state(state, t, f, convert=False)
    ref = max(hi.step().max_speed for _ in range(3))
    lo = Simulation("jet-impact", n_star=1000, method="lores", seed=0, capacity=len(state["x"]) + 1024)
    conv = lo.load_state(state, t, f)
    assert conv["unconverted"] <= 0.05 * conv["particles"]
    speed = max(lo.step().max_speed for _ in range(3))
    assert speed <= 1.1 * ref, (speed, ref)


def test_the_conversion_marks_the_particles_it_made(jet):
    """HiRes -> FovFluid: the XSPH boost of the conversion's blend lies on exactly the particles
    merges made (every particle coarser than the checkpoint's level 0), whatever order the
    relaxation's sort left; no particle reads a negative δ; and each particle got the level its
    own target asked for (the targets, computed in the sorted order, follow the particles).
    Before, the boost and the targets were indexed in another order than the particles'."""
    sim, state, t, f = jet
    fov = Simulation("jet-impact", n_star=1000, method="fovfluid", seed=0, capacity=len(state["x"]) + 1024,
                     adaptivity={"blend_xsph": 0.6})  # a boost to find (the default is none)
    fov.load_state(state, t, f)
    fov.solver.measure_density()                      # completes the conversion's pending blend
    n = fov.particles.n
    level = fov.particles.level.to_numpy()[:n]
    boost = fov.solver.xsph_boost.to_numpy()[:n]
    assert 0 < (level > 0).sum() < n
    assert ((boost > 0) == (level > 0)).all()
    assert fov.solver.rho_off.to_numpy()[:n].min() >= 0.0
    target = fov._targets(fov.gaze.sample(fov.time, fov.camera), hysteresis=False).to_numpy()[:n]
    assert (level <= target).mean() >= 0.97, (level <= target).mean()     # never coarser than asked
