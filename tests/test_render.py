"""SSF renderer tests (CPU): analytic scenes first, tolerant golden images second (docs/conventions.md, 10).

Golden images live in tests/golden/render/<mode>.png (160x90). They are compared with a
tolerance and rewritten only when the environment variable VIPFLUID_UPDATE_GOLDEN=1 is set:

    VIPFLUID_UPDATE_GOLDEN=1 python -m pytest tests/test_render.py -k golden
"""
from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

GOLDEN = Path(__file__).parent / "golden" / "render"


@pytest.fixture(scope="module", autouse=True)
def taichi_cpu():
    import vipfluid.backend

    vipfluid.backend.init("cpu")
    yield


def _render_api():
    from vipfluid.render import Camera, Environment, Renderer, RenderSettings
    return Camera, Environment, Renderer, RenderSettings


def _ray_sphere(cam, px, py, centre, r):
    """Analytic reference in float64: eye depth, chord and eye-space (GL) normal for the ray
    through pixel point (px, py) (the renderer's pixel convention)."""
    R, U, F = cam.basis()
    f = cam.focal_px
    d = R * (px - cam.width / 2) / f - U * (py - cam.height / 2) / f + F     # forward component 1
    c = np.asarray(centre, float) - np.asarray(cam.eye, float)
    a, b, cc = d @ d, d @ c, c @ c - r * r
    disc = b * b - a * cc
    if disc <= 0:
        return None
    t0, t1 = (b - np.sqrt(disc)) / a, (b + np.sqrt(disc)) / a
    p = t0 * d - c
    n = p / np.linalg.norm(p)
    n_eye = np.array([n @ R, n @ U, -(n @ F)])
    return t0, (t1 - t0) * np.linalg.norm(d), n_eye


def test_single_sphere_analytic_depth_normal_thickness():
    Camera, Environment, Renderer, RenderSettings = _render_api()
    # 25 deg FOV: the sphere spans ~86 px, so one-sided differences resolve its curvature
    cam = Camera(eye=(0.0, 0.0, 3.0), look_at=(0.0, 0.0, 0.0), fov_y_deg=25.0, width=128, height=96)
    r = 0.5
    ren = Renderer(cam, RenderSettings(filter="none", thickness_blur_ratio=0.0),
                   Environment(floor_y=None))
    ren.render(np.zeros((1, 3), np.float32), np.array([r], np.float32))
    g = ren.gbuffer.numpy()
    cy, cx = cam.height // 2, cam.width // 2
    ref = _ray_sphere(cam, cx + 0.5, cy + 0.5, (0, 0, 0), r)
    assert g["particle_id"][cy, cx] == 0
    assert g["depth"][cy, cx] == pytest.approx(ref[0], abs=1e-5)
    assert g["depth"][cy, cx] == pytest.approx(2.5, abs=2e-3)           # 3 - r, one pixel off axis
    assert g["thickness"][cy, cx] == pytest.approx(ref[1], abs=1e-5)
    assert g["thickness"][cy, cx] == pytest.approx(2 * r, abs=2e-3)

    # profile along the centre row: depth and thickness exact, normals from depth within 3 deg
    checked = 0
    for px in range(cam.width):
        ref = _ray_sphere(cam, px + 0.5, cy + 0.5, (0, 0, 0), r)
        if ref is None:
            assert g["particle_id"][cy, px] == -1 and not g["mask"][cy, px]
            continue
        if ref[1] < 0.02:            # grazing edge pixels: the ray barely touches the sphere
            continue
        assert g["depth"][cy, px] == pytest.approx(ref[0], abs=1e-5)
        assert g["thickness"][cy, px] == pytest.approx(ref[1], abs=1e-5)
        if ref[2][2] > 0.5:          # within 60 deg of facing: finite differences stay accurate
            cosang = float(g["normal"][cy, px] @ ref[2])
            assert np.degrees(np.arccos(min(cosang, 1.0))) < 3.0, px
            checked += 1
    assert checked > 50
    # the normal at the centre faces the viewer; left / right halves tilt to -x / +x
    assert g["normal"][cy, cx][2] > 0.99
    assert g["normal"][cy, cx - 10][0] < -0.2 and g["normal"][cy, cx + 10][0] > 0.2


def test_smoothed_single_sphere_keeps_shape():
    """The default (narrow-range) filter flattens a lone droplet (its window is wider than the
    sphere, and the background is clamped to z + mu behind it) but keeps it within its radius."""
    Camera, Environment, Renderer, RenderSettings = _render_api()
    cam = Camera(eye=(0.0, 0.0, 3.0), look_at=(0.0, 0.0, 0.0), fov_y_deg=40.0, width=96, height=64)
    ren = Renderer(cam, RenderSettings(), Environment(floor_y=None))
    ren.render(np.zeros((1, 3), np.float32), 0.5)
    g = ren.gbuffer.numpy()
    cy, cx = cam.height // 2, cam.width // 2
    assert 2.5 <= g["depth"][cy, cx] < 2.5 + 0.5          # in front of the centre plane, z0 + mu
    assert g["normal"][cy, cx][2] > 0.98
    assert g["normal"][cy, cx - 10][0] < -0.2 and g["normal"][cy, cx + 10][0] > 0.2   # still round


def _angles_deg(normals, ref):
    c = np.clip(normals @ ref, -1.0, 1.0)
    return np.degrees(np.arccos(c))


def _slab(r=0.02, n=24, layers=3, seed=3):
    """Cubic lattice slab, spacing 2r, layers alternately shifted by r in x and z so that no
    straight channel lets the eye see through it."""
    rng = np.random.default_rng(seed)
    ax = (np.arange(n) - (n - 1) / 2) * 2 * r
    g = np.stack(np.meshgrid(ax, np.arange(layers) * 2 * r + r, ax, indexing="ij"), -1).reshape(-1, 3)
    odd = (np.round((g[:, 1] - r) / (2 * r)) % 2) == 1
    g[odd, 0] += r
    g[odd, 2] += r
    g += rng.normal(0.0, 0.05 * r, g.shape)          # a little disorder, as in a simulation
    return g.astype(np.float32)


@pytest.mark.parametrize("filt,iters,tol", [("narrow_range", 1, (2.0, 4.0)), ("bilateral", 2, (4.0, 8.0))])
def test_flat_slab_normals_parallel_after_smoothing(filt, iters, tol):
    """A slab of particles (normal +y) seen from 45 deg above: after smoothing, the normals of the
    interior of its top face are parallel to the slab normal, while the raw sphere normals are not
    (tol: median and 90th percentile angle, degrees)."""
    Camera, Environment, Renderer, RenderSettings = _render_api()
    cam = Camera(eye=(0.0, 0.9, 0.9), look_at=(0.0, 0.0, 0.0), fov_y_deg=40.0, width=128, height=96)
    x = _slab()
    R, U, F = cam.basis()
    n_ref = np.array([R @ [0, 1, 0], U @ [0, 1, 0], -(F @ [0, 1, 0])])   # +y in GL eye space
    out = {}
    for name, s in (("raw", RenderSettings(filter="none")),
                    ("smooth", RenderSettings(filter=filt, filter_iterations=iters))):
        ren = Renderer(cam, s, Environment(floor_y=None))
        ren.render(x, 0.02)
        g = ren.gbuffer.numpy()
        # world points of the pixels; keep the top face's interior (the slab spans |x|, |z| < 0.48)
        py, px = np.nonzero(g["mask"])
        f = cam.focal_px
        d = (np.outer((px + 0.5 - cam.width / 2) / f, R) - np.outer((py + 0.5 - cam.height / 2) / f, U) + F)
        P = np.asarray(cam.eye) + g["depth"][py, px, None] * d
        top = (np.abs(P[:, 0]) < 0.36) & (np.abs(P[:, 2]) < 0.36)
        assert top.sum() > 2000
        out[name] = _angles_deg(g["normal"][py[top], px[top]], n_ref)
    assert np.median(out["raw"]) > 15.0                  # spheres: normals all over the place
    assert np.median(out["smooth"]) < tol[0], np.median(out["smooth"])
    assert np.percentile(out["smooth"], 90) < tol[1], np.percentile(out["smooth"], 90)


def test_depth_compositing_against_box_in_front():
    """A collider box between the eye and the fluid hides it: no fluid in the G-buffer there and
    the box colour in the image; a box cutting through the sphere clips its thickness."""
    Camera, Environment, Renderer, RenderSettings = _render_api()
    cam = Camera(eye=(0.0, 0.0, 3.0), look_at=(0.0, 0.0, 0.0), fov_y_deg=40.0, width=96, height=64)
    x = np.zeros((1, 3), np.float32)
    # box in front of the right half of the sphere
    env = Environment(floor_y=None, boxes=[((0.0, -1.0, 1.0), (1.0, 1.0, 1.2))])
    ren = Renderer(cam, RenderSettings(filter="none"), env)
    img = ren.render(x, 0.5)
    g = ren.gbuffer.numpy()
    cy, cx = cam.height // 2, cam.width // 2
    assert g["particle_id"][cy, cx - 5] == 0                  # left of the box edge: fluid
    assert g["particle_id"][cy, cx + 5] == -1                 # behind the box: hidden
    assert not g["mask"][cy, cx + 5] and g["thickness"][cy, cx + 5] == 0.0
    box_px, fluid_px = img[cy, cx + 5].astype(int), img[cy, cx - 5].astype(int)
    assert box_px[0] > box_px[2]                              # the box is orange, the water blue
    assert fluid_px[2] > fluid_px[0]

    # a box whose front face cuts the sphere at z = 0 (eye depth 3): thickness = 3 - t_near
    env2 = Environment(floor_y=None, boxes=[((-2.0, -2.0, -2.0), (2.0, 2.0, 0.0))])
    ren2 = Renderer(cam, RenderSettings(filter="none", thickness_blur_ratio=0.0), env2)
    ren2.render(x, 0.5)
    g2 = ren2.gbuffer.numpy()
    ref = _ray_sphere(cam, cx + 0.5, cy + 0.5, (0, 0, 0), 0.5)
    d = np.linalg.norm([0.5 / cam.focal_px, 0.5 / cam.focal_px, 1.0])
    assert g2["thickness"][cy, cx] == pytest.approx((3.0 - ref[0]) * d, abs=1e-5)
    assert g2["depth"][cy, cx] == pytest.approx(ref[0], abs=1e-5)


def _blob(r0=0.02, seed=1):
    """Deterministic test scene: a lattice block of four granularity levels along x, radius
    r0 * 2^(l/3) (mass doubling per level), slightly jittered."""
    rng = np.random.default_rng(seed)
    pts, rad, lev = [], [], []
    for l in range(4):
        r = r0 * 2 ** (l / 3)
        xs = np.arange(-0.3 + l * 0.15, -0.3 + (l + 1) * 0.15, 2 * r) + r
        ys = np.arange(0.0, 0.3, 2 * r) + r
        zs = np.arange(-0.15, 0.15, 2 * r) + r
        g = np.stack(np.meshgrid(xs, ys, zs, indexing="ij"), -1).reshape(-1, 3)
        pts.append(g)
        rad.append(np.full(len(g), r))
        lev.append(np.full(len(g), l))
    x = np.concatenate(pts) + rng.normal(0.0, 0.05 * r0, (sum(map(len, pts)), 3))
    return x.astype(np.float32), np.concatenate(rad).astype(np.float32), np.concatenate(lev).astype(np.int32)


def _blob_scene(width=160, height=90):
    Camera, Environment, Renderer, RenderSettings = _render_api()
    cam = Camera(eye=(0.25, 0.5, 0.9), look_at=(0.0, 0.12, 0.0), fov_y_deg=50.0, width=width, height=height)
    env = Environment(floor_y=0.0, boxes=[((-0.1, 0.0, 0.2), (0.0, 0.08, 0.3))])
    return cam, env


def test_determinism_identical_bits():
    """Same input, same image bits and G-buffer, across renders and Renderer instances, with many
    overlapping spheres competing for each pixel (atomic order must not matter)."""
    Camera, Environment, Renderer, RenderSettings = _render_api()
    cam, env = _blob_scene()
    rng = np.random.default_rng(7)
    x = rng.uniform([-0.2, 0.0, -0.15], [0.2, 0.3, 0.15], (3000, 3)).astype(np.float32)
    rad = rng.uniform(0.01, 0.03, 3000).astype(np.float32)
    a = Renderer(cam, RenderSettings(), env)
    img1 = a.render(x, rad)
    g1 = a.gbuffer.numpy()
    img2 = a.render(x, rad)
    b = Renderer(cam, RenderSettings(), env, capacity=16)    # grows its capacity on the way
    img3 = b.render(x, rad)
    g3 = b.gbuffer.numpy()
    assert np.array_equal(img1, img2) and np.array_equal(img1, img3)
    for k in ("depth", "normal", "thickness", "particle_id"):
        assert np.array_equal(g1[k], g3[k]), k
    # the id is the lowest index among equal-depth spheres: duplicate particle 0 at the end
    x2 = np.concatenate([x, x[:1]])
    rad2 = np.concatenate([rad, rad[:1]])
    b.render(x2, rad2)
    assert not np.any(b.gbuffer.numpy()["particle_id"] == len(x))


def test_taichi_field_input_matches_numpy_and_project():
    import taichi as ti

    Camera, Environment, Renderer, RenderSettings = _render_api()
    cam, env = _blob_scene()
    x, rad, lev = _blob()
    n = len(x)
    xf = ti.Vector.field(3, ti.f32, shape=n + 10)              # first n active
    rf = ti.field(ti.f32, shape=n + 10)
    lf = ti.field(ti.i32, shape=n + 10)
    xf.from_numpy(np.concatenate([x, np.zeros((10, 3), np.float32)]))
    rf.from_numpy(np.concatenate([rad, np.full(10, 0.5, np.float32)]))
    lf.from_numpy(np.concatenate([lev, np.zeros(10, np.int32)]))
    ren = Renderer(cam, RenderSettings(mode="level", n_levels=4), env)
    img_np = ren.render(x, rad, level=lev)
    img_ti = ren.render(xf, rf, n=n, level=lf)
    assert np.array_equal(img_np, img_ti)

    # project(): a particle that owns a pixel projects near that pixel (within its radius)
    g = ren.gbuffer.numpy()
    proj = ren.project(xf, n=n)
    assert proj.pixels.shape == (n, 2) and proj.visible.dtype == bool
    ids, counts = np.unique(g["particle_id"][g["mask"]], return_counts=True)
    i = int(ids[np.argmax(counts)])
    ys, xs = np.nonzero(g["particle_id"] == i)
    r_px = cam.focal_px * rad[i] / proj.depth[i]
    assert np.hypot(xs.mean() + 0.5 - proj.pixels[i, 0], ys.mean() + 0.5 - proj.pixels[i, 1]) < r_px
    assert proj.visible[i]
    assert np.allclose(ren.project(x).pixels, proj.pixels)


def test_stereo_side_by_side_left_eye_matches_mono():
    Camera, Environment, Renderer, RenderSettings = _render_api()
    cam, env = _blob_scene()
    x, rad, _ = _blob()
    st = Renderer(cam, RenderSettings(stereo=True, ipd=0.064), env)
    img = st.render(x, rad)
    assert img.shape == (cam.height, 2 * cam.width, 3)
    left_eye = cam.eye_positions(True, 0.064)[0]
    R, _, F = cam.basis()
    mono_cam = cam.model_copy(update={"eye": tuple(left_eye),
                                      "look_at": tuple(np.asarray(cam.look_at) - 0.032 * R)})
    mono = Renderer(mono_cam, RenderSettings(), env)
    img_l = mono.render(x, rad)
    diff = np.abs(img[:, : cam.width].astype(int) - img_l.astype(int))
    assert diff.max() <= 1                                   # same eye, up to f32 rounding
    assert not np.array_equal(img[:, : cam.width], img[:, cam.width:])
    gl = st.gbuffer.numpy()                                   # G-buffer = left eye
    assert np.mean(gl["mask"] == mono.gbuffer.numpy()["mask"]) > 0.999


def test_settings_validation():
    Camera, Environment, Renderer, RenderSettings = _render_api()
    from pydantic import ValidationError

    with pytest.raises(ValidationError, match="mode"):
        RenderSettings(mode="wireframe")
    with pytest.raises(ValidationError, match="ipd"):
        RenderSettings(ipd=-1.0)
    with pytest.raises(ValidationError, match="look_at"):
        Camera(eye=(0, 0, 0), look_at=(0, 0, 0))
    with pytest.raises(ValidationError, match="boxes"):
        Environment(boxes=[((0, 0, 0), (1, 0, 1))])


# ------------------------------------------------------------------------------------------------
# golden images, one per view mode

def _golden_render(mode: str) -> np.ndarray:
    Camera, Environment, Renderer, RenderSettings = _render_api()
    cam, env = _blob_scene(160, 90)
    x, rad, lev = _blob()
    ren = Renderer(cam, RenderSettings(mode=mode, n_levels=4), env)
    gaze = (0.6, 0.4) if mode in ("shaded", "scalar") else None
    return ren.render(x, rad, level=lev, scalar=x[:, 1], gaze=gaze)


@pytest.mark.parametrize("mode", ["shaded", "depth", "normal", "thickness", "level", "scalar"])
def test_golden_image(mode):
    from vipfluid.render.io import write_png
    import imageio.v3 as iio

    img = _golden_render(mode)
    path = GOLDEN / f"{mode}.png"
    if os.environ.get("VIPFLUID_UPDATE_GOLDEN") == "1":
        write_png(path, img)
        pytest.skip(f"golden image {path.name} rewritten")
    if not path.exists():
        pytest.fail(f"{path} missing: run with VIPFLUID_UPDATE_GOLDEN=1 to create it")
    ref = iio.imread(path)
    assert ref.shape == img.shape
    d = np.abs(ref.astype(np.int16) - img.astype(np.int16))
    # tolerant: other CPUs / LLVM versions may round differently near silhouettes
    assert d.mean() < 1.0, f"mean abs difference {d.mean():.2f}"
    assert np.mean(d.max(axis=2) > 24) < 0.01, "more than 1% of pixels differ by > 24"


@pytest.mark.slow   # not one of the physics checks the brief names (docs/decisions/test-suite-time.md)
def test_a_renderer_made_after_another_is_collected_uploads_its_own_settings(monkeypatch):
    """Renderers of one resolution share pixel buffers and skip uploading their static settings
    when they uploaded last. That check was id(self): a renderer created after another one was
    collected can take its id, and then drew with the colour map and environment of the one
    before it (the golden scalar image after the level one failed in a fresh clone's suite).
    Here every object has the same id, the worst case of that reuse."""
    import vipfluid.render.renderer as R
    Camera, Environment, Renderer, RenderSettings = _render_api()
    cam, env = _blob_scene(160, 90)
    x, rad, lev = _blob()
    want = Renderer(cam, RenderSettings(mode="scalar", n_levels=4), env, share_buffers=False).render(
        x, rad, level=lev, scalar=x[:, 1])
    monkeypatch.setattr(R, "id", lambda obj: 1, raising=False)
    a = Renderer(cam, RenderSettings(mode="level", n_levels=4), Environment())
    a.render(x, rad, level=lev)
    b = Renderer(cam, RenderSettings(mode="scalar", n_levels=4), env)
    np.testing.assert_array_equal(b.render(x, rad, level=lev, scalar=x[:, 1]), want)


@pytest.mark.slow   # not one of the physics checks the brief names (docs/decisions/test-suite-time.md)
def test_a_new_taichi_runtime_gets_new_pooled_buffers(monkeypatch):
    """The shared buffers belong to one Taichi program; after a re-initialisation the pool must
    hand out new ones even when the new program object has the old one's id (here every object
    has the same id)."""
    import vipfluid.render.renderer as R
    from conftest import fresh_taichi
    Camera, Environment, Renderer, RenderSettings = _render_api()
    cam, env = _blob_scene(160, 90)
    monkeypatch.setattr(R, "id", lambda obj: 1, raising=False)
    old = Renderer(cam, RenderSettings(mode="depth"), env)._b
    fresh_taichi()
    new = Renderer(cam, RenderSettings(mode="depth"), env)
    assert new._b is not old
    x, rad, lev = _blob()
    assert np.isfinite(new.render(x, rad, level=lev)).all()
