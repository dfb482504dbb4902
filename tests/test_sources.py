"""Emitters deliver their volume rate, sinks remove particles, mass is accounted exactly,
capacity is never exceeded silently."""
import logging
import math

import numpy as np
import pytest

from vipfluid import Simulation


FRESH_RUNTIME_PER_TEST = True   # a fresh Taichi runtime per test: kernels from the offline cache (conftest)

def _jet_scene(**kw):
    extra = dict(emitters=[{"center": [0.5, 0.9, 0.5], "direction": [0, -1, 0], "speed": 2.0, "radius": 0.06}],
                 fluid={"blocks": [{"min": [0, 0, 0], "max": [1, 0.1, 1]}], "reference_volume": 0.1})
    extra.update(kw)
    d = ((0, 0, 0), (1, 1, 1))
    from vipfluid.scenes import scene_from_dict
    base = {"name": "jet", "description": "t", "domain": {"min": list(d[0]), "max": list(d[1])},
            "camera": {"eye": [0.5, 0.5, 3.0], "look_at": [0.5, 0.5, 0.5]}}
    base.update(extra)
    return scene_from_dict(base)


@pytest.mark.parametrize("method", ["lores", "hires"])
def test_emitter_volume_rate(method):
    sc = _jet_scene()
    sim = Simulation(sc, n_star=800, method=method)
    frames = 30
    for _ in range(frames):
        sim.step()
    lv = sim.emitters[0].level
    vol = sim.emitted_total * float(sim.table.spacing(lv)) ** 3
    expected = math.pi * 0.06**2 * 2.0 * sim.time
    layer = len(sim.emitters[0].disc) * float(sim.table.spacing(lv)) ** 3
    assert abs(vol - expected) <= layer + 1e-9     # exact up to one layer
    assert sim.outside_domain() == 0


def test_mass_balance_with_sink():
    sc = _jet_scene(sinks=[{"min": [0, 0, 0], "max": [1, 0.05, 1]}])
    sim = Simulation(sc, n_star=800, method="lores")
    m_level = float(sim.table.mass(sim.emitters[0].level))
    for _ in range(40):
        s = sim.step()
    assert sim.removed_total > 0
    expected = sim.initial_mass + (sim.emitted_total - sim.removed_total) * m_level
    assert s.mass == pytest.approx(expected, rel=1e-6)
    assert s.particles == sim.particles.n


def test_capacity_is_never_exceeded_and_logged(caplog):
    sc = _jet_scene(solver={"capacity_factor": 1.0}, emitters=[
        {"center": [0.5, 0.9, 0.5], "direction": [0, -1, 0], "speed": 4.0, "radius": 0.2}])
    sim = Simulation(sc, n_star=200, method="hires")
    with caplog.at_level(logging.WARNING, logger="vipfluid"):
        for _ in range(60):
            sim.step()
    assert sim.particles.n <= sim.capacity
    assert sim.emitters[0].refused > 0
    assert any("capacity" in r.getMessage() for r in caplog.records)
    assert np.isfinite(sim.state()["x"]).all()


def test_shipped_inflow_scenes_run_and_keep_balance():
    for name in ("jet-impact", "faucet"):
        sim = Simulation(name, n_star=600, method="lores")
        for _ in range(20):
            s = sim.step()
        assert sim.emitted_total > 0, name
        assert sim.outside_domain() == 0
        assert np.isfinite(sim.state()["v"]).all()
        m = float(sim.table.mass(sim.emitters[0].level))
        assert s.mass == pytest.approx(sim.initial_mass + (sim.emitted_total - sim.removed_total) * m, rel=1e-6)
