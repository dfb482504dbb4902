"""Anisotropic splats (Yu & Turk 2013): ellipsoids against a float64 ray cast, flat surfaces,
isolated particles, determinism."""
from __future__ import annotations

import numpy as np
import pytest

pytestmark = pytest.mark.slow   # the anisotropic surface (a render option; test_render.py keeps the analytic and golden checks): make test-all


FRESH_RUNTIME_PER_TEST = True   # a fresh Taichi runtime per test: kernels from the offline cache (conftest)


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
    for c, m in zip(centre.astype(float), M.astype(float), strict=True):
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
    """A lone particle (spray) is the sphere of its volume (2 r)^3 on the anisotropic path: the
    isotropic path's sphere of radius (6 / pi)^(1/3) r, through the ellipsoid kernels."""
    from vipfluid.render import Environment, Renderer, RenderSettings
    from vipfluid.render.anisotropy import SPRAY_RADIUS
    cam = _cam()
    x = np.array([[0.3, 0.2, 0.3], [0.6, 0.25, 0.1]], np.float32)
    out = []
    for an in (False, True):
        ren = Renderer(cam, RenderSettings(anisotropic=an), Environment(floor_y=0.0), share_buffers=False)
        out.append((ren.render(x, 0.04 * (1.0 if an else SPRAY_RADIUS)), ren.gbuffer.numpy()["depth_raw"]))
    # same sphere through the ellipsoid path (M = I / r); the filter and thickness blur widths follow the radius given (r vs the sphere's 1.24 r):
    # the images differ a little, the depth buffers only by f32 rounding
    assert np.abs(out[0][0].astype(int) - out[1][0].astype(int)).mean() < 0.05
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
        P = np.asarray(cam.eye) + g["depth"][jj, ii][:, None] * d
        # the top face away from the slab's free edges (5 r), which every reconstruction rounds
        sel = (P[:, 1] > top - 2.0 * r) & (P[:, 0] > 5 * r) & (P[:, 0] < 35 * r) & (P[:, 2] > 5 * r) & (P[:, 2] < 35 * r)
        n = g["normal"][jj[sel], ii[sel]]
        ang = np.degrees(np.arccos(np.clip(n @ up_eye, -1, 1)))
        res[an] = np.mean(ang < 3.0)
    assert res[True] > res[False] + 0.1, res


def _top_offset(settings, x, r, top, env):
    """Median world height of the smoothed surface over the top face's interior, minus ``top``, in r."""
    from vipfluid.render import Renderer
    cam = _cam(240, 160)
    ren = Renderer(cam, settings, env, share_buffers=False)
    ren.render(x, r)
    g = ren.gbuffer.numpy()
    R, U, F = cam.basis()
    jj, ii = np.nonzero(g["mask"])
    f = cam.focal_px
    d = (R[None] * ((ii + 0.5 - cam.width / 2) / f)[:, None] - U[None] * ((jj + 0.5 - cam.height / 2) / f)[:, None]
         + F[None])
    P = np.asarray(cam.eye) + g["depth"][jj, ii][:, None] * d
    L = x[:, 0].max()
    sel = (P[:, 1] > top - 2 * r) & (P[:, 0] > 0.25 * L) & (P[:, 0] < 0.75 * L) & (P[:, 2] > 0.25 * L) & (P[:, 2] < 0.75 * L)
    return float(np.median(P[sel, 1]) - top) / r, ren


def test_flat_layer_surface_half_a_spacing_above_the_centres():
    """A flat lattice (spacing 2 r) is drawn with its surface where the liquid ends, half a spacing
    (r) above the outermost centres, as splashsurf's mesh of the same particles (+0.97 r): the
    exposed ellipsoids keep their height (no Laplacian pull-in) and have semi-axis r along the
    normal. Yu & Turk's centre smoothing with volume-preserving axes drew it ~1.3 r lower."""
    from vipfluid.render import Environment, RenderSettings
    x, r = _slab(20, 4, 20, r=0.015, jitter=0.1)
    top = 7 * r                                  # layers at r, 3 r, 5 r, 7 r
    env = Environment(floor_y=None)
    new, ren = _top_offset(RenderSettings(anisotropic=True), x, r, top, env)
    old, _ = _top_offset(RenderSettings(anisotropic=True, aniso_centres="laplacian", aniso_axes="volume"), x, r, top, env)
    assert 0.75 < new < 1.1, new
    assert old < 0.0, old
    ell = ren.ellipsoids()
    L = x[:, 0].max()
    inner = (x[:, 0] > 0.25 * L) & (x[:, 0] < 0.75 * L) & (x[:, 2] > 0.25 * L) & (x[:, 2] < 0.75 * L)
    exposed = ell["exposed"] & (x[:, 1] > top - r) & inner
    assert exposed.sum() > 80                    # the top layer is found ...
    assert np.abs(ell["centre"][exposed, 1] - x[exposed, 1]).mean() < 0.1 * r   # ... and stays put


def test_container_wall_is_flat_and_exact():
    """Particles resting against a container wall (drawn or not) end at the wall: the splats are
    clipped to the container, the gaps between them within 1.5 r of the wall are filled, the
    filter leaves those pixels alone, so depth is the wall's plane and the normal its normal
    (but for the occasional gap in the layer along the wall)."""
    from vipfluid.render import Camera, Environment, Renderer, RenderSettings
    r = 0.02
    g3 = np.mgrid[0:12, 0:8, 0:6].reshape(3, -1).T * (2 * r) + r
    odd = (np.round((g3[:, 2] - r) / (2 * r)) % 2) == 1
    g3[odd, :2] += r                             # no straight channel through the lattice
    rng = np.random.default_rng(1)
    x = (g3 + rng.normal(0, 0.1 * r, g3.shape)).astype(np.float32)
    front = x[:, 2] > 10 * r
    x[front, 2] = 11.7 * r                       # the front layer pressed against the wall z = 12 r
    box = ((0.0, 0.0, 0.0), (24 * r, 0.6, 12 * r))
    cam = Camera(eye=(12 * r, 8 * r, 1.2), look_at=(12 * r, 8 * r, 0.0), fov_y_deg=30.0, width=160, height=120)
    ren = Renderer(cam, RenderSettings(anisotropic=True), Environment(floor_y=None, container=box),
                   share_buffers=False)
    ren.render(x, r)
    g = ren.gbuffer.numpy()
    zw = 1.2 - 12 * r                            # eye depth of the wall plane on the optical axis
    c = g["depth"][40:80, 50:110]                # the middle of the front face
    assert np.all(np.isfinite(c))
    # the wall is perpendicular to the optical axis; where a particle of the front layer is
    # missing (the second layer shows 2 r behind, beyond the 1.5 r that wet the wall) the filter
    # pulls the gap most of the way to the wall
    on = np.abs(c - zw) < 1e-5 * zw
    assert on.mean() > 0.8, on.mean()
    assert np.abs(c - zw).max() < 0.5 * r
    n = g["normal"][40:80, 50:110]
    assert np.mean(n[on][..., 2] > 0.9999) > 0.95   # (one-sided differences: a gap on both sides tilts it)
    # without the container the front layer's splats bulge through the wall (their centres are
    # 0.3 r from it)
    ren2 = Renderer(cam, RenderSettings(anisotropic=True), Environment(floor_y=None), share_buffers=False)
    ren2.render(x, r)
    assert np.median(ren2.gbuffer.numpy()["depth"][40:80, 50:110]) < zw - 0.2 * r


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
