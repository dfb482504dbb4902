"""Diffuse particles (Ihmsen et al. 2012): deterministic with the seed, visual only, classified,
drawn white in the shaded view."""
from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(scope="module", autouse=True)
def taichi_cpu():
    import vipfluid.backend
    vipfluid.backend.init("cpu")
    yield


def _splash(seed=0, n=12):
    """A resting slab and a block thrown sideways into the air above it."""
    r = 0.02
    g = np.mgrid[0:n, 0:3, 0:n].reshape(3, -1).T * (2 * r) + r
    blob = np.mgrid[0:5, 0:5, 0:5].reshape(3, -1).T * (2 * r) + np.array([0.1, 0.2, 0.1])
    x = np.concatenate([g, blob]).astype(np.float64)
    v = np.zeros_like(x)
    rng = np.random.default_rng(seed)
    v[len(g):] = np.array([2.5, 1.0, 0.0]) + rng.normal(0, 0.8, (len(blob), 3))
    return x, v, np.full(len(x), r)


def _run(seed, frames=6):
    from vipfluid.render.diffuse import DiffuseParticles
    x, v, r = _splash()
    x0, v0 = x.copy(), v.copy()
    d = DiffuseParticles(seed=seed, domain=((0, 0, 0), (1, 1, 1)))
    stats = []
    for _ in range(frames):
        stats.append(d.step(x, v, r))
        assert np.array_equal(x, x0) and np.array_equal(v, v0)    # the liquid is never touched
    return d, stats


def test_deterministic_with_seed_and_visual_only():
    a, sa = _run(0)
    b, sb = _run(0)
    c, _ = _run(1)
    assert a.count > 0
    assert np.array_equal(a.x, b.x) and np.array_equal(a.kind, b.kind)
    assert [s["count"] for s in sa] == [s["count"] for s in sb]
    assert a.count != c.count or not np.array_equal(a.x, c.x)
    s = sa[-1]
    assert s["spray"] + s["foam"] + s["bubbles"] == s["count"] and s["ms"] > 0


def test_resting_liquid_makes_no_diffuse():
    from vipfluid.render.diffuse import DiffuseParticles
    x, v, r = _splash()
    v[:] = 0.0
    d = DiffuseParticles(seed=0)
    for _ in range(3):
        d.step(x, v, r)
    assert d.count == 0


def test_diffuse_drawn_white_in_shaded_only():
    from vipfluid.render import Camera, Environment, Renderer, RenderSettings
    cam = Camera(eye=(0.2, 0.4, 1.2), look_at=(0.2, 0.1, 0.2), width=160, height=90)
    x, _, r = _splash()
    spray = np.array([[0.2, 0.35, 0.5], [0.22, 0.36, 0.5]])      # in front of the slab, in the air
    ren = Renderer(cam, RenderSettings(), Environment(), share_buffers=False)
    base = ren.render(x, r).astype(int)
    img = ren.render(x, r, diffuse=spray).astype(int)
    px = cam.project(spray).pixels.astype(int)
    for u, w in px:
        assert img[w, u].mean() > base[w, u].mean() + 10 and img[w, u].min() > 150
    assert np.mean(np.any(img != base, axis=2)) < 0.01       # only around the two particles
    assert ren.timings["diffuse"] > 0
    ren_d = Renderer(cam, RenderSettings(mode="depth"), Environment(), share_buffers=False)
    assert np.array_equal(ren_d.render(x, r), ren_d.render(x, r, diffuse=spray))
