"""Static solid boundaries: the domain box, planes and axis-aligned boxes.

Two roles, both per particle:

* a density contribution ρ0 Φ(d, h) from every solid within the support (analytic integral of
  the poly6 kernel over the solid half-space, see ``kernels.wall_fraction``), with its
  gradient, so that particles next to a wall reach rest density instead of being sucked into
  it (docs/decisions/boundary-density.md);
* a hard projection out of every solid, to a tiny per-particle offset inside the fluid side
  (docs/pitfalls.md: without the offset particles clamped into a corner land on one point).
"""

import numpy as np
import taichi as ti

from .kernels import cubic_wall_fraction_grad_ti, cubic_wall_fraction_ti, wall_fraction_ti

MAX_PLANES = 64
MAX_BOXES = 64


@ti.data_oriented
class Boundary:
    def __init__(self, domain_lo, domain_hi, planes=(), boxes=()):
        """``planes``: (point, normal) with the normal pointing into the fluid;
        ``boxes``: (min, max) solid boxes. The domain box contributes its 6 inner walls."""
        pl = []
        for a in range(3):
            n = np.zeros(3); n[a] = 1.0
            pl.append((n, float(domain_lo[a])))
            pl.append((-n, -float(domain_hi[a])))
        for p, n in planes:
            n = np.asarray(n, dtype=np.float64); n = n / np.linalg.norm(n)
            pl.append((n, float(np.dot(n, p))))
        if len(pl) > MAX_PLANES or len(boxes) > MAX_BOXES:
            raise ValueError(f"at most {MAX_PLANES - 6} planes and {MAX_BOXES} boxes are supported")
        self.n_planes = len(pl)
        self.n_boxes = len(boxes)
        self.plane = ti.Vector.field(4, ti.f32, MAX_PLANES)
        self.box_lo = ti.Vector.field(3, ti.f32, MAX_BOXES)
        self.box_hi = ti.Vector.field(3, ti.f32, MAX_BOXES)
        a = np.zeros((MAX_PLANES, 4), np.float32)
        for k, (n, c) in enumerate(pl):
            a[k, :3], a[k, 3] = n, c
        self.plane.from_numpy(a)
        lo = np.zeros((MAX_BOXES, 3), np.float32); hi = np.zeros((MAX_BOXES, 3), np.float32)
        span = float(np.max(np.subtract(domain_hi, domain_lo)))
        for k, (bl, bh) in enumerate(boxes):
            # a box standing on a domain wall (a pillar on the floor) reaches through it, so its
            # face on the wall is never the "nearest face" a particle is pushed out through: a
            # particle squeezed into the floor-pillar junction would go through the floor and
            # the floor would push it back into the pillar
            bl, bh = np.array(bl, np.float64), np.array(bh, np.float64)
            bl[bl <= np.asarray(domain_lo) + 1e-9] -= span
            bh[bh >= np.asarray(domain_hi) - 1e-9] += span
            lo[k], hi[k] = bl, bh
        self.box_lo.from_numpy(lo); self.box_hi.from_numpy(hi)
        self.domain_lo = np.asarray(domain_lo, np.float64)
        self.domain_hi = np.asarray(domain_hi, np.float64)
        self.boxes = [(np.asarray(l, float), np.asarray(h, float)) for l, h in boxes]
        self.planes = pl[6:]

    @ti.func
    def _box_sdf(self, k, x):
        """Signed distance to solid box k (> 0 outside) and its outward unit gradient."""
        c = 0.5 * (self.box_lo[k] + self.box_hi[k])
        e = 0.5 * (self.box_hi[k] - self.box_lo[k])
        p = x - c
        q = ti.abs(p) - e
        outside = ti.max(q, 0.0)
        dist = outside.norm()
        grad = ti.Vector([0.0, 0.0, 0.0])
        if dist > 1e-12:
            grad = outside / dist
            for a in ti.static(range(3)):
                if p[a] < 0:
                    grad[a] = -grad[a]
        else:
            # inside: the nearest face
            a = 0
            if q[1] > q[a]:
                a = 1
            if q[2] > q[a]:
                a = 2
            dist = q[a]
            grad[a] = 1.0 if p[a] >= 0 else -1.0
        return dist, grad

    @ti.func
    def density(self, x, h: ti.f32, rho0: ti.f32, n_planes: ti.i32, n_boxes: ti.i32):
        """ρ_b(x) = ρ0 Σ_solids Φ(d, h) and ∇ρ_b (kg/m^3, kg/m^4), Φ of the cubic density kernel."""
        rho = 0.0
        grad = ti.Vector([0.0, 0.0, 0.0])
        for k in range(n_planes):
            pl = self.plane[k]
            n = ti.Vector([pl[0], pl[1], pl[2]])
            d = n.dot(x) - pl[3]
            if d < h:
                rho += rho0 * cubic_wall_fraction_ti(d, h)
                grad += rho0 * cubic_wall_fraction_grad_ti(d, h) * n
        for k in range(n_boxes):
            d, n = self._box_sdf(k, x)
            if d < h:
                rho += rho0 * cubic_wall_fraction_ti(d, h)
                grad += rho0 * cubic_wall_fraction_grad_ti(d, h) * n
        return rho, grad

    @ti.func
    def _solid(self, k, x, n_planes: ti.i32):
        """(signed distance, outward normal) of solid k at x: planes first, then boxes."""
        n = ti.Vector([0.0, 0.0, 0.0])
        d = 0.0
        if k < n_planes:
            pl = self.plane[k]
            n = ti.Vector([pl[0], pl[1], pl[2]])
            d = n.dot(x) - pl[3]
        else:
            d, n = self._box_sdf(k - n_planes, x)
        return d, n

    @ti.func
    def friction(self, x, v, h: ti.f32, k_dt: ti.f32, down, n_planes: ti.i32, n_boxes: ti.i32):
        """Bed friction: damp the tangential velocity over floors, v_t *= exp(-k dt c f).

        c = min(2 Φ(d, h), 1) is the solid's share of the support (1 on the wall, 0 at distance
        h) and f = max(-n · ĝ, 0) how much the solid is a floor (1 for a floor, 0 for a wall or a
        ceiling); ``down`` is ĝ. It stands for the bed resistance that retards a dam-break surge
        tip (Dressler 1952); walls stay free-slip so fluid does not cling to them
        (docs/decisions/wall-friction.md). k_dt = k * dt."""
        for k in range(n_planes + n_boxes):
            d, n = self._solid(k, x, n_planes)
            f = ti.max(-n.dot(down), 0.0)
            if d < h and f > 0.0:
                c = ti.min(2.0 * wall_fraction_ti(d, h), 1.0)
                vn = v.dot(n)
                vt = v - vn * n
                v = vn * n + vt * ti.exp(-k_dt * c * f)
        return v

    @ti.func
    def no_inflow(self, x, v, h: ti.f32, n_planes: ti.i32, n_boxes: ti.i32):
        """v without its component into any solid closer than h (the no-penetration condition
        of a grid velocity: an unsolved particle's, Alg. 3 l. 15, docs/decisions/temporal-no-inflow.md)."""
        for k in range(n_planes + n_boxes):
            d, n = self._solid(k, x, n_planes)
            vn = v.dot(n)
            if d < h and vn < 0.0:
                v -= vn * n
        return v

    @ti.func
    def project(self, x, eps: ti.f32, n_planes: ti.i32, n_boxes: ti.i32):
        """Move x out of every solid to at least ``eps`` on the fluid side."""
        for k in range(n_boxes):
            d, n = self._box_sdf(k, x)
            if d < eps:
                x += (eps - d) * n
        for k in range(n_planes):
            pl = self.plane[k]
            n = ti.Vector([pl[0], pl[1], pl[2]])
            d = n.dot(x) - pl[3]
            if d < eps:
                x += (eps - d) * n
        return x

    # host-side check used by tests and the run summary
    def outside(self, x: np.ndarray, tol: float = 1e-6) -> np.ndarray:
        """Boolean mask of particles outside the fluid region (domain minus solids)."""
        bad = np.any(x < self.domain_lo - tol, axis=1) | np.any(x > self.domain_hi + tol, axis=1)
        for lo, hi in self.boxes:
            bad |= np.all((x > lo + tol) & (x < hi - tol), axis=1)
        for n, c in self.planes:
            bad |= x @ n - c < -tol
        return bad
