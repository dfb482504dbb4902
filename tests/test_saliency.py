"""Saliency model (paper Sec. 3.2, Eq. 1-9): every term on constructed inputs, and the Taichi
kernels against their numpy twins (vipfluid.saliency.terms)."""
import math
from dataclasses import dataclass

import numpy as np
import pytest
import taichi as ti

from vipfluid.config import ConfigError
from vipfluid.gaze import FixedGaze
from vipfluid.render import Camera
from vipfluid.render.kernels import FAR
from vipfluid.saliency import SaliencyConfig, SaliencyModel
from vipfluid.saliency import kernels as K
from vipfluid.saliency import terms as T
from vipfluid.solver.particles import LevelTable, Particles

CAP = 4096
TABLE = LevelTable(n_levels=4, r_star=0.01, rest_density=1000.0, support_factor=4.2)
CAM = Camera(eye=(0.5, 0.5, 3.0), look_at=(0.5, 0.5, 0.5), width=160, height=120, fov_y_deg=50.0)
PLANE = 2.5                                       # |look_at - eye|: the default image plane distance
FWD = np.array([0.0, 0.0, -1.0])
RIGHT = np.array([1.0, 0.0, 0.0])


@dataclass
class FakeGBuffer:
    depth: object
    normal: object


@pytest.fixture(scope="module")
def env():
    """One model, particle store, density field and G-buffer for the module (one compilation)."""
    P = Particles(CAP)
    rho = ti.field(ti.f32, CAP)
    gb = FakeGBuffer(ti.field(ti.f32, (CAM.height, CAM.width)), ti.Vector.field(3, ti.f32, (CAM.height, CAM.width)))
    model = SaliencyModel(SaliencyConfig(), CAP, (0.0, 0.0, 0.0), (1.0, 1.0, 1.0), TABLE)
    return P, rho, gb, model


def _run(env, x, v=None, level=None, rho=1000.0, depth=None, normal=None, gaze_point=(0.5, 0.5, 0.5),
         cfg=None):
    """Load particles, optionally a G-buffer (depth (H, W) m, normal (H, W, 3)), and compute."""
    P, rho_f, gb, model = env
    x = np.asarray(x, np.float64).reshape(-1, 3)
    n = len(x)
    v = np.zeros((n, 3)) if v is None else np.asarray(v, np.float64)
    level = np.zeros(n, int) if level is None else np.asarray(level)
    P.set(x, v, level, TABLE)
    r = np.full(CAP, 1000.0, np.float32)
    r[:n] = rho
    rho_f.from_numpy(r)
    if depth is not None:
        gb.depth.from_numpy(np.asarray(depth, np.float32))
        gb.normal.from_numpy(np.asarray(normal, np.float32))
    if cfg is not None:
        model.cfg = cfg
    model.reset()
    gaze = FixedGaze(gaze_point, CAM).sample(0.0)
    st = model.compute(P, n, rho_f, gb if depth is not None else None, CAM, gaze)
    model.cfg = SaliencyConfig()
    return model.numpy(n), st, gaze


def _lattice(nx, ny, nz, spacing=0.02, centre=(0.5, 0.5, 0.5)):
    g = [np.arange(k) * spacing - (k - 1) * spacing / 2 for k in (nx, ny, nz)]
    return np.stack(np.meshgrid(*g, indexing="ij"), -1).reshape(-1, 3) + np.asarray(centre)


def _flat_gbuffer(z_front, n=(0.0, 0.0, 1.0)):
    depth = np.full((CAM.height, CAM.width), z_front, np.float32)
    normal = np.broadcast_to(np.asarray(n, np.float32), (CAM.height, CAM.width, 3)).copy()
    return depth, normal


def _at(depth_eye, angle_deg=0.0):
    """World point at eye depth ``depth_eye`` (m), ``angle_deg`` to the right of the optical axis."""
    return np.asarray(CAM.eye) + depth_eye * FWD + depth_eye * math.tan(math.radians(angle_deg)) * RIGHT


# ----------------------------------------------------------------------------------------------
# f_a (Eq. 3-4)
def test_relative_acuity_model():
    floor = T.mar_floor_deg(CAM.focal_px, 1 / 48)
    assert floor == pytest.approx(math.degrees(math.atan(1 / CAM.focal_px)))
    th = np.linspace(0, 60, 601)
    e = T.relative_acuity(th, 1 / 48, 0.0275, floor)
    assert e[0] == 1.0 and np.all(np.diff(e) <= 0) and np.all(e > 0)
    plateau = (floor - 1 / 48) / 0.0275                    # display-limited fovea (deg)
    assert np.all(e[th <= plateau] == 1.0) and np.all(e[th > plateau + 0.1] < 1.0)
    assert T.relative_acuity(30.0, 1 / 48, 0.0275, floor) == pytest.approx(floor / (1 / 48 + 0.0275 * 30))
    # without the display limit e is the eye's own relative acuity, ω0 / MAR(θ)
    assert T.relative_acuity(10.0, 1 / 48, 0.0275, 1 / 48) == pytest.approx((1 / 48) / (1 / 48 + 0.275))


def test_gamma_d_is_distance_over_image_plane_intersection():
    x = np.array([_at(2.0, 20.0), _at(5.0, -35.0)])
    gd = T.gamma_d(x, CAM.eye, FWD, PLANE)
    for p, g in zip(x, gd, strict=True):
        c = p - np.asarray(CAM.eye)
        hit = np.asarray(CAM.eye) + c * (PLANE / (c @ FWD))   # ints_Π(x - p_v): ray meets the plane
        assert g == pytest.approx(np.linalg.norm(c) / np.linalg.norm(hit - np.asarray(CAM.eye)))


DISPLAY = SaliencyConfig(acuity="display")     # e(.) as the ratio floor / MAR(θ), the display's floor


def test_f_a_higher_at_the_gaze_than_30_degrees_away(env):
    x = [_at(PLANE, 0.0), _at(PLANE, 30.0)]
    out, _, gaze = _run(env, x, gaze_point=_at(PLANE, 0.0), cfg=DISPLAY)
    assert out["f_a"][0] == pytest.approx(1.0)
    floor = T.mar_floor_deg(CAM.focal_px, 1 / 48)
    assert out["f_a"][1] == pytest.approx(floor / (1 / 48 + 0.0275 * 30), rel=1e-4)
    assert out["f_a"][0] > out["f_a"][1]
    assert out["gamma_d"] == pytest.approx([1.0, 1.0], rel=1e-5)
    # without the display limit (a 160 x 120 image has 0.45 deg pixels) the eye's own fall-off
    eye, _, _ = _run(env, x, gaze_point=_at(PLANE, 0.0), cfg=SaliencyConfig(display_limited=False, acuity="display"))
    assert eye["f_a"][0] == pytest.approx(1.0)
    assert eye["f_a"][1] == pytest.approx((1 / 48) / (1 / 48 + 0.0275 * 30), rel=1e-4)
    # the default plateau (saliency-absolute.md): e = 1 over the 7.5 deg foveated area, MAR(7.5) / MAR(θ)
    # beyond it, here above the display's 0.45 deg pixels
    fov, _, _ = _run(env, [_at(PLANE, 7.0), _at(PLANE, 30.0)], gaze_point=_at(PLANE, 0.0),
                     cfg=SaliencyConfig(display_limited=False, acuity="fovea"))
    assert fov["f_a"][0] == pytest.approx(1.0, rel=1e-5)          # 7 deg: inside the fovea
    assert fov["f_a"][1] == pytest.approx((1 / 48 + 0.0275 * 7.5) / (1 / 48 + 0.0275 * 30), rel=1e-4)


def test_f_a_higher_near_than_far(env):
    x = [_at(1.25, 25.0), _at(5.0, 25.0), _at(2.5, 25.0)]
    out, _, _ = _run(env, x, gaze_point=_at(PLANE, 0.0), cfg=DISPLAY)
    np.testing.assert_allclose(out["gamma_d"], [0.5, 2.0, 1.0], rtol=1e-5)
    e25 = T.relative_acuity(25.0, 1 / 48, 0.0275, T.mar_floor_deg(CAM.focal_px, 1 / 48))
    np.testing.assert_allclose(out["f_a"], np.clip(e25 / np.array([0.5, 2.0, 1.0]), 0, 1), rtol=1e-4)
    assert out["f_a"][0] > out["f_a"][2] > out["f_a"][1]


def test_behind_the_eye_has_no_spatial_saliency(env):
    out, _, _ = _run(env, [np.asarray(CAM.eye) - FWD])
    assert out["f_a"][0] == 0.0 and out["f_m"][0] == 0.0 and out["gamma_d"][0] >= 1e29


# ----------------------------------------------------------------------------------------------
# f_m (Eq. 5)
def _crease_normals(col):
    depth, normal = _flat_gbuffer(PLANE - 0.01)
    n1 = np.array([-0.6, 0, 1.0]) / math.sqrt(1.36)
    n2 = np.array([0.6, 0, 1.0]) / math.sqrt(1.36)
    normal[:, :col] = n1
    normal[:, col:] = n2
    return depth, normal, n1, n2


def test_f_m_higher_at_a_crease_than_on_a_flat_surface(env):
    depth, normal, n1, n2 = _crease_normals(80)
    # particle 0 projects onto the crease column, 1 onto the flat left half, 2 behind a flat buffer
    x = [_at(PLANE, 0.0) + [0.5 / CAM.focal_px * PLANE, 0, 0], _at(PLANE, -10.0)]
    out, _, _ = _run(env, x, depth=depth, normal=normal)
    px = CAM.project(np.array(x)).pixels
    assert int(px[0, 0]) == 80 and int(px[1, 0]) < 60
    assert out["f_m"][1] == 0.0
    # ring of radius 3 px (5 r f / z = 2.6): three of eight samples cross the crease
    rad = int(np.round(5 * 0.01 * CAM.focal_px / PLANE))
    assert rad == 3
    expect = 2 / 8 * np.linalg.norm(n1 - n2) * (1 + math.sqrt(2))
    assert out["f_m"][0] == pytest.approx(expect, rel=1e-4)
    flat_d, flat_n = _flat_gbuffer(PLANE - 0.01)
    out_flat, _, _ = _run(env, x, depth=flat_d, normal=flat_n)
    assert np.all(out_flat["f_m"] == 0.0)


def test_f_m_is_divided_by_gamma_d(env):
    depth, normal, _, _ = _crease_normals(80)
    x0 = _at(PLANE, 0.0) + [0.5 / CAM.focal_px * PLANE, 0, 0]
    d = x0 - np.asarray(CAM.eye)
    x = [np.asarray(CAM.eye) + 0.5 * d, np.asarray(CAM.eye) + 2.0 * d]   # same pixel, near and far
    out, _, _ = _run(env, x, depth=depth, normal=normal, cfg=SaliencyConfig(manifold_occlusion=False))
    g = np.array([T.normal_gradient(normal, 80, 60, int(r)) for r in
                  T.manifold_radius_px([0.01, 0.01], [1.25, 5.0], CAM.focal_px, 5.0, 32)])
    np.testing.assert_allclose(out["f_m"], g / np.array([0.5, 2.0]), rtol=1e-4)
    assert out["f_m"][0] > out["f_m"][1] > 0
    # the default fades f_m with the fluid in front (saliency-absolute.md): the near particle is in
    # front of the surface (d = 0, unchanged), the far one 2.5 m behind it (f_m -> 0)
    occ, _, _ = _run(env, x, depth=depth, normal=normal)
    np.testing.assert_allclose(occ["f_m"], out["f_m"] * np.exp(-occ["thickness"] / (2 * TABLE.r_star)), rtol=1e-4)
    assert occ["f_m"][0] == pytest.approx(out["f_m"][0]) and occ["f_m"][1] < 1e-6 < out["f_m"][1]


# ----------------------------------------------------------------------------------------------
# f_T (Eq. 6-8)
BLOCK = (10, 10, 14)       # spacing 2 r*: interior particles are >= 2 h* from the block's faces


def _shear(x, k=5.0):
    v = np.zeros_like(x)
    v[:, 0] = k * (x[:, 1] - 0.5)
    return v


REL_V = SaliencyConfig(velocity_term="relative")


def test_f_T_higher_with_shear_than_uniform_velocity(env):
    x = _lattice(*BLOCK)
    c = np.argmin(np.linalg.norm(x - 0.5 - [0.01, 0.01, 0.01], axis=1))      # an interior particle
    uni, _, _ = _run(env, x, v=np.tile([1.0, 0.0, 0.0], (len(x), 1)), cfg=REL_V)
    she, _, _ = _run(env, x, v=_shear(x), cfg=REL_V)
    assert uni["f_T_raw"][c] == 0.0           # uniform v and ρ: the difference estimates vanish
    assert she["f_T_raw"][c] > 0.05
    # the interior velocity gradient is the shear rate, ∂v_x/∂y = 5 1/s (SPH estimate within 30 %)
    h = TABLE.support(0)
    grad = she["f_T_raw"][c] / h * (np.linalg.norm(_shear(x)[c]) + 0.1)
    assert 3.5 < grad < 6.5
    # the kernel equals its numpy twin
    raw = T.temporal_raw(x, _shear(x), np.full(len(x), TABLE.mass(0)), np.full(len(x), 1000.0),
                         np.full(len(x), h), length=h)
    np.testing.assert_allclose(she["f_T_raw"], raw, rtol=2e-4, atol=1e-6)
    # no G-buffer: d = 0, γ = 5
    np.testing.assert_allclose(she["f_T"], she["f_T_raw"] / 5.0, rtol=1e-6)
    # the frame reading (the default, saliency-absolute.md): ||∇v|| over one frame, whatever the speed;
    # the relative one divides by the particle's own speed, so the same shear carried at 5 m/s reads lower
    fast = _shear(x) + [5.0, 0.0, 0.0]
    fr, _, _ = _run(env, x, v=_shear(x))
    fr_fast, _, _ = _run(env, x, v=fast)
    rel_fast, _, _ = _run(env, x, v=fast, cfg=REL_V)
    assert 3.5 < fr["f_T_raw"][c] * 60.0 < 6.5                  # 5 1/s times 1/60 s
    assert fr_fast["f_T_raw"][c] == pytest.approx(fr["f_T_raw"][c], rel=1e-4)
    assert rel_fast["f_T_raw"][c] < 0.2 * she["f_T_raw"][c]
    np.testing.assert_allclose(fr["f_T_raw"], T.temporal_raw(x, _shear(x), np.full(len(x), TABLE.mass(0)),
                               np.full(len(x), 1000.0), np.full(len(x), h), length=h, velocity_time=1 / 60),
                               rtol=2e-4, atol=1e-6)


def test_f_T_trimmed_more_for_thick_fluid(env):
    x = _lattice(*BLOCK)
    z_eye = np.asarray(CAM.eye)[2] - x[:, 2]
    depth, normal = _flat_gbuffer(z_eye.min() - TABLE.r_star)     # the block's front surface
    out, _, _ = _run(env, x, v=_shear(x), depth=depth, normal=normal)
    col = np.nonzero((np.abs(x[:, 0] - 0.51) < 1e-6) & (np.abs(x[:, 1] - 0.51) < 1e-6))[0]
    col = col[np.argsort(z_eye[col])]                            # front to back along the view ray
    d = out["thickness"][col]
    np.testing.assert_allclose(d, 0.02 * np.arange(len(col)), atol=1e-5)    # Eq. 8 (m)
    gamma = np.maximum(np.exp(0.5 * d / TABLE.r_star), 5.0)                 # Eq. 7, d in r*
    np.testing.assert_allclose(out["f_T"][col], out["f_T_raw"][col] / gamma, rtol=1e-4)
    thin, thick = col[5], col[8]          # both interior: equal raw feature, different depth
    assert out["f_T_raw"][thin] == pytest.approx(out["f_T_raw"][thick], rel=1e-3)
    assert out["f_T"][thin] > 10 * out["f_T"][thick]
    assert out["f_T"][col[0]] == pytest.approx(out["f_T_raw"][col[0]] / 5.0, rel=1e-5)   # the floor 5


def test_temporal_kernel_equals_twin_mixed_levels(env, rng):
    n = 700
    x = rng.uniform(0.3, 0.6, (n, 3))
    v = rng.normal(0, 0.5, (n, 3))
    lv = rng.integers(0, 4, n)
    rho = rng.uniform(600, 1100, n)
    out, _, _ = _run(env, x, v=v, level=lv, rho=rho)
    raw = T.temporal_raw(x, v, TABLE.mass(lv), rho.astype(np.float32), TABLE.support(lv), length=TABLE.support(0),
                         rho_floor=TABLE.rest_density, velocity_time=1 / 60)
    np.testing.assert_allclose(out["f_T_raw"], raw, rtol=1e-3, atol=1e-5)
    out, _, _ = _run(env, x, v=v, level=lv, rho=rho, cfg=SaliencyConfig(density_term="raw", velocity_term="relative"))
    raw = T.temporal_raw(x, v, TABLE.mass(lv), rho.astype(np.float32), TABLE.support(lv), length=TABLE.support(0))
    np.testing.assert_allclose(out["f_T_raw"], raw, rtol=1e-3, atol=1e-5)


def test_a_resting_free_surface_is_not_a_density_change(env):
    """A lattice at rest: its top layers are below ρ0 (kernel deficiency), the interior at ρ0.
    The raw density gradient is large at the surface; the compression-only one vanishes."""
    x = _lattice(8, 8, 8)
    rho = np.where(x[:, 1] > x[:, 1].max() - 2.5 * TABLE.r_star * 2, 800.0, 1000.0)
    comp, _, _ = _run(env, x, rho=rho)
    raw, _, _ = _run(env, x, rho=rho, cfg=SaliencyConfig(density_term="raw"))
    assert raw["f_T_raw"].max() > 0.05 and np.abs(comp["f_T_raw"]).max() < 1e-6
    # compression still counts: a compressed patch gives a gradient around it
    rho2 = np.where(np.linalg.norm(x - x.mean(0), axis=1) < 3 * TABLE.r_star * 2, 1100.0, 1000.0)
    hot, _, _ = _run(env, x, rho=rho2)
    assert hot["f_T_raw"].max() > 0.05


# ----------------------------------------------------------------------------------------------
# the spatial kernel against its twin on a rendered-like buffer
def test_spatial_kernel_equals_twin(env, rng):
    n = 500
    x = rng.uniform(0.2, 0.8, (n, 3))
    lv = rng.integers(0, 4, n)
    H, W = CAM.height, CAM.width
    yy, xx = np.mgrid[0:H, 0:W]
    depth = (2.2 + 0.1 * np.sin(xx / 9.0)).astype(np.float32)
    nrm = np.stack([np.sin(xx / 7.0) * 0.5, np.cos(yy / 5.0) * 0.3, np.ones_like(xx, float)], -1)
    nrm /= np.linalg.norm(nrm, axis=-1, keepdims=True)
    hole = (xx - 40) ** 2 + (yy - 60) ** 2 < 15 ** 2          # no fluid there
    depth[hole] = FAR
    nrm[hole] = 0.0
    gp = (0.45, 0.55, 0.6)
    v = rng.normal(0, 1.0, (n, 3))
    # Eq. 3-5 as printed (the ratio e(.), no occlusion of f_m), then the defaults: e(.) in levels over
    # the 7.5 deg plateau, f_m fading with the fluid in front, the gaze read 0.1 s ahead too
    for cfg, kw in ((SaliencyConfig(acuity="display", manifold_occlusion=False), {}),
                    (SaliencyConfig(), {"n_levels": 4, "occlusion": 0.5 / TABLE.r_star, "lead": 0.1})):
        P, rho_f, gb, model = env
        model.cfg = cfg
        model.reset()
        P.set(x, v, lv, TABLE)
        rho_f.from_numpy(np.full(CAP, 1000.0, np.float32))
        gb.depth.from_numpy(depth)
        gb.normal.from_numpy(nrm.astype(np.float32))
        gaze = FixedGaze(gp, CAM).sample(0.0)
        model.compute(P, n, rho_f, gb, CAM, gaze, lead=kw.get("lead", 0.0))
        out = model.numpy(n)
        model.cfg = SaliencyConfig()
        floor = T.mar_floor_deg(CAM.focal_px, 1 / 48)
        if kw:
            floor = max(floor, T.fovea_mar_deg(1 / 48, 0.0275, 7.5))
        fa, fm, d, gd = T.spatial_features(CAM.uniforms(), CAM.focal_px, x, TABLE.radius(lv), gaze.eye,
                                           gaze.direction, PLANE, 1 / 48, 0.0275, floor, depth, nrm.astype(np.float32),
                                           v=v, **kw)
        np.testing.assert_allclose(out["f_a"], fa, rtol=1e-4, atol=1e-5)
        np.testing.assert_allclose(out["gamma_d"], gd, rtol=1e-5)
        np.testing.assert_allclose(out["thickness"], d, rtol=1e-4, atol=1e-5)
        close = np.isclose(out["f_m"], fm, rtol=1e-4, atol=1e-5)
        assert close.mean() > 0.99, np.nonzero(~close)     # rare pixel-rounding ties only
        assert (fm > 0).sum() > n // 4
        assert 0 < (fa == 1).sum() < n


# ----------------------------------------------------------------------------------------------
# Eq. 1-2, normalisation, Eq. 9
def test_level_mapping():
    s = np.array([0.0, 0.1, 0.25, 0.26, 0.5, 0.74, 0.75, 0.76, 0.99, 1.0])
    np.testing.assert_array_equal(T.target_level(s, 4), [3, 3, 3, 2, 2, 1, 1, 0, 0, 0])
    np.testing.assert_array_equal(T.target_level(s, 1), np.zeros(len(s)))
    np.testing.assert_array_equal(T.target_level([0.0, 0.5, 1.0], 2), [1, 1, 0])


def test_normalise_kernel_equals_twin(env, rng):
    _, _, _, model = env
    n = 3000
    F = rng.lognormal(-1.0, 1.0, n).astype(np.float32)
    buf = np.zeros(CAP, np.float32)
    buf[:n] = F
    model.F.from_numpy(buf)
    scale = float(np.quantile(F, 0.9))
    K._kernel_normalise(n, 1.0 / scale, 4, model.F, model.s, model.level)
    s = model.s.to_numpy()[:n]
    np.testing.assert_allclose(s, T.normalise(F, scale), rtol=1e-6, atol=1e-7)
    np.testing.assert_array_equal(model.level.to_numpy()[:n], T.target_level(s, 4))
    # the percentile of the log histogram is within a bin (1.4 %) of the exact quantile
    for q in (0.5, 0.9, 0.95, 0.99):
        assert T.robust_scale(F, q) == pytest.approx(np.quantile(F, q), rel=0.02)
    K._kernel_hist(n, float(F.max()), model.F, model._hist)
    hist = model._hist.to_numpy()
    ref = np.bincount(T.hist_bin(F, float(F.max())), minlength=T.HIST_BINS)
    assert hist.sum() == n and np.abs(hist - ref).sum() <= 0.002 * n
    assert T.percentile_from_hist(hist, float(F.max()), 0.95) == pytest.approx(np.quantile(F, 0.95), rel=0.02)


REL = {"term_balance": "per_term", "normalisation": "running_percentile"}


def test_absolute_reading_does_not_depend_on_the_rest_of_the_frame(env):
    """The default reading (saliency-absolute.md): F = (1 - α) f_S + α f_T / T_ref and
    s = clamp(F / (1 - α), 0, 1): a particle's s is its own, whatever the other particles do; the
    relative reading moves it when a salient block joins the frame."""
    x = _lattice(*BLOCK)
    z_eye = np.asarray(CAM.eye)[2] - x[:, 2]
    depth, normal, _, _ = _crease_normals(80)
    depth[:] = z_eye.min() - TABLE.r_star
    v = 0.2 * _shear(x)
    cfg = SaliencyConfig()
    out, st, _ = _run(env, x, v=v, depth=depth, normal=normal)
    a = cfg.alpha
    assert st["scale"] == pytest.approx(1 - a) and st["w_t"] == pytest.approx(a / cfg.temporal_scale)
    np.testing.assert_allclose(out["F"], (1 - a) * (out["f_a"] + out["f_m"] / cfg.manifold_scale)
                               + a / cfg.temporal_scale * out["f_T"], rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(out["s"], np.clip(out["F"] / (1 - a), 0, 1), rtol=1e-5, atol=1e-6)
    assert out["s"].min() > 0.0 and out["s"].max() <= 1.0
    # a second, violently sheared block far from the first joins the frame
    far = x + [0.0, 0.0, -0.3]
    both = np.concatenate([x, far])
    vb = np.concatenate([v, 40.0 * _shear(far)])
    out2, _, _ = _run(env, both, v=vb, depth=depth, normal=normal)
    n = len(x)
    np.testing.assert_allclose(out2["s"][:n], out["s"], rtol=1e-3, atol=1e-5)    # (f32 sums in another order)
    rel, _, _ = _run(env, x, v=v, depth=depth, normal=normal, cfg=SaliencyConfig(**REL))
    rel2, _, _ = _run(env, both, v=vb, depth=depth, normal=normal, cfg=SaliencyConfig(**REL))
    assert np.abs(rel2["s"][:n] - rel["s"]).max() > 0.1


def test_absolute_reading_puts_the_fovea_at_level_0(env):
    """With no other feature, a particle at the gaze on Π, or anywhere in the 7.5 deg fovea, has
    s = f_a = 1 (level 0); outside it e(.) is read in levels, s = 1 - (3/N) log2(MAR(θ) / MAR(7.5)):
    the level whose radius grows as the MAR (Eq. 9-10). The ratio reading keeps 30 deg at level 2."""
    pts = [_at(PLANE, 0.0), _at(PLANE, 5.0), _at(PLANE, 7.4), _at(PLANE, 10.0), _at(PLANE, 13.0), _at(PLANE, 30.0)]
    mar = lambda t: 1 / 48 + 0.0275 * t   # noqa: E731
    out, _, _ = _run(env, pts, gaze_point=_at(PLANE, 0.0), cfg=SaliencyConfig(display_limited=False))
    want = [1.0, 1.0, 1.0, 1 - 0.75 * math.log2(mar(10) / mar(7.5)), 1 - 0.75 * math.log2(mar(13) / mar(7.5)), 0.0]
    np.testing.assert_allclose(out["s"], want, rtol=1e-4, atol=1e-6)
    np.testing.assert_array_equal(out["level"], [0, 0, 0, 1, 2, 3])
    np.testing.assert_allclose(T.acuity_in_levels(T.relative_acuity([10.0, 13.0], 1 / 48, 0.0275, mar(7.5)), 4),
                               want[3:5], rtol=1e-5)
    ratio, _, _ = _run(env, pts, gaze_point=_at(PLANE, 0.0), cfg=SaliencyConfig(display_limited=False, acuity="fovea"))
    assert ratio["s"][-1] == pytest.approx(mar(7.5) / mar(30), rel=1e-4) and ratio["level"][-1] == 2


def test_combination_and_statistics_relative_reading(env):
    """The relative reading (saliency-term-balance.md, saliency-normalisation.md): each term over its
    own running percentile, s over the percentile of F."""
    x = _lattice(*BLOCK)
    z_eye = np.asarray(CAM.eye)[2] - x[:, 2]
    depth, normal, _, _ = _crease_normals(80)
    depth[:] = z_eye.min() - TABLE.r_star
    out, st, _ = _run(env, x, v=_shear(x), depth=depth, normal=normal, cfg=SaliencyConfig(**REL))
    a = 2 / 3
    # per-term balance (saliency-term-balance.md): each term over its own percentile
    q = SaliencyConfig().percentile
    f_s, f_t = out["f_a"] + out["f_m"], out["f_T"]
    s_s, s_t = np.quantile(f_s, q), np.quantile(f_t, q)
    assert st["w_s"] == pytest.approx((1 - a) / s_s, rel=0.02) and st["w_t"] == pytest.approx(a / s_t, rel=0.02)
    np.testing.assert_allclose(out["F"], st["w_s"] * f_s + st["w_t"] * f_t, rtol=1e-5, atol=1e-7)
    raw, _, _ = _run(env, x, v=_shear(x), depth=depth, normal=normal, cfg=SaliencyConfig(**{**REL, "term_balance": "raw"}))
    np.testing.assert_allclose(raw["F"], (1 - a) * (raw["f_a"] + raw["f_m"]) + a * raw["f_T"], rtol=1e-5, atol=1e-7)
    assert st["frame_scale"] == pytest.approx(np.quantile(out["F"], q), rel=0.02)
    np.testing.assert_allclose(out["s"], np.clip(out["F"] / st["scale"], 0, 1), rtol=1e-5, atol=1e-6)
    assert np.mean(out["s"] >= 1.0) == pytest.approx(1 - q, abs=0.02)
    np.testing.assert_array_equal(out["level"], T.target_level(out["s"], 4))
    assert st["level_hist"] == np.bincount(out["level"], minlength=4).tolist()
    assert st["s_mean"] == pytest.approx(out["s"].mean(), rel=1e-5)
    assert st["s_min"] == out["s"].min() and st["s_max"] == out["s"].max()
    assert st["f_T_mean"] == pytest.approx(out["f_T"].mean(), rel=1e-4)
    assert st["nonfinite"] == 0 and st["n"] == len(x)
    # α = 0 and α = 1 give the spatial-only and temporal-only maps (paper Fig. 4 a, d)
    sp, _, _ = _run(env, x, v=_shear(x), depth=depth, normal=normal, cfg=SaliencyConfig(**REL, alpha=0.0))
    np.testing.assert_allclose(sp["F"] * np.quantile(f_s, q), f_s, rtol=0.03, atol=1e-6)
    tm, _, _ = _run(env, x, v=_shear(x), depth=depth, normal=normal, cfg=SaliencyConfig(**REL, alpha=1.0))
    np.testing.assert_allclose(tm["F"] * np.quantile(f_t, q), f_t, rtol=0.03, atol=1e-6)
    # the balance makes α matter: f_T's share of F at α = 1/2, raw vs per-term
    half, st_h, _ = _run(env, x, v=_shear(x), depth=depth, normal=normal, cfg=SaliencyConfig(**REL, alpha=0.5))
    share = np.mean(st_h["w_t"] * f_t) / np.mean(half["F"])
    share_raw = np.mean(0.5 * f_t) / np.mean(0.5 * (f_s + f_t))
    print(f"f_T share of F at alpha=1/2: raw {share_raw:.3f}, per-term {share:.3f}")
    assert share > 2 * share_raw and share > 0.1


def test_running_scale_is_smoothed(env):
    P, rho, gb, model = env
    x = _lattice(6, 6, 6)
    P.set(x, _shear(x), np.zeros(len(x), int), TABLE)
    gaze = FixedGaze((0.5, 0.5, 0.5), CAM).sample(0.0)
    model.reset()
    s1 = model.compute(P, len(x), rho, None, CAM, gaze)["scale"]
    P.set(x, 3.0 * _shear(x), np.zeros(len(x), int), TABLE)
    st = model.compute(P, len(x), rho, None, CAM, gaze)
    assert st["scale"] == pytest.approx(0.8 * s1 + 0.2 * st["frame_scale"], rel=1e-6)
    st0 = model.compute(P, 0, rho, None, CAM, gaze)
    assert st0["n"] == 0 and st0["level_hist"] == [0, 0, 0, 0]


def test_config_errors_are_one_line():
    assert SaliencyConfig().alpha == pytest.approx(2 / 3) and SaliencyConfig().n_levels == 4
    for bad, field in [({"alpha": 1.5}, "alpha"), ({"n_levels": 0}, "n_levels"), ({"percentile": 0.2}, "percentile"),
                       ({"normalisation": "minmax"}, "normalisation"), ({"eps_v": -1}, "eps_v"),
                       ({"fovea": 5}, "fovea")]:
        with pytest.raises(ConfigError) as err:
            SaliencyConfig.from_dict(bad)
        msg = str(err.value)
        assert "\n" not in msg and msg.startswith(f"saliency: field '{field}'"), msg
