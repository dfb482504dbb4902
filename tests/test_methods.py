"""The adaptive methods run through the whole pipeline (gaze -> saliency -> split/merge -> PBF).

Smoke level here; the energy of the adaptive methods against hires (KE, largest speed, substeps,
churn, the paired one-frame test) is measured by benchmarks/adaptivity.py
(docs/results/vip-adapt-energy.md) and its fast parts are tested in test_neutral_adaptivity.py."""
import numpy as np
import pytest

from conftest import fresh_taichi
from vipfluid import Simulation
from vipfluid.config import ConfigError
from vipfluid.saliency.fovea import fovea_levels_np


FRESH_RUNTIME_PER_TEST = True   # a fresh Taichi runtime per test: kernels from the offline cache (conftest)

@pytest.mark.parametrize("method", [pytest.param("fovfluid", marks=pytest.mark.slow), "vip"])   # vip: the same pipeline
def test_adaptive_methods_run_and_conserve_mass(method):
    # n* and view as the 500-frame run below: the same kernels, compiled once (offline cache)
    sim = Simulation("single-dam", n_star=250, method=method, gaze="fixed:0.5,0.5,0.6", view_size=(160, 90))
    for _ in range(8):
        s = sim.step()
    st = sim.state()
    assert np.isfinite(st["x"]).all() and np.isfinite(st["v"]).all()
    assert sim.outside_domain() == 0
    assert abs(s.mass - sim.initial_mass) / sim.initial_mass < 1e-5
    per = [int(c) for c in s.particles_per_level.split(";")]
    assert sum(per) == s.particles and len(per) == 4
    assert s.particles >= sim.initial_mass / float(sim.table.mass(3)) * 0.99  # at least the n* baseline
    if method == "fovfluid":
        assert per[0] > 0          # the fovea at the gaze point has refined


def test_fovea_policy_two_levels_with_hysteresis():
    eye = np.zeros(3)
    g = np.array([0.0, 0.0, -1.0])
    x = np.array([[0, 0, -1.0], [np.tan(np.radians(10.5)), 0, -1.0], [np.tan(np.radians(10.5)), 0, -1.0],
                  [1.0, 0, -1.0]])
    level = np.array([3, 3, 0, 0])
    t = fovea_levels_np(x, level, eye, g, fovea_deg=7.5, band_deg=5.0, n_levels=4, band="keep")
    assert t.tolist() == [0, 3, 0, 3]    # inside, band (keeps coarse), band (keeps fine), outside
    # graded (the default): the band's first half at level 1, its second at 2, a finer particle kept
    x2 = np.array([[np.tan(np.radians(a)), 0, -1.0] for a in (5.0, 8.0, 11.0, 11.0, 13.0)])
    t = fovea_levels_np(x2, np.array([3, 3, 3, 0, 0]), eye, g, fovea_deg=7.5, band_deg=5.0, n_levels=4)
    assert t.tolist() == [0, 1, 2, 0, 3]
    # the kernel agrees, and the gaze lead reads the fovea where a particle will be in 0.1 s
    import taichi as ti

    from vipfluid.saliency.fovea import fovea_levels
    xs = np.concatenate([x, x2])
    lv = np.concatenate([level, [3, 3, 3, 0, 0]]).astype(np.int32)
    v = np.zeros_like(xs)
    v[-1] = [-np.tan(np.radians(13.0)) / 0.1, 0, 0]          # at the gaze 0.1 s from now
    fx, fv = ti.Vector.field(3, ti.f32, len(xs)), ti.Vector.field(3, ti.f32, len(xs))
    fl, ft = ti.field(ti.i32, len(xs)), ti.field(ti.i32, len(xs))
    fx.from_numpy(xs.astype(np.float32)); fv.from_numpy(v.astype(np.float32)); fl.from_numpy(lv)
    fovea_levels(len(xs), fx, fl, ft, eye, g, 7.5, 5.0, 4, v=fv, lead=0.0)
    assert ft.to_numpy().tolist() == [0, 2, 0, 3, 0, 1, 2, 0, 3]     # 10.5 deg: the band's second half
    fovea_levels(len(xs), fx, fl, ft, eye, g, 7.5, 5.0, 4, v=fv, lead=0.1)
    assert ft.to_numpy()[-1] == 0
    assert fovea_levels_np(xs, lv, eye, g, 7.5, 5.0, 4, v=v, lead=0.1).tolist() == ft.to_numpy().tolist()


def test_bad_gaze_spec():
    with pytest.raises(ConfigError, match="--gaze"):
        Simulation("single-dam", n_star=100, method="vip", gaze="fixed:1,2")


@pytest.mark.slow
def test_vip_500_frames_conserves_and_stays_within_3x_hires_density_error():
    """Issue 4's acceptance run, at a small n*: 500 frames of vip on single-dam."""
    def run(method):
        # a 160 x 90 view has 0.55 deg pixels: display-limited, e(.) = 1 out to 19 deg and nothing
        # ever merges; without the display limit the plateau is the 7.5 deg fovea (saliency-absolute.md)
        sal = {"saliency": {"display_limited": False}} if method == "vip" else {}
        sim = Simulation("single-dam", n_star=250, method=method, view_size=(160, 90), **sal)
        stats = [sim.step() for _ in range(500)]
        return sim, stats
    vip, vs = run("vip")
    n0 = round(vip.initial_mass / float(vip.table.mass(3)))   # the n* baseline as built
    counts = np.array([s.particles for s in vs])
    assert counts.min() >= n0 and counts.max() <= 8 * n0
    masses = np.array([s.mass for s in vs])
    assert np.max(np.abs(masses - vip.initial_mass)) / vip.initial_mass < 1e-6
    st = vip.state()
    assert np.isfinite(st["x"]).all() and np.isfinite(st["v"]).all()
    assert vip.outside_domain() == 0
    del vip
    fresh_taichi()            # hires first in its runtime: its kernels from the offline cache
    _, hs = run("hires")
    # after the start-up transient (the first split of the whole baseline)
    assert max(s.density_error_max for s in vs[5:]) <= 3 * max(s.density_error_max for s in hs[5:])
    assert sum(s.splits for s in vs) > 0 and sum(s.merges for s in vs) > 0   # it did adapt


def test_a_vanishing_cfl_step_is_a_blow_up_not_a_zero_division(monkeypatch):
    """A run whose speeds explode reaches dt = 0 in the CFL step before any value is NaN: it
    stops with the blow-up's one line (FloatingPointError), not a ZeroDivisionError."""
    sim = Simulation("single-dam", n_star=40, method="lores", view_size=(160, 90))
    sim.step()
    monkeypatch.setattr(sim.solver, "cfl_dt", lambda remaining: 0.0)
    with pytest.raises(FloatingPointError, match="CFL time step fell to 0.0 s.*blew up"):
        sim.step()
