"""Emitters deliver their volume rate, sinks remove particles, mass is accounted exactly,
capacity is never exceeded silently."""
import logging
import math

import numpy as np
import pytest

from conftest import fresh_taichi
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


@pytest.mark.parametrize("method", [pytest.param("lores", marks=pytest.mark.slow), "hires"])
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


@pytest.mark.slow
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


@pytest.mark.slow   # not one of the physics checks the brief names (docs/decisions/test-suite-time.md)
def test_shipped_inflow_scenes_run_and_keep_balance():
    for name in ("jet-impact", "faucet"):
        fresh_taichi()           # each first in its runtime: kernels from the offline cache
        sim = Simulation(name, n_star=600, method="lores")
        for _ in range(20):
            s = sim.step()
        assert sim.emitted_total > 0, name
        assert sim.outside_domain() == 0
        assert np.isfinite(sim.state()["v"]).all()
        m = float(sim.table.mass(sim.emitters[0].level))
        assert s.mass == pytest.approx(sim.initial_mass + (sim.emitted_total - sim.removed_total) * m, rel=1e-6)


def test_narrow_nozzle_discs_never_overlap_and_keep_the_volume_rate():
    """A nozzle narrower than about two particles held one centred point whose layers, emitted
    at the exact volume rate, lay 0.44 dx apart (jet-impact, n* = 250, level 1): the solver
    pushed them apart at up to 31 m/s. Then a half-shifted disc of two, 0.87 dx apart, was still
    pushed apart at Δx/dt (faucet HiRes n* = 1000 at a quarter of the CFL: 69 m/s). The disc is
    now the packing whose layers lie at least dx apart, nearest dx; MIN_LAYER_RATIO dx only where
    no packing reaches dx (docs/decisions/solver-timestep.md)."""
    from vipfluid.solver.sources import MIN_LAYER_RATIO, PACKINGS, best_disc, disc_points, layer_spacing
    R = 0.1
    below = 0
    for dx in np.linspace(0.03, 0.19, 81):
        disc, sp = best_disc((0, -1, 0), R, dx)
        assert sp == pytest.approx(layer_spacing(len(disc), dx, R))       # volume rate exact
        assert np.allclose(disc.mean(axis=0), 0.0, atol=1e-12)          # centred on the nozzle
        assert np.all(np.hypot(disc[:, 0], disc[:, 2]) <= R + 1e-12)
        assert sp >= MIN_LAYER_RATIO * dx, dx
        spacings = [layer_spacing(len(disc_points((0, -1, 0), R, dx, off)), dx, R) for off in PACKINGS]
        if any(s >= dx for s in spacings):
            assert sp >= dx * (1 - 1e-9), dx
            assert sp == min((s for s in spacings if s >= dx * (1 - 1e-9)), key=lambda s: abs(s / dx - 1))
        else:
            below += 1
    assert below <= 2                               # nearly every spacing has a packing >= dx
    disc, sp = best_disc((0, -1, 0), R, 0.117)       # the case that sprayed
    assert len(disc) == 4 and sp / 0.117 >= 1.0


def test_emitter_skips_a_level_whose_layers_would_overlap(monkeypatch):
    """With the three packings every spacing of a 0.1 m nozzle qualifies at the shipped ratio, so
    the rule is exercised with a stricter one: a level without a qualifying disc is not emitted
    at, the next finer one is."""
    from vipfluid.scenes.schema import Emitter
    from vipfluid.solver import sources
    monkeypatch.setattr(sources, "MIN_LAYER_RATIO", 1.3)
    spec = Emitter(center=[0, 1, 0], direction=[0, -1, 0], speed=1.0, radius=0.1)
    bad = [dx for dx in np.linspace(0.1, 0.6, 400) if sources.best_disc(spec.direction, 0.1, dx)[1] < 1.3 * dx]
    good = [dx for dx in np.linspace(0.02, 0.1, 400) if sources.best_disc(spec.direction, 0.1, dx)[1] >= 1.3 * dx]
    assert bad and len(good) >= 2
    levels = {0: float(good[0]), 1: float(good[-1]), 2: float(bad[0])}
    st = sources.EmitterState(spec, levels[2], 2, 0, levels=levels)
    assert st.skipped == [2] and st.levels == [0, 1]
    assert st.level == 1                              # asked for 2: the nearest finer level
    st.set_level(2)
    assert st.level == 1
    st.set_level(0)
    assert st.level == 0
    assert st.size == sum(len(st._discs[lv][0]) for lv in st.levels)
    only = sources.EmitterState(spec, levels[2], 2, 0)        # one level: kept, with a warning
    assert only.level == 2 and only.skipped == []


def test_level_switch_never_emits_into_the_last_layer():
    """After a switch the first layer of the new level leaves at least the two levels' mean
    spacing behind the last layer of the old one (in distance travelled): no overlap."""
    from vipfluid.scenes.schema import Emitter
    from vipfluid.solver.sources import EmitterState
    spec = Emitter(center=[0, 1, 0], direction=[0, -1, 0], speed=3.0, radius=0.1)
    levels = {1: 0.117, 2: 0.147}            # jet-impact at n* = 250
    rng = np.random.default_rng(3)
    st = EmitterState(spec, levels[2], 2, 0, levels=levels)
    t, dt, pos = 0.0, 1.0 / 240, []         # (distance travelled by the flow at emission, level)
    flow = 0.0
    for step in range(3000):
        if step % 7 == 0:
            st.set_level(int(rng.integers(1, 3)))
        lv = st.level
        for off in st.layers_due(t, dt):
            pos.append((flow + spec.speed * dt - off, lv))
        flow += spec.speed * dt
        t += dt
    gaps = [(b[0] - a[0]) / (0.5 * (levels[a[1]] + levels[b[1]])) for a, b in zip(pos, pos[1:], strict=False)]
    assert min(gaps) >= 1 - 1e-9
    # the inflow stays within a few per cent of the nozzle's (switches every 7 substeps here)
    vol = sum(len(st._discs[lv][0]) * levels[lv] ** 3 for _, lv in pos)
    assert vol == pytest.approx(math.pi * 0.1**2 * flow, rel=0.1)
