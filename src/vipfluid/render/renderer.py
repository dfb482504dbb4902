"""Screen-space fluid renderer: host side (field allocation, pass order, timings, G-buffer).

One frame, per eye (right eye first in stereo, so that the G-buffer ends with the left eye):

    environment -> depth (+ id resolve) -> thickness -> smooth -> normals -> shade -> overlay

Fields are allocated once per Renderer; image fields depend only on the camera, particle fields
grow (by re-creation, which recompiles the template kernels once) when a frame has more
particles than the capacity. Live counts are kernel arguments, so nothing recompiles per frame.
"""
from __future__ import annotations

import itertools
import time
from dataclasses import dataclass

import numpy as np
import taichi as ti

from ..timing import ms_since
from . import kernels as K
from .camera import Camera, Projection
from .settings import Environment, RenderSettings

FAR = K.FAR


def _taichi_ready() -> bool:
    try:
        return ti.lang.impl.get_runtime().prog is not None
    except Exception:  # pragma: no cover - private API moved
        return True


def _is_field(a) -> bool:
    return isinstance(a, (ti.Field, ti.MatrixField, ti.ScalarField))


@dataclass
class GBuffer:
    """Per-pixel buffers of the last rendered left / mono eye, shape (height, width), as Taichi
    fields (live, no copy; overwritten by the next render):

    - ``depth``: f32 eye-space depth of the smoothed fluid surface (m); ``FAR`` (1e30) where no
      fluid is seen. This is the paper's Phi_z (Sec. 3.2).
    - ``depth_raw``: f32 unsmoothed sphere depth (m), ``FAR`` where none.
    - ``normal``: vec3 f32 unit eye-space normal Phi_n (OpenGL convention: x right, y up, z towards
      the viewer), (0, 0, 0) where no fluid.
    - ``thickness``: f32 fluid thickness along the pixel ray (m), clipped at the environment,
      after the thickness blur (``thickness_blur_ratio``).
    - ``particle_id``: i32 index of the particle whose sphere is nearest at the pixel, -1 where none.
    """

    depth: ti.Field
    depth_raw: ti.Field
    normal: ti.MatrixField
    thickness: ti.Field
    particle_id: ti.Field

    def numpy(self) -> dict[str, np.ndarray]:
        """Copies as numpy: depth, depth_raw (float32 (H, W), ``inf`` where no fluid), normal
        (float32 (H, W, 3)), thickness (float32 (H, W)), particle_id (int32 (H, W)), mask (bool
        (H, W), fluid seen)."""
        pid = self.particle_id.to_numpy()
        depth = self.depth.to_numpy()
        raw = self.depth_raw.to_numpy()
        mask = pid >= 0
        depth[~mask] = np.inf
        raw[~mask] = np.inf
        return {"depth": depth, "depth_raw": raw, "normal": self.normal.to_numpy(),
                "thickness": self.thickness.to_numpy(), "particle_id": pid, "mask": mask}


class _PixelBuffers:
    """All fields of one eye resolution: per-pixel buffers, G-buffer, output image and the small
    uniform fields. Static parameters are re-uploaded whenever another Renderer used it last."""

    def __init__(self, H: int, W: int, n_eyes: int):
        f32, i32 = ti.f32, ti.i32
        self.cam = ti.Vector.field(3, f32, shape=6)
        self.envp = ti.Vector.field(3, f32, shape=K.ENV_ROWS)
        self.boxes = ti.Vector.field(3, f32, shape=(K.MAX_BOXES, 2))
        self.shadep = ti.Vector.field(3, f32, shape=K.SH_ROWS)
        self.lut = ti.Vector.field(3, f32, shape=256)
        self.stats = ti.field(i32, shape=8)
        self.env_depth = ti.field(f32, shape=(H, W))
        self.env_color = ti.Vector.field(3, f32, shape=(H, W))
        self.clip = ti.Vector.field(3, f32, shape=(H, W))      # container (entry, exit, wall factor)
        self.depth_bits = ti.field(i32, shape=(H, W))
        self.id_min = ti.field(i32, shape=(H, W))
        self.thick_fixed = ti.field(i32, shape=(H, W))
        self.tmp = ti.field(f32, shape=(H, W))
        self.thick_raw = ti.field(f32, shape=(H, W))
        self.gbuffer = GBuffer(depth=ti.field(f32, shape=(H, W)), depth_raw=ti.field(f32, shape=(H, W)),
                               normal=ti.Vector.field(3, f32, shape=(H, W)),
                               thickness=ti.field(f32, shape=(H, W)),
                               particle_id=ti.field(i32, shape=(H, W)))
        self.image = ti.field(i32, shape=(H, W * n_eyes))      # packed sRGB8: r | g<<8 | b<<16
        self.diffuse_fixed = ti.field(i32, shape=(H, W))      # diffuse coverage, fixed point
        self.dummy_mat = ti.Matrix.field(3, 3, f32, shape=1)   # ellipsoid args of the sphere path
        self.owner = None                                       # token of the Renderer that uploaded
        self.env_key = None                                     # (renderer token, camera) of env_depth/env_color


class _ParticleBuffers:
    """Fixed-capacity copies of numpy particle inputs (positions, radii, levels, scalars)."""

    def __init__(self, cap: int):
        self.capacity = cap
        self.x = ti.Vector.field(3, ti.f32, shape=cap)
        self.r = ti.field(ti.f32, shape=cap)
        self.level = ti.field(ti.i32, shape=cap)
        self.scalar = ti.field(ti.f32, shape=cap)


# Shared per process and per Taichi runtime: Taichi specialises template kernels per field, so
# private fields per Renderer cost a full recompilation (~1.5-4 s on CPU) for every instance.
_POOL: dict = {}


_POOL_PROG = None      # the Taichi program the pooled fields belong to (held: see _pooled)


def _pooled(key, make):
    # A re-initialised Taichi invalidates every field: the pool is emptied when the program
    # changes. The old program object is held until then, so a new one cannot take its id (an
    # id-keyed pool handed a fresh runtime the fields of a destroyed one).
    prog = ti.lang.impl.get_runtime().prog
    global _POOL_PROG
    if _POOL_PROG is not prog:
        _POOL.clear()
        _POOL_PROG = prog
    if key not in _POOL:
        _POOL[key] = make()
    return _POOL[key]


_TOKENS = itertools.count(1)


def _round_capacity(n: int) -> int:
    """Capacities are powers of two (>= 1024) so that renderers of similar sizes share fields."""
    return max(1024, 1 << (max(1, int(n)) - 1).bit_length())


class Renderer:
    """SSF renderer for particles of per-particle radius (van der Laan et al. 2009, ref. [39]).

    ``Renderer(camera, settings, environment, capacity, share_buffers)``; Taichi must already be
    initialised (``vipfluid.backend.init``). ``capacity``: initial particle capacity (grows on
    demand, to powers of two).

    ``share_buffers=True`` (default): renderers of the same resolution share their Taichi fields
    (G-buffer, image, scratch), so the kernels compile once per process rather than once per
    renderer; the G-buffer and ``image`` then hold the last frame rendered by any of them. Pass
    False for private fields (e.g. two renderers whose G-buffers must both stay alive).
    """

    def __init__(self, camera: Camera, settings: RenderSettings | None = None,
                 environment: Environment | None = None, capacity: int = 1024,
                 share_buffers: bool = True):
        if not _taichi_ready():
            raise RuntimeError("Taichi is not initialised: call vipfluid.backend.init(arch) first")
        self.camera = camera
        self.settings = settings or RenderSettings()
        self.environment = environment or Environment()
        self.share_buffers = bool(share_buffers)
        # who last uploaded into shared buffers: a token unique for the process's lifetime, not
        # id(self), which a renderer created after this one is collected can take (it then
        # skipped its own upload and drew with this one's environment, shading and colour map)
        self._token = next(_TOKENS)
        self.timings: dict[str, float] = {}
        self.n_eyes = 2 if self.settings.stereo else 1
        key = ("pixels", camera.height, camera.width, self.n_eyes)
        make = lambda: _PixelBuffers(camera.height, camera.width, self.n_eyes)  # noqa: E731
        self._b = _pooled(key, make) if self.share_buffers else make()
        self._p: _ParticleBuffers | None = None
        self._ensure_capacity(int(capacity))
        self._aniso = None
        self._xd = None              # diffuse particle positions (own capacity: no recompile of the rest)

    @property
    def gbuffer(self) -> GBuffer:
        """G-buffer of the last rendered left / mono eye (see :class:`GBuffer`)."""
        return self._b.gbuffer

    @property
    def image(self) -> ti.Field:
        """The last frame as a packed i32 field (height, width * eyes): r | g << 8 | b << 16."""
        return self._b.image

    # ------------------------------------------------------------------------------------------
    # allocation and static uploads
    def _ensure_capacity(self, n: int) -> None:
        if self._p is not None and n <= self._p.capacity:
            return
        cap = _round_capacity(n)
        make = lambda: _ParticleBuffers(cap)  # noqa: E731
        self._p = _pooled(("particles", cap), make) if self.share_buffers else make()

    def _upload_static(self) -> None:
        b = self._b
        if b.owner == self._token:
            return
        env, s = self.environment, self.settings
        L = np.asarray(env.light_dir, np.float64)
        L /= max(np.linalg.norm(L), 1e-12)
        envp = np.zeros((K.ENV_ROWS, 3), np.float32)
        envp[K.ENV_FLOOR0], envp[K.ENV_FLOOR1] = env.floor_colors
        envp[K.ENV_BOX] = env.box_color
        envp[K.ENV_HORIZON] = env.sky_horizon
        envp[K.ENV_ZENITH] = env.sky_zenith
        envp[K.ENV_LIGHT] = L
        envp[K.ENV_FLOOR] = (env.floor_y or 0.0, 0.0 if env.floor_y is None else 1.0, env.checker_size)
        envp[K.ENV_MISC] = (env.fog_distance, len(env.boxes), 0.0 if env.container is None else 1.0)
        if env.container is not None:
            envp[K.ENV_CONT_LO], envp[K.ENV_CONT_HI] = env.container
        b.envp.from_numpy(envp)
        boxes = np.zeros((K.MAX_BOXES, 2, 3), np.float32)
        for k, (lo, hi) in enumerate(env.boxes):
            boxes[k, 0], boxes[k, 1] = lo, hi
        b.boxes.from_numpy(boxes)
        F0 = ((1.0 - s.ior) / (1.0 + s.ior)) ** 2          # Schlick (1994) normal-incidence term
        shadep = np.zeros((K.SH_ROWS, 3), np.float32)
        shadep[K.SH_ABSORB] = s.absorption
        shadep[K.SH_WATER] = s.water_color
        shadep[K.SH_OPTICS] = (F0, 1.0 / s.ior, s.refraction_strength)
        shadep[K.SH_SPEC] = (s.shininess, s.specular, 1.0 / s.gamma)
        shadep[K.SH_LEVEL] = (s.n_levels, s.refraction_thickness_ratio, 0.0)
        b.shadep.from_numpy(shadep)
        if s.mode == "scalar":
            from .colormap import colormap_lut
            b.lut.from_numpy(colormap_lut(s.colormap, linear=True, gamma=s.gamma))
        b.owner = self._token

    # ------------------------------------------------------------------------------------------
    # inputs
    def _count(self, x, n) -> int:
        if n is not None:
            return int(n)
        return int(x.shape[0])

    def _positions(self, x, n):
        if _is_field(x):
            if x.shape[0] < n:
                raise ValueError(f"x: field has {x.shape[0]} entries, n = {n}")
            return x
        a = np.ascontiguousarray(np.asarray(x, np.float32).reshape(-1, 3)[:n])
        if a.shape[0] < n:
            raise ValueError(f"x: {a.shape[0]} positions given, n = {n}")
        K._kernel_upload_vec3(n, a, self._p.x)
        return self._p.x

    def _per_particle(self, v, n, name, dtype, dst):
        if _is_field(v):
            if v.shape[0] < n:
                raise ValueError(f"{name}: field has {v.shape[0]} entries, n = {n}")
            return v
        if np.ndim(v) == 0:
            if dtype is np.float32:
                K._kernel_fill_f32(n, float(v), dst)
                return dst
            v = np.full(n, int(v), np.int32)
        a = np.ascontiguousarray(np.asarray(v, dtype).reshape(-1)[:n])
        if a.shape[0] < n:
            raise ValueError(f"{name}: {a.shape[0]} values given, n = {n}")
        (K._kernel_upload_f32 if dtype is np.float32 else K._kernel_upload_i32)(n, a, dst)
        return dst

    # ------------------------------------------------------------------------------------------
    def render(self, x, radius, n: int | None = None, level=None, scalar=None, gaze=None,
               diffuse=None) -> np.ndarray:
        """Render one frame; return uint8 (height, width * (2 if stereo), 3), left eye on the left.

        x: world positions (m), numpy (n, 3) or a ``ti.Vector.field(3, f32)`` whose first n are live.
        radius: particle radii (m), numpy (n,), a ``ti.field(f32)`` or one float for all.
        level: int granularity level per particle (``level`` mode; 0 finest = white ... n_levels-1
        coarsest = blue, the paper's Fig. 1); scalar: float per particle (``scalar`` mode, mapped
        through ``settings.colormap`` over ``settings.scalar_range`` or the values' min / max).
        gaze: None, (u, v) normalised image coordinates (0..1, origin top-left) used for both eyes,
        or ((uL, vL), (uR, vR)); draws the gaze marker and the fovea circle
        (``settings.fovea_radius_deg``).
        diffuse: None or numpy (m, 3) positions of diffuse particles (spray, foam, bubbles;
        :mod:`.diffuse`), drawn white in ``shaded`` mode with radius ``diffuse_radius_ratio`` * the
        smallest liquid radius.
        """
        self.render_fields(x, radius, n=n, level=level, scalar=scalar, gaze=gaze, diffuse=diffuse)
        t0 = time.perf_counter()
        img = self.image.to_numpy().view(np.uint8).reshape(self.image.shape + (4,))[..., :3]
        img = np.ascontiguousarray(img)
        self.timings["readback"] = (time.perf_counter() - t0) * 1e3
        self.timings["total"] += self.timings["readback"]
        return img

    def render_fields(self, x, radius, n: int | None = None, level=None, scalar=None, gaze=None,
                      diffuse=None) -> None:
        """As :meth:`render` but leave the result in ``self.image`` (packed i32) and the G-buffer,
        without copying the image to the host."""
        s = self.settings
        n = self._count(x, n)
        md = 0
        if diffuse is not None and s.mode == "shaded":
            xd = np.ascontiguousarray(np.asarray(diffuse, np.float32).reshape(-1, 3))
            md = xd.shape[0]
        self._ensure_capacity(n)
        self._upload_static()
        T = {k: 0.0 for k in ("upload", "anisotropy", "environment", "depth", "thickness", "smooth",
                              "normal", "shade", "diffuse", "overlay")}
        t_all = time.perf_counter()
        t0 = time.perf_counter()
        xf = self._positions(x, n)
        p = self._p
        rf = self._per_particle(radius, n, "radius", np.float32, p.r)
        lf = p.level if level is None else self._per_particle(level, n, "level", np.int32, p.level)
        sf = p.scalar if scalar is None else self._per_particle(scalar, n, "scalar", np.float32, p.scalar)
        if s.mode == "level" and level is None:
            K._kernel_upload_i32(n, np.zeros(n, np.int32), p.level)
        if s.mode == "scalar" and scalar is None:
            raise ValueError("scalar: mode 'scalar' needs a per-particle scalar array")
        self._sync()
        T["upload"] += self._ms(t0)
        if md:
            t0 = time.perf_counter()
            cap = _round_capacity(md)
            if self._xd is None or self._xd.shape[0] < cap:
                make = lambda: ti.Vector.field(3, ti.f32, shape=cap)  # noqa: E731
                self._xd = _pooled(("diffuse", cap), make) if self.share_buffers else make()
            K._kernel_upload_vec3(md, xd, self._xd)
            rad = radius.to_numpy()[:n] if _is_field(radius) else np.asarray(radius, np.float32)
            self._diffuse_r = float(np.min(rad)) if n else 0.0
            T["diffuse"] += self._ms(t0)
        self._md = md
        ell = (False, xf, self._b.dummy_mat, self._b.dummy_mat)
        if s.anisotropic and n > 0:
            t0 = time.perf_counter()
            ell = self._anisotropy(x, radius, n, xf, rf)
            self._sync()
            T["anisotropy"] += self._ms(t0)
        gazes = self._gazes(gaze)
        eyes = self.camera.eye_positions(s.stereo, s.ipd)
        for e in reversed(range(self.n_eyes)):       # left eye last: G-buffer = left / mono eye
            self._render_eye(e, eyes[e], n, xf, rf, lf, sf, gazes[e] if gazes else None, T, ell)
        T["total"] = self._ms(t_all)
        self.timings = T

    def _anisotropy(self, x, radius, n, xf, rf):
        """Yu & Turk ellipsoids of this frame (:mod:`.anisotropy`): (True, centres, M, S)."""
        from .anisotropy import Anisotropy
        s = self.settings
        if self._aniso is None:
            make = lambda: Anisotropy(n)  # noqa: E731
            self._aniso = _pooled(("aniso",), make) if self.share_buffers else make()
        xn = x.to_numpy()[:n] if _is_field(x) else np.asarray(x, np.float32).reshape(-1, 3)[:n]
        rn = rf.to_numpy()[:n]
        a = self._aniso
        a.compute(xn, rn, s.aniso_support_ratio, s.aniso_max_ratio, s.aniso_min_neighbors, s.aniso_smoothing,
                  s.aniso_centres, s.aniso_axes, self.environment.container)
        return (True, a.centre, a.M, a.S)

    def ellipsoids(self) -> dict | None:
        """centre, M, S, neighbors (numpy) of the last anisotropic frame, None if there was none."""
        if self._aniso is None or not self._aniso.last.get("n"):
            return None
        return self._aniso.numpy(self._aniso.last["n"])

    def _gazes(self, gaze):
        if gaze is None:
            return None
        g = np.asarray(gaze, np.float64)
        if g.shape == (2,):
            return [g] * self.n_eyes
        if g.shape == (2, 2):
            return [g[0], g[1]][: self.n_eyes]
        raise ValueError(f"gaze: expected (u, v) or ((uL, vL), (uR, vR)), got shape {g.shape}")

    def _sync(self) -> None:
        if self.settings.timing:
            ti.sync()

    _ms = staticmethod(ms_since)   # the one timer helper (vipfluid.timing)

    def _render_eye(self, e, eye_pos, n, xf, rf, lf, sf, gaze, T, ell) -> None:
        s, cam, g, b = self.settings, self.camera, self.gbuffer, self._b
        uni = cam.uniforms(eye_pos)
        b.cam.from_numpy(uni)
        t0 = time.perf_counter()
        # the environment (floor, sky, boxes) depends only on this renderer's static scene and
        # this eye's camera: drawn again only when either changed (or another renderer drew
        # into these buffers); a static camera draws it once
        key = (self._token, uni.tobytes())
        if b.env_key != key:
            K._kernel_environment(b.cam, b.envp, b.boxes, b.env_depth, b.env_color, b.clip)
            b.env_key = key
        self._sync()
        T["environment"] += self._ms(t0)

        t0 = time.perf_counter()
        K._kernel_clear(b.depth_bits, b.id_min, b.thick_fixed)
        aniso, xc, eM, eS = ell
        K._kernel_splat_depth(n, aniso, b.cam, xc, rf, eM, eS, b.env_depth, b.clip, b.depth_bits)
        K._kernel_resolve_id(n, aniso, b.cam, xc, rf, eM, eS, b.clip, b.depth_bits, b.id_min)
        self._sync()
        T["depth"] += self._ms(t0)

        t0 = time.perf_counter()
        if not s.gbuffer_only:
            K._kernel_splat_thickness(n, aniso, b.cam, xc, rf, eM, eS, b.env_depth, b.clip, b.thick_fixed)
        K._kernel_resolve(b.depth_bits, b.id_min, b.thick_fixed,
                          g.depth_raw, g.particle_id, b.thick_raw)
        if s.gbuffer_only:
            pass
        elif s.thickness_blur_ratio > 0:
            K._kernel_blur_thickness(0, s.thickness_blur_ratio, s.max_filter_px, b.cam, rf,
                                     g.particle_id, g.depth_raw, b.thick_raw, b.tmp)
            K._kernel_blur_thickness(1, s.thickness_blur_ratio, s.max_filter_px, b.cam, rf,
                                     g.particle_id, g.depth_raw, b.tmp, g.thickness)
        else:
            g.thickness.copy_from(b.thick_raw)
        self._sync()
        T["thickness"] += self._ms(t0)

        t0 = time.perf_counter()
        self._smooth(rf)
        self._sync()
        T["smooth"] += self._ms(t0)

        t0 = time.perf_counter()
        K._kernel_normals(b.cam, g.depth, g.normal)
        self._sync()
        T["normal"] += self._ms(t0)

        if s.gbuffer_only:
            return
        t0 = time.perf_counter()
        auto = self._stats_pass(n, sf)
        d_lo, d_hi = s.depth_range or (0.0, 1.0)
        t_max = s.thickness_range or 1.0
        s_lo, s_hi = s.scalar_range or (0.0, 1.0)
        K._kernel_shade(K.MODE_IDS[s.mode], e * cam.width, d_lo, d_hi, t_max, s_lo, s_hi, auto,
                        b.cam, b.envp, b.boxes, b.shadep, b.lut, b.stats,
                        rf, lf, sf, b.env_depth, b.env_color, g.depth, g.normal, g.thickness,
                        g.particle_id, self.image)
        self._sync()
        T["shade"] += self._ms(t0)

        if self._md > 0:
            t0 = time.perf_counter()
            K._kernel_clear_i32(b.diffuse_fixed)
            K._kernel_splat_diffuse(self._md, s.diffuse_radius_ratio * self._diffuse_r, s.diffuse_opacity,
                                    s.diffuse_absorption, b.cam, self._xd, b.env_depth, g.depth,
                                    b.diffuse_fixed)
            K._kernel_composite_diffuse(e * cam.width, 1.0 / s.gamma, b.envp, b.diffuse_fixed, self.image)
            self._sync()
            T["diffuse"] += self._ms(t0)

        if gaze is not None:
            t0 = time.perf_counter()
            fovea_px = cam.focal_px * np.tan(np.radians(s.fovea_radius_deg))
            K._kernel_overlay(e * cam.width, float(gaze[0] * cam.width), float(gaze[1] * cam.height),
                              float(fovea_px), b.cam, self.image)
            self._sync()
            T["overlay"] += self._ms(t0)

    def _smooth(self, rf) -> None:
        """Depth smoothing: ``filter_iterations`` x (x pass, y pass), then for the narrow-range
        filter one small 2D pass (``filter_2d_px``); ping-pong between the scratch field and
        ``gbuffer.depth`` so that the last pass lands in ``gbuffer.depth``."""
        s, g, b = self.settings, self.gbuffer, self._b
        if s.filter == "none":
            g.depth.copy_from(g.depth_raw)
            return
        kind = K.FILTER_IDS[s.filter]
        passes = [0, 1] * s.filter_iterations
        if s.filter == "narrow_range" and s.filter_2d_px > 0:
            passes.append(2)
        src = g.depth_raw
        for j, axis in enumerate(passes):
            dst = g.depth if (len(passes) - 1 - j) % 2 == 0 else b.tmp
            if axis == 2:
                K._kernel_filter_depth_2d(s.filter_radius_ratio, s.filter_2d_px, s.nr_threshold_ratio,
                                          s.nr_clamp_ratio, int(s.filter_occluders), b.cam, rf, g.particle_id,
                                          b.clip, b.env_depth, g.depth_raw, src, dst)
            else:
                K._kernel_filter_depth(kind, axis, s.filter_radius_ratio, s.max_filter_px,
                                       s.nr_threshold_ratio, s.nr_clamp_ratio, s.bilateral_range_ratio,
                                       int(s.filter_occluders), b.cam, rf, g.particle_id, b.clip, b.env_depth,
                                       g.depth_raw, src, dst)
            src = dst

    def _stats_pass(self, n, sf) -> int:
        s, b = self.settings, self._b
        auto = 0
        if s.mode == "depth" and s.depth_range is None:
            auto |= 1
        if s.mode == "thickness" and s.thickness_range is None:
            auto |= 2
        if s.mode == "scalar" and s.scalar_range is None:
            auto |= 4
        if auto:
            b.stats.from_numpy(np.array([K.INT_MAX, 0, 0, K.INT_MAX, K.INT_MIN, 0, 0, 0], np.int32))
            if auto & 3:
                K._kernel_screen_stats(self.gbuffer.depth, self.gbuffer.thickness, b.stats)
            if auto & 4:
                K._kernel_scalar_stats(n, sf, b.stats)
        return auto

    # ------------------------------------------------------------------------------------------
    def project(self, x, n: int | None = None, eye: int = 0) -> Projection:
        """Project particle centres with the renderer's camera: ``eye`` 0 = left / mono, 1 = right
        (stereo). ``x``: numpy (n, 3) or a vec3 field (first n). Returns :class:`Projection`
        (pixels (n, 2) float32 in that eye's image, depth (n,), visible (n,))."""
        cam, s = self.camera, self.settings
        eyes = cam.eye_positions(s.stereo, s.ipd)
        if eye >= len(eyes):
            raise ValueError(f"eye: {eye} but the renderer has {len(eyes)} eye(s)")
        if _is_field(x):
            n = self._count(x, n)
            x = x.to_numpy()[:n]
        elif n is not None:
            x = np.asarray(x)[:n]
        return cam.project(x, eyes[eye])

    @property
    def capacity(self) -> int:
        """Current particle capacity of the numpy-input buffers."""
        return self._p.capacity
