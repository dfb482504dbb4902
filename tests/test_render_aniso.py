"""Anisotropic splats (Yu & Turk 2013): ellipsoids against a float64 ray cast, flat surfaces,
isolated particles, determinism."""
from __future__ import annotations

import numpy as np
import pytest


@pytest.fixture(scope="module", autouse=True)
def taichi_cpu():
    import vipfluid.backend
    vipfluid.backend.init("cpu")
    yield


def _slab(nx=16, ny=4, nz=16, r=0.02, jitter=0.1, seed=0):
    g = np.mgrid[0:nx, 0:ny, 0:nz].reshape(3, -1).T * (2 * r) + r
    rng = np.random.default_rng(seed)
    return (g + rng.normal(0, jitter * r, g.shape)).astype(np.float32), r


def _cam(w=160, h=120):
    from vipfluid.render import Camera
    return Camera(eye=(0.33, 0.9, 1.3), look_at=(0.33, 0.1, 0.33), fov_y_deg=45.0, width=w, height=h)


def _ray_ellipsoids(cam, centre, M):
    """float64 nearest eye depth per pixel of the ellipsoids {|M (p - c)| <= 1} (world space)."""
    R, U, F = cam.basis()
    f = cam.focal_px
    jj, ii = np.mgrid[0:cam.height, 0:cam.width]
    D = (R[None, None] * ((ii + 0.5 - cam.width / 2) / f)[..., None]
         - U[None, None] * ((jj + 0.5 - cam.height / 2) / f)[..., None] + F[None, None])
    depth = np.full((cam.height, cam.width), np.inf)
    e = np.asarray(cam.eye, float)
    for c, m in zip(centre.astype(float), M.astype(float)):
        md = D @ m.T
        mc = m @ (c - e)
        a = np.sum(md * md, -1)
        b = md @ mc
        cc = mc @ mc - 1.0
        disc = b * b - a * cc
        hit = disc > 0
        t = np.where(hit, (b - np.sqrt(np.maximum(disc, 0))) / a, np.inf)
        depth = np.minimum(depth, t)
    return depth


def test_ellipsoid_depth_matches_float64_ray_cast():
    from vipfluid.render import Environment, Renderer, RenderSettings
    cam = _cam()
    x, r = _slab(6, 3, 6, r=0.05)
    ren = Renderer(cam, RenderSettings(anisotropic=True, filter="none", thickness_blur_ratio=0.0),
                   Environment(floor_y=None), share_buffers=False)
    ren.render(x, r)
    g = ren.gbuffer.numpy()
    ell = ren.ellipsoids()
    assert ell is not None and ell["M"].shape == (len(x), 3, 3)
    ref = _ray_ellipsoids(cam, ell["centre"], ell["M"])
    both = np.isfinite(ref) & g["mask"]
    # coverage: the bounding boxes of the splats miss no pixel of the exact ellipsoids
    assert np.sum(np.isfinite(ref) != g["mask"]) <= 0.002 * ref.size
    err = np.abs(g["depth_raw"][both] - ref[both])
    assert np.median(err) < 1e-5 and err.max() < 1e-3


def test_isolated_particle_stays_a_sphere():
    from vipfluid.render import Environment, Renderer, RenderSettings
    cam = _cam()
    x = np.array([[0.3, 0.2, 0.3], [0.6, 0.25, 0.1]], np.float32)
    out = []
    for an in (False, True):
        ren = Renderer(cam, RenderSettings(anisotropic=an), Environment(floor_y=0.0), share_buffers=False)
        out.append((ren.render(x, 0.04), ren.gbuffer.numpy()["depth"]))
    # same sphere through the ellipsoid path (M = I / r): equal up to f32 rounding
    assert np.abs(out[0][0].astype(int) - out[1][0].astype(int)).max() <= 1
    m = out[0][1] < 1e29
    assert np.array_equal(m, out[1][1] < 1e29)
    assert np.allclose(out[0][1][m], out[1][1][m], rtol=1e-5)


def test_flat_surface_normals_flatter_than_spheres():
    from vipfluid.render import Environment, Renderer, RenderSettings
    cam = _cam(240, 160)
    x, r = _slab(20, 4, 20, r=0.015, jitter=0.15)
    top = x[:, 1].max()
    R, U, F = cam.basis()
    up = np.array([0, 1, 0.0])
    up_eye = np.array([up @ R, up @ U, -(up @ F)])
    res = {}
    for an in (False, True):
        ren = Renderer(cam, RenderSettings(anisotropic=an), Environment(floor_y=None), share_buffers=False)
        ren.render(x, r)
        g = ren.gbuffer.numpy()
        # pixels whose surface point is on the top layer: world y from the depth
        jj, ii = np.nonzero(g["mask"])
        f = cam.focal_px
        d = (R[None] * ((ii + 0.5 - cam.width / 2) / f)[:, None] - U[None] * ((jj + 0.5 - cam.height / 2) / f)[:, None]
             + F[None])
        y = cam.eye[1] + g["depth"][jj, ii] * d[:, 1]
        sel = y > top - 2.0 * r       # the top face (smoothed centres sit up to ~1 r lower)
        n = g["normal"][jj[sel], ii[sel]]
        ang = np.degrees(np.arccos(np.clip(n @ up_eye, -1, 1)))
        res[an] = np.mean(ang < 3.0)
    assert res[True] > res[False] + 0.1, res


def test_anisotropic_deterministic():
    from vipfluid.render import Environment, Renderer, RenderSettings
    cam = _cam()
    x, r = _slab(10, 3, 10, r=0.03, jitter=0.2)
    a = Renderer(cam, RenderSettings(anisotropic=True), Environment(), share_buffers=False)
    i1 = a.render(x, r)
    e1 = a.ellipsoids()
    i2 = a.render(x, r)
    assert np.array_equal(i1, i2)
    assert np.array_equal(e1["M"], a.ellipsoids()["M"])


# ------------------------------------------------------------------------------------------------
# golden images of the new path (the isotropic goldens in tests/golden/render/<mode>.png stay as
# they were: RenderSettings' default is still the isotropic path)
@pytest.mark.parametrize("mode", ["shaded", "normal"])
def test_golden_image_anisotropic(mode):
    import os
    import sys
    from pathlib import Path

    import imageio.v3 as iio

    from vipfluid.render import Renderer, RenderSettings
    from vipfluid.render.io import write_png
    sys.path.insert(0, str(Path(__file__).parent))
    from test_render import _blob, _blob_scene
    cam, env = _blob_scene(160, 90)
    x, rad, lev = _blob()
    spray = np.array([[0.05, 0.34, 0.05], [0.08, 0.36, 0.02], [0.1, 0.33, 0.08]], np.float32)
    ren = Renderer(cam, RenderSettings(mode=mode, anisotropic=True), env, share_buffers=False)
    img = ren.render(x, rad, level=lev, diffuse=spray)
    path = Path(__file__).parent / "golden" / "render" / f"aniso-{mode}.png"
    if os.environ.get("VIPFLUID_UPDATE_GOLDEN") == "1":
        write_png(path, img)
        pytest.skip(f"golden image {path.name} rewritten")
    if not path.exists():
        pytest.fail(f"{path} missing: run with VIPFLUID_UPDATE_GOLDEN=1 to create it")
    ref = iio.imread(path)
    d = np.abs(ref.astype(np.int16) - img.astype(np.int16))
    assert d.mean() < 1.0, f"mean abs difference {d.mean():.2f}"
    assert np.mean(d.max(axis=2) > 24) < 0.01


def test_capacity_growth_keeps_ellipsoids():
    """More particles than the capacity: the fields are reallocated and the kernels must write the
    new ones (a data-oriented kernel reading self.fields kept the old ones: an empty frame)."""
    from vipfluid.render import Environment, Renderer, RenderSettings
    cam = _cam()
    ren = Renderer(cam, RenderSettings(anisotropic=True), Environment(floor_y=None), share_buffers=False)
    x1, r = _slab(6, 3, 6, r=0.03)
    ren.render(x1, r)
    x2, _ = _slab(12, 4, 12, r=0.03)            # 576 -> beyond the first capacity of 1024? make sure
    x2 = np.concatenate([x2, x2 + np.array([0.0, 0.0, -0.5], np.float32)])
    assert len(x2) > 1024
    ren.render(x2, r)
    g = ren.gbuffer.numpy()
    assert g["mask"].sum() > 1000
    assert np.allclose(ren.ellipsoids()["centre"].shape, (len(x2), 3))
