"""Anisotropic particle splats (Yu & Turk 2013, "Reconstructing surfaces of particle-based fluids
using anisotropic kernels"): each particle becomes an ellipsoid from its weighted neighbour
covariance, so a flat free surface is drawn flat and a thin sheet thin.

Per particle i, with support h_i = ``support_ratio`` * r_i (its own level's radius) and the
neighbours j (any level) closer than h_i:

    w_ij = (1 - (|x_ij| / h_i)^3) (r_j / r_i)^3        (Yu & Turk's weight times the volume ratio)
    m_i  = sum w_ij (x_j - x_i) / sum w_ij               (weighted mean offset)
    C_i  = sum w_ij (x_j - x_i)(x_j - x_i)^T / sum w_ij - m_i m_i^T
    centre_i = x_i + lambda m_i                          (Laplacian smoothing of the centres)

C_i = R diag(s) R^T, s clamped to >= s_max / k_r; the semi-axes are a_k = r_i s_k / cbrt(s1 s2 s3)
(volume preserving, so a particle in the bulk keeps its sphere's volume). Particles with fewer
than ``min_neighbors`` neighbours (spray) stay spheres of radius r_i.

The neighbour query is this module's own uniform grid: cell ids and a stable counting sort on the
host (numpy, so the order within a cell and therefore every sum is the same on every run and
backend), the covariance in a Taichi kernel that scans the 27 cells around each particle.
The output, per particle in world space: ``centre`` (vec3), ``M`` = R diag(1/a) R^T and
``S`` = R diag(a^2) R^T (mat3), read by the splatting kernels in :mod:`.kernels`.
"""

import numpy as np
import taichi as ti

MAX_CELLS = 1 << 22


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
        if cells > self.cell_capacity:
            self.cell_capacity = cells
            self.start = ti.field(ti.i32, shape=cells + 1)

    def compute(self, x: np.ndarray, r: np.ndarray, support_ratio: float = 6.0, max_ratio: float = 4.0,
                min_neighbors: int = 12, smoothing: float = 0.9) -> None:
        """Ellipsoids of the n particles ``x`` (n, 3), radii ``r`` (n,) (numpy)."""
        x = np.ascontiguousarray(np.asarray(x, np.float32).reshape(-1, 3))
        r = np.ascontiguousarray(np.asarray(r, np.float32).reshape(-1))
        n = x.shape[0]
        if r.shape[0] != n:
            r = np.broadcast_to(r, (n,)).astype(np.float32) if r.size == 1 else r[:n]
        if n == 0:
            self.last = {"n": 0, "spheres": 0}
            return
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
        self._k_upload(n, x, r, order.astype(np.int32), self.xs, self.rs)
        self._k_upload_start(ncell + 1, start, self.start)
        # the fields go in as arguments: a kernel that read self.xs would keep the fields it was
        # compiled with after a reallocation (and write the centres of a grown run into stale ones)
        self._k_cov(n, x, r, float(lo[0]), float(lo[1]), float(lo[2]), 1.0 / cs, nx, ny, nz,
                    float(support_ratio), float(max_ratio), int(min_neighbors), float(smoothing),
                    self.xs, self.rs, self.start, self.centre, self.M, self.S, self.nbrs)
        self.last = {"n": n}

    @ti.kernel
    def _k_upload(self, n: ti.i32, x_in: ti.types.ndarray(), r_in: ti.types.ndarray(),
                  order_in: ti.types.ndarray(), xs_out: ti.template(), rs_out: ti.template()):
        for k in range(n):
            j = order_in[k]
            xs_out[k] = ti.math.vec3(x_in[j, 0], x_in[j, 1], x_in[j, 2])
            rs_out[k] = r_in[j]

    @ti.kernel
    def _k_upload_start(self, m: ti.i32, s_in: ti.types.ndarray(), s_out: ti.template()):
        for k in range(m):
            s_out[k] = s_in[k]

    @ti.kernel
    def _k_cov(self, n: ti.i32, x_in: ti.types.ndarray(), r_in: ti.types.ndarray(), ox: ti.f32,
               oy: ti.f32, oz: ti.f32, inv: ti.f32, nx: ti.i32, ny: ti.i32, nz: ti.i32,
               support_ratio: ti.f32, max_ratio: ti.f32, min_neighbors: ti.i32, smoothing: ti.f32,
               xs: ti.template(), rs: ti.template(), start: ti.template(), centre_out: ti.template(),
               M_out: ti.template(), S_out: ti.template(), nbrs_out: ti.template()):
        for i in range(n):
            p = ti.math.vec3(x_in[i, 0], x_in[i, 1], x_in[i, 2])
            ri = r_in[i]
            h = support_ratio * ri
            ix = ti.math.clamp(ti.cast(ti.floor((p.x - ox) * inv), ti.i32), 0, nx - 1)
            iy = ti.math.clamp(ti.cast(ti.floor((p.y - oy) * inv), ti.i32), 0, ny - 1)
            iz = ti.math.clamp(ti.cast(ti.floor((p.z - oz) * inv), ti.i32), 0, nz - 1)
            sw = 0.0
            sd = ti.math.vec3(0.0)
            sdd = ti.math.mat3(0.0)
            cnt = 0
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
                            q2 = d.dot(d)
                            if q2 < h * h:
                                q = ti.sqrt(q2) / h
                                vr = rs[k] / ri
                                w = (1.0 - q * q * q) * vr * vr * vr
                                sw += w
                                sd += w * d
                                sdd += w * d.outer_product(d)
                                cnt += 1
            m = sd / sw                          # the particle itself is in the sum: sw >= 1
            C = sdd / sw - m.outer_product(m)
            centre_out[i] = p + smoothing * m
            nbrs_out[i] = cnt - 1
            Mi = ti.Matrix.identity(ti.f32, 3) / ri
            Si = ti.Matrix.identity(ti.f32, 3) * (ri * ri)
            if cnt - 1 >= min_neighbors:
                # C is symmetric positive semi-definite: its SVD is its eigendecomposition.
                # McAdams et al.'s 3x3 SVD stays orthonormal for repeated eigenvalues (a lattice
                # has them), where ti.sym_eig's closed form returned non-orthogonal vectors.
                V, sig, _W = ti.svd(C, ti.f32)
                ev = ti.math.vec3(sig[0, 0], sig[1, 1], sig[2, 2])
                smax = ti.max(ev[0], ti.max(ev[1], ev[2]))
                if smax > 0.0:
                    s = ti.max(ev, smax / max_ratio)
                    g = ti.pow(s[0] * s[1] * s[2], 1.0 / 3.0)
                    a = ri * s / g
                    Mi = V @ ti.Matrix([[1.0 / a[0], 0.0, 0.0], [0.0, 1.0 / a[1], 0.0],
                                        [0.0, 0.0, 1.0 / a[2]]]) @ V.transpose()
                    Si = V @ ti.Matrix([[a[0] * a[0], 0.0, 0.0], [0.0, a[1] * a[1], 0.0],
                                        [0.0, 0.0, a[2] * a[2]]]) @ V.transpose()
            M_out[i] = Mi
            S_out[i] = Si

    def numpy(self, n: int) -> dict[str, np.ndarray]:
        """centre (n, 3), M (n, 3, 3), S (n, 3, 3), neighbours (n,) of the last :meth:`compute`."""
        return {"centre": self.centre.to_numpy()[:n], "M": self.M.to_numpy()[:n], "S": self.S.to_numpy()[:n],
                "neighbors": self.nbrs.to_numpy()[:n]}
