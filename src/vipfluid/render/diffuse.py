"""Diffuse particles: spray, foam and bubbles (Ihmsen, Akinci, Akinci & Teschner 2012, "Unified
spray, foam and bubbles for particle-based fluids"). Visual only: generated from the liquid's
positions and velocities, advected on their own, drawn white by the renderer; they never feed back
into the liquid's mass or momentum.

Per liquid particle i, neighbours j within h_i = ``support_ratio`` r_i, W(d) = 1 - d / h_i:

- trapped air  I_ta = sum_j |v_ij| (1 - v^_ij . x^_ij) W          (fluid converging: air is trapped)
- wave crest   I_wc = sum_j (1 - n^_i . n^_j) W over j behind i (x_ji . n^_i < 0), for surface
               particles moving outwards (v^_i . n^_i >= 0.6); n_i = -sum_j x_ji W, normalised
- kinetic      I_k  = |v_i|^2 / 2 (per unit mass, so that every level counts alike)

each clamped to [0, 1] by Phi(I, tau_min, tau_max). Particle i emits
n_d = Phi_k (k_ta Phi_ta + k_wc Phi_wc) dt (r_i / r_min)^3 diffuse particles per frame (the volume
factor: a coarse particle stands for more liquid), rounded stochastically, sampled in the cylinder
of radius r_i along v_i (Ihmsen Eq. 8-9). Each is classified by its liquid neighbours: spray (< 6:
ballistic under gravity), foam (6..20: carried with the liquid's velocity, ages and dies), bubble
(> 20: buoyancy and drag towards the liquid velocity). Spray that lands becomes foam.

Deterministic: the random numbers of frame k come from ``numpy.random.default_rng([seed, k])``,
neighbour sums from a k-d tree's pair list summed with ``numpy.bincount`` (fixed order).
"""
from __future__ import annotations

import time

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

SPRAY, FOAM, BUBBLE = 0, 1, 2


class DiffuseConfig(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")

    support_ratio: float = Field(4.0, gt=0.0)      # neighbourhood h = ratio * r
    ta_range: tuple[float, float] = (2.0, 10.0)    # trapped-air potential clamp (m/s, summed)
    wc_range: tuple[float, float] = (2.0, 8.0)     # wave-crest potential clamp (dimensionless sum)
    ke_range: tuple[float, float] = (0.5, 4.0)     # kinetic energy per kg (J/kg)
    k_ta: float = Field(40.0, ge=0.0)             # diffuse particles per second per unit potential
    k_wc: float = Field(40.0, ge=0.0)
    lifetime: tuple[float, float] = (0.6, 1.6)     # lifetime range (s): foam ages, bubbles at half the rate
    buoyancy: float = Field(1.5, ge=0.0)           # k_b: bubble buoyancy in units of g
    drag: float = Field(0.5, ge=0.0, le=1.0)       # k_d: bubble velocity pulled to the liquid's per frame
    spray_max: int = Field(6, ge=0)                # < spray_max liquid neighbours: spray
    bubble_min: int = Field(20, ge=0)              # > bubble_min: bubble
    max_count: int = Field(200_000, ge=0)


class DiffuseParticles:
    """State of the diffuse particles of one run. ``step(x, v, r, dt)`` once per frame."""

    def __init__(self, config: DiffuseConfig | None = None, seed: int = 0, gravity=(0.0, -9.81, 0.0),
                 domain: tuple | None = None):
        self.cfg = config or DiffuseConfig()
        self.seed = int(seed)
        self.g = np.asarray(gravity, np.float64)
        self.domain = None if domain is None else (np.asarray(domain[0], float), np.asarray(domain[1], float))
        self.x = np.zeros((0, 3))
        self.v = np.zeros((0, 3))
        self.life = np.zeros(0)
        self.kind = np.zeros(0, np.int8)
        self.frame = 0
        self.last: dict = {"count": 0, "spray": 0, "foam": 0, "bubbles": 0, "emitted": 0, "ms": 0.0}

    @property
    def count(self) -> int:
        return int(self.x.shape[0])

    # ------------------------------------------------------------------------------------------
    def potentials(self, x: np.ndarray, v: np.ndarray, r: np.ndarray, tree=None):
        """(Phi_ta, Phi_wc, Phi_k) per liquid particle, each in [0, 1]."""
        from scipy.spatial import cKDTree
        c = self.cfg
        n = x.shape[0]
        h = c.support_ratio * r
        tree = tree or cKDTree(x)
        pairs = tree.query_pairs(float(h.max()), output_type="ndarray")
        i, j = np.concatenate([pairs[:, 0], pairs[:, 1]]), np.concatenate([pairs[:, 1], pairs[:, 0]])
        xij = x[i] - x[j]
        d = np.linalg.norm(xij, axis=1)
        keep = d < h[i]
        i, j, xij, d = i[keep], j[keep], xij[keep], d[keep]
        W = 1.0 - d / h[i]
        vij = v[i] - v[j]
        vn = np.linalg.norm(vij, axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            cos = np.where((vn > 1e-9) & (d > 1e-12), np.einsum("ij,ij->i", vij, xij) / (vn * d + 1e-30), 0.0)
        I_ta = np.bincount(i, vn * (1.0 - cos) * W, minlength=n)
        # normals (outwards): minus the weighted sum of offsets to the neighbours
        g = np.stack([np.bincount(i, -xij[:, k] * W, minlength=n) for k in range(3)], axis=1) * -1.0
        gn = np.linalg.norm(g, axis=1)
        nhat = g / np.maximum(gn, 1e-30)[:, None]
        surface = gn > 0.5 * r * 3.0      # offsets do not cancel: a free-surface particle
        xji_n = np.einsum("ij,ij->i", -xij, nhat[i])
        conv = (xji_n < 0) & surface[i] & surface[j]
        kap = np.bincount(i, np.where(conv, (1.0 - np.einsum("ij,ij->i", nhat[i], nhat[j])) * W, 0.0), minlength=n)
        speed = np.linalg.norm(v, axis=1)
        vhat_n = np.einsum("ij,ij->i", v, nhat) / np.maximum(speed, 1e-30)
        I_wc = np.where(surface & (vhat_n >= 0.6), kap, 0.0)
        I_k = 0.5 * speed * speed

        def phi(I, rng):
            lo, hi = rng
            return (np.minimum(I, hi) - np.minimum(I, lo)) / (hi - lo)
        return phi(I_ta, c.ta_range), phi(I_wc, c.wc_range), phi(I_k, c.ke_range)

    def step(self, x, v, r, dt: float = 1.0 / 60.0) -> dict:
        """Advect the diffuse particles over dt in the liquid (x, v, r: numpy, (n, 3), (n, 3), (n,)),
        then emit this frame's new ones. Returns (and keeps in ``last``) count, spray, foam, bubbles,
        emitted and ms."""
        from scipy.spatial import cKDTree
        t0 = time.perf_counter()
        c = self.cfg
        x = np.asarray(x, np.float64).reshape(-1, 3)
        v = np.asarray(v, np.float64).reshape(-1, 3)
        r = np.broadcast_to(np.asarray(r, np.float64), (x.shape[0],)).copy()
        rng = np.random.default_rng([self.seed, self.frame])
        self.frame += 1
        if x.shape[0] == 0:
            self.last = {"count": self.count, "spray": 0, "foam": 0, "bubbles": 0, "emitted": 0,
                         "ms": (time.perf_counter() - t0) * 1e3}
            return self.last
        tree = cKDTree(x)
        h = c.support_ratio * float(r.min())
        # ---- advect the existing ones
        if self.count:
            cnt, vf = self._liquid_at(tree, x, v, self.x, h)
            kind = np.where(cnt < c.spray_max, SPRAY, np.where(cnt > c.bubble_min, BUBBLE, FOAM)).astype(np.int8)
            sp, fo, bu = kind == SPRAY, kind == FOAM, kind == BUBBLE
            self.v[sp] += self.g * dt
            self.v[fo] = vf[fo]
            self.v[bu] += -c.buoyancy * self.g * dt + c.drag * (vf[bu] - self.v[bu])
            self.x += self.v * dt
            self.life[fo] -= dt
            self.life[bu] -= 0.5 * dt
            self.kind = kind
            alive = self.life > 0
            if self.domain is not None:
                lo, hi = self.domain
                below = self.x[:, 1] < lo[1]
                alive &= ~below
                self.x = np.clip(self.x, lo, hi)
            self._keep(alive)
        # ---- emit
        p_ta, p_wc, p_k = self.potentials(x, v, r, tree)
        nd = p_k * (c.k_ta * p_ta + c.k_wc * p_wc) * dt * (r / r.min()) ** 3
        k = np.floor(nd + rng.random(nd.shape[0])).astype(np.int64)
        src = np.repeat(np.arange(x.shape[0]), k)
        m = src.shape[0]
        if m:
            vi = v[src]
            s = np.linalg.norm(vi, axis=1, keepdims=True)
            vh = np.where(s > 1e-9, vi / np.maximum(s, 1e-30), np.array([0.0, 1.0, 0.0]))
            a = np.where(np.abs(vh[:, :1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
            e1 = np.cross(vh, a)
            e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
            e2 = np.cross(vh, e1)
            u = rng.random((m, 3))
            rad = r[src] * np.sqrt(u[:, 0])
            th = 2 * np.pi * u[:, 1]
            off = rad[:, None] * (np.cos(th)[:, None] * e1 + np.sin(th)[:, None] * e2)
            nx = x[src] + off + (u[:, 2] * s[:, 0] * dt)[:, None] * vh
            nv = off + vi
            life = c.lifetime[0] + (c.lifetime[1] - c.lifetime[0]) * rng.random(m)
            self.x = np.concatenate([self.x, nx])
            self.v = np.concatenate([self.v, nv])
            self.life = np.concatenate([self.life, life])
            self.kind = np.concatenate([self.kind, np.full(m, SPRAY, np.int8)])
        if self.count > c.max_count:          # drop the oldest
            keep = np.zeros(self.count, bool)
            keep[-c.max_count:] = True
            self._keep(keep)
        kinds = np.bincount(self.kind.astype(np.int64), minlength=3) if self.count else np.zeros(3, int)
        self.last = {"count": self.count, "spray": int(kinds[SPRAY]), "foam": int(kinds[FOAM]),
                     "bubbles": int(kinds[BUBBLE]), "emitted": int(m), "ms": (time.perf_counter() - t0) * 1e3}
        return self.last

    def _liquid_at(self, tree, x, v, q, h):
        """Liquid neighbour count and kernel-averaged liquid velocity at the points q."""
        from scipy.spatial import cKDTree
        qt = cKDTree(q)
        sd = qt.sparse_distance_matrix(tree, h, output_type="ndarray")
        a, b, d = sd["i"], sd["j"], sd["v"]
        w = 1.0 - d / h
        cnt = np.bincount(a, minlength=q.shape[0])
        ws = np.bincount(a, w, minlength=q.shape[0])
        vf = np.stack([np.bincount(a, w * v[b, k], minlength=q.shape[0]) for k in range(3)], axis=1)
        vf /= np.maximum(ws, 1e-30)[:, None]
        return cnt, vf

    def _keep(self, mask) -> None:
        self.x, self.v, self.life, self.kind = self.x[mask], self.v[mask], self.life[mask], self.kind[mask]

    def state(self) -> dict:
        return {"x": self.x.astype(np.float32), "kind": self.kind.astype(np.int32)}
