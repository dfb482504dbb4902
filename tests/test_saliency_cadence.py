"""vip evaluates the saliency model every ``saliency_every`` frames; in between each particle
keeps the saliency it was given (docs/decisions/saliency-cadence.md)."""
import numpy as np
import pytest

from vipfluid import Simulation
from vipfluid.adaptivity import AdaptivityConfig

pytestmark = pytest.mark.slow   # the saliency every k frames (an optimisation; the terms are test_saliency.py): make test-all


FRESH_RUNTIME_PER_TEST = True   # a fresh Taichi runtime per test: kernels from the offline cache (conftest)

def _run(every, frames=8):
    sim = Simulation("single-dam", n_star=250, method="vip", view_size=(160, 90),
                     adaptivity={"saliency_every": every})
    evaluated, held_ok = [], []
    for _ in range(frames):
        sim.step()
        ev = "gbuffer" in sim.adapt_timings
        evaluated.append(ev)
        if not ev:
            # the held saliency moved with its particles: s is still in [0, 1] for every live
            # particle and the target levels are Eq. 9 of it (with the hysteresis, never finer)
            n = sim.particles.n
            s = sim.saliency.s.to_numpy()[:n]
            held_ok.append(bool(np.all((s >= 0) & (s <= 1))))
    return sim, evaluated, held_ok


@pytest.mark.parametrize("every", [1, 3])
def test_saliency_is_evaluated_every_k_frames(every):
    sim, evaluated, held_ok = _run(every)
    assert evaluated == [f % every == 0 for f in range(len(evaluated))]
    assert all(held_ok)
    st = sim.state()
    assert np.isfinite(st["x"]).all() and sim.outside_domain() == 0


def test_held_saliency_follows_the_particles_through_the_sort():
    sim = Simulation("single-dam", n_star=250, method="vip", view_size=(160, 90),
                     adaptivity={"saliency_every": 2})
    sim.step()                                       # frame 0: evaluated
    n = sim.particles.n
    by_pid = dict(zip(sim.particles.pid.to_numpy()[:n], sim.saliency.s.to_numpy()[:n], strict=True))
    sim.solver.measure_density()                     # a sort: particles change slots
    m = sim.particles.n
    pid = sim.particles.pid.to_numpy()[:m]
    s = sim.saliency.s.to_numpy()[:m]
    same = [by_pid[q] == v for q, v in zip(pid, s, strict=True) if q in by_pid]
    assert len(same) == m and all(same)


def test_the_paper_evaluates_every_frame_and_the_default_every_other():
    assert AdaptivityConfig.paper().saliency_every == 1
    assert AdaptivityConfig().saliency_every == 2


def test_evaluate_targets_is_eq9_of_a_fresh_saliency_in_the_current_order():
    from vipfluid.config import ConfigError
    from vipfluid.saliency.terms import gamma_d, target_level
    sim = Simulation("single-dam", n_star=250, method="vip", view_size=(160, 90), gaze="center")
    for _ in range(3):
        sim.step()
    sim.solver.measure_density()                     # a sort: the model's fields now lag the slots
    x = sim.state()["x"]
    gs = sim.gaze.sample(sim.time, sim.camera)
    plane = float(np.linalg.norm(np.subtract(sim.camera.look_at, sim.camera.eye)))
    ref = gamma_d(x, gs.eye, gs.direction, plane)    # Eq. 4, a function of each particle's position
    stale = np.isclose(sim.saliency.numpy(len(x))["gamma_d"], ref, rtol=1e-4).mean()
    t = sim.evaluate_targets()
    d = sim.saliency.numpy(len(x))
    assert t.shape == (len(x),) and np.array_equal(t, target_level(d["s"], sim.cfg.n_levels))
    np.testing.assert_allclose(d["gamma_d"], ref, rtol=1e-4)    # slot by slot: the current order
    assert stale < 0.5, stale                                    # (it was not before the evaluation)
    with pytest.raises(ConfigError, match="method"):
        Simulation("single-dam", n_star=250, method="hires", view_size=(160, 90)).evaluate_targets()
