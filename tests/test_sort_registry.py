"""The solver's spatial sort moves every registered per-particle field with its particle."""
import numpy as np
import pytest
import taichi as ti

from vipfluid import Simulation

pytestmark = pytest.mark.slow   # registered fields through sorts and events (test_field_registry.py keeps the registry): make test-all


FRESH_RUNTIME_PER_TEST = True   # a fresh Taichi runtime per test: kernels from the offline cache (conftest)

def _tagged(method):
    sim = Simulation("single-dam", n_star=250, method=method, view_size=(160, 90))
    p = sim.particles
    tag = ti.field(ti.f32, p.capacity)
    sim.solver.follow_sort(tag)
    if sim.adapt is not None:
        sim.adapt.follow(tag)       # and through split, merge and compaction
    tag.from_numpy(np.pad(p.pid.to_numpy()[:p.n].astype(np.float32), (0, p.capacity - p.n)))
    return sim, tag


def test_a_registered_field_follows_its_particle_through_the_sorts():
    sim, tag = _tagged("hires")
    p, s = sim.particles, sim.solver
    order0 = p.pid.to_numpy()[:p.n].copy()
    for _ in range(8):
        sim.step()
    pid = p.pid.to_numpy()[:p.n]
    assert not np.array_equal(pid, order0)          # the sort did reorder the particles
    np.testing.assert_array_equal(tag.to_numpy()[:p.n], pid.astype(np.float32))
    # every field the solver owns per particle is in the one list the sort walks
    listed = {id(f) for f, _ in s._sorted}
    for f in (s.xsph_boost, s.rho_off, s.wabs, s.active, s.xp, p.x, p.v, p.m, p.r, p.h, p.level, p.pid, tag):
        assert id(f) in listed
    with pytest.raises(RuntimeError, match="follow_sort"):
        s.follow_sort(ti.field(ti.f32, p.capacity))


def test_a_registered_field_follows_through_split_and_merge():
    sim, tag = _tagged("vip")
    p = sim.particles
    n0 = p.n
    for _ in range(8):
        sim.step()
    pid = p.pid.to_numpy()[:p.n]
    got = tag.to_numpy()[:p.n]
    assert (pid >= n0).any()                        # splits happened (children get new ids)
    # an initial particle keeps its own tag unless it merged (then: the mean of two tags,
    # both initial ids, so within the id range)
    old = pid < n0
    assert np.isclose(got[old], pid[old]).mean() > 0.5
    assert got.min() >= 0 and got.max() <= n0 - 1
