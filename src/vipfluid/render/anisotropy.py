"""Anisotropic particle splats (Yu & Turk 2013, "Reconstructing surfaces of particle-based fluids
using anisotropic kernels"): each particle becomes an ellipsoid from its weighted neighbour
covariance, so a flat free surface is drawn flat and a thin sheet thin.

Per particle i, with support h_i = ``support_ratio`` * r_i (its own level's radius) and the
neighbours j (any level) closer than h_i:

    w_ij = (1 - (|x_ij| / h_i)^3) (r_j / r_i)^3        (Yu & Turk's weight times the volume ratio)
    m_i  = sum w_ij (x_j - x_i) / sum w_ij               (weighted mean offset)
    C_i  = sum w_ij (x_j - x_i)(x_j - x_i)^T / sum w_ij - m_i m_i^T

Within h_i of a face of the ``container`` (the scene's domain) the mirror images of the neighbours
across that face count too: liquid against a wall is not a free surface. C_i = R diag(s) R^T,
s clamped to >= s_max / k_r. Axes ``"surface"`` (default): the semi-axes are a_k = r_i
sqrt(s_k / s_min), so the smallest is r_i, half the particle spacing, and a flat layer's top stays
where the liquid ends (x + r); ``"volume"``: Yu & Turk's r_i s_k / cbrt(s1 s2 s3) (the sphere's
volume; a flat layer is drawn 0.4 r thick). Particles with fewer than ``min_neighbors`` neighbours
(spray) are spheres: of radius (6 / pi)^(1/3) r_i (the sphere of the particle's volume (2 r)^3)
with surface axes, r_i with volume axes.

Centres ``"surface"`` (default): an ellipsoid is *exposed* when no particle lies more than 1 r
above it along its normal n (the smallest axis, pointing away from m_i) within 1.5 r of the normal
line, and n does not point into a near container face. Exposed ellipsoids get the mean normal of
the exposed neighbours within 25 deg, move along it towards the weighted mean height of the
exposed neighbours with a similar normal (lambda = ``smoothing``, ``SURFACE_ITERATIONS`` passes),
and become spheroids with semi-axis r along n and sqrt(k_r) r across: the surface is smoothed,
its outer layer is not pulled in. ``"laplacian"``: Yu & Turk's x_i + lambda m_i, which pulls the
outermost layer in by ~1 r; ``"none"``: x_i.

The neighbour query is this module's own uniform grid: cell ids and a stable counting sort on the
host (numpy, so the order within a cell and therefore every sum is the same on every run and
backend), Taichi kernels that scan the 27 cells around each particle (or its mirror image).
The output, per particle in world space: ``centre`` (vec3), ``M`` = R diag(1/a) R^T and
``S`` = R diag(a^2) R^T (mat3), read by the splatting kernels in :mod:`.kernels`.
"""

import numpy as np
import taichi as ti

MAX_CELLS = 1 << 22
CENTRES = ("surface", "laplacian", "none")
AXES = ("surface", "volume")
COVER_HEIGHT = 1.0      # a particle more than 1 r above along the normal ...
COVER_RADIUS = 1.5      # ... and within 1.5 r of the normal line hides the ellipsoid
SURFACE_COS = 0.7       # exposed neighbours whose normal is within 45 deg ...
SURFACE_BAND = 3.0      # ... and whose height is within 3 r count in the surface smoothing
SURFACE_ITERATIONS = 2
NORMAL_COS = 0.9       # the normal of an exposed ellipsoid: mean over exposed neighbours within 25 deg
SPRAY_RADIUS = (6.0 / np.pi) ** (1.0 / 3.0)   # a lone particle: the sphere of its volume (2 r)^3


@ti.func
def by_axis(a: ti.f32, b: ti.f32, c: ti.f32, ax: ti.template()) -> ti.f32:
    out = a
    if ti.static(ax == 1):
        out = b
    elif ti.static(ax == 2):
        out = c
    return out


def _pow2(n: int, lo: int = 1024) -> int:
    return max(lo, 1 << (max(1, int(n)) - 1).bit_length())


@ti.data_oriented
class Anisotropy:
    """Fields for up to ``capacity`` particles (grow on demand by re-creation, which recompiles)."""

    def __init__(self, capacity: int = 1024):
        self.capacity = 0
        self.cell_capacity = 0
        self._alloc(_pow2(capacity), 1 << 12)
        self.last = {"n": 0, "spheres": 0}

    def _alloc(self, cap: int, cells: int) -> None:
        if cap > self.capacity:
            self.capacity = cap
            self.xs = ti.Vector.field(3, ti.f32, shape=cap)     # positions in cell order
            self.rs = ti.field(ti.f32, shape=cap)               # radii in cell order
            self.centre = ti.Vector.field(3, ti.f32, shape=cap)
            self.M = ti.Matrix.field(3, 3, ti.f32, shape=cap)
            self.S = ti.Matrix.field(3, 3, ti.f32, shape=cap)
            self.nbrs = ti.field(ti.i32, shape=cap)
            self.nrm = ti.Vector.field(3, ti.f32, shape=cap)    # outward normal (0 where none)
            self.flag = ti.field(ti.i32, shape=cap)             # 0 sphere, 1 ellipsoid, 2 + exposed
            self.ids = ti.field(ti.i32, shape=cap)              # cell order -> input index
            self.centre2 = ti.Vector.field(3, ti.f32, shape=cap)
            self.nrm2 = ti.Vector.field(3, ti.f32, shape=cap)   # smoothed normal of exposed ellipsoids
        if cells > self.cell_capacity:
            self.cell_capacity = cells
            self.start = ti.field(ti.i32, shape=cells + 1)

    def compute(self, x: np.ndarray, r: np.ndarray, support_ratio: float = 6.0, max_ratio: float = 4.0,
                min_neighbors: int = 12, smoothing: float = 0.9, centres: str = "surface",
                axes: str = "surface", container=None) -> None:
        """Ellipsoids of the n particles ``x`` (n, 3), radii ``r`` (n,) (numpy).

        ``centres``: "surface" (exposed surface particles smoothed along their normal over the
        exposed neighbours, weight ``smoothing``), "laplacian" (Yu & Turk: x + smoothing * m) or
        "none". ``axes``: "surface" (smallest semi-axis r, the others r sqrt(s_k / s_min)) or
        "volume" (Yu & Turk: r s_k / cbrt(s1 s2 s3), the sphere's volume). ``container``: None or
        ((x0, y0, z0), (x1, y1, z1)), a solid box around the liquid: within the support of one of
        its faces the neighbours are mirrored across it (solid, not free surface), and an
        ellipsoid whose normal points into a near face is not exposed."""
        x = np.ascontiguousarray(np.asarray(x, np.float32).reshape(-1, 3))
        r = np.ascontiguousarray(np.asarray(r, np.float32).reshape(-1))
        n = x.shape[0]
        if r.shape[0] != n:
            r = np.broadcast_to(r, (n,)).astype(np.float32) if r.size == 1 else r[:n]
        if n == 0:
            self.last = {"n": 0, "spheres": 0}
            return
        if centres not in CENTRES or axes not in AXES:
            raise ValueError(f"centres: one of {CENTRES}, axes: one of {AXES}")
        cs = float(support_ratio * r.max()) * (1.0 + 1e-6)
        lo = x.min(axis=0).astype(np.float64) - cs
        ext = x.max(axis=0).astype(np.float64) - lo + cs
        dims = np.maximum(np.ceil(ext / cs).astype(np.int64), 1) + 1
        while int(np.prod(dims)) > MAX_CELLS:          # far-flung spray: coarser cells, same result
            cs *= 2.0
            dims = np.maximum(np.ceil(ext / cs).astype(np.int64), 1) + 1
        nx, ny, nz = (int(d) for d in dims)
        ijk = np.floor((x - lo) / cs).astype(np.int64)
        ijk = np.clip(ijk, 0, dims - 1)
        cid = (ijk[:, 2] * ny + ijk[:, 1]) * nx + ijk[:, 0]
        order = np.argsort(cid, kind="stable")
        ncell = nx * ny * nz
        start = np.zeros(ncell + 1, np.int32)
        start[1:] = np.cumsum(np.bincount(cid, minlength=ncell), dtype=np.int64).astype(np.int32)
        self._alloc(_pow2(n), _pow2(ncell + 1, 1 << 12))
        self._k_upload(n, x, r, order.astype(np.int32), self.xs, self.rs, self.ids)
        self._k_upload_start(ncell + 1, start, self.start)
        grid = (float(lo[0]), float(lo[1]), float(lo[2]), 1.0 / cs, nx, ny, nz)
        has = 0 if container is None else 1
        clo, chi = ((0.0, 0.0, 0.0), (0.0, 0.0, 0.0)) if container is None else container
        box = (has, *(float(v) for v in clo), *(float(v) for v in chi))
        # the fields go in as arguments: a kernel that read self.xs would keep the fields it was
        # compiled with after a reallocation (and write the centres of a grown run into stale ones)
        self._k_cov(n, x, r, *grid, *box, float(support_ratio), float(max_ratio), int(min_neighbors),
                    float(smoothing if centres == "laplacian" else 0.0), AXES.index(axes), SPRAY_RADIUS,
                    self.xs, self.rs, self.start, self.centre, self.M, self.S, self.nbrs, self.nrm, self.flag)
        if centres == "surface" and smoothing > 0.0:
            self._k_exposed(n, x, r, *grid, *box, float(support_ratio), COVER_HEIGHT, COVER_RADIUS,
                            self.xs, self.start, self.nrm, self.flag)
            self._k_surface_normals(n, x, r, *grid, float(support_ratio), self.xs, self.rs, self.ids,
                                    self.start, self.nrm, self.flag, self.nrm2)
            # ping-pong: the input positions are in self.centre (the cov pass wrote x there)
            src, dst = self.centre, self.centre2
            for _ in range(SURFACE_ITERATIONS):
                self._k_surface_smooth(n, x, r, *grid, float(support_ratio), float(smoothing), SURFACE_COS,
                                       SURFACE_BAND, float(np.sqrt(max_ratio)), src, self.rs, self.ids,
                                       self.start, self.nrm2, self.flag, dst, self.M, self.S)
                src, dst = dst, src
            if src is not self.centre:
                self.centre.copy_from(src)
        self.last = {"n": n}

    @ti.kernel
    def _k_upload(self, n: ti.i32, x_in: ti.types.ndarray(), r_in: ti.types.ndarray(),
                  order_in: ti.types.ndarray(), xs_out: ti.template(), rs_out: ti.template(),
                  ids_out: ti.template()):
        for k in range(n):
            j = order_in[k]
            xs_out[k] = ti.math.vec3(x_in[j, 0], x_in[j, 1], x_in[j, 2])
            rs_out[k] = r_in[j]
            ids_out[k] = j

    @ti.kernel
    def _k_upload_start(self, m: ti.i32, s_in: ti.types.ndarray(), s_out: ti.template()):
        for k in range(m):
            s_out[k] = s_in[k]

    @ti.kernel
    def _k_cov(self, n: ti.i32, x_in: ti.types.ndarray(), r_in: ti.types.ndarray(), ox: ti.f32,
               oy: ti.f32, oz: ti.f32, inv: ti.f32, nx: ti.i32, ny: ti.i32, nz: ti.i32,
               has_box: ti.i32, bx0: ti.f32, by0: ti.f32, bz0: ti.f32, bx1: ti.f32, by1: ti.f32, bz1: ti.f32,
               support_ratio: ti.f32, max_ratio: ti.f32, min_neighbors: ti.i32, smoothing: ti.f32,
               axes: ti.i32, spray_radius: ti.f32, xs: ti.template(), rs: ti.template(), start: ti.template(),
               centre_out: ti.template(), M_out: ti.template(), S_out: ti.template(),
               nbrs_out: ti.template(), nrm_out: ti.template(), flag_out: ti.template()):
        for i in range(n):
            p = ti.math.vec3(x_in[i, 0], x_in[i, 1], x_in[i, 2])
            ri = r_in[i]
            h = support_ratio * ri
            sw = 0.0
            sd = ti.math.vec3(0.0)
            sdd = ti.math.mat3(0.0)
            cnt = 0
            blo = ti.math.vec3(bx0, by0, bz0)
            bhi = ti.math.vec3(bx1, by1, bz1)
            # mi = 0: the neighbours; mi = 1..6: their mirror images across a near face of the
            # container (lo x, hi x, lo y, ...), which stand for the solid behind it
            for mi in range(7):
                e = ti.math.vec3(0.0)
                plane = 0.0
                use = mi == 0
                if mi > 0 and has_box == 1:
                    ax = (mi - 1) // 2
                    e[ax] = 1.0
                    plane = ti.select((mi - 1) % 2 == 0, blo.dot(e), bhi.dot(e))
                    use = ti.abs(p.dot(e) - plane) < h
                if use:
                    c = p + 2.0 * (plane - p.dot(e)) * e       # the mirror of p (p for mi = 0)
                    jx = ti.math.clamp(ti.cast(ti.floor((c.x - ox) * inv), ti.i32), 0, nx - 1)
                    jy = ti.math.clamp(ti.cast(ti.floor((c.y - oy) * inv), ti.i32), 0, ny - 1)
                    jz = ti.math.clamp(ti.cast(ti.floor((c.z - oz) * inv), ti.i32), 0, nz - 1)
                    for dz in range(-1, 2):
                        for dy in range(-1, 2):
                            z = jz + dz
                            y = jy + dy
                            if 0 <= z < nz and 0 <= y < ny:
                                row = (z * ny + y) * nx
                                c0 = row + ti.max(jx - 1, 0)
                                c1 = row + ti.min(jx + 1, nx - 1)
                                for k in range(start[c0], start[c1 + 1]):
                                    qk = xs[k]
                                    d = qk + 2.0 * (plane - qk.dot(e)) * e - p
                                    q2 = d.dot(d)
                                    if q2 < h * h:
                                        q = ti.sqrt(q2) / h
                                        vr = rs[k] / ri
                                        w = (1.0 - q * q * q) * vr * vr * vr
                                        sw += w
                                        sd += w * d
                                        sdd += w * d.outer_product(d)
                                        if mi == 0:
                                            cnt += 1
            m = sd / sw                          # the particle itself is in the sum: sw >= 1
            C = sdd / sw - m.outer_product(m)
            centre_out[i] = p + smoothing * m
            nbrs_out[i] = cnt - 1
            rs_ = ri * ti.select(axes == 0, spray_radius, 1.0)      # a lone particle's sphere
            Mi = ti.Matrix.identity(ti.f32, 3) / rs_
            Si = ti.Matrix.identity(ti.f32, 3) * (rs_ * rs_)
            nrm = ti.math.vec3(0.0)
            flag = 0
            if cnt - 1 >= min_neighbors:
                # C is symmetric positive semi-definite: its SVD is its eigendecomposition.
                # McAdams et al.'s 3x3 SVD stays orthonormal for repeated eigenvalues (a lattice
                # has them), where ti.sym_eig's closed form returned non-orthogonal vectors.
                V, sig, _W = ti.svd(C, ti.f32)
                ev = ti.math.vec3(sig[0, 0], sig[1, 1], sig[2, 2])
                smax = ti.max(ev[0], ti.max(ev[1], ev[2]))
                if smax > 0.0:
                    s = ti.max(ev, smax / max_ratio)
                    a = ti.math.vec3(ri)
                    if axes == 0:                # smallest semi-axis r (a flat surface stays at x + r)
                        smin = ti.min(s[0], ti.min(s[1], s[2]))
                        a = ri * ti.sqrt(s / smin)
                    else:                        # Yu & Turk: the sphere's volume
                        g = ti.pow(s[0] * s[1] * s[2], 1.0 / 3.0)
                        a = ri * s / g
                    Mi = V @ ti.Matrix([[1.0 / a[0], 0.0, 0.0], [0.0, 1.0 / a[1], 0.0],
                                        [0.0, 0.0, 1.0 / a[2]]]) @ V.transpose()
                    Si = V @ ti.Matrix([[a[0] * a[0], 0.0, 0.0], [0.0, a[1] * a[1], 0.0],
                                        [0.0, 0.0, a[2] * a[2]]]) @ V.transpose()
                    kmin = 0
                    if ev[1] < ev[kmin]:
                        kmin = 1
                    if ev[2] < ev[kmin]:
                        kmin = 2
                    nrm = ti.math.vec3(V[0, kmin], V[1, kmin], V[2, kmin])
                    if nrm.dot(m) > 0.0:          # outwards: away from the neighbours' mean
                        nrm = -nrm
                    flag = 1
            M_out[i] = Mi
            S_out[i] = Si
            nrm_out[i] = nrm
            flag_out[i] = flag

    @ti.kernel
    def _k_exposed(self, n: ti.i32, x_in: ti.types.ndarray(), r_in: ti.types.ndarray(), ox: ti.f32,
                   oy: ti.f32, oz: ti.f32, inv: ti.f32, nx: ti.i32, ny: ti.i32, nz: ti.i32,
                   has_box: ti.i32, bx0: ti.f32, by0: ti.f32, bz0: ti.f32, bx1: ti.f32, by1: ti.f32, bz1: ti.f32,
                   support_ratio: ti.f32, cover_height: ti.f32, cover_radius: ti.f32, xs: ti.template(),
                   start: ti.template(), nrm_in: ti.template(), flag_out: ti.template()):
        """flag 1 -> 2 where no particle lies above the ellipsoid along its normal (higher than
        ``cover_height`` r, within ``cover_radius`` r of the normal line) and whose normal does not
        point into a container face within the support: the visible surface."""
        for i in range(n):
            if flag_out[i] == 1:
                p = ti.math.vec3(x_in[i, 0], x_in[i, 1], x_in[i, 2])
                ri = r_in[i]
                nr = nrm_in[i]
                ix = ti.math.clamp(ti.cast(ti.floor((p.x - ox) * inv), ti.i32), 0, nx - 1)
                iy = ti.math.clamp(ti.cast(ti.floor((p.y - oy) * inv), ti.i32), 0, ny - 1)
                iz = ti.math.clamp(ti.cast(ti.floor((p.z - oz) * inv), ti.i32), 0, nz - 1)
                hc = cover_height * ri
                rc2 = (cover_radius * ri) ** 2
                hmax = support_ratio * ri
                covered = 0
                if has_box == 1:
                    for ax in ti.static(range(3)):
                        if (p[ax] - by_axis(bx0, by0, bz0, ax) < hmax and nr[ax] < -0.5) or \
                                (by_axis(bx1, by1, bz1, ax) - p[ax] < hmax and nr[ax] > 0.5):
                            covered = 1
                for dz in range(-1, 2):
                    for dy in range(-1, 2):
                        z = iz + dz
                        y = iy + dy
                        if 0 <= z < nz and 0 <= y < ny:
                            row = (z * ny + y) * nx
                            c0 = row + ti.max(ix - 1, 0)
                            c1 = row + ti.min(ix + 1, nx - 1)
                            for k in range(start[c0], start[c1 + 1]):
                                d = xs[k] - p
                                hh = d.dot(nr)
                                if hh > hc and hh < hmax and d.norm_sqr() - hh * hh < rc2:
                                    covered = 1
                if covered == 0:
                    flag_out[i] = 2

    @ti.kernel
    def _k_surface_normals(self, n: ti.i32, x_in: ti.types.ndarray(), r_in: ti.types.ndarray(), ox: ti.f32,
                           oy: ti.f32, oz: ti.f32, inv: ti.f32, nx: ti.i32, ny: ti.i32, nz: ti.i32,
                           support_ratio: ti.f32, xs: ti.template(), rs: ti.template(), ids: ti.template(),
                           start: ti.template(), nrm_in: ti.template(), flag_in: ti.template(),
                           nrm_out: ti.template()):
        """Exposed ellipsoids: the weighted mean normal of the exposed neighbours facing the same
        side (n_j . n_i > 0), normalised; the others keep their own."""
        for i in range(n):
            nr = nrm_in[i]
            out = nr
            if flag_in[i] == 2:
                p = ti.math.vec3(x_in[i, 0], x_in[i, 1], x_in[i, 2])
                ri = r_in[i]
                h = support_ratio * ri
                ix = ti.math.clamp(ti.cast(ti.floor((p.x - ox) * inv), ti.i32), 0, nx - 1)
                iy = ti.math.clamp(ti.cast(ti.floor((p.y - oy) * inv), ti.i32), 0, ny - 1)
                iz = ti.math.clamp(ti.cast(ti.floor((p.z - oz) * inv), ti.i32), 0, nz - 1)
                acc = ti.math.vec3(0.0)
                for dz in range(-1, 2):
                    for dy in range(-1, 2):
                        z = iz + dz
                        y = iy + dy
                        if 0 <= z < nz and 0 <= y < ny:
                            row = (z * ny + y) * nx
                            c0 = row + ti.max(ix - 1, 0)
                            c1 = row + ti.min(ix + 1, nx - 1)
                            for k in range(start[c0], start[c1 + 1]):
                                j = ids[k]
                                nj = nrm_in[j]
                                if flag_in[j] == 2 and nj.dot(nr) > NORMAL_COS:
                                    d = xs[k] - p
                                    q2 = d.dot(d)
                                    if q2 < h * h:
                                        q = ti.sqrt(q2) / h
                                        vr = rs[k] / ri
                                        acc += (1.0 - q * q * q) * vr * vr * vr * nj
                if acc.norm() > 1e-6:
                    out = acc.normalized()
            nrm_out[i] = out

    @ti.kernel
    def _k_surface_smooth(self, n: ti.i32, x_in: ti.types.ndarray(), r_in: ti.types.ndarray(), ox: ti.f32,
                          oy: ti.f32, oz: ti.f32, inv: ti.f32, nx: ti.i32, ny: ti.i32, nz: ti.i32,
                          support_ratio: ti.f32, smoothing: ti.f32, min_cos: ti.f32, band: ti.f32,
                          tangential_axis: ti.f32, pos_in: ti.template(), rs: ti.template(), ids: ti.template(), start: ti.template(),
                          nrm_in: ti.template(), flag_in: ti.template(),
                          centre_out: ti.template(), M_out: ti.template(), S_out: ti.template()):
        """Exposed ellipsoids move along their (smoothed) normal n towards the weighted mean height
        (offset along n) of the exposed neighbours whose normal is within acos(min_cos) of n and
        whose height is within ``band`` r: the surface is smoothed, the outer layer is not pulled
        in. They become spheroids about n: semi-axis r along n, ``at`` across."""
        for i in range(n):
            p = pos_in[i]
            centre_out[i] = p
            if flag_in[i] == 2:
                ri = r_in[i]
                nr = nrm_in[i]
                h = support_ratio * ri
                # cells of the input position: the centres moved by less than a cell
                ix = ti.math.clamp(ti.cast(ti.floor((x_in[i, 0] - ox) * inv), ti.i32), 0, nx - 1)
                iy = ti.math.clamp(ti.cast(ti.floor((x_in[i, 1] - oy) * inv), ti.i32), 0, ny - 1)
                iz = ti.math.clamp(ti.cast(ti.floor((x_in[i, 2] - oz) * inv), ti.i32), 0, nz - 1)
                sw = 0.0
                sh = 0.0
                for dz in range(-1, 2):
                    for dy in range(-1, 2):
                        z = iz + dz
                        y = iy + dy
                        if 0 <= z < nz and 0 <= y < ny:
                            row = (z * ny + y) * nx
                            c0 = row + ti.max(ix - 1, 0)
                            c1 = row + ti.min(ix + 1, nx - 1)
                            for k in range(start[c0], start[c1 + 1]):
                                j = ids[k]
                                if flag_in[j] == 2 and nrm_in[j].dot(nr) > min_cos:
                                    d = pos_in[j] - p
                                    hh = d.dot(nr)
                                    q2 = d.dot(d)
                                    if q2 < h * h and ti.abs(hh) < band * ri:
                                        q = ti.sqrt(q2) / h
                                        vr = rs[k] / ri
                                        w = (1.0 - q * q * q) * vr * vr * vr
                                        sw += w
                                        sh += w * hh
                if sw > 0.0:
                    centre_out[i] = p + (smoothing * sh / sw) * nr
                at = tangential_axis * ri
                P = nr.outer_product(nr)
                I = ti.Matrix.identity(ti.f32, 3)
                M_out[i] = I / at + (1.0 / ri - 1.0 / at) * P
                S_out[i] = I * (at * at) + (ri * ri - at * at) * P

    def numpy(self, n: int) -> dict[str, np.ndarray]:
        """centre (n, 3), M (n, 3, 3), S (n, 3, 3), neighbours (n,) of the last :meth:`compute`."""
        return {"centre": self.centre.to_numpy()[:n], "M": self.M.to_numpy()[:n], "S": self.S.to_numpy()[:n],
                "neighbors": self.nbrs.to_numpy()[:n], "normal": self.nrm2.to_numpy()[:n],
                "exposed": self.flag.to_numpy()[:n] == 2}
