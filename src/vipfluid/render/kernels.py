"""Taichi kernels of the screen-space fluid (SSF) renderer (van der Laan et al. 2009, ref. [39]).

One source for CPU, CUDA and Vulkan: only i32 atomics (min / max / add) are used, so that the
passes are deterministic and need no float or 64-bit atomics (which Vulkan may lack):

- the depth buffer holds the bit pattern of the (positive) f32 eye depth; for positive IEEE floats
  the integer order is the float order, so ``atomic_min`` on the bits is a float depth test;
- the particle id is resolved in a second pass that compares each sphere's depth with the final
  buffer and keeps the lowest index among equals (order independent, hence deterministic);
- thickness is accumulated in fixed point (``THICK_SCALE`` units per metre) with an integer
  ``atomic_add``, which is associative, unlike a float sum in thread order.

Field layouts: image fields are indexed [y, x] (row y = 0 at the top), shape (height, width).
Kernel arguments follow docs/conventions.md 6: parameters, inputs (``_in``), outputs (``_out``).
The camera is a (6,) vec3 field, rows as in :meth:`Camera.uniforms`.
"""

import numpy as np
import taichi as ti

FAR = 1.0e30                  # depth of "no surface" (sky, or no fluid) in every depth field
FAR_T = 1.0e29                # anything at or beyond this is "no surface"
FAR_BITS = int(np.float32(FAR).view(np.int32))
INT_MAX = 2147483647
INT_MIN = -2147483648
THICK_SCALE = 1.0e6           # fixed-point thickness: micrometres (overflow only beyond 2 km)
MAX_BOXES = 64                # environment boxes (fixed, so that all renderers share kernels)
WET_RATIO = 1.5               # splats less than 1.5 r behind a container wall are drawn at the wall

MODE_IDS = {"shaded": 0, "depth": 1, "normal": 2, "thickness": 3, "level": 4, "scalar": 5}
FILTER_IDS = {"narrow_range": 0, "bilateral": 1, "none": 2}

# Rows of the environment parameter field ``envp`` (vec3 each).
ENV_FLOOR0, ENV_FLOOR1, ENV_BOX, ENV_HORIZON, ENV_ZENITH, ENV_LIGHT, ENV_FLOOR, ENV_MISC = range(8)
ENV_CONT_LO, ENV_CONT_HI = 8, 9       # container box corners (world); ENV_MISC[2] = 1 if there is one
ENV_ROWS = 10
# Rows of the shading parameter field ``shadep`` (vec3 each).
SH_ABSORB, SH_WATER, SH_OPTICS, SH_SPEC, SH_LEVEL = range(5)
SH_ROWS = 5


# ----------------------------------------------------------------------------------------------
# camera helpers
@ti.func
def _ray(cam: ti.template(), px: ti.f32, py: ti.f32) -> ti.math.vec3:
    """Eye-space (right, up, forward) direction through pixel point (px, py), forward component 1,
    so that the ray parameter t of a hit is its eye-space depth."""
    fc = cam[4]
    return ti.math.vec3((px - fc[1]) / fc[0], (fc[2] - py) / fc[0], 1.0)


@ti.func
def _to_eye(cam: ti.template(), p: ti.math.vec3) -> ti.math.vec3:
    d = p - cam[0]
    return ti.math.vec3(d.dot(cam[1]), d.dot(cam[2]), d.dot(cam[3]))


@ti.func
def _to_world_dir(cam: ti.template(), v: ti.math.vec3) -> ti.math.vec3:
    return cam[1] * v.x + cam[2] * v.y + cam[3] * v.z


@ti.func
def _sphere_hit(c: ti.math.vec3, r: ti.f32, D: ti.math.vec3) -> ti.math.vec3:
    """Ray t*D (from the eye) against the sphere (c, r) in eye space: (hit, t_near, t_far).
    The squared ray-centre distance comes from |c x D|^2 / |D|^2, which keeps f32 precision
    when c is metres away and r is millimetres (b^2 - ac would cancel catastrophically)."""
    a = D.dot(D)
    d2 = c.cross(D).norm_sqr() / a
    h2 = r * r - d2
    out = ti.math.vec3(0.0, 0.0, 0.0)
    if h2 > 0.0:
        tc = D.dot(c) / a
        dt = ti.sqrt(h2 / a)
        out = ti.math.vec3(1.0, tc - dt, tc + dt)
    return out


@ti.func
def _bbox_from_slopes(cam: ti.template(), kx0, kx1, ky0, ky1) -> ti.math.ivec4:
    """Pixel box [x0, x1) x [y0, y1) between the tangent planes x = k z (kx0 < kx1) and
    y = k z (ky0 < ky1) in eye space, clamped to the image (shared by spheres and ellipsoids)."""
    fc = cam[4]
    wh = cam[5]
    fx0 = ti.math.clamp(fc[1] + fc[0] * kx0, -1.0, wh[0] + 1.0)
    fx1 = ti.math.clamp(fc[1] + fc[0] * kx1, -1.0, wh[0] + 1.0)
    fy0 = ti.math.clamp(fc[2] - fc[0] * ky1, -1.0, wh[1] + 1.0)
    fy1 = ti.math.clamp(fc[2] - fc[0] * ky0, -1.0, wh[1] + 1.0)
    w = ti.cast(wh[0], ti.i32)
    h = ti.cast(wh[1], ti.i32)
    return ti.math.ivec4(ti.max(0, ti.cast(ti.floor(fx0), ti.i32)),
                         ti.min(w, ti.cast(ti.floor(fx1), ti.i32) + 1),
                         ti.max(0, ti.cast(ti.floor(fy0), ti.i32)),
                         ti.min(h, ti.cast(ti.floor(fy1), ti.i32) + 1))


@ti.func
def _bbox(cam: ti.template(), c: ti.math.vec3, r: ti.f32) -> ti.math.ivec4:
    """Pixel bounding box [x0, x1) x [y0, y1) of the sphere's projection, exact: planes x = k z
    through the eye tangent to the sphere satisfy k^2 (cz^2 - r^2) - 2 k cx cz + cx^2 - r^2 = 0.
    Requires cz > r."""
    den = c.z * c.z - r * r
    sx = ti.sqrt(ti.max(c.x * c.x + den, 0.0))
    sy = ti.sqrt(ti.max(c.y * c.y + den, 0.0))
    kx0 = (c.x * c.z - r * sx) / den
    kx1 = (c.x * c.z + r * sx) / den
    ky0 = (c.y * c.z - r * sy) / den
    ky1 = (c.y * c.z + r * sy) / den
    return _bbox_from_slopes(cam, kx0, kx1, ky0, ky1)


@ti.func
def _bbox_ellipsoid(cam: ti.template(), c: ti.math.vec3, S: ti.math.mat3) -> ti.math.ivec4:
    """As :func:`_bbox` for the ellipsoid {p : (p - c)^T S^-1 (p - c) <= 1} (eye space, S the
    symmetric shape matrix R diag(a^2) R^T): a plane through the eye with normal n is tangent where
    (n.c)^2 = n^T S n (the dual quadric), so the planes x = k z satisfy
    k^2 (cz^2 - Szz) - 2 k (cx cz - Sxz) + cx^2 - Sxx = 0. S = r^2 I gives :func:`_bbox`.
    Requires cz > sqrt(Szz)."""
    den = c.z * c.z - S[2, 2]
    bx = c.x * c.z - S[0, 2]
    by = c.y * c.z - S[1, 2]
    sx = ti.sqrt(ti.max(bx * bx - den * (c.x * c.x - S[0, 0]), 0.0))
    sy = ti.sqrt(ti.max(by * by - den * (c.y * c.y - S[1, 1]), 0.0))
    kx0 = (bx - sx) / den
    kx1 = (bx + sx) / den
    ky0 = (by - sy) / den
    ky1 = (by + sy) / den
    return _bbox_from_slopes(cam, kx0, kx1, ky0, ky1)


@ti.func
def _eye_basis(cam: ti.template()) -> ti.math.mat3:
    """Rows (right, up, forward): world -> eye rotation."""
    return ti.Matrix.rows([cam[1], cam[2], cam[3]])


@ti.func
def _splat_setup(aniso: ti.template(), cam: ti.template(), x_in: ti.template(), r_in: ti.template(),
                 ell_M: ti.template(), ell_S: ti.template(), i: ti.i32):
    """Per particle: (ok, centre, radius, M, bbox) of its splat in eye space. Spheres: the centre,
    r, M = I. Ellipsoids (Yu & Turk 2013): the ray t D meets {|M (p - c)| <= 1} where the unit
    sphere meets the ray t (M D) from the transformed centre M c, so :func:`_sphere_hit` with
    (M c, 1, M D) gives the same ray parameters t (eye depths); ``centre`` is then M c."""
    near = cam[5][2]
    c = _to_eye(cam, x_in[i])
    r = r_in[i]
    M = ti.Matrix.identity(ti.f32, 3)
    bb = ti.math.ivec4(0, 0, 0, 0)
    ok = 0
    cc = c
    rr = r
    if ti.static(aniso):
        B = _eye_basis(cam)
        S = B @ ell_S[i] @ B.transpose()
        if r > 0.0 and c.z - ti.sqrt(ti.max(S[2, 2], 0.0)) > near:
            ok = 1
            M = B @ ell_M[i] @ B.transpose()
            bb = _bbox_ellipsoid(cam, c, S)
            cc = M @ c
            rr = 1.0
    else:
        if r > 0.0 and c.z - r > near:
            ok = 1
            bb = _bbox(cam, c, r)
    return ok, cc, rr, M, bb


@ti.func
def _splat_ray(aniso: ti.template(), M: ti.math.mat3, D: ti.math.vec3) -> ti.math.vec3:
    out = D
    if ti.static(aniso):
        out = M @ D
    return out


@ti.func
def _clip_hit(h: ti.math.vec3, clip: ti.math.vec3, wet: ti.f32) -> ti.math.vec3:
    """A hit (hit, t_near, t_far) clipped to the container's [entry, exit] = clip[0], clip[1]
    along the ray: the liquid ends at the tank's walls, drawn or not. A near side less than ``wet``
    (m) behind the wall the ray entered through (clip[2]: distance from that wall per unit eye
    depth) is moved onto the wall: liquid that close to a wall wets it, and the gaps between the
    splats of the layer along the glass are filled. No container: clip = (0, FAR, 0), h unchanged."""
    out = h
    t0 = ti.max(h[1], clip[0])
    t1 = ti.min(h[2], clip[1])
    if clip[2] > 0.0 and (t0 - clip[0]) * clip[2] < wet:
        t0 = clip[0]
    if h[0] > 0.5:
        if t0 < t1:  # noqa: SIM108 - Taichi refuses `a if c else b` over vectors (ti.select would be needed)
            out = ti.math.vec3(1.0, t0, t1)
        else:
            out = ti.math.vec3(0.0, 0.0, 0.0)
    return out


# ----------------------------------------------------------------------------------------------
# particle upload (numpy -> fixed-capacity fields; ndarray args compile once per dtype)
@ti.kernel
def _kernel_upload_vec3(n: ti.i32, src_in: ti.types.ndarray(), dst_out: ti.template()):
    for i in range(n):
        dst_out[i] = ti.math.vec3(src_in[i, 0], src_in[i, 1], src_in[i, 2])


@ti.kernel
def _kernel_upload_f32(n: ti.i32, src_in: ti.types.ndarray(), dst_out: ti.template()):
    for i in range(n):
        dst_out[i] = src_in[i]


@ti.kernel
def _kernel_upload_i32(n: ti.i32, src_in: ti.types.ndarray(), dst_out: ti.template()):
    for i in range(n):
        dst_out[i] = src_in[i]


@ti.kernel
def _kernel_fill_f32(n: ti.i32, value: ti.f32, dst_out: ti.template()):
    for i in range(n):
        dst_out[i] = value


# ----------------------------------------------------------------------------------------------
# environment: floor, sky, boxes (analytic ray tracing, also used for reflections / refraction)
@ti.func
def _sky(envp: ti.template(), d: ti.math.vec3) -> ti.math.vec3:
    dn = d.normalized()
    L = envp[ENV_LIGHT]
    col = envp[ENV_HORIZON] * 0.7
    if dn.y >= 0.0:
        col = ti.math.mix(envp[ENV_HORIZON], envp[ENV_ZENITH], ti.sqrt(dn.y))
    sun = ti.max(dn.dot(L), 0.0)
    return col + ti.math.vec3(1.0, 0.95, 0.85) * (sun ** 256) * 4.0


@ti.func
def _trace_env(envp: ti.template(), boxes: ti.template(), o: ti.math.vec3, d: ti.math.vec3,
               tmin: ti.f32) -> ti.math.vec4:
    """Nearest environment surface along o + t d with t > tmin: (r, g, b, t) in linear RGB;
    t = FAR and the sky colour when nothing is hit. Boxes that contain o (t_enter <= tmin < t_exit)
    are skipped, so a container around the eye does not hide the scene."""
    fl = envp[ENV_FLOOR]        # (floor_y, has_floor, checker_size)
    misc = envp[ENV_MISC]       # (fog_distance, n_boxes, 0)
    L = envp[ENV_LIGHT]
    t_best = FAR
    kind = 0
    nrm = ti.math.vec3(0.0, 1.0, 0.0)
    if fl[1] > 0.5 and ti.abs(d.y) > 1e-12:
        t = (fl[0] - o.y) / d.y
        if t > tmin:
            t_best = t
            kind = 1
            nrm = ti.math.vec3(0.0, ti.select(d.y < 0.0, 1.0, -1.0), 0.0)
    nb = ti.cast(misc[1], ti.i32)
    for b in range(nb):
        lo = boxes[b, 0]
        hi = boxes[b, 1]
        t0 = -FAR
        t1 = FAR
        ax = 0
        for k in ti.static(range(3)):
            if ti.abs(d[k]) > 1e-12:
                ta = (lo[k] - o[k]) / d[k]
                tb = (hi[k] - o[k]) / d[k]
                tn = ti.min(ta, tb)
                tf = ti.max(ta, tb)
                if tn > t0:
                    t0 = tn
                    ax = k
                t1 = ti.min(t1, tf)
            elif o[k] < lo[k] or o[k] > hi[k]:
                t1 = -FAR  # parallel to this slab and outside it: miss
        if t0 <= t1 and t0 > tmin and t0 < t_best:
            t_best = t0
            kind = 2
            nrm = ti.math.vec3(0.0, 0.0, 0.0)
            nrm[ax] = ti.select(d[ax] > 0.0, -1.0, 1.0)
    col = _sky(envp, d)
    if kind == 1:
        p = o + t_best * d
        cs = fl[2]
        parity = (ti.cast(ti.floor(p.x / cs), ti.i32) + ti.cast(ti.floor(p.z / cs), ti.i32)) & 1
        base = ti.select(parity == 0, envp[ENV_FLOOR0], envp[ENV_FLOOR1])
        lit = base * (0.35 + 0.65 * ti.max(nrm.dot(L), 0.0))
        fog = 1.0 - ti.exp(-(t_best * d.norm()) / misc[0])
        col = ti.math.mix(lit, envp[ENV_HORIZON], fog)
    elif kind == 2:
        col = envp[ENV_BOX] * (0.3 + 0.7 * ti.max(nrm.dot(L), 0.0))
    return ti.math.vec4(col, t_best)


@ti.kernel
def _kernel_environment(cam: ti.template(), envp: ti.template(), boxes: ti.template(),
                        env_depth_out: ti.template(), env_color_out: ti.template(), clip_out: ti.template()):
    """Per pixel: eye depth and colour of the environment (primary rays, t = eye depth), and the
    eye depths (entry, exit) of the ray in the container box (ENV_CONT_*; (0, FAR) without one,
    (FAR, FAR) for a ray that misses it) and the entry wall's distance per unit eye depth."""
    near = cam[5][2]
    has = envp[ENV_MISC][2]
    lo = envp[ENV_CONT_LO]
    hi = envp[ENV_CONT_HI]
    for py, px in env_depth_out:
        d = _to_world_dir(cam, _ray(cam, px + 0.5, py + 0.5))
        h = _trace_env(envp, boxes, cam[0], d, near)
        env_depth_out[py, px] = h.w
        env_color_out[py, px] = h.xyz
        clip = ti.math.vec3(0.0, FAR, 0.0)
        if has > 0.5:
            o = cam[0]
            t0 = 0.0
            t1 = FAR
            kw = 0.0                    # |d . wall normal| of the wall the ray enters through
            for k in ti.static(range(3)):
                if ti.abs(d[k]) > 1e-12:
                    ta = (lo[k] - o[k]) / d[k]
                    tb = (hi[k] - o[k]) / d[k]
                    if ti.min(ta, tb) > t0:
                        t0 = ti.min(ta, tb)
                        kw = ti.abs(d[k])
                    t1 = ti.min(t1, ti.max(ta, tb))
                elif o[k] < lo[k] or o[k] > hi[k]:
                    t1 = -1.0
            clip = ti.math.vec3(t0, t1, kw)
            if t1 <= t0:
                clip = ti.math.vec3(FAR, FAR, 0.0)
        clip_out[py, px] = clip


# ----------------------------------------------------------------------------------------------
# splatting passes (sphere impostors, exact ray-sphere per pixel)
@ti.kernel
def _kernel_clear(depth_bits_out: ti.template(), id_out: ti.template(), thick_out: ti.template()):
    for py, px in depth_bits_out:
        depth_bits_out[py, px] = FAR_BITS
        id_out[py, px] = INT_MAX
        thick_out[py, px] = 0


@ti.kernel
def _kernel_splat_depth(n: ti.i32, aniso: ti.template(), cam: ti.template(), x_in: ti.template(),
                        r_in: ti.template(), ell_M: ti.template(), ell_S: ti.template(),
                        env_depth_in: ti.template(), clip_in: ti.template(), depth_bits_out: ti.template()):
    """Depth pass: nearest sphere (or, ``aniso``, ellipsoid: ``ell_M``, ``ell_S`` per particle in
    world space, see :func:`_splat_setup`) hit per pixel, clipped to the container (``clip_in``:
    the ray's (entry, exit) eye depth, see :func:`_kernel_environment`) and depth-tested against
    the environment."""
    for i in range(n):
        ok, cc, rr, M, bb = _splat_setup(aniso, cam, x_in, r_in, ell_M, ell_S, i)
        wet = WET_RATIO * r_in[i]
        if ok == 1:
            for py in range(bb[2], bb[3]):
                for px in range(bb[0], bb[1]):
                    h = _clip_hit(_sphere_hit(cc, rr, _splat_ray(aniso, M, _ray(cam, px + 0.5, py + 0.5))),
                                  clip_in[py, px], wet)
                    if h[0] > 0.5 and h[1] < env_depth_in[py, px]:
                        ti.atomic_min(depth_bits_out[py, px], ti.bit_cast(h[1], ti.i32))


@ti.kernel
def _kernel_resolve_id(n: ti.i32, aniso: ti.template(), cam: ti.template(), x_in: ti.template(),
                       r_in: ti.template(), ell_M: ti.template(), ell_S: ti.template(),
                       clip_in: ti.template(), depth_bits_in: ti.template(), id_out: ti.template()):
    """Second pass: the lowest index whose sphere depth equals the buffer's (relative 1e-6, a few
    ulps, in case the two kernels round differently) owns the pixel. Deterministic."""
    for i in range(n):
        ok, cc, rr, M, bb = _splat_setup(aniso, cam, x_in, r_in, ell_M, ell_S, i)
        wet = WET_RATIO * r_in[i]
        if ok == 1:
            for py in range(bb[2], bb[3]):
                for px in range(bb[0], bb[1]):
                    h = _clip_hit(_sphere_hit(cc, rr, _splat_ray(aniso, M, _ray(cam, px + 0.5, py + 0.5))),
                                  clip_in[py, px], wet)
                    if h[0] > 0.5:
                        z = ti.bit_cast(depth_bits_in[py, px], ti.f32)
                        if ti.abs(h[1] - z) <= 1e-6 * z:
                            ti.atomic_min(id_out[py, px], i)


@ti.kernel
def _kernel_splat_thickness(n: ti.i32, aniso: ti.template(), cam: ti.template(), x_in: ti.template(),
                            r_in: ti.template(), ell_M: ti.template(), ell_S: ti.template(),
                            env_depth_in: ti.template(), clip_in: ti.template(), thick_out: ti.template()):
    """Thickness pass: sum of chord lengths (t_far - t_near) |D| of all spheres (ellipsoids) along
    the pixel ray, each chord clipped to the container and at the environment surface (fluid
    behind a box does not count)."""
    for i in range(n):
        ok, cc, rr, M, bb = _splat_setup(aniso, cam, x_in, r_in, ell_M, ell_S, i)
        if ok == 1:
            for py in range(bb[2], bb[3]):
                for px in range(bb[0], bb[1]):
                    D = _ray(cam, px + 0.5, py + 0.5)
                    h = _clip_hit(_sphere_hit(cc, rr, _splat_ray(aniso, M, D)), clip_in[py, px], 0.0)
                    if h[0] > 0.5:
                        t1 = ti.min(h[2], env_depth_in[py, px])
                        if t1 > h[1]:
                            chord = (t1 - h[1]) * D.norm()
                            ti.atomic_add(thick_out[py, px], ti.cast(chord * THICK_SCALE + 0.5, ti.i32))


@ti.kernel
def _kernel_resolve(depth_bits_in: ti.template(), id_in: ti.template(), thick_in: ti.template(),
                    depth_out: ti.template(), id_out: ti.template(), thick_out: ti.template()):
    for py, px in depth_bits_in:
        z = ti.bit_cast(depth_bits_in[py, px], ti.f32)
        pid = id_in[py, px]
        if pid == INT_MAX or z >= FAR_T:
            pid = -1
            z = FAR
        depth_out[py, px] = z
        id_out[py, px] = pid
        thick_out[py, px] = ti.cast(thick_in[py, px], ti.f32) * (1.0 / THICK_SCALE)


# ----------------------------------------------------------------------------------------------
# depth smoothing and thickness blur (separable 1D passes along axis 0 = x, 1 = y)
@ti.func
def _taper(q: ti.f32) -> ti.f32:
    """Spatial weight at squared normalised distance q = (k / R)^2: (1 - q)^3, close to a Gaussian
    of sigma ~ R / 2.5 but exactly 0 at the window edge, so the result stays continuous where the
    projected half-width R (a float, varying with depth) crosses an integer pixel count. With a
    truncated Gaussian the jump showed as iso-depth contour lines in the normals."""
    u = ti.max(1.0 - q, 0.0)
    return u * u * u


@ti.func
def _sample_depth(depth_in: ti.template(), x: ti.i32, y: ti.i32, w: ti.i32, h: ti.i32) -> ti.f32:
    z = FAR
    if 0 <= x < w and 0 <= y < h:
        z = depth_in[y, x]
    return z


@ti.func
def _sample_occ(depth_in: ti.template(), env_in: ti.template(), occl: ti.i32, x: ti.i32, y: ti.i32,
                w: ti.i32, h: ti.i32, lo: ti.f32, hi: ti.f32) -> ti.f32:
    """:func:`_sample_depth`, but with ``occl`` a pixel without fluid whose environment surface
    lies in front of the range's far end ``hi`` (a wall hiding the liquid, or the wall the liquid
    rests against) returns a depth below ``lo``, so the narrow-range filter drops it (and its
    mirror) instead of clamping it to z + mu as background: the liquid goes on to the wall, its
    edge there is no silhouette to round off."""
    z = _sample_depth(depth_in, x, y, w, h)
    if occl == 1 and z >= FAR_T and 0 <= x < w and 0 <= y < h:  # noqa: SIM102 - no short-circuit in Taichi: guards env_in[y, x]
        if env_in[y, x] < hi:
            z = lo - 1.0
    return z


@ti.func
def _on_wall(z0: ti.f32, clip: ti.math.vec3) -> ti.i32:
    """The unfiltered depth lies on the container wall the ray entered through (clipped or
    wetted, see :func:`_clip_hit`): the surface there is the wall, flat, and is not filtered."""
    return clip[2] > 0.0 and z0 <= clip[0] * (1.0 + 1e-6)


@ti.kernel
def _kernel_filter_depth(kind: ti.i32, axis: ti.i32, radius_ratio: ti.f32, max_px: ti.i32,
                         nr_threshold_ratio: ti.f32, nr_clamp_ratio: ti.f32, bil_range_ratio: ti.f32,
                         occl: ti.i32, cam: ti.template(), r_in: ti.template(), id_in: ti.template(),
                         clip_in: ti.template(), env_in: ti.template(), depth_raw_in: ti.template(),
                         depth_in: ti.template(), depth_out: ti.template()):
    """One 1D pass of the depth filter. The half-width in pixels is the projected world size
    R = radius_ratio * r * f / z (r of the particle seen at the pixel, capped at max_px), so
    particles of any size are smoothed over the same number of their own radii; weights _taper.

    kind 0, narrow-range filter (Truong & Yuksel 2018, ref. [38]): samples farther than the
    current range [lo, hi] (background, or a surface behind) are clamped to z0 + mu (z0 the
    unfiltered depth of the pixel), which rounds silhouettes; samples in front of the range (an occluding surface)
    are discarded together with their mirror sample, so the filter stays symmetric and a back
    surface is not dragged forward; accepted samples widen the range by +-delta, so the range
    follows a slanted surface outwards from the centre. delta = threshold_ratio r, mu = clamp_ratio r.
    kind 1, bilateral: Gaussian in pixels times Gaussian in depth (sigma_z = range_ratio r);
    background samples are ignored."""
    wh = cam[5]
    w = ti.cast(wh[0], ti.i32)
    h = ti.cast(wh[1], ti.i32)
    f = cam[4][0]
    dx = 1 - axis
    dy = axis
    for py, px in depth_in:
        z = depth_in[py, px]
        out = z
        pid = id_in[py, px]
        if z < FAR_T and pid >= 0 and not _on_wall(depth_raw_in[py, px], clip_in[py, px]):
            r = r_in[pid]
            R = ti.min(ti.cast(max_px, ti.f32), radius_ratio * r * f / z)
            s = ti.cast(R, ti.i32)
            if s >= 1:
                inv_r2 = 1.0 / (R * R)
                acc = z
                wsum = 1.0
                if kind == 0:
                    thr = nr_threshold_ratio * r
                    # range and clamp are anchored at the unfiltered depth: anchored at the current
                    # iterate, the clamp z + mu compounded over passes and pushed lone droplets
                    # back by more than their radius
                    z0 = depth_raw_in[py, px]
                    zc = z0 + nr_clamp_ratio * r
                    lo_a = ti.min(z, z0) - thr
                    hi_a = ti.max(z, z0) + thr
                    lo_b = lo_a
                    hi_b = hi_a
                    for k in range(1, s + 1):
                        wk = _taper(k * k * inv_r2)
                        za = _sample_occ(depth_in, env_in, occl, px + k * dx, py + k * dy, w, h, lo_a, hi_a)
                        zb = _sample_occ(depth_in, env_in, occl, px - k * dx, py - k * dy, w, h, lo_b, hi_b)
                        ok = 1
                        if za < lo_a:
                            ok = 0
                        elif za > hi_a:
                            za = zc
                        else:
                            lo_a = ti.min(lo_a, za - thr)
                            hi_a = ti.max(hi_a, za + thr)
                        if zb < lo_b:
                            ok = 0
                        elif zb > hi_b:
                            zb = zc
                        else:
                            lo_b = ti.min(lo_b, zb - thr)
                            hi_b = ti.max(hi_b, zb + thr)
                        if ok == 1:
                            acc += wk * (za + zb)
                            wsum += 2.0 * wk
                elif kind == 1:
                    sz = bil_range_ratio * r
                    inv2z2 = 1.0 / (2.0 * sz * sz)
                    for k in range(1, s + 1):
                        for sgn in ti.static((-1, 1)):
                            zk = _sample_depth(depth_in, px + sgn * k * dx, py + sgn * k * dy, w, h)
                            if zk < FAR_T:
                                wk = _taper(k * k * inv_r2) * ti.exp(-(zk - z) * (zk - z) * inv2z2)
                                acc += wk * zk
                                wsum += wk
                out = acc / wsum
        depth_out[py, px] = out


@ti.kernel
def _kernel_filter_depth_2d(radius_ratio: ti.f32, max_px: ti.i32, nr_threshold_ratio: ti.f32,
                            nr_clamp_ratio: ti.f32, occl: ti.i32, cam: ti.template(), r_in: ti.template(),
                            id_in: ti.template(), clip_in: ti.template(), env_in: ti.template(),
                            depth_raw_in: ti.template(), depth_in: ti.template(), depth_out: ti.template()):
    """Small final 2D narrow-range pass (Truong & Yuksel 2018 filter it in 2D; the separable 1D
    passes leave streaks along the last pass's axis at silhouettes, which this removes). Same
    rules as the 1D pass over mirrored pairs (p + o, p - o) of the half window, with the fixed
    range [z - delta, z + delta] (the window is a few pixels, so the range needs no widening)."""
    wh = cam[5]
    w = ti.cast(wh[0], ti.i32)
    h = ti.cast(wh[1], ti.i32)
    f = cam[4][0]
    for py, px in depth_in:
        z = depth_in[py, px]
        out = z
        pid = id_in[py, px]
        if z < FAR_T and pid >= 0 and not _on_wall(depth_raw_in[py, px], clip_in[py, px]):
            r = r_in[pid]
            R = ti.min(ti.cast(max_px, ti.f32), radius_ratio * r * f / z)
            s = ti.cast(R, ti.i32)
            if s >= 1:
                inv_r2 = 1.0 / (R * R)
                z0 = depth_raw_in[py, px]          # anchored as in the 1D pass
                lo = ti.min(z, z0) - nr_threshold_ratio * r
                hi = ti.max(z, z0) + nr_threshold_ratio * r
                zc = z0 + nr_clamp_ratio * r
                acc = z
                wsum = 1.0
                for oy in range(0, s + 1):
                    for ox in range(-s, s + 1):
                        if oy > 0 or ox > 0:            # half window; the mirror is -o
                            q = (ox * ox + oy * oy) * inv_r2
                            if q < 1.0:
                                wk = _taper(q)
                                za = _sample_occ(depth_in, env_in, occl, px + ox, py + oy, w, h, lo, hi)
                                zb = _sample_occ(depth_in, env_in, occl, px - ox, py - oy, w, h, lo, hi)
                                if za >= lo and zb >= lo:     # else: occluder, drop the pair
                                    acc += wk * (ti.select(za > hi, zc, za) + ti.select(zb > hi, zc, zb))
                                    wsum += 2.0 * wk
                out = acc / wsum
        depth_out[py, px] = out


@ti.kernel
def _kernel_blur_thickness(axis: ti.i32, radius_ratio: ti.f32, max_px: ti.i32, cam: ti.template(),
                           r_in: ti.template(), id_in: ti.template(), depth_in: ti.template(),
                           thick_in: ti.template(), thick_out: ti.template()):
    """1D Gaussian blur of thickness over fluid pixels, half-width ratio * r projected; the sum
    of spheres has a bump per particle that Beer-Lambert would show. Zero-thickness neighbours are
    included, so thickness falls off towards silhouettes."""
    wh = cam[5]
    w = ti.cast(wh[0], ti.i32)
    h = ti.cast(wh[1], ti.i32)
    f = cam[4][0]
    dx = 1 - axis
    dy = axis
    for py, px in thick_in:
        t = thick_in[py, px]
        pid = id_in[py, px]
        out = 0.0
        if pid >= 0:
            out = t
            z = depth_in[py, px]
            R = ti.min(ti.cast(max_px, ti.f32), radius_ratio * r_in[pid] * f / z)
            s = ti.cast(R, ti.i32)
            if s >= 1:
                inv_r2 = 1.0 / (R * R)
                acc = t
                wsum = 1.0
                for k in range(1, s + 1):
                    wk = _taper(k * k * inv_r2)
                    for sgn in ti.static((-1, 1)):
                        x = px + sgn * k * dx
                        y = py + sgn * k * dy
                        if 0 <= x < w and 0 <= y < h:
                            acc += wk * thick_in[y, x]
                            wsum += wk
                out = acc / wsum
        thick_out[py, px] = out


# ----------------------------------------------------------------------------------------------
# normals from the smoothed depth
@ti.kernel
def _kernel_normals(cam: ti.template(), depth_in: ti.template(), normal_out: ti.template()):
    """Eye-space normals from the smoothed depth (van der Laan et al. 2009): rebuild the
    eye-space position P = z * ray(p) of the pixel and its neighbours; of the two one-sided
    differences per axis take the one with smaller |dz|, so a silhouette (a jump to a surface far
    behind, or to the background) does not tilt the normal. Output: unit vector in the OpenGL eye
    convention (x right, y up, z towards the viewer); (0, 0, 0) where there is no fluid."""
    wh = cam[5]
    w = ti.cast(wh[0], ti.i32)
    h = ti.cast(wh[1], ti.i32)
    f = cam[4][0]
    for py, px in depth_in:
        z = depth_in[py, px]
        n = ti.math.vec3(0.0, 0.0, 0.0)
        if z < FAR_T:
            P = z * _ray(cam, px + 0.5, py + 0.5)
            ddx = ti.math.vec3(z / f, 0.0, 0.0)      # no neighbour: assume facing the camera
            ddy = ti.math.vec3(0.0, -z / f, 0.0)
            best = FAR
            if px + 1 < w:
                zn = depth_in[py, px + 1]
                if zn < FAR_T:
                    ddx = zn * _ray(cam, px + 1.5, py + 0.5) - P
                    best = ti.abs(ddx.z)
            if px >= 1:
                zn = depth_in[py, px - 1]
                if zn < FAR_T:
                    d = P - zn * _ray(cam, px - 0.5, py + 0.5)
                    if ti.abs(d.z) < best:
                        ddx = d
            best = FAR
            if py + 1 < h:
                zn = depth_in[py + 1, px]
                if zn < FAR_T:
                    ddy = zn * _ray(cam, px + 0.5, py + 1.5) - P
                    best = ti.abs(ddy.z)
            if py >= 1:
                zn = depth_in[py - 1, px]
                if zn < FAR_T:
                    d = P - zn * _ray(cam, px + 0.5, py - 0.5)
                    if ti.abs(d.z) < best:
                        ddy = d
            m = ddx.cross(ddy)                     # (right, up, forward); faces -forward
            if m.z > 0.0:
                m = -m
            m = m.normalized(1e-30)
            n = ti.math.vec3(m.x, m.y, -m.z)
        normal_out[py, px] = n


# ----------------------------------------------------------------------------------------------
# range statistics for the data views (integer atomics: deterministic)
@ti.func
def _ordered_key(v: ti.f32) -> ti.i32:
    """Monotone map f32 -> i32 (IEEE trick) so integer min / max order floats of any sign."""
    b = ti.bit_cast(v, ti.i32)
    return ti.select(b >= 0, b, b ^ 0x7FFFFFFF)


@ti.kernel
def _kernel_screen_stats(depth_in: ti.template(), thick_in: ti.template(), stats_out: ti.template()):
    """stats_out[0..2] = bits of min depth, max depth, max thickness over fluid pixels."""
    for py, px in depth_in:
        z = depth_in[py, px]
        if z < FAR_T:
            ti.atomic_min(stats_out[0], ti.bit_cast(z, ti.i32))
            ti.atomic_max(stats_out[1], ti.bit_cast(z, ti.i32))
            ti.atomic_max(stats_out[2], ti.bit_cast(ti.max(thick_in[py, px], 0.0), ti.i32))


@ti.kernel
def _kernel_scalar_stats(n: ti.i32, s_in: ti.template(), stats_out: ti.template()):
    """stats_out[3], [4] = ordered keys of min / max of the per-particle scalar."""
    for i in range(n):
        k = _ordered_key(s_in[i])
        ti.atomic_min(stats_out[3], k)
        ti.atomic_max(stats_out[4], k)


@ti.func
def _key_to_f32(k: ti.i32) -> ti.f32:
    return ti.bit_cast(ti.select(k >= 0, k, k ^ 0x7FFFFFFF), ti.f32)


# ----------------------------------------------------------------------------------------------
# shading and visualisation
@ti.func
def _pack(c: ti.math.vec3) -> ti.i32:
    q = ti.cast(ti.math.clamp(c, 0.0, 1.0) * 255.0 + 0.5, ti.i32)
    return q[0] | (q[1] << 8) | (q[2] << 16)


@ti.func
def _unpack(v: ti.i32) -> ti.math.vec3:
    return ti.math.vec3(v & 255, (v >> 8) & 255, (v >> 16) & 255) * (1.0 / 255.0)


@ti.func
def _bilinear(img: ti.template(), x: ti.f32, y: ti.f32, w: ti.i32, h: ti.i32) -> ti.math.vec3:
    """Bilinear lookup at pixel coordinates (x, y) (pixel centres at +0.5), edges clamped."""
    fx = ti.math.clamp(x - 0.5, 0.0, w - 1.0)
    fy = ti.math.clamp(y - 0.5, 0.0, h - 1.0)
    x0 = ti.min(ti.cast(fx, ti.i32), w - 1)
    y0 = ti.min(ti.cast(fy, ti.i32), h - 1)
    x1 = ti.min(x0 + 1, w - 1)
    y1 = ti.min(y0 + 1, h - 1)
    ax = fx - x0
    ay = fy - y0
    top = ti.math.mix(img[y0, x0], img[y0, x1], ax)
    bot = ti.math.mix(img[y1, x0], img[y1, x1], ax)
    return ti.math.mix(top, bot, ay)


@ti.kernel
def _kernel_shade(mode: ti.i32, x_off: ti.i32, d_lo: ti.f32, d_hi: ti.f32, t_max: ti.f32,
                  s_lo: ti.f32, s_hi: ti.f32, auto_ranges: ti.i32,
                  cam: ti.template(), envp: ti.template(), boxes: ti.template(),
                  shadep: ti.template(), lut: ti.template(), stats_in: ti.template(),
                  r_in: ti.template(), level_in: ti.template(), scalar_in: ti.template(),
                  env_depth_in: ti.template(), env_color_in: ti.template(), depth_in: ti.template(),
                  normal_in: ti.template(), thick_in: ti.template(), id_in: ti.template(),
                  img_out: ti.template()):
    """Compose one eye into img_out[:, x_off:x_off + W] (packed sRGB8). ``auto_ranges`` bits:
    1 depth, 2 thickness, 4 scalar take their range from ``stats_in`` instead of the arguments.

    shaded: c = (1 - F) * refracted + F * reflected + specular, with Schlick's Fresnel
    F = F0 + (1 - F0)(1 - cos)^5, F0 = ((1 - ior)/(1 + ior))^2; the refracted background is looked
    up at the pixel shifted by the bend of the refracted ray over the fluid thickness (the SSF
    thickness-offset approximation of van der Laan et al. 2009) and attenuated by
    Beer-Lambert T = exp(-k * thickness), with in-scattered water colour (1 - T)."""
    wh = cam[5]
    w = ti.cast(wh[0], ti.i32)
    h = ti.cast(wh[1], ti.i32)
    f = cam[4][0]
    L = envp[ENV_LIGHT]
    optics = shadep[SH_OPTICS]      # (F0, 1 / ior, refraction_strength)
    spec_p = shadep[SH_SPEC]        # (shininess, specular, 1 / gamma)
    lev_p = shadep[SH_LEVEL]        # (n_levels, refraction_thickness_ratio, 0)
    dlo = d_lo
    dhi = d_hi
    tmx = t_max
    slo = s_lo
    shi = s_hi
    if auto_ranges & 1:
        dlo = ti.bit_cast(stats_in[0], ti.f32)
        dhi = ti.bit_cast(stats_in[1], ti.f32)
    if auto_ranges & 2:
        tmx = ti.bit_cast(stats_in[2], ti.f32)
    if auto_ranges & 4:
        slo = _key_to_f32(stats_in[3])
        shi = _key_to_f32(stats_in[4])
    for py, px in depth_in:
        z = depth_in[py, px]
        pid = id_in[py, px]
        bg = env_color_in[py, px]
        fluid = z < FAR_T and pid >= 0
        col = bg
        linear = 1                      # data views are written as they are (no gamma)
        if mode == 1:
            linear = 0
            col = ti.math.vec3(0.0)
            if fluid:
                col = ti.math.vec3(1.0 - ti.math.clamp((z - dlo) / ti.max(dhi - dlo, 1e-9), 0.0, 1.0))
        elif mode == 2:
            linear = 0
            col = ti.math.vec3(0.0)
            if fluid:
                col = normal_in[py, px] * 0.5 + 0.5
        elif mode == 3:
            linear = 0
            col = ti.math.vec3(0.0)
            if fluid:
                col = ti.math.vec3(ti.math.clamp(thick_in[py, px] / ti.max(tmx, 1e-9), 0.0, 1.0))
        elif fluid:
            ne = normal_in[py, px]
            nw = _to_world_dir(cam, ti.math.vec3(ne.x, ne.y, -ne.z))
            dv = _to_world_dir(cam, _ray(cam, px + 0.5, py + 0.5))
            p_hit = cam[0] + z * dv
            dn = dv.normalized()
            diffuse = ti.max(nw.dot(L), 0.0)
            if mode == 0:
                cosi = ti.math.clamp(-dn.dot(nw), 0.0, 1.0)
                F0 = optics[0]
                fres = F0 + (1.0 - F0) * (1.0 - cosi) ** 5
                rd = dn - 2.0 * dn.dot(nw) * nw
                refl = _trace_env(envp, boxes, p_hit, rd, 1e-4).xyz
                th = thick_in[py, px]
                eta = optics[1]
                k = 1.0 - eta * eta * (1.0 - cosi * cosi)
                td = dn
                if k > 0.0:
                    td = eta * dn + (eta * cosi - ti.sqrt(k)) * nw
                # thickness beyond refr_p[0] radii adds no shift: a thick body's thickness
                # varies particle by particle, and that noise, not the surface, then warped the
                # background into ripples; the surface normal keeps driving the distortion.
                th_r = ti.min(th, lev_p[1] * r_in[pid])
                shift = (td - dn) * th_r * optics[2]
                qx = px + 0.5 + f * shift.dot(cam[1]) / z
                qy = py + 0.5 - f * shift.dot(cam[2]) / z
                back = _bilinear(env_color_in, qx, qy, w, h)
                qi = ti.math.clamp(ti.cast(qx, ti.i32), 0, w - 1)
                qj = ti.math.clamp(ti.cast(qy, ti.i32), 0, h - 1)
                if env_depth_in[qj, qi] < z:   # the shifted lookup landed on something in front
                    back = bg
                T = ti.exp(-shadep[SH_ABSORB] * th)
                refr = back * T + shadep[SH_WATER] * (0.4 + 0.6 * diffuse) * (1.0 - T)
                hv = (L - dn).normalized()
                spec = spec_p[1] * ti.max(nw.dot(hv), 0.0) ** spec_p[0]
                col = (1.0 - fres) * refr + fres * refl + ti.math.vec3(spec)
            elif mode == 4:
                nl = lev_p[0]
                tl = ti.math.clamp(ti.cast(level_in[pid], ti.f32) / ti.max(nl - 1.0, 1.0), 0.0, 1.0)
                base = ti.math.mix(ti.math.vec3(1.0, 1.0, 1.0), ti.math.vec3(0.05, 0.2, 1.0), tl)
                col = base * (0.45 + 0.55 * diffuse)
            elif mode == 5:
                u = ti.math.clamp((scalar_in[pid] - slo) / ti.max(shi - slo, 1e-30), 0.0, 1.0)
                li = ti.min(ti.cast(u * 255.0 + 0.5, ti.i32), 255)
                col = lut[li] * (0.6 + 0.4 * diffuse)
        if linear == 1:
            col = ti.pow(ti.math.clamp(col, 0.0, 1.0), spec_p[2])
        img_out[py, px + x_off] = _pack(col)


@ti.kernel
def _kernel_overlay(x_off: ti.i32, gx: ti.f32, gy: ti.f32, fovea_px: ti.f32, cam: ti.template(),
                    img_out: ti.template()):
    """Gaze marker (red dot, black outline) and fovea circle (white ring) over one eye's image."""
    wh = cam[5]
    w = ti.cast(wh[0], ti.i32)
    h = ti.cast(wh[1], ti.i32)
    for py, px in ti.ndrange(h, w):
        d = ti.math.vec2(px + 0.5 - gx, py + 0.5 - gy).norm()
        c = _unpack(img_out[py, px + x_off])
        changed = 0
        if fovea_px > 0.0 and ti.abs(d - fovea_px) < 1.0:
            c = ti.math.mix(c, ti.math.vec3(1.0, 1.0, 1.0), 0.8)
            changed = 1
        if d < 4.0:
            c = ti.select(d < 3.0, ti.math.vec3(1.0, 0.1, 0.1), ti.math.vec3(0.0, 0.0, 0.0))
            changed = 1
        if changed == 1:
            img_out[py, px + x_off] = _pack(c)


# ----------------------------------------------------------------------------------------------
# diffuse particles (spray, foam, bubbles; Ihmsen et al. 2012): white splats over the shaded image
DIFFUSE_SCALE = 1024.0        # fixed-point coverage units (integer atomics: deterministic)


@ti.kernel
def _kernel_clear_i32(buf_out: ti.template()):
    for I in ti.grouped(buf_out):
        buf_out[I] = 0


@ti.kernel
def _kernel_splat_diffuse(m: ti.i32, radius: ti.f32, opacity: ti.f32, absorb: ti.f32, cam: ti.template(),
                          xd_in: ti.template(), env_depth_in: ti.template(), depth_in: ti.template(),
                          cover_out: ti.template()):
    """Each diffuse particle adds opacity * (1 - (d / R)^2)^3 coverage over its projected disc
    (R = radius f / z, at least 1 px), depth-tested against the environment. Behind the liquid's
    surface (a bubble) it is attenuated by exp(-absorb * (z - z_surface)); in front of it or at it
    (spray, foam: within one radius) it counts fully."""
    near = cam[5][2]
    wh = cam[5]
    w = ti.cast(wh[0], ti.i32)
    h = ti.cast(wh[1], ti.i32)
    fc = cam[4]
    for k in range(m):
        c = _to_eye(cam, xd_in[k])
        if c.z > near:
            R = ti.max(radius * fc[0] / c.z, 1.0)
            sx = fc[1] + fc[0] * c.x / c.z
            sy = fc[2] - fc[0] * c.y / c.z
            x0 = ti.max(ti.cast(ti.floor(sx - R), ti.i32), 0)
            x1 = ti.min(ti.cast(ti.floor(sx + R), ti.i32) + 1, w)
            y0 = ti.max(ti.cast(ti.floor(sy - R), ti.i32), 0)
            y1 = ti.min(ti.cast(ti.floor(sy + R), ti.i32) + 1, h)
            inv = 1.0 / (R * R)
            for py in range(y0, y1):
                for px in range(x0, x1):
                    dx = px + 0.5 - sx
                    dy = py + 0.5 - sy
                    q = (dx * dx + dy * dy) * inv
                    if q < 1.0 and c.z < env_depth_in[py, px]:
                        wgt = opacity * _taper(q)
                        zs = depth_in[py, px]
                        if zs < FAR_T and c.z > zs + radius:
                            wgt *= ti.exp(-absorb * (c.z - zs))
                        ti.atomic_add(cover_out[py, px], ti.cast(wgt * DIFFUSE_SCALE + 0.5, ti.i32))


@ti.kernel
def _kernel_composite_diffuse(x_off: ti.i32, gamma_inv: ti.f32, envp: ti.template(), cover_in: ti.template(),
                              img_out: ti.template()):
    """img = mix(img, white lit by the sky, 1 - exp(-coverage)), in linear RGB."""
    for py, px in cover_in:
        a = 1.0 - ti.exp(-ti.cast(cover_in[py, px], ti.f32) * (1.0 / DIFFUSE_SCALE))
        if a > 0.0:
            c = ti.pow(_unpack(img_out[py, px + x_off]), 1.0 / gamma_inv)
            white = ti.math.vec3(0.92, 0.95, 0.97)
            c = ti.math.mix(c, white, a)
            img_out[py, px + x_off] = _pack(ti.pow(ti.math.clamp(c, 0.0, 1.0), gamma_inv))
