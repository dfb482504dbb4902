"""The spatio-temporal saliency model (paper Sec. 3.2): per particle f_a, f_m, f_T, F, s and the
target level l, from the previous frame's G-buffer, the gaze and the particle state.

The host step reads like the paper::

    spatial (Eq. 3-5, 8) -> temporal (Eq. 6-7) -> combine (Eq. 1-2) -> normalise -> level (Eq. 9)
"""
from __future__ import annotations  # no Taichi kernels in this module

import math
import time

import numpy as np
import taichi as ti

from .. import backend
from ..solver.grid import NeighborGrid
from ..timing import ms_since
from . import kernels as K
from .config import SaliencyConfig
from .terms import HIST_BINS, absolute_scale, fovea_mar_deg, mar_floor_deg, percentile_from_hist

MAX_LEVELS = 8


@ti.data_oriented
class SaliencyModel:
    """Saliency of up to ``capacity`` particles in the domain [lo, hi] (m).

    ``SaliencyModel(config, capacity, lo, hi, table)``: ``table`` is the run's
    :class:`~vipfluid.solver.particles.LevelTable` (its finest r*, h* set the default length
    units; its coarsest h sizes the f_T neighbour grid). Taichi must be initialised.

    Output fields (f32 unless noted, first ``n`` live, aligned with the particle arrays):
    ``s`` (saliency in [0, 1]), ``f_a``, ``f_m``, ``f_T`` (the terms, for visualisation),
    ``F`` (Eq. 1), ``gamma_d`` (Eq. 4; 1e30 behind the eye), ``thickness`` (Eq. 8 d_i, m),
    ``f_T_raw`` (Eq. 6 before the trim γ) and ``level`` (i32 target level, Eq. 9).
    The running normalisation scale persists between frames (:meth:`reset` clears it).
    """

    def __init__(self, config: SaliencyConfig | None, capacity: int, lo, hi, table):
        self.cfg = config or SaliencyConfig()
        self.capacity = int(capacity)
        self.table = table
        c = self.capacity
        f32 = ti.f32
        self.s = ti.field(f32, c)
        self.f_a = ti.field(f32, c)
        self.f_m = ti.field(f32, c)
        self.f_T = ti.field(f32, c)
        self.f_T_raw = ti.field(f32, c)
        self.F = ti.field(f32, c)
        self.gamma_d = ti.field(f32, c)
        self.thickness = ti.field(f32, c)
        self.level = ti.field(ti.i32, c)
        self._alive = ti.field(ti.i32, c)
        self._cam = ti.Vector.field(3, f32, 6)
        self._gaze = ti.Vector.field(3, f32, 2)
        self._no_depth = ti.field(f32, (1, 1))
        self._no_normal = ti.Vector.field(3, f32, (1, 1))
        self._fmax_bits = ti.field(ti.i32, ())
        self._bad = ti.field(ti.i32, ())
        self._hist = ti.field(ti.i32, HIST_BINS)
        nb = (c + K.RED_BLOCK - 1) // K.RED_BLOCK
        self._blocks = ti.Vector.field(4, f32, nb)
        self._minmax = ti.field(ti.i32, 2)
        self._level_hist = ti.field(ti.i32, MAX_LEVELS)
        # f_T needs neighbours within support * h_i <= support * h_max: a grid of its own, only
        # sorted, never asked for neighbour lists (max_neighbors 1 keeps its list field small).
        self.grid = NeighborGrid(lo, hi, self._grid_support(table.n_levels - 1), c, 1, reach=2,
                                 min_cell_size=self._grid_support(0))
        K._kernel_fill_i32(c, 1, self._alive)
        self.length = self.cfg.temporal_length or float(table.support(0))
        self.thickness_unit = self.cfg.thickness_unit or float(table.r_star)
        self.scale: float | None = None
        self.term_scales: dict[str, float | None] = {}
        self.timings: dict[str, float] = {}
        self.last_stats: dict = {}

    def _grid_support(self, level: int) -> float:
        return self.cfg.gradient_support * float(self.table.support(level)) * (1.0 + 1e-5)

    def set_level_range(self, lo: int, hi: int) -> None:
        """Tell the f_T grid the coarsest level present, so its cells fit the largest support
        (cells grow only by reallocation, which recompiles the grid kernels once)."""
        self.grid.set_cell_size(self._grid_support(int(hi)))

    def state_dict(self) -> dict:
        """The running normalisation, the last statistics and the f_T grid's cells."""
        return {"scale": self.scale, "term_scales": dict(self.term_scales), "last_stats": dict(self.last_stats),
                "grid_support": self.grid.support}

    def load_state_dict(self, d: dict) -> None:
        self.scale = d["scale"]
        self.term_scales = dict(d["term_scales"])
        self.last_stats = dict(d["last_stats"])
        self.grid.set_cell_size(d["grid_support"])

    def reset(self) -> None:
        """Forget the running normalisation scales (e.g. at a scene cut)."""
        self.scale = None
        self.term_scales = {}

    # ------------------------------------------------------------------------------------------
    def compute(self, particles, n: int, rho_field, gbuffer, camera, gaze_sample, view_eye=None,
                lead: float = 0.0) -> dict:
        """Fill ``s``, ``f_a``, ``f_m``, ``f_T``, ``level`` (and the other output fields) for the
        first ``n`` particles; return the frame's statistics (:meth:`stats`).

        particles: :class:`~vipfluid.solver.particles.Particles` (x, v, m, r, h fields);
        rho_field: f32 field of particle densities (kg/m^3) aligned with ``particles``;
        gbuffer: the renderer's :class:`~vipfluid.render.GBuffer` of the previous frame (depth
        Φ_z, normal Φ_n), rendered with ``camera`` from ``view_eye``; None on the first frame
        (then f_m = 0 and d_i = 0); camera: :class:`~vipfluid.render.Camera` (image plane Π);
        gaze_sample: :class:`~vipfluid.gaze.GazeSample` (eye p_v, direction g);
        view_eye: (3,) eye of the G-buffer (default ``camera.eye``; the left eye in stereo);
        lead: seconds ahead at which f_a also reads the gaze (x + v lead; 0: x only).
        """
        cfg = self.cfg
        n = int(n)
        if n > self.capacity:
            raise ValueError(f"n: {n} particles exceed the saliency capacity {self.capacity}")
        T = {}
        t0 = time.perf_counter()
        self._cam.from_numpy(camera.uniforms(None if view_eye is None else np.asarray(view_eye, np.float64)))
        self._gaze.from_numpy(np.stack([gaze_sample.eye, gaze_sample.direction]).astype(np.float32))
        plane = cfg.image_plane_distance or float(np.linalg.norm(np.subtract(camera.look_at, camera.eye)))
        floor_deg = mar_floor_deg(camera.focal_px if cfg.display_limited else None, cfg.mar0_deg)
        e_log = 3.0 / cfg.n_levels if cfg.acuity == "level" else 0.0
        occlusion = 0.5 / self.thickness_unit if cfg.manifold_occlusion else 0.0    # f_m *= exp(-d / 2 unit)
        if cfg.acuity in ("fovea", "level"):     # e = 1 over the foveated area (saliency-absolute.md)
            floor_deg = max(floor_deg, fovea_mar_deg(cfg.mar0_deg, cfg.mar_slope, cfg.fovea_deg))
        if gbuffer is not None:
            shape = tuple(gbuffer.depth.shape)
            if shape != (camera.height, camera.width):
                raise ValueError(f"gbuffer: shape {shape} does not match the camera's {(camera.height, camera.width)}")
            depth, normal, has = gbuffer.depth, gbuffer.normal, 1
        else:
            depth, normal, has = self._no_depth, self._no_normal, 0
        if n > 0:
            K._kernel_spatial(n, cfg.mar0_deg, cfg.mar_slope, floor_deg, plane, cfg.manifold_radius,
                              cfg.manifold_max_px, has, float(lead), e_log, occlusion, self._cam, self._gaze,
                              particles.x, particles.v, particles.r, depth, normal, self.f_a, self.f_m,
                              self.thickness, self.gamma_d)
        T["spatial"] = _ms(t0)

        t0 = time.perf_counter()
        if n > 0:
            g = self.grid
            # a stable sort only for CPU determinism; on GPUs its serial scatter would dominate
            g.sort(particles.x, self._alive, n, stable=backend.current() in (None, "cpu"))
            o = g.origin.astype(np.float32)
            nx, ny, nz = g.dims
            rho_floor = float(self.table.rest_density) if cfg.density_term == "compression" else 0.0
            # Eq. 6's velocity term: over one frame (weight t, no speed in the denominator) or
            # relative to the particle's speed (weight h*, denominator |v| + ε_v)
            frame = cfg.velocity_term == "frame"
            v_w, v_rel, v_eps = ((cfg.velocity_time, 0.0, 1.0) if frame else (self.length, 1.0, cfg.eps_v))
            K._kernel_temporal(n, cfg.gradient_support, cfg.eps_rho, v_w, v_rel, v_eps, rho_floor, self.length,
                               self.thickness_unit, cfg.gamma_floor, g.reach, o[0], o[1], o[2], 1.0 / g.cell_size,
                               nx, ny, nz, particles.x, particles.v, particles.m, rho_field, particles.h,
                               self.thickness, g.start, g.order, self.f_T_raw, self.f_T)
        T["temporal"] = _ms(t0)

        t0 = time.perf_counter()
        w_s, w_t, w_m = 1.0 - cfg.alpha, cfg.alpha, 1.0
        if cfg.term_balance == "fixed":
            w_t, w_m = w_t / cfg.temporal_scale, 1.0 / cfg.manifold_scale
        elif cfg.term_balance == "per_term":
            s_s, s_t = self._term_scale("S", n, 1.0, 0.0), self._term_scale("T", n, 0.0, 1.0)
            w_s = w_s / s_s if s_s > 0 else 0.0
            w_t = w_t / s_t if s_t > 0 else 0.0
        fmax = self._combine(n, w_s, w_t, w_m)
        frame_scale = self._frame_scale(n, fmax)
        scale = self._update_scale(frame_scale)
        if n > 0:
            K._kernel_normalise(n, 1.0 / scale, cfg.n_levels, self.F, self.s, self.level)
        T["normalise"] = _ms(t0)
        t0 = time.perf_counter()
        st = self.stats(n)
        st.update(scale=scale, frame_scale=frame_scale, F_max=fmax, nonfinite=int(self._bad[None]),
                  w_s=w_s, w_t=w_t)
        T["stats"] = _ms(t0)
        self.timings = T
        self.last_stats = st
        return st

    def _combine(self, n: int, w_s: float, w_t: float, w_m: float = 1.0) -> float:
        """F = w_s (f_a + w_m f_m) + w_t f_T into ``F`` (Eq. 1-2 with the weights of compute); returns max F."""
        self._fmax_bits[None] = 0
        self._bad[None] = 0
        if n == 0:
            return 0.0
        K._kernel_combine(n, w_s, w_m, w_t, self.f_a, self.f_m, self.f_T, self.F, self._fmax_bits, self._bad)
        return float(np.int32(self._fmax_bits[None]).view(np.float32))

    def _term_scale(self, term: str, n: int, w_s: float, w_t: float) -> float:
        """Running ``percentile`` of one term (f_S or f_T) over the live particles, smoothed like
        the overall scale; the maximum where the percentile is 0 (a term that is sparse), 0 where
        the term vanishes everywhere (it then gets no weight)."""
        fmax = self._combine(n, w_s, w_t)
        q = self._frame_scale(n, fmax, "running_percentile")
        frame = q if q > 0 else fmax
        old = self.term_scales.get(term)
        self.term_scales[term] = frame if old is None or not old > 0 else \
            (1.0 - self.cfg.smoothing) * old + self.cfg.smoothing * frame
        return self.term_scales[term]

    def _frame_scale(self, n: int, fmax: float, normalisation: str | None = None) -> float:
        """This frame's normaliser: the configured quantile of F (log histogram, terms.py)."""
        cfg = self.cfg
        mode = normalisation or cfg.normalisation
        if mode == "fixed":
            return float(cfg.fixed_scale)
        if mode == "absolute":
            return absolute_scale(cfg.alpha)
        if n == 0 or not fmax > 0.0:
            return 0.0
        if cfg.percentile >= 1.0:
            return fmax
        K._kernel_hist(n, fmax, self.F, self._hist)
        return percentile_from_hist(self._hist.to_numpy(), fmax, cfg.percentile)

    def _update_scale(self, frame_scale: float) -> float:
        """Running scale S: exponential moving average (weight ``smoothing`` for this frame),
        floored so that a fluid with no feature at all maps to s = 0, not 0/0."""
        cfg = self.cfg
        # fixed and absolute scales have no memory; a running one starts at this frame's
        if cfg.normalisation in ("fixed", "absolute") or self.scale is None or not math.isfinite(self.scale):
            self.scale = frame_scale
        else:
            self.scale = (1.0 - cfg.smoothing) * self.scale + cfg.smoothing * frame_scale
        self.scale = max(self.scale, 1e-12)
        return self.scale

    # ------------------------------------------------------------------------------------------
    def stats(self, n: int) -> dict:
        """Statistics of the last :meth:`compute`: ``s_mean``, ``s_min``, ``s_max``, means of
        ``f_a``, ``f_m``, ``f_T`` and ``level_hist`` (list of N counts, level 0 = finest)."""
        N = self.cfg.n_levels
        if n == 0:
            return {"n": 0, "s_mean": 0.0, "s_min": 0.0, "s_max": 0.0, "f_a_mean": 0.0, "f_m_mean": 0.0,
                    "f_T_mean": 0.0, "level_hist": [0] * N}
        nb = (n + K.RED_BLOCK - 1) // K.RED_BLOCK
        self._minmax.from_numpy(np.array([0x7F7FFFFF, 0], np.int32))
        self._level_hist.fill(0)
        K._kernel_stats(n, nb, self.s, self.f_a, self.f_m, self.f_T, self.level,
                        self._blocks, self._minmax, self._level_hist)
        sums = self._blocks.to_numpy()[:nb].astype(np.float64).sum(axis=0)
        mm = self._minmax.to_numpy().view(np.float32)
        return {"n": n, "s_mean": float(sums[0] / n), "s_min": float(mm[0]), "s_max": float(mm[1]),
                "f_a_mean": float(sums[1] / n), "f_m_mean": float(sums[2] / n), "f_T_mean": float(sums[3] / n),
                "level_hist": [int(c) for c in self._level_hist.to_numpy()[:N]]}

    def numpy(self, n: int) -> dict[str, np.ndarray]:
        """Copies of the first n entries of every output field."""
        return {k: getattr(self, k).to_numpy()[:n] for k in
                ("s", "f_a", "f_m", "f_T", "f_T_raw", "F", "gamma_d", "thickness", "level")}


_ms = ms_since   # the one timer helper (vipfluid.timing)
