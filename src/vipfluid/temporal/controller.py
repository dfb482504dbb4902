"""Alg. 3 driven by Eq. 11: the frame clock, the PTPE window and the activation toggle.

Per frame (``Simulation.step`` for ``vip-tsp``)::

    adapt:  targets of last frame's inactive particles never finer than their level (l. 16)
    begin:  tau from the window; tau >= 0: every particle solved (l. 1-7, the plain vip frame);
            tau < 0: beta = exp(2 b tau), p_i from F_pim (Eq. 12-14), active set sampled (l. 8-9)
    solve:  PBF on the active set; the others move with the grid velocity (l. 10-15, pbf.py)
    end:    grids downsampled (l. 4-5, 13, 17), the frame's clock time pushed to the window
"""

import math

import taichi as ti

from ..solver.particles import COPY, MAX

from .config import TemporalConfig
from .grids import CoarseGrid
from .importance import activation_probability, cell_importance, importance, sample_active
from .ptpe import FrameRateWindow


@ti.kernel
def _k_copy_f32(n: ti.i32, src: ti.template(), dst: ti.template()):
    for i in range(n):
        dst[i] = src[i]


@ti.kernel
def _k_pause_splits(n: ti.i32, paused: ti.template(), level: ti.template(), target: ti.template()):
    for i in range(n):
        if paused[i] != 0:
            target[i] = ti.max(target[i], level[i])


@ti.kernel
def _k_mark_unsolved(n: ti.i32, active: ti.template(), paused: ti.template()):
    for i in range(n):
        paused[i] = 1 - ti.min(active[i], 1)


class FrameClock:
    """The time of one frame as the controller sees it: ``wall`` (measured) or ``model``
    (``TemporalConfig.clock_ms``, its timing noise seeded by the run's seed and the frame number);
    with the window of Eq. 11 over it."""

    def __init__(self, cfg: TemporalConfig, seed: int = 0):
        self.cfg, self.seed = cfg, int(seed)
        self.window = FrameRateWindow(cfg.window, cfg.ptpe_a, cfg.ptpe_b)

    def frame_ms(self, wall_ms: float, solved: int, total: int, frame: int = 0) -> float:
        """This frame's time: the wall time, or the model clock's for frame number ``frame``."""
        if self.cfg.clock == "wall":
            return float(wall_ms)
        return self.cfg.clock_ms(solved, total, frame, self.seed)

    def push(self, ms: float) -> None:
        self.window.push(max(ms, 1e-6))


class TemporalController:
    """Owns the coarse grids and the activation toggle of one simulation (method ``vip-tsp``)."""

    def __init__(self, cfg: TemporalConfig, particles, solver, adapt, table, lo, hi, seed: int,
                 frame_dt: float):
        self.cfg = cfg
        self.p, self.solver, self.adapt, self.table = particles, solver, adapt, table
        self.seed = int(seed)
        self.grid = CoarseGrid(lo, hi, cfg.grid, table.n_levels)
        solver.passive = self.grid
        solver.passive_no_inflow = bool(cfg.passive_no_inflow)
        share = float(cfg.grid_share)
        # the grid's share over one frame as a rate, so that a frame takes the same at any substep
        solver.passive_rate = math.inf if share >= 1.0 else -math.log1p(-share) / float(frame_dt)
        self.had_unsolved = False     # last frame left particles unsolved (restabilise)
        # Alg. 3 l. 16: "pause the splitting behaviour of i* for the next frame". The activation
        # toggle itself is cleared before the next frame's events (measure_density solves every
        # particle), so the frame's unsolved particles are marked in a field of their own; it
        # follows sort, split (children stay paused), merge (paused if either was) and compaction
        self.paused = particles.fields.new("tsp_paused", ti.i32, owner="temporal", split=COPY, merge=MAX, emit=0,
                                           reset=0)
        self.m_star = float(table.m_star)
        self.frame = 0
        self.last: dict = {"tau": math.inf, "beta": 1.0, "active_fraction": 1.0, "p_mean": 1.0}

    _GRID = ("msum", "psum", "V", "has", "mall", "pall", "Vall", "has_all", "Ek")

    def state_dict(self, arrays: dict) -> dict:
        """The frame counter (the sampling's seed), the last decision and the coarse grids the
        next frame's importance and the unsolved particles read (their pause marks are in the
        registry)."""
        from ..solver.particles import save_fields
        save_fields(arrays, "temporal.grid", self.grid, self._GRID)
        return {"frame": self.frame, "last": dict(self.last), "had_unsolved": bool(self.had_unsolved)}

    def load_state_dict(self, d: dict, arrays: dict) -> None:
        from ..solver.particles import load_fields
        load_fields(arrays, "temporal.grid", self.grid, self._GRID)
        self.frame, self.last = int(d["frame"]), dict(d["last"])
        self.had_unsolved = bool(d.get("had_unsolved", False))

    def carry_saliency(self, s_field, n: int) -> None:
        """s of this frame into the particles' carried scalar (it follows split and merge)."""
        if n:
            _k_copy_f32(n, s_field, self.adapt.carry)

    def pause_splits(self, target, n: int) -> None:
        """Alg. 3 l. 16: last frame's inactive particles do not split in this frame."""
        if n:
            _k_pause_splits(n, self.paused, self.p.level, target)

    def restabilise(self) -> int:
        """Before a frame: where the last one left particles unsolved, a position-only density
        projection (``PBFSolver.relax``, PBD pre-stabilisation) takes out the compression they
        gathered with no constraint of their own, so that solving them does not turn it into
        velocity (docs/decisions/temporal-passive-velocity.md). Returns its iterations."""
        if not (self.cfg.restabilise and self.had_unsolved and self.p.n):
            return 0
        # every particle's constraint, s_corr's displacement in it (an unsolved pair had no s_corr
        # either), on the pre-pass's lists where no event changed the set since
        self.solver.relax(self.cfg.restabilise_iterations, reuse=True)
        return int(self.solver.relax_iterations_run)

    def begin_frame(self, tau: float) -> dict:
        """Choose this frame's active set from tau (Eq. 11) and return tau, beta, p_mean."""
        cfg, n = self.cfg, self.p.n
        self.frame += 1
        if cfg.controller == "off" or not tau < 0 or n == 0:
            self.solver.set_active(None)
            self.last = {"tau": tau, "beta": 1.0, "active_fraction": 1.0, "p_mean": 1.0}
            return self.last
        b = math.exp(2.0 * cfg.ptpe_b * tau)                      # Alg. 3 l. 8
        d = self.p.numpy()
        s = self.adapt.carry.to_numpy()[:n]
        imp = cell_importance(self.grid.numpy(), cfg.eps_v, cfg.eps_e)
        F = importance(d["x"], d["level"], d["m"], s, self.m_star, self.grid, imp)
        p = activation_probability(F, b, cfg.importance_percentile)
        act = sample_active(p, self.seed, self.frame)            # Alg. 3 l. 9
        self.solver.set_active(act)
        self.last = {"tau": tau, "beta": b, "active_fraction": float(act.mean()), "p_mean": float(p.mean())}
        return self.last

    def end_frame(self) -> None:
        """Downsample the solved velocities and every particle's kinetic energy (l. 4-5, 13, 17),
        and mark this frame's unsolved particles for l. 16."""
        p = self.p
        self.had_unsolved = self.solver.n_inactive > 0
        if p.n:
            _k_mark_unsolved(p.n, self.solver.active, self.paused)
        self.grid.splat(p.n, p.x, p.v, p.m, p.level, self.solver.active, 1)
