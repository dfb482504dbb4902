"""Position Based Fluids (Macklin & Müller 2013, ref. [18]) with per-particle mass and support.

One substep (conventions 5, docs/conventions.md: the host step reads like the paper's Algorithm 1)::

    predict()                      v += dt g ; x* = x + dt v           (Alg. 1, l. 2-3)
    sort_and_find_neighbours()     counting sort, reorder, lists       (l. 5-7)
    while iter < max and (iter < min or err > tol):                    (l. 8-19)
        lambda_()                  ρ_i, C_i = max(ρ_i/ρ0 - 1, 0), λ_i
        delta()                    Δx_i with s_corr, boundary term
        apply()                    x* += Δx, project out of solids
    velocity()                     v = (x* - x)/dt                     (l. 21)
    vorticity_and_xsph()           confinement + XSPH viscosity        (l. 22)
    x = x*                                                             (l. 23)

Mixed masses: the constraint C_i = ρ_i/ρ0 - 1 - δ_i with ρ_i = Σ_j m_j W(x_ij, h_ij) + ρ_b(x_i)
(W the cubic spline, h_ij = h_i^0.7 h_j^0.3: kernels.py) is projected with inverse-mass weights
(PBD), each constraint with its own gradients ∇_j C_i = -m_j ∇W(x_ij, h_ij)/ρ0, which gives

    λ_i  = -C_i / ( (|Σ_j m_j ∇W_ij + ∇ρ_b|^2 / m_i + Σ_j m_j |∇W_ij|^2) / ρ0^2 + ε_i )
    Δx_i = (1/ρ0) Σ_j [ (m_j/m_i) λ_i ∇W_ij + λ_j ∇W_ji' + 2 m_j/(m_i+m_j) s_ij ∇W^s_ij ]
           + λ_i ∇ρ_b / (ρ0 m_i)

(∇W_ji' = ∇_i W(x_ij, h_ji), ∇W^s the mean of both), which conserves linear momentum exactly and
reduces to the paper's form for equal masses (docs/decisions/pbf-mixed-mass.md,
docs/decisions/density-kernel.md). δ_i is the density offset of an adaptivity event
(``rho_off``): right after a split or merge every particle reads the constraint it read before
it, and δ_i decays over ``blend_time`` (docs/decisions/adaptivity-blending.md).
"""

import math
import time
from dataclasses import dataclass

import numpy as np
import taichi as ti

from ..config import SolverConfig
from ..timing import ms_since
from .boundary import Boundary
from .forces import DEFAULT_FORCES, NonPressureForce, vec3
from .grid import NeighborGrid, cell_size_for
from .level_lists import LevelLists
from .kernels import (CUBIC, PAIR_EXP, density_pair_ih_q, density_terms_ti, inv_pair_support, pair_terms_ti,
                      spiky_grad_np)
from .particles import COPY, IGNORE, KEEP, MASS, LevelTable, Particles

RED_BLOCK = 1024
MAX_SINKS = 32
# the coarsest level present becomes the neighbour grid's wide support (cells of the next
# level's) when it holds at most this share of the particles (set_level_range; NOTES.md §17)
WIDE_FRACTION = 0.05
MAX_DISC = 8192
# Alg. 3 l. 15: a grid cell's velocity counts fully for an unsolved particle once the cell holds this
# many of its level's particle masses of solved particles (temporal/grids.py sample_confident)
PASSIVE_MIN_SAMPLES = 4.0
# The reactions unsolved particles take from their solved neighbours (vip-tsp) are summed on the
# CPU as 64-bit fixed point, units of 2^-36 m (or m/s): integer sums do not depend on the order
# the threads add them in, float atomics do, so a run's bits would (tests/test_state.py). The
# range, 1.3e8, is far beyond any finite step; the resolution 1.5e-11. Other backends add floats.
REACT_SCALE = float(2 ** 36)


@dataclass
class SubstepStats:
    dt: float
    iterations: int
    density_error: float      # mean over particles of max(ρ/ρ0 - 1, 0), at the last λ pass
    density_error_max: float
    max_neighbors: int
    removed: int


def rest_denominator(table: LevelTable, level: int = 0) -> float:
    """Σ_k |∇_k C_i|^2 (our mass-weighted form) for a particle inside a rest lattice.

    Used to scale the constraint relaxation ε and s_corr to the units (docs/pitfalls.md: s_corr's k
    must be scaled; here k is relative to the λ of a unit compression)."""
    dx = float(table.spacing(level)); h = float(table.support(level)); m = float(table.mass(level))
    k = int(np.ceil(h / dx)) + 1
    g = np.arange(-k, k + 1) * dx
    p = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    p = p[np.linalg.norm(p, axis=1) > 0]
    gw = spiky_grad_np(-p, h)  # ∇_i W(x_i - x_j) with x_i = 0
    s = m * np.sum(gw * gw) + np.sum((m * gw.sum(0)) ** 2) / m
    return s / table.rest_density**2


@ti.data_oriented
class PBFSolver:
    """Owns its scratch (conventions 3); reads and writes a :class:`Particles` store."""

    def __init__(self, particles: Particles, boundary: Boundary, table: LevelTable, cfg: SolverConfig,
                 sinks=(), stable_sort: bool = True, level_range: tuple[int, int] | None = None):
        """``level_range`` (finest, coarsest): the levels that may ever exist in this run; the
        neighbour grid is allocated for the finest one's support (default: all levels)."""
        self.p = particles
        self.b = boundary
        self.table = table
        self.cfg = cfg
        self.stable_sort = stable_sort
        # callables (order_field, n) run after each spatial sort, for per-particle state kept
        # outside ``particles.fields`` (a registered field is moved by the sort itself)
        self.reorder_hooks = []
        self.profile = False          # per-phase timers (benchmarks/solver.py)
        self.timers: dict[str, float] = {}
        self._t = 0.0
        c = particles.capacity
        self.xp = ti.Vector.field(3, ti.f32, c)     # predicted position x*
        self.dx = ti.Vector.field(3, ti.f32, c)
        self._fixed_react = ti.lang.impl.current_cfg().arch in (ti.x64, ti.arm64)
        self.react = ti.Vector.field(3, ti.i64 if self._fixed_react else ti.f32, c)   # see REACT_SCALE
        self.lam = ti.field(ti.f32, c)
        self.rho = ti.field(ti.f32, c)
        self.err = ti.field(ti.f32, c)
        # density offset δ_i of the last adaptivity event (relative to ρ0; decays, see module doc)
        self.rho_off = ti.field(ti.f32, c)
        self.blend_time = 0.1         # s: δ decays as exp(-t / blend_time)
        # extra XSPH coefficient of particles just made by an event (decays like δ): their
        # velocity blends into their neighbours' while they settle (Orthmann & Kolb 2012)
        self.xsph_boost = ti.field(ti.f32, c)
        self.xsph_e = ti.field(ti.f32, c)            # this substep's XSPH blend of each particle
        self.omega = ti.Vector.field(3, ti.f32, c)
        self.wabs = ti.field(ti.f32, c)             # |ω| of the last substep (moves with the sort)
        self.v2 = ti.Vector.field(3, ti.f32, c)
        self.alive = ti.field(ti.i32, c)
        # Alg. 3: particles with active[i] == 0 are not solved this frame; they move with the
        # velocity of ``passive`` (the temporal grids) and neighbours see them as they are
        self.active = ti.field(ti.i32, c)
        self.active.fill(1)
        self.n_inactive = 0           # host count of inactive particles (0: plain PBF)
        # the particles' epoch at the last neighbour-list build, if every particle got a list then
        # (measure_density(reuse=True) takes those lists instead of building again)
        self._lists_epoch = None
        self.reused_lists = 0         # measure_density calls served by the last lists (tests, benchmarks)
        # an adaptivity event's blend waiting for the next density pass at x (defer_blend): the
        # reference field, the since-change field and the XSPH boost of the new particles
        self._pending_blend = None
        self.deferred_blends = 0      # blends completed inside a substep (tests, benchmarks)
        self.passive = None           # object with splat(n, ...) and a ti.func sample_confident(x, level, m_min)
        self.passive_no_inflow = True  # TemporalConfig.passive_no_inflow (compiled into _k_passive)
        self.passive_rate = math.inf   # per second: the grid's share in a substep is 1 - exp(-rate dt)
        # h_i^a and h_i^-a of the pair support h_ij = h_i^(1-a) h_j^a (kernels.PAIR_EXP), per
        # particle after each sort: a pair needs two products, not a pow (benchmarks/NOTES.md §8)
        self.hq = ti.field(ti.f32, c)
        self.ihq = ti.field(ti.f32, c)
        # the solver's per-particle fields in the particles' one registry (particles.py), which
        # the sort, the split/merge compaction and emission walk (docs/decisions/field-registry.md).
        # x* is rewritten by every predict, but the sort runs between predict and solve;
        # the activation toggle is set each frame before the solve, and events run with every
        # particle solved (measure_density clears it): a child is solved, a merge keeps the owner's
        reg = particles.fields
        # (x* is not saved in a state: every predict writes it before it is read)
        reg.add("xp", self.xp, "solver", split=IGNORE, merge=IGNORE, emit=IGNORE, saved=False)
        reg.add("active", self.active, "solver", split=1, merge=KEEP, emit=1, reset=1)
        # solver state of a particle: children inherit it, a merge takes the mass-weighted
        # mean, and an emitted particle starts at 0 (its slot may hold a removed particle's),
        # as do all particles when they are replaced (clear_particle_state)
        for name in ("rho_off", "wabs", "xsph_boost"):
            reg.add(name, getattr(self, name), "solver", split=COPY, merge=MASS, emit=0, reset=0)
        nb = (c + RED_BLOCK - 1) // RED_BLOCK
        self._red_a = ti.field(ti.f32, nb); self._red_b = ti.field(ti.f32, nb)
        # sinks
        if len(sinks) > MAX_SINKS:
            raise ValueError(f"at most {MAX_SINKS} sinks are supported")
        self.n_sinks = len(sinks)
        self.sink_lo = ti.Vector.field(3, ti.f32, MAX_SINKS); self.sink_hi = ti.Vector.field(3, ti.f32, MAX_SINKS)
        lo = np.zeros((MAX_SINKS, 3), np.float32); hi = np.zeros((MAX_SINKS, 3), np.float32)
        for k, (a, bb) in enumerate(sinks):
            lo[k], hi[k] = a, bb
        self.sink_lo.from_numpy(lo); self.sink_hi.from_numpy(hi)
        # emitter disc
        self.disc = ti.Vector.field(3, ti.f32, MAX_DISC)
        # unit scales (level 0 reference)
        self.h0 = float(table.support(0))
        self.s_ref0 = rest_denominator(table, 0)
        self.lam_ref0 = 1.0 / self.s_ref0
        lo_l, hi_l = level_range or (0, table.n_levels - 1)
        h_max = float(table.support(hi_l))
        # one guard cell more than the reach: a sparse coarsest level is served as the grid's
        # wide support (set_level_range), its neighbours scanning one more cell each side
        self.grid = NeighborGrid(boundary.domain_lo, boundary.domain_hi, cell_size_for(h_max), c, cfg.max_neighbors,
                                 min_cell_size=cell_size_for(float(table.support(lo_l))), guard=3)
        self.levels_present = (lo_l, hi_l)
        self._alloc_lo = lo_l
        # one grid per level for the lists of a run whose levels may mix (level_lists.py, NOTES.md
        # §21), used while one level is present too: an adaptive solver compiles one list build
        # (docs/decisions/test-suite-time.md); a one-level method (HiRes, LoRes) keeps the shared
        # grid's
        self.level_lists = (LevelLists(self.grid, [table.support(L) for L in range(table.n_levels)], c)
                            if cfg.lists == "per-level" and hi_l > lo_l else None)
        self.g = np.asarray(cfg.gravity, np.float32)
        self._scorr_n = int(cfg.scorr_n)  # compile-time power
        # the non-pressure forces of the velocity pass, in order (solver/forces.py); add_force
        # appends one before the first substep (the pass is compiled with the list)
        self.forces: list[NonPressureForce] = [F(self) for F in DEFAULT_FORCES]
        self._pass_type = None

    def add_force(self, force: NonPressureForce) -> NonPressureForce:
        """Append a non-pressure force (a :class:`~vipfluid.solver.forces.NonPressureForce` made
        with this solver) to the velocity pass; before the first substep."""
        if self._pass_type is not None:
            raise RuntimeError(f"add_force({force.name!r}): the velocity pass is compiled with its forces; "
                               "add forces before the first substep")
        if not isinstance(force, NonPressureForce) or force.s is not self:
            raise TypeError("add_force: expected a NonPressureForce made with this solver")
        self.forces.append(force)
        return force

    def force(self, name: str) -> NonPressureForce:
        """The force of the velocity pass called ``name``."""
        for f in self.forces:
            if f.name == name:
                return f
        raise KeyError(f"no force {name!r}; the solver has {[f.name for f in self.forces]}")

    def _prepare_forces(self) -> None:
        """Each force's parameters of this substep; the first time, the velocity pass's struct of
        per-particle values and sums (the solver's, then every force's ``acc``)."""
        if self._pass_type is None:
            fields = {"xi": vec3, "vi": vec3, "hi": ti.f32, "ihi": ti.f32, "mi": ti.f32, "dt": ti.f32,
                      "rho0": ti.f32, "k_force": ti.f32, "h0": ti.f32, "inv_wdq": ti.f32, "ghat": vec3,
                      "n_planes": ti.i32, "n_boxes": ti.i32, "fc": vec3, "a": vec3, "dv": vec3}
            for f in self.forces:
                for k, t in f.acc.items():
                    if k in fields:
                        raise ValueError(f"force {f.name!r}: its sum {k!r} is already a field of the velocity pass")
                    fields[k] = t
            self._pass_type = ti.types.struct(**fields)
        for f in self.forces:
            f.update(self.cfg)

    def set_level_range(self, lo: int, hi: int, counts=None) -> None:
        """Tell the grid which levels exist, so its cells fit the largest support present.

        ``counts`` (particles per level): where the coarsest level present holds at most
        ``WIDE_FRACTION`` of the particles, the cells fit the next level's support and the
        coarsest one is the grid's wide support (grid.set_cell_size): the particles away from
        it scan the smaller cells. The lists are the same either way (benchmarks/NOTES.md §17)."""
        lo, hi = int(lo), int(hi)
        self.levels_present = (lo, hi)
        h_hi = float(self.table.support(hi))
        if (counts is not None and hi > lo and hi - 1 >= self._alloc_lo
                and counts[hi] <= WIDE_FRACTION * max(sum(counts), 1)):
            self.grid.set_cell_size(cell_size_for(float(self.table.support(hi - 1))), wide=cell_size_for(h_hi))
        else:
            self.grid.set_cell_size(cell_size_for(h_hi))

    # ================================================================== host step
    def _tick(self, name: str) -> None:
        """Per-phase wall time (ms) into ``timers`` when ``profile`` is on (benchmarks); syncs."""
        if self.profile:
            ti.sync()
            self.timers[name] = self.timers.get(name, 0.0) + ms_since(self._t)
            self._t = time.perf_counter()

    def substep(self, dt: float) -> SubstepStats:
        cfg, p = self.cfg, self.p
        n = p.n
        g = self.g
        if self.profile:
            ti.sync()
            self._t = time.perf_counter()
        decay = float(np.exp(-dt / self.blend_time)) if self.blend_time > 0 else 0.0
        pending = self._pending_blend
        # a pending blend (defer_blend) compares densities at x with the references of the same
        # particles: the sinks take theirs one substep later, or the blend would fill the holes
        # they leave with a density that pushes (docs/decisions/adaptivity-deferred-blend.md)
        self._k_predict(n, dt, g[0], g[1], g[2], self.n_sinks if pending is None else 0, decay)
        n_alive = self.grid.sort(self.xp, self.alive, n, stable=self.stable_sort)
        for hook in self.reorder_hooks:   # unregistered per-particle state owned elsewhere
            hook(self.grid.order, n)
        self._reorder(n)
        removed = n - n_alive
        p.truncate(n_alive)     # the sort put the removed particles after the live ones
        n = n_alive
        self._tick("sort")
        # a pending blend needs every particle's density at x, the unsolved ones' too (Alg. 3)
        max_nbr = self._build_lists(n, self.active if pending is None else None)
        self._lists_epoch = p.epoch if (self.n_inactive == 0 or pending is not None) else None
        self._tick("neighbours")
        if pending is not None:
            # the post-event density pass of defer_blend, on this substep's lists: ρ at the
            # positions x of the events' state (the lists were built at x* = x + dt v; a pair
            # that opened by more than one substep's motion sits at the edge of the support,
            # docs/decisions/adaptivity-deferred-blend.md), then δ, decayed as predict would have
            self._k_density_x(n, self.table.rest_density, self.b.n_planes, self.b.n_boxes)
            self._finish_blend(decay)
            self.deferred_blends += 1
            self._tick("blend")
        n_solved = max(n - self.n_inactive, 1)
        rho0 = self.table.rest_density
        # s_corr: a displacement in every iteration ("iteration", dt-dependent), or once per
        # substep scaled by (dt/dt_ref)^2 ("substep": the displacement of an acceleration,
        # docs/decisions/solver-timestep.md)
        k_corr = cfg.scorr_k * self.lam_ref0
        per_substep = cfg.scorr_mode == "substep"
        if per_substep:
            k_corr *= (dt / cfg.dt_ref) ** 2
        # "force": s_corr is a pair force of the velocity pass (an artificial pressure after the
        # projection), the acceleration whose displacement over dt_ref is the printed s_corr
        k_force = self._scorr_force_k()
        if k_force > 0.0:
            k_corr = 0.0
        it = 0
        err_mean = err_max = 0.0
        while True:
            # λ pass: density and error of the positions after `it` corrections
            self._k_lambda(n, rho0, self.s_ref0, self.h0, cfg.relaxation, self.b.n_planes, self.b.n_boxes)
            err_mean, err_max = self._reduce_err(n, n_solved)
            converged = err_mean <= cfg.density_tolerance
            if it >= cfg.max_iterations or (converged and it >= cfg.min_iterations):
                break
            self._k_delta(n, rho0, k_corr if (it == 0 or not per_substep) else 0.0, self.h0, cfg.scorr_dq,
                          self.b.n_planes, self.b.n_boxes)
            self._k_apply(n, self.b.n_planes, self.b.n_boxes)
            it += 1
            if converged and it >= cfg.min_iterations:
                # already within tolerance: this was the last correction the minimum asked for;
                # no λ pass just to re-measure (the error reported is the one before it)
                break
        self._tick("iterations")
        # XSPH per substep, or per dt_ref of simulated time (exponential in dt: a blend <= 1)
        self._k_velocity(n, 1.0 / dt, cfg.xsph_c, self._xsph_rate(dt))
        if self.n_inactive:
            # Alg. 3 l. 13-15: solved velocities to the grid, the grid's share to the others (none
            # by default: the frame's end downsamples for the next F_pim, temporal/controller.py)
            share = 1.0 if math.isinf(self.passive_rate) else 1.0 - math.exp(-self.passive_rate * dt)
            if share > 0.0:
                self.passive.splat(n, self.p.x, self.p.v, self.p.m, self.p.level, self.active, 1)
            self._k_passive(n, dt, share, self.b.n_planes, self.b.n_boxes)
        self._velocity_pass(n, dt, k_force)
        self._tick("velocity")
        return SubstepStats(dt, it, err_mean, err_max, max_nbr, removed)

    def _build_lists(self, n: int, active) -> int:
        """Neighbour lists of the n sorted particles (only where ``active`` != 0, default all):
        per level where the run's levels may mix and ``cfg.lists`` says so, else the shared grid's."""
        lo, hi = self.levels_present
        if self.level_lists is not None:
            if active is None:
                active = self.grid._all_ones()
            return self.level_lists.build(self.xp, self.p.h, self.p.level, n, active, self.hq, self.ihq, lo, hi)
        return self.grid.build(self.xp, self.p.h, n, active, self.hq, self.ihq)

    def measure_density(self, project: bool = True, reuse: bool = False) -> None:
        """Sort, neighbour lists and one density pass at the current positions (x* = x), every
        particle solved: fills ``rho`` (and the lists) for the particles in their new order.
        With ``project``, particles inside a solid (split children) are moved out first, at no
        cost in velocity. Velocities are untouched.

        ``reuse``: where no particle was added, removed or reordered since the last list build
        and that build gave every particle its list (the last substep of a frame without
        emission or unsolved particles), take those lists and the present order: no sort, no
        build. The lists were built at that substep's predicted positions, within one substep's
        corrections of x; a pair that closed in by more has W ~ 0 at the edge of the support
        (measured, docs/decisions/adaptivity-prepass.md)."""
        p = self.p
        n = p.n
        if n == 0:
            return
        self.set_active(None)
        self._k_predict(n, 0.0, 0.0, 0.0, 0.0, 0, 1.0)       # x* = x, v unchanged, no sinks
        if project:
            self._k_project(n, self.b.n_planes, self.b.n_boxes)
        if reuse and self._lists_epoch == p.epoch and self._pending_blend is None:
            # (None, no complete lists, never equals the epoch; a pending blend comes after events,
            # which always change the epoch)
            self.reused_lists += 1
        else:
            self.grid.sort(self.xp, self.alive, n, stable=self.stable_sort)
            for hook in self.reorder_hooks:
                hook(self.grid.order, n)
            self._reorder(n)
            self._build_lists(n, None)
            self._lists_epoch = p.epoch
        self._k_lambda(n, self.table.rest_density, self.s_ref0, self.h0, self.cfg.relaxation, self.b.n_planes,
                       self.b.n_boxes)
        self._k_commit_positions(n)
        if self._pending_blend is not None:      # the events' densities are these: blend now
            self._finish_blend(1.0)

    def clear_particle_state(self) -> None:
        """Forget the per-particle solver state (|ω|, δ, the XSPH boost, a pending blend): the
        particles were replaced (Simulation.load_state)."""
        self.p.fields.reset(owner="solver")      # each field's reset rule (|ω|, δ, boost: 0; active: 1)
        self._pending_blend = None
        self._lists_epoch = None

    # ------------------------------------------------------------------ state (vipfluid/state.py)
    _GRID_ROWS = ("cell", "order", "n_nbr", "n_raw")      # per particle
    _GRID_CELLS = ("count", "start", "cursor", "near_wide")

    def state_dict(self, arrays: dict) -> dict:
        """The solver's host state; into ``arrays`` what carries over a frame: the neighbour
        lists and cells while the next frame's measure_density reuses them, h^±a of that sort,
        and a pending blend (after a conversion)."""
        from .particles import save_fields
        p, g = self.p, self.grid
        n = p.n
        lists = self._lists_epoch is not None and self._lists_epoch == p.epoch
        d = {"n_inactive": self.n_inactive, "levels_present": list(self.levels_present), "blend_time": self.blend_time,
             "deferred_blends": self.deferred_blends, "reused_lists": self.reused_lists, "lists": lists,
             "grid": {"support": g.support, "wide": g.wide}, "pending_blend": None}
        if lists:
            save_fields(arrays, "solver.grid", g, self._GRID_ROWS, rows=n)
            k = int(g.n_nbr.to_numpy()[:n].max()) if n else 0
            arrays["solver.grid.nbr"] = g.nbr.to_numpy()[:n, :k]
            save_fields(arrays, "solver.grid", g, self._GRID_CELLS, rows=g.ncells + 1)
            arrays["solver.grid.overflow"] = np.asarray(g.overflow[None])
            save_fields(arrays, "solver", self, ("hq", "ihq"), rows=n)
        if self._pending_blend is not None:
            ref, since, boost = self._pending_blend
            arrays["solver.blend.ref"] = ref.to_numpy()[:n]
            arrays["solver.blend.since"] = since.to_numpy()[:n]
            d["pending_blend"] = float(boost)
        return d

    def load_state_dict(self, d: dict, arrays: dict, blend_fields=None) -> None:
        """The inverse of :meth:`state_dict`, after the particles' fields are restored.
        ``blend_fields``: (ref, since) fields to hold a pending blend (Simulation's)."""
        from .particles import load_fields
        g = self.grid
        self.n_inactive = int(d["n_inactive"])
        self.levels_present = tuple(int(v) for v in d["levels_present"])
        self.blend_time = float(d["blend_time"])
        self.deferred_blends, self.reused_lists = int(d["deferred_blends"]), int(d["reused_lists"])
        g.set_cell_size(d["grid"]["support"], wide=d["grid"]["wide"])
        self._lists_epoch = None
        if d["lists"]:
            load_fields(arrays, "solver.grid", g, self._GRID_ROWS + ("nbr",) + self._GRID_CELLS)
            g.overflow[None] = int(arrays["solver.grid.overflow"])
            load_fields(arrays, "solver", self, ("hq", "ihq"))
            self._lists_epoch = self.p.epoch
        self._pending_blend = None
        if d.get("pending_blend") is not None:
            if blend_fields is None:
                raise ValueError("state: a pending blend needs fields to hold it")
            ref, since = blend_fields
            for f, key in ((ref, "solver.blend.ref"), (since, "solver.blend.since")):
                a = np.zeros_like(f.to_numpy())
                a[: len(arrays[key])] = arrays[key]
                f.from_numpy(a)
            self._pending_blend = (ref, since, float(d["pending_blend"]))

    def defer_blend(self, ref, since_change, boost: float) -> None:
        """After an adaptivity event: δ_i from ``ref`` (:meth:`capture_reference`) and the raised
        XSPH coefficient ``boost`` of the particles made this frame (``since_change == 0``), set by
        the next density pass at x instead of a sort, build and density pass of their own. The
        next :meth:`substep` computes ρ at x on its own lists (built at x*) before its first λ;
        :meth:`measure_density` also completes it. Particles inside a solid (split children) are
        moved out now, as :meth:`measure_density` would (docs/decisions/adaptivity-deferred-blend.md)."""
        n = self.p.n
        if n:
            self._k_predict(n, 0.0, 0.0, 0.0, 0.0, 0, 1.0)       # x* = x, v unchanged, no sinks
            self._k_project(n, self.b.n_planes, self.b.n_boxes)
            self._k_commit_positions(n)
        self._pending_blend = (ref, since_change, float(boost))

    def _finish_blend(self, decay: float) -> None:
        ref, since_change, boost = self._pending_blend
        self._pending_blend = None
        self._k_blend_new(self.p.n, 1.0 / self.table.rest_density, ref, since_change, boost, decay)

    @ti.kernel
    def _k_blend_new(self, n: ti.i32, inv_rho0: ti.f32, ref: ti.template(), since_change: ti.template(),
                     boost: ti.f32, decay: ti.f32):
        # δ and the new particles' XSPH boost in one pass, times the decay of the substep they precede
        for i in range(n):
            self.rho_off[i] = (self.rho[i] * inv_rho0 - 1.0 - ref[i]) * decay
            if since_change[i] == 0:
                self.xsph_boost[i] = boost * decay

    @ti.kernel
    def _k_density_x(self, n: ti.i32, rho0: ti.f32, n_planes: ti.i32, n_boxes: ti.i32):
        # the density part of _k_lambda at the positions x (not x*), every particle
        for i in range(n):
            xi = self.p.x[i]
            hi = self.p.h[i]
            ihi = 1.0 / hi
            ret = ti.Struct(xi=xi, hi=hi, ihi=ihi, hqi=self.hq[i], rho=self.p.m[i] * CUBIC * ihi * ihi * ihi)
            self.grid.for_all_neighbors(i, self._task_density_x, ret)
            rb, _gb = self.b.density(xi, hi, rho0, n_planes, n_boxes)
            self.rho[i] = ret.rho + rb

    # ------------------------------------------------------------------ the pair terms (list walks)
    @ti.func
    def _density_pair(self, ret: ti.template(), j, d, r2):
        """W and ∇_i W of the density pair (i, j), support h_ij = h_i^(1-a) h_j^a (kernels.py):
        the one place the density passes take a pair's support."""
        return density_terms_ti(d, r2, density_pair_ih_q(ret.hi, ret.ihi, self.p.h[j], ret.hqi, self.ihq[j]))

    @ti.func
    def _task_density_x(self, i, j, ret: ti.template()):
        d = ret.xi - self.p.x[j]
        w, _gw = self._density_pair(ret, j, d, d.dot(d))
        ret.rho += self.p.m[j] * w

    @ti.func
    def _task_lambda(self, i, j, ret: ti.template()):
        d = ret.xi - self.xp[j]
        mj = self.p.m[j]
        w, gw = self._density_pair(ret, j, d, d.dot(d))
        ret.rho += mj * w
        ret.gi += mj * gw
        ret.ss += mj * gw.dot(gw)

    @ti.func
    def _task_delta(self, i, j, ret: ti.template()):
        d = ret.xi - self.xp[j]
        r2 = d.dot(d)
        hj = self.p.h[j]
        mj = self.p.m[j]
        hi = ret.hi
        ihi = ret.ihi
        _w, gw = self._density_pair(ret, j, d, r2)     # ∇_i W(x_ij, h_ij): constraint i
        gj = gw                                 # ∇_i W(x_ij, h_ji): constraint j
        gs = gw                                 # symmetric pair gradient for s_corr
        ihs = ihi
        if hj != hi:
            ihj = 1.0 / hj
            _wj, gj = density_terms_ti(d, r2, density_pair_ih_q(hj, ihj, hi, self.hq[j], ret.ihqi))
            gs = 0.5 * (gw + gj)
            ihs = inv_pair_support(hi, ihi, hj)
        corr = 0.0
        if ret.k_corr > 0.0:
            # s_corr = -k (W(r)/W(Δq h))^n, in units of the λ of a unit compression
            wn, s5 = self._scorr_shape(ti.max(1.0 - r2 * ihs * ihs, 0.0), ihs, ret.inv_wdq, ret.h0)
            corr = -ret.k_corr * wn * s5
        mi = ret.mi
        li = ret.li
        mr = 1.0
        sym = 1.0
        if mj != mi:  # mixed levels; equal masses need no division
            mr = mj / mi
            sym = 2.0 * mr / (1.0 + mr)
        ret.acc += (mr * li) * gw + self.lam[j] * gj + (sym * corr) * gs
        react = -(li * gw + (2.0 - sym) * corr * gs) * ret.inv_rho0
        if self.active[j] == 0:
            # an unsolved neighbour still takes the reaction of constraint i (Newton's
            # third law: the pair's correction keeps Σ m Δx = 0, docs/decisions/temporal-substeps.md)
            self._add_reaction(j, react)

    @ti.func
    def _add_reaction(self, j, r):
        """Add ``r`` to the reactions unsolved particle j collects (REACT_SCALE)."""
        if ti.static(self._fixed_react):
            ti.atomic_add(self.react[j], ti.cast(ti.round(r * REACT_SCALE), ti.i64))
        else:
            ti.atomic_add(self.react[j], r)

    @ti.func
    def _take_reaction(self, i):
        """The reactions particle i collected, as a float vector; cleared."""
        r = ti.cast(self.react[i], ti.f32)
        if ti.static(self._fixed_react):
            r *= 1.0 / REACT_SCALE
        self.react[i] = ti.cast(ti.Vector([0, 0, 0]), self.react.dtype)
        return r

    @ti.func
    def _scorr_shape(self, sq, ihs, inv_wdq, h0):
        """(W(r)/W(Δq h))^n and (h_ij/h0)^5 of s_corr (Macklin & Müller 2013 Eq. 13; the W ratio as
        (1 - r^2/h^2)^3 ratios of the poly6 form, the (h/h0)^5 the λ unit of a coarser pair)."""
        w = sq * inv_wdq   # sq = 1 - r^2/h_ij^2, clamped at 0
        w3 = w * w * w
        wn = 1.0
        for _ in ti.static(range(self._scorr_n)):
            wn *= w3
        sc = 1.0 / (ihs * h0)
        return wn, sc * sc * sc * sc * sc

    @ti.func
    def _task_velocity(self, i, j, ret: ti.template()):
        """The velocity pass's pair (i, j): s_corr as a force, then every non-pressure force's term."""
        d = ret.xi - self.xp[j]
        r2 = d.dot(d)
        mj = self.p.m[j]
        ihs = inv_pair_support(ret.hi, ret.ihi, self.p.h[j])
        wk, gw, sq = pair_terms_ti(d, r2, ihs)
        if ret.k_force > 0.0:
            # s_corr as a force: -k (W/W(Δq h))^n (h_ij/h0)^5 along the pair gradient,
            # 2 m_j/(m_i+m_j) of it on i (Σ m Δv = 0), per unit time
            wn, s5 = self._scorr_shape(sq, ihs, ret.inv_wdq, ret.h0)
            fp = (ret.k_force * wn * s5 / (ret.mi + mj)) * gw
            ret.fc += (2.0 * mj) * fp
            if self.active[j] == 0:
                # an unsolved neighbour takes the reaction (its velocity change, in dx:
                # _k_passive cleared it, _k_finish adds it; Newton's third law)
                self._add_reaction(j, (2.0 * ret.mi * ret.dt / ret.rho0) * fp)
        pr = ti.Struct(j=j, d=d, r2=r2, w=wk, gw=gw, mj=mj, vij=self.p.v[j] - ret.vi)
        for f in ti.static(self.forces):
            f.pair(i, pr, ret)

    def capture_reference(self, ref) -> None:
        """ref_i = ρ_i/ρ0 - 1 - δ_i: the constraint each particle reads now (before an event;
        ``ref`` is an f32 field that follows the particles through split and merge). After the
        event, :meth:`defer_blend` sets δ_i = ρ_i/ρ0 - 1 - ref_i, so that every particle reads the
        constraint it read before; δ then decays over ``blend_time`` (module doc)."""
        self._k_capture(self.p.n, 1.0 / self.table.rest_density, ref)

    @ti.kernel
    def _k_capture(self, n: ti.i32, inv_rho0: ti.f32, ref: ti.template()):
        for i in range(n):
            ref[i] = self.rho[i] * inv_rho0 - 1.0 - self.rho_off[i]

    def relax(self, iterations: int, settle: float = 0.0, reuse: bool = False) -> float:
        """Position-only density projection (PBD pre-stabilisation): resolve the overlaps that
        split and merge leave without turning the correction into velocity, which would fling
        particles (docs/decisions/adaptivity-relaxation.md; ``AdaptivityConfig.paper()`` runs,
        and checkpoint conversion). Stops once no particle is compressed by more than
        10 x density_tolerance and, with ``settle`` > 0, the mean move of an iteration is at most
        ``settle`` radii (s_corr's pair repulsion settled too: a converted checkpoint released it
        as heat, docs/decisions/conversion-settle.md), or after ``iterations``. ``reuse``:
        measure_density's (vip-tsp's restabilisation, docs/decisions/temporal-passive-velocity.md).
        Returns the mean compression left."""
        p = self.p
        n = p.n
        self.relax_iterations_run = 0
        if n == 0 or iterations <= 0:
            return 0.0
        self.measure_density(reuse=reuse)
        self._k_predict(n, 0.0, 0.0, 0.0, 0.0, 0, 1.0)       # x* = x again
        rho0 = self.table.rest_density
        err, moved, done = 0.0, float("inf"), 0
        for it in range(iterations):
            if it > 0:
                self._k_lambda(n, rho0, self.s_ref0, self.h0, self.cfg.relaxation, self.b.n_planes, self.b.n_boxes)
            err, err_max = self._reduce_err(n, n)
            # the overlaps are local: judge them by the largest compression, not the mean
            if err_max <= 10 * self.cfg.density_tolerance and (settle <= 0 or (it > 0 and moved <= settle)):
                break
            # with s_corr a force of the velocity pass, its pair repulsion is relaxed here too (as
            # the displacement it gives over dt_ref): left in, a merged pair's overlap would turn
            # into velocity in the next substep (docs/decisions/solver-timestep.md)
            kc = self.cfg.scorr_k * self.lam_ref0 if self.cfg.scorr_mode == "force" else 0.0
            self._k_delta(n, rho0, kc, self.h0, self.cfg.scorr_dq, self.b.n_planes, self.b.n_boxes)
            self._k_apply(n, self.b.n_planes, self.b.n_boxes)
            done += 1
            if settle > 0:
                moved = self._mean_move(n)
        self._k_commit_positions(n)
        self.relax_iterations_run = done
        return err

    def _mean_move(self, n: int) -> float:
        """Mean |Δx_i| / r_i of the last projection (relax's settle criterion)."""
        nb = (n + RED_BLOCK - 1) // RED_BLOCK
        self._k_reduce_move(n, nb)
        return float(self._red_a.to_numpy()[:nb].astype(np.float64).sum() / max(n, 1))

    @ti.kernel
    def _k_reduce_move(self, n: ti.i32, nb: ti.i32):
        for b in range(nb):
            s = 0.0
            for k in range(RED_BLOCK):
                i = b * RED_BLOCK + k
                if i < n:
                    s += self.dx[i].norm() / self.p.r[i]
            self._red_a[b] = s

    def set_active(self, mask: np.ndarray | None) -> None:
        """Alg. 3's activation toggle for the next substeps: ``mask`` (n,) bool/int, nonzero =
        solved; None = all solved. Inactive particles need ``passive`` (the temporal grids)."""
        n = self.p.n
        if mask is None:
            if self.n_inactive:
                self.active.fill(1)
            self.n_inactive = 0
            return
        m = np.ones(self.p.capacity, np.int32)
        m[:n] = np.asarray(mask).reshape(-1)[:n] != 0
        self.n_inactive = int(n - m[:n].sum())
        if self.n_inactive and self.passive is None:
            raise ValueError("set_active: inactive particles need a passive velocity source (solver.passive)")
        self.active.from_numpy(m)

    @ti.kernel
    def _k_project(self, n: ti.i32, n_planes: ti.i32, n_boxes: ti.i32):
        for i in range(n):
            self.xp[i] = self.b.project(self.xp[i], self._wall_eps(i), n_planes, n_boxes)

    @ti.kernel
    def _k_commit_positions(self, n: ti.i32):
        for i in range(n):
            self.p.x[i] = self.xp[i]

    def cfl_dt(self, remaining: float) -> float:
        """Largest dt with dt (|v_i| + |g| dt) <= cfl r_i for all i, capped by ``remaining``."""
        n = self.p.n
        if n == 0:
            return min(remaining, self.cfg.max_dt)
        nb = (n + RED_BLOCK - 1) // RED_BLOCK
        self._k_reduce_cfl(n, nb)
        a = float(self._red_a.to_numpy()[:nb].max())          # max |v_i| / r_i
        rmin = float(self._red_b.to_numpy()[:nb].min())
        b = float(np.linalg.norm(self.g)) / max(rmin, 1e-12)
        c = self.cfg.cfl
        dt = (-a + np.sqrt(a * a + 4 * b * c)) / (2 * b) if b > 0 else c / max(a, 1e-12)
        return float(min(dt, self.cfg.max_dt, remaining))

    def _reduce_err(self, n: int, n_solved: int) -> tuple[float, float]:
        """Mean compression over the ``n_solved`` solved particles (inactive ones report 0) and the max."""
        if n == 0:
            return 0.0, 0.0
        nb = (n + RED_BLOCK - 1) // RED_BLOCK
        self._k_reduce_err(n, nb)
        s = self._red_a.to_numpy()[:nb].astype(np.float64)
        return float(s.sum() / max(n_solved, 1)), float(self._red_b.to_numpy()[:nb].max())

    def total_mass(self) -> float:
        """Σ m_i over live particles, summed in float64 on the host (float32 block sums of mixed
        levels round differently as particles split and merge)."""
        n = self.p.n
        if n == 0:
            return 0.0
        return float(self.p.m.to_numpy()[:n].astype(np.float64).sum())

    def momentum(self) -> np.ndarray:
        d = self.p.numpy()
        return (d["m"][:, None].astype(np.float64) * d["v"].astype(np.float64)).sum(0)

    # ================================================================== kernels
    @ti.func
    def _wall_eps(self, i):
        # a tiny per-particle offset (<= r/1000) so particles pushed into a corner do not coincide
        u = ti.cast((self.p.pid[i] * 1103515245 + 12345) & 0xFFFF, ti.f32) / 65536.0
        return self.p.r[i] * 1e-3 * (0.5 + 0.5 * u)

    @ti.kernel
    def _k_predict(self, n: ti.i32, dt: ti.f32, gx: ti.f32, gy: ti.f32, gz: ti.f32, n_sinks: ti.i32,
                   decay: ti.f32):
        g = ti.Vector([gx, gy, gz])
        for i in range(n):
            self.rho_off[i] *= decay
            self.xsph_boost[i] *= decay
            x = self.p.x[i]
            alive = 1
            for k in range(n_sinks):
                if (x >= self.sink_lo[k]).all() and (x <= self.sink_hi[k]).all():
                    alive = 0
            self.alive[i] = alive
            v = self.p.v[i] + dt * g
            self.p.v[i] = v
            self.xp[i] = x + dt * v

    def follow_sort(self, field, zero_on_emit: bool = False, name: str | None = None) -> None:
        """Register a per-particle field (capacity-long) in the particles' registry
        (``particles.fields.add``, which names every rule): the sort, the split/merge compaction
        and every other permutation move it with the particles, children of a split copy it, a
        merge takes the mass-weighted mean (float) or the owner's value (integer); with
        ``zero_on_emit`` an emitted particle starts with 0 in it (its slot may hold a removed
        particle's value). A field already registered only gets ``zero_on_emit``. Before the
        first step only: the kernels are compiled with the list."""
        reg = self.p.fields
        if reg.frozen:
            raise RuntimeError("follow_sort: the sort kernels are already compiled; register fields before the first step")
        if field.shape != (self.p.capacity,):
            raise ValueError(f"follow_sort: expected a field of shape ({self.p.capacity},), got {field.shape}")
        if reg.entry(field) is not None:
            if zero_on_emit:
                reg.set_rules(field, emit=0)
            return
        reg.add(name or f"sorted{len(reg)}", field, "user", emit=0 if zero_on_emit else IGNORE)

    @property
    def _sorted(self) -> list:
        """(field, scratch) of every registered per-particle field: what the sort moves."""
        return self.p.fields.pairs

    def _reorder(self, n: int) -> None:
        """Apply the grid's new order to every registered field, then compute h^±a."""
        self.p.fields.freeze("solver sort")
        self._k_gather(n)
        self._k_scatter_back(n)
        self.p.fields.permuted(n)

    @ti.kernel
    def _k_gather(self, n: ti.i32):
        for i in range(n):
            o = self.grid.order[i]
            for f, sc in ti.static(self.p.fields.pairs):
                sc[i] = f[o]

    @ti.kernel
    def _k_scatter_back(self, n: ti.i32):
        for i in range(n):
            for f, sc in ti.static(self.p.fields.pairs):
                f[i] = sc[i]
            q = ti.pow(self.p.h[i], PAIR_EXP)
            self.hq[i] = q
            self.ihq[i] = 1.0 / q

    @ti.kernel
    def _k_lambda(self, n: ti.i32, rho0: ti.f32, s_ref0: ti.f32, h0: ti.f32, relax: ti.f32,
                  n_planes: ti.i32, n_boxes: ti.i32):
        inv_rho0 = 1.0 / rho0
        for i in range(n):
            if self.active[i] == 0:    # not solved (Alg. 3): no λ, no error; ρ0 for its volume
                self.rho[i] = rho0
                self.err[i] = 0.0
                self.lam[i] = 0.0
                self.dx[i] = ti.Vector([0.0, 0.0, 0.0])   # its solved neighbours' reaction (_k_apply)
                self.react[i] = ti.cast(ti.Vector([0, 0, 0]), self.react.dtype)
                continue
            xi = self.xp[i]
            hi = self.p.h[i]
            ihi = 1.0 / hi
            hqi = self.hq[i]
            mi = self.p.m[i]
            ret = ti.Struct(xi=xi, hi=hi, ihi=ihi, hqi=hqi, rho=mi * CUBIC * ihi * ihi * ihi,
                            gi=ti.Vector([0.0, 0.0, 0.0]), ss=0.0)
            self.grid.for_all_neighbors(i, self._task_lambda, ret)
            rho = ret.rho
            gi = ret.gi
            ss = ret.ss
            rb, gb = self.b.density(xi, hi, rho0, n_planes, n_boxes)
            rho += rb
            gi += gb
            self.rho[i] = rho
            c = ti.max(rho * inv_rho0 - 1.0 - self.rho_off[i], 0.0)   # compression only (docs/pitfalls.md)
            self.err[i] = c
            q = h0 / hi
            eps = relax * s_ref0 * q * q * q * q * q
            denom = (gi.dot(gi) / mi + ss) * inv_rho0 * inv_rho0
            self.lam[i] = -c / (denom + eps)

    @ti.kernel
    def _k_delta(self, n: ti.i32, rho0: ti.f32, k_corr: ti.f32, h0: ti.f32, dq: ti.f32,
                 n_planes: ti.i32, n_boxes: ti.i32):
        inv_rho0 = 1.0 / rho0
        inv_wdq = 1.0 / (1.0 - dq * dq)
        for i in range(n):
            if self.active[i] == 0:    # no constraint of its own; reactions arrive from its neighbours
                continue
            xi = self.xp[i]
            hi = self.p.h[i]
            mi = self.p.m[i]
            li = self.lam[i]
            ret = ti.Struct(xi=xi, hi=hi, ihi=1.0 / hi, hqi=self.hq[i], ihqi=self.ihq[i], mi=mi, li=li,
                            k_corr=k_corr, h0=h0, inv_wdq=inv_wdq, inv_rho0=inv_rho0,
                            acc=ti.Vector([0.0, 0.0, 0.0]))
            self.grid.for_all_neighbors(i, self._task_delta, ret)
            acc = ret.acc * inv_rho0
            rb, gb = self.b.density(xi, hi, rho0, n_planes, n_boxes)
            acc += li * gb * (inv_rho0 / mi)
            self.dx[i] = acc

    @ti.kernel
    def _k_apply(self, n: ti.i32, n_planes: ti.i32, n_boxes: ti.i32):
        for i in range(n):
            if self.active[i] == 0:
                self.dx[i] = self._take_reaction(i)
            self.xp[i] = self.b.project(self.xp[i] + self.dx[i], self._wall_eps(i), n_planes, n_boxes)

    @ti.kernel
    def _k_velocity(self, n: ti.i32, inv_dt: ti.f32, c_xsph: ti.f32, xs: ti.f32):
        for i in range(n):
            if self.active[i] != 0:    # an unsolved particle keeps its predicted v (_k_passive)
                self.p.v[i] = (self.xp[i] - self.p.x[i]) * inv_dt
            self._xsph_blend(i, c_xsph, xs)

    @ti.func
    def _xsph_blend(self, i, c_xsph, xs):
        # the particle's XSPH blend this substep: c + boost per substep (xs = 0), or
        # 1 - exp(-(c + boost) dt/dt_ref) (xs = dt/dt_ref): the same blend per second at any dt
        a = c_xsph + self.xsph_boost[i]
        if xs > 0.0:
            a = 1.0 - ti.exp(-a * xs)
        self.xsph_e[i] = a

    @ti.kernel
    def _k_xsph_blend(self, n: ti.i32, c_xsph: ti.f32, xs: ti.f32):
        for i in range(n):
            self._xsph_blend(i, c_xsph, xs)

    def apply_forces(self, dt: float) -> None:
        """The velocity pass alone on the present state (x* = x, lists and densities at x, every
        particle solved): every force of ``forces`` and s_corr change v over ``dt``; positions
        stay. For tests and tools (a force's effect on a known velocity field)."""
        n = self.p.n
        if n == 0:
            return
        self.measure_density(project=False)
        self._k_xsph_blend(n, self.cfg.xsph_c, self._xsph_rate(dt))
        self._velocity_pass(n, dt, self._scorr_force_k())

    def _scorr_force_k(self) -> float:
        """s_corr's force constant (scorr_mode "force": the acceleration whose displacement over
        dt_ref is the printed s_corr); 0 in the other modes."""
        cfg = self.cfg
        return cfg.scorr_k * self.lam_ref0 / cfg.dt_ref**2 if cfg.scorr_mode == "force" else 0.0

    def _xsph_rate(self, dt: float) -> float:
        """dt/dt_ref for XSPH as a rate (xsph_mode "rate"); 0: the blend per substep."""
        return dt / self.cfg.dt_ref if self.cfg.xsph_mode == "rate" else 0.0

    def _velocity_pass(self, n: int, dt: float, k_force: float) -> None:
        """s_corr as a force and the non-pressure forces (``forces``), then v and x committed."""
        g = self.g
        ghat = g / max(float(np.linalg.norm(g)), 1e-12)
        self._prepare_forces()
        self._k_vorticity_xsph(n, dt, self.table.rest_density, ghat[0], ghat[1], ghat[2], self.b.n_planes,
                               self.b.n_boxes, k_force, self.h0, self.cfg.scorr_dq)
        self._k_finish(n)

    @ti.kernel
    def _k_vorticity_xsph(self, n: ti.i32, dt: ti.f32, rho0: ti.f32, gx: ti.f32, gy: ti.f32, gz: ti.f32,
                          n_planes: ti.i32, n_boxes: ti.i32, k_force: ti.f32, h0: ti.f32, dq: ti.f32):
        """The velocity pass (Alg. 1 l. 22): one walk of each solved particle's list gives s_corr
        as a force and every non-pressure force's sums (``self.forces``, solver/forces.py); then
        v_i + dt (a - f_scorr/ρ0) + dv and the forces' velocity filters, into ``v2``."""
        for i in range(n):
            inv_wdq = 1.0 / (1.0 - dq * dq)   # in the loop, as before: hoisted, the bits change (fast math)
            vi = self.p.v[i]
            hi = self.p.h[i]
            ret = self._pass_type(0)
            ret.xi = self.xp[i]
            ret.vi = vi
            ret.hi = hi
            ret.ihi = 1.0 / hi
            ret.mi = self.p.m[i]
            ret.dt = dt
            ret.rho0 = rho0
            ret.k_force = k_force
            ret.h0 = h0
            ret.inv_wdq = inv_wdq
            ret.ghat = ti.Vector([gx, gy, gz])
            ret.n_planes = n_planes
            ret.n_boxes = n_boxes
            if self.active[i] == 0:
                # not solved (Alg. 3): no neighbour walk; the forces' per-particle filters (the bed
                # friction) still act on its velocity (docs/decisions/temporal-passive-velocity.md)
                vu = vi
                for f in ti.static(self.forces):
                    vu = f.correct(i, ret, vu)
                self.v2[i] = vu
                self.omega[i] = ti.Vector([0.0, 0.0, 0.0])
                continue
            self.grid.for_all_neighbors(i, self._task_velocity, ret)
            for f in ti.static(self.forces):
                f.finish(i, ret)
            vnew = vi + dt * (ret.a - ret.fc / rho0) + ret.dv
            for f in ti.static(self.forces):
                vnew = f.correct(i, ret, vnew)
            self.v2[i] = vnew

    @ti.kernel
    def _k_passive(self, n: ti.i32, dt: ti.f32, share: ti.f32, n_planes: ti.i32, n_boxes: ti.i32):
        """Alg. 3 l. 15: an inactive particle takes ``share`` of the grid velocity at its position
        and level (TemporalConfig.grid_share, per substep) and keeps the rest of its own (gravity
        included); where the grid's cells hold less than PASSIVE_MIN_SAMPLES solved particles'
        mass the grid's share shrinks with it; within its support of a solid it takes no velocity
        into it (docs/decisions/temporal-no-inflow.md, temporal-passive-velocity.md)."""
        for i in range(n):
            if self.active[i] == 0:
                v = self.p.v[i]             # its own (predicted) velocity
                if share > 0.0:
                    # where the grid holds less than a few solved particles' mass the grid's share
                    # shrinks (beta < 1): a one-particle cell is no flow average
                    vg, beta = self.passive.sample_confident(self.p.x[i], self.p.level[i],
                                                             PASSIVE_MIN_SAMPLES * self.p.m[i])
                    if ti.static(self.passive_no_inflow):
                        # a cell's mean carries the flow past a wall into it (the surge's +x at the
                        # far wall): within its support the particle takes none of it into the solid
                        vg = self.b.no_inflow(self.p.x[i], vg, self.p.h[i], n_planes, n_boxes)
                    a = share * beta
                    v = a * vg + (1.0 - a) * v
                # plus the displacement its solved neighbours' constraints gave it this substep
                corr = self.xp[i] - (self.p.x[i] + dt * self.p.v[i])
                v += corr / dt
                self.p.v[i] = v
                self.xp[i] = self.b.project(self.p.x[i] + dt * v, self._wall_eps(i), n_planes, n_boxes)
                self.react[i] = ti.cast(ti.Vector([0, 0, 0]), self.react.dtype)   # the velocity pass's reactions

    @ti.kernel
    def _k_finish(self, n: ti.i32):
        for i in range(n):
            self.p.v[i] = self.v2[i]
            if self.active[i] == 0:       # the reactions of the velocity pass (_velocity_pass)
                self.p.v[i] += self._take_reaction(i)
            self.wabs[i] = self.omega[i].norm()
            self.p.x[i] = self.xp[i]

    @ti.kernel
    def _k_reduce_err(self, n: ti.i32, nb: ti.i32):
        for b in range(nb):
            s = 0.0
            mx = 0.0
            for k in range(RED_BLOCK):
                i = b * RED_BLOCK + k
                if i < n:
                    e = self.err[i]
                    s += e
                    mx = ti.max(mx, e)
            self._red_a[b] = s
            self._red_b[b] = mx

    @ti.kernel
    def _k_reduce_cfl(self, n: ti.i32, nb: ti.i32):
        for b in range(nb):
            mx = 0.0
            rmin = 1e30
            for k in range(RED_BLOCK):
                i = b * RED_BLOCK + k
                if i < n:
                    r = self.p.r[i]
                    mx = ti.max(mx, self.p.v[i].norm() / r)
                    rmin = ti.min(rmin, r)
            self._red_a[b] = mx
            self._red_b[b] = rmin

    # ------------------------------------------------------------------ emission
    def set_disc(self, pts: np.ndarray) -> None:
        a = np.zeros((MAX_DISC, 3), np.float32)
        a[: len(pts)] = pts
        self.disc.from_numpy(a)

    def emit(self, count: int, disc_offset: int, center, velocity, level: int) -> int:
        """Append ``count`` particles of ``level`` at ``center`` + the disc points from
        ``disc_offset`` (set_disc), all with ``velocity``; returns how many (the live count
        and next pid of the particle store advance through ``Particles.grow``). The other
        registered fields take their emit rule (``particles.fields``)."""
        p, t = self.p, self.table
        if p.n + count > p.capacity:
            raise ValueError(f"emit: {p.n} + {count} particles exceed the capacity {p.capacity}")
        p.fields.freeze("solver emit")
        lo_p, hi_p = self.levels_present
        if not lo_p <= level <= hi_p:         # a level the grid's cells were not set for
            self.set_level_range(min(lo_p, level), max(hi_p, level))
        c = np.asarray(center, np.float32); v = np.asarray(velocity, np.float32)
        self._k_emit(p.n, count, disc_offset, p.next_pid, c[0], c[1], c[2], v[0], v[1], v[2],
                     float(t.mass(level)), float(t.radius(level)), float(t.support(level)), int(level))
        p.grow(count)
        return count

    @ti.kernel
    def _k_emit(self, base: ti.i32, count: ti.i32, off: ti.i32, pid0: ti.i32, cx: ti.f32, cy: ti.f32, cz: ti.f32,
                vx: ti.f32, vy: ti.f32, vz: ti.f32, m: ti.f32, r: ti.f32, h: ti.f32, level: ti.i32):
        for k in range(count):
            i = base + k
            self.p.x[i] = ti.Vector([cx, cy, cz]) + self.disc[off + k]
            self.p.v[i] = ti.Vector([vx, vy, vz])
            self.p.m[i] = m; self.p.r[i] = r; self.p.h[i] = h
            self.p.level[i] = level
            self.p.pid[i] = pid0 + k
            # every other registered field with an emit value (active = 1; rho_off, wabs,
            # xsph_boost = 0: the slot may hold a removed particle's state)
            for f, val in ti.static(self.p.fields.emit_set):
                f[i] = val
