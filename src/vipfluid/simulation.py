"""The Python API: ``Simulation(scene, n_star, method)``, ``.step()``, ``.state()``.

One frame is ``frame_dt`` (1/60 s) of simulated time, split into substeps by a CFL condition
(no particle moves more than ``cfl`` of its radius per substep; the peer leaks through walls at
1/60 s steps).
"""
from __future__ import annotations

import logging
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from . import backend
from .config import ConfigError
from .methods import get_method
from .scenes import Scene, load_scene

log = logging.getLogger("vipfluid")
EMIT_MEMORY = 8   # layers per emitter whose particles' targets choose its next emission level


@dataclass
class FrameStats:
    frame: int
    sim_time: float
    wall_ms: float
    particles: int
    mass: float
    density_error: float        # mean over substeps of the mean compression after the last iteration
    density_error_max: float    # largest single-particle compression seen in the frame
    iterations: int             # solver iterations, summed over the frame's substeps
    substeps: int
    dt_min: float
    emitted: int
    removed: int
    max_neighbors: int
    max_speed: float
    warnings: str = ""
    particles_per_level: str = ""   # "n0;n1;...;nN-1", level 0 finest
    s_mean: float = float("nan")    # saliency statistics (vip)
    s_max: float = float("nan")
    f_a_mean: float = float("nan")
    f_m_mean: float = float("nan")
    f_T_mean: float = float("nan")
    splits: int = 0
    merges: int = 0
    adapt_ms: float = 0.0           # G-buffer + saliency + split/merge time in the frame
    clock: str = ""                 # frame clock feeding Eq. 11: "model" | "wall"
    clock_ms: float = float("nan")  # this frame's time on that clock
    tau: float = float("nan")       # Eq. 11 over the window before this frame (what Alg. 3 decided on)
    beta: float = 1.0               # Alg. 3 l. 8 (1: every particle solved)
    active_fraction: float = 1.0    # solved particles / live particles at the start of the frame
    restabilise_iterations: int = 0  # position-only iterations before the frame (vip-tsp after unsolved ones)

    def row(self) -> dict:
        return asdict(self)


class Simulation:
    """A PBF simulation of one scene with one method.

    Parameters
    ----------
    scene: a shipped scene name, a path to a scene TOML, or a :class:`Scene`.
    n_star: baseline count n* (coarsest-level particles of the reference volume, §5.2.1);
        default from the scene.
    method: ``lores`` | ``hires`` | ``fovfluid`` | ``vip`` | ``vip-tsp`` (:mod:`vipfluid.methods`).
    seed: seeds the initial jitter (and every later random choice).
    arch: Taichi backend (cpu | cuda | vulkan | auto), initialised on first use.
    solver: overrides of :class:`vipfluid.config.SolverConfig` fields.
    capacity: at least this many particle slots (e.g. to load another method's state).
    adaptivity: settings of :class:`vipfluid.adaptivity.AdaptivityConfig` (split/merge, churn
        limits, blending; adaptive methods), plus ``level_hysteresis`` (levels of margin before a
        vip particle coarsens, docs/decisions/adaptivity-hysteresis.md).
    temporal: settings of :class:`vipfluid.temporal.TemporalConfig` (the frame clock and the
        PTPE window are kept for every method; the acceleration acts in ``vip-tsp`` only).
    """

    def __init__(self, scene: str | Path | Scene = "single-dam", n_star: int | None = None, method: str = "hires",
                 seed: int = 0, arch: str = "cpu", solver: dict | None = None, gaze: str = "center",
                 saliency: dict | None = None, view_size: tuple[int, int] = (640, 360),
                 fovea_deg: float = 7.5, band_deg: float = 5.0, temporal: dict | None = None,
                 capacity: int | None = None, adaptivity: dict | None = None):
        self.scene = scene if isinstance(scene, Scene) else load_scene(scene)
        self.method = get_method(method)
        self.n_star = int(n_star if n_star is not None else self.scene.defaults.n_star)
        if self.n_star < 8:
            raise ConfigError(f"n_star: expected an integer >= 8, got {self.n_star}")
        if not isinstance(seed, int) or seed < 0:
            raise ConfigError(f"seed: expected a non-negative integer, got {seed!r}")
        self.seed = seed
        overrides = dict(solver or {})
        if self.method.adaptive and "max_neighbors" not in overrides and "max_neighbors" not in self.scene.solver:
            overrides["max_neighbors"] = 192   # a coarse particle among fine ones has ~130 (pbf-mixed-mass.md)
        self.cfg = self.scene.solver_config(**overrides)
        if not (0 < fovea_deg < 90 and 0 <= band_deg < 90):
            raise ConfigError(f"fovea_deg/band_deg: expected 0 < fovea < 90 and 0 <= band < 90 degrees, got {fovea_deg}, {band_deg}")
        self.fovea_deg, self.band_deg = float(fovea_deg), float(band_deg)
        ad_cfg = dict(adaptivity or {})
        self.level_hysteresis = float(ad_cfg.pop("level_hysteresis", 0.5))
        if not 0.0 <= self.level_hysteresis <= 4.0:
            raise ConfigError(f"adaptivity.level_hysteresis: expected 0 <= value <= 4 levels, got {self.level_hysteresis}")
        self._adapt_overrides = ad_cfg
        from .temporal import TemporalConfig
        from .temporal.controller import FrameClock
        self.temporal_cfg = TemporalConfig.from_dict({**self.scene.temporal, **(temporal or {})})
        self.clock = FrameClock(self.temporal_cfg, seed)
        self.arch = backend.init(arch)

        from .solver.boundary import Boundary
        from .solver.particles import LevelTable, Particles
        from .solver.pbf import MAX_DISC, PBFSolver
        from .solver.sources import EmitterState, fill_box

        sc, cfg = self.scene, self.cfg
        N = cfg.n_levels
        capacity_min = capacity
        self.table = LevelTable.from_baseline(sc.reference_volume, self.n_star, N, sc.fluid.rest_density,
                                              cfg.support_factor)
        self.rng = np.random.default_rng(seed)
        level0 = self.method.initial_level(N)
        dx = float(self.table.spacing(level0))
        blocks = [fill_box(b.min, b.max, dx, self.rng, cfg.jitter) for b in sc.fluid.blocks]
        x0 = np.concatenate(blocks) if blocks else np.zeros((0, 3))
        lo_level, _ = self.method.level_range(N)
        finest_dx = float(self.table.spacing(lo_level))
        capacity = int(math.ceil(cfg.capacity_factor * sc.reference_volume / finest_dx**3)) + len(x0) // 16 + 1024
        capacity = max(capacity, len(x0) + 1024, int(capacity_min or 0))
        self.capacity = capacity

        self.particles = Particles(capacity)
        self.particles.set(x0, np.zeros_like(x0), np.full(len(x0), level0), self.table)
        planes = [(c.point, c.normal) for c in sc.colliders if c.type == "plane"]
        boxes = [(c.min, c.max) for c in sc.colliders if c.type == "box"]
        self.boundary = Boundary(sc.domain.min, sc.domain.max, planes, boxes)
        self.solver = PBFSolver(self.particles, self.boundary, self.table, cfg,
                                sinks=[(s.min, s.max) for s in sc.sinks],
                                stable_sort=cfg.deterministic and self.arch == "cpu",
                                level_range=self.method.level_range(N))
        # emitters
        self.emitters = []
        off = 0
        discs = []
        el = self.method.emit_level(N)
        lo_l, hi_l = self.method.level_range(N)
        for e in sc.emitters:
            # adaptive methods: a disc per level, the level following the targets of what the
            # emitter emitted last (adaptivity-churn.md); it starts at the method's emit level
            levels = {l: float(self.table.spacing(l)) for l in range(lo_l, hi_l + 1)} if self.method.adaptive else None
            st = EmitterState(e, float(self.table.spacing(el)), el, off, levels=levels)
            off += st.size
            discs.append(st.all_discs())
            self.emitters.append(st)
        if off > MAX_DISC:
            raise ConfigError(f"emitters: the nozzles hold {off} particles per layer at this n*, more than {MAX_DISC}")
        if discs:
            self.solver.set_disc(np.concatenate(discs))
        self.gaze_spec = gaze
        self.view_size = tuple(int(v) for v in view_size)
        self.saliency = self.adapt = self.gbuf = self.tsp = None
        self.last_targets: dict = {}
        self.last_saliency: dict | None = None
        self.keep_saliency = False      # copy x, r, s each frame (for --view saliency)
        if self.method.adaptive:
            # the scene's [saliency] section, then the caller's settings
            self._init_adaptive({**self.scene.saliency, **(saliency or {})})
        self.frame = 0
        self.time = 0.0
        self.initial_mass = self.solver.total_mass()
        self.emitted_total = 0
        self.removed_total = 0
        self._capacity_warned = False

    def _init_adaptive(self, saliency_cfg: dict) -> None:
        """Gaze, the G-buffer renderer, the saliency model and split/merge (§3.2-3.3)."""
        import taichi as ti

        from .adaptivity import Adaptivity, AdaptivityConfig
        from .config import validate
        from .gaze import gaze_from_spec
        from .render.scene_view import camera_for, renderer_for
        from .saliency import SaliencyConfig, SaliencyModel

        sc, N = self.scene, self.cfg.n_levels
        w, h = self.view_size
        self.camera = camera_for(sc, w, h)
        self.gaze = gaze_from_spec(self.gaze_spec, self.camera)
        # the G-buffer of the previous frame feeds the saliency model (Fig. 2); "normal" mode skips shading
        # (public: scripts/figures.py); depth and normals only, no thickness or shading pass
        self.gbuf = renderer_for(sc, "normal", False, w, h, N, share_buffers=False, gbuffer_only=True)
        lo, hi = sc.domain.min, sc.domain.max
        self.saliency = SaliencyModel(validate(SaliencyConfig, {"n_levels": N, **saliency_cfg}, "saliency"),
                                      self.capacity, lo, hi, self.table)
        self.adapt = Adaptivity(self.particles, self.table,
                                validate(AdaptivityConfig, {"seed": self.seed, **self._adapt_overrides}, "adaptivity"),
                                self.capacity, domain=(lo, hi), boundary=self.boundary)
        self.solver.blend_time = self.adapt.cfg.blend_time
        # the solver's per-particle state (|ω|, the blending offset and XSPH boost) and the
        # adaptivity's history are in the particles' registry already, with their rules
        # (docs/decisions/field-registry.md): every sort, split, merge and compaction moves them
        if self.method.policy == "vip" and self.adapt.cfg.saliency_every > 1:
            # between two evaluations each particle keeps its saliency (children inherit it,
            # a merge averages it, an emitted particle starts at 0 until the next evaluation)
            from .solver.particles import COPY, MASS
            self.particles.fields.add("s", self.saliency.s, "saliency", split=COPY, merge=MASS, emit=0, reset=0)
        self._last_eval = None        # frame of the last saliency evaluation
        self._target = ti.field(ti.i32, self.capacity)
        if self.method.temporal:
            from .temporal.controller import TemporalController
            self.tsp = TemporalController(self.temporal_cfg, self.particles, self.solver, self.adapt, self.table,
                                          lo, hi, self.seed, self.cfg.frame_dt)
        self.adapt_timings: dict[str, float] = {}

    def _adapt_frame(self) -> dict:
        """Saliency (or the fovea) -> target levels -> split/merge (Alg. 1-2), before the solver.

        Phase times (ms, synchronised) are kept in ``adapt_timings``."""
        import taichi as ti
        p = self.particles
        n = p.n
        from .timing import PhaseTimer
        timer = PhaseTimer(sync=ti.sync)
        T = timer.times
        lap = timer.lap

        blend = self.adapt.cfg.blend_time > 0
        # neighbour lists and densities: the churn gate's neighbours, f_T (Eq. 6) and, with
        # blending, the constraint every particle reads before the events; the last substep's
        # lists where they still hold every particle in this order (pbf.measure_density)
        self.solver.measure_density(reuse=True)
        if blend:
            self.solver.capture_reference(self.adapt.ref)
        lap("density")
        gs = self.gaze.sample(self.time, self.camera)
        k = self.adapt.cfg.saliency_every
        fresh = (self.method.policy != "vip" or self._last_eval is None
                 or not 0 <= self.frame - self._last_eval < k)     # (a restored earlier frame: evaluate)
        self._targets(gs, hysteresis=True, lap=lap, evaluate=fresh)
        if fresh:
            self._last_eval = self.frame
        out = dict(self.last_targets)
        if fresh:        # the layers' targets are only fresh right after an evaluation
            self._emit_levels()
        lap("target")
        st = self.adapt.update(self._target, n, neighbors=self.solver.grid)
        lap("split_merge")
        per = list(st["particles_per_level"])
        present = [l for l, c in enumerate(per) if c > 0] or [0]
        self.solver.set_level_range(min(present), max(present), counts=per)
        self.saliency.set_level_range(min(present), max(present))
        if st["splits"] or st["merges"]:
            if blend:   # events neutral: each particle reads its old constraint (pbf.py, δ),
                # from the densities the first substep measures on its own lists (defer_blend)
                self.solver.defer_blend(self.adapt.ref, self.adapt.since_change, self.adapt.cfg.blend_xsph)
            else:       # Alg. 1-2 as printed: position-only relaxation
                out["relax_error"] = self.solver.relax(self.cfg.relax_iterations)
        lap("relax")
        self.adapt_timings = T
        out.update(splits=st["splits"], merges=st["merges"], per_level=per,
                   capacity_refusals=st.get("capacity_refusals", 0))
        return out

    def _emit_levels(self) -> None:
        """Each emitter emits next at the median target level of the particles of its last
        layers that are still live (so emitted particles enter at their target level)."""
        if not self.emitters or not any(e.recent for e in self.emitters):
            return
        n = self.particles.n
        pid = self.particles.pid.to_numpy()[:n]
        tgt = self._target.to_numpy()[:n]
        for e in self.emitters:
            mask = np.zeros(n, bool)
            for p0, k in e.recent:
                mask |= (pid >= p0) & (pid < p0 + k)
            if mask.any():
                e.set_level(int(np.round(np.median(tgt[mask]))))

    def _targets(self, gs, hysteresis: bool, lap=lambda name: None, evaluate: bool = True):
        """Target levels of the live particles into ``_target`` (returned): Eq. 9 from the
        saliency (vip, with the coarsening hysteresis) or the fovea (fovfluid). ``lap`` times
        the phases; the saliency statistics are left in ``last_targets``. ``evaluate=False``
        (vip, between two evaluations, ``saliency_every``): Eq. 9 from the saliency each
        particle carries, no G-buffer and no saliency pass."""
        p = self.particles
        n = p.n
        out: dict = {}
        if self.method.policy == "vip":
            if evaluate:
                self.gbuf.render_fields(p.x, p.r, n=n, level=p.level)
                lap("gbuffer")
                out = self.saliency.compute(p, n, self.solver.rho, self.gbuf.gbuffer, self.camera, gs,
                                            lead=self.adapt.cfg.gaze_lead)
                lap("saliency")
            else:
                out = dict(self.saliency.last_stats, held=True)
            from .saliency.fovea import hysteresis_levels
            hysteresis_levels(n, self.cfg.n_levels, self.level_hysteresis if hysteresis else 0.0, self.saliency.s,
                              p.level, self._target)
            if self.tsp is not None:
                self.tsp.carry_saliency(self.saliency.s, n)
                self.tsp.pause_splits(self._target, n)
            if self.keep_saliency:
                self.last_saliency = {"x": p.x.to_numpy()[:n], "r": p.r.to_numpy()[:n],
                                      "s": self.saliency.s.to_numpy()[:n], "gaze": gs.overlay(self.camera, False)}
        else:
            from .saliency.fovea import fovea_levels
            fovea_levels(n, p.x, p.level, self._target, gs.eye, gs.direction, self.fovea_deg, self.band_deg,
                         self.cfg.n_levels, v=p.v, lead=self.adapt.cfg.gaze_lead, band=self.adapt.cfg.fovea_band)
        self.last_targets = out
        return self._target

    # ------------------------------------------------------------------ stepping
    def step(self) -> FrameStats:
        """Advance one frame (frame_dt of simulated time); return its statistics."""
        cfg = self.cfg
        t0 = time.perf_counter()
        ad: dict = {}
        adapt_ms = 0.0
        if self.method.adaptive:
            ta = time.perf_counter()
            ad = self._adapt_frame()
            adapt_ms = (time.perf_counter() - ta) * 1e3
        tau = self.clock.window.state().tau
        restab = self.tsp.restabilise() if self.tsp is not None else 0
        tp = self.tsp.begin_frame(tau) if self.tsp is not None else {"beta": 1.0, "active_fraction": 1.0}
        solved = self.particles.n - self.solver.n_inactive
        remaining = cfg.frame_dt
        sub = its = emitted = removed = 0
        errs, err_max, max_nbr, dt_min = [], 0.0, 0, math.inf
        warnings = []
        while remaining > 1e-12:
            left = cfg.max_substeps - sub
            dt = self.solver.cfl_dt(remaining)
            if not (math.isfinite(dt) and dt > 0.0):
                raise FloatingPointError(f"frame {self.frame + 1}: the CFL time step fell to {dt} s, largest speed "
                                         f"{self._max_speed():.3g} m/s (the simulation blew up)")
            n_needed = math.ceil(remaining / dt - 1e-9)
            if n_needed > left:
                if "cfl" not in warnings:
                    warnings.append("cfl")
                    log.warning("frame %d: CFL asks for %d more substeps, max_substeps=%d caps it",
                                self.frame, n_needed, cfg.max_substeps)
                n_needed = left
            dt = remaining / max(n_needed, 1)
            st = self.solver.substep(dt)
            self.time += dt
            remaining -= dt
            sub += 1
            its += st.iterations
            errs.append(st.density_error)
            err_max = max(err_max, st.density_error_max)
            max_nbr = max(max_nbr, st.max_neighbors)
            removed += st.removed
            dt_min = min(dt_min, dt)
            emitted += self._emit(self.time - dt, dt)
        if max_nbr > cfg.max_neighbors:
            warnings.append("neighbors")
            log.warning("frame %d: a particle had %d neighbours, more than max_neighbors=%d (extra dropped)",
                        self.frame, max_nbr, cfg.max_neighbors)
        if self.tsp is not None:
            self.tsp.end_frame()
        self.frame += 1
        self.emitted_total += emitted
        self.removed_total += removed
        wall = (time.perf_counter() - t0) * 1e3
        n = self.particles.n
        clock_ms = self.clock.frame_ms(wall, solved, n, self.frame)
        self.clock.push(clock_ms)
        vmax = self._max_speed()
        if not math.isfinite(vmax):
            raise FloatingPointError(f"frame {self.frame}: non-finite velocity (the simulation blew up)")
        if ad.get("capacity_refusals"):
            warnings.append("capacity")
        per = ad.get("per_level") or self.levels_histogram()
        nan = float("nan")
        return FrameStats(self.frame, self.time, wall, n, self.solver.total_mass(), float(np.mean(errs)) if errs else 0.0,
                          err_max, its, sub, dt_min, emitted, removed, max_nbr, vmax, ";".join(warnings),
                          ";".join(str(int(c)) for c in per), ad.get("s_mean", nan), ad.get("s_max", nan),
                          ad.get("f_a_mean", nan), ad.get("f_m_mean", nan), ad.get("f_T_mean", nan),
                          int(ad.get("splits", 0)), int(ad.get("merges", 0)), adapt_ms, self.temporal_cfg.clock,
                          clock_ms, tau, tp["beta"], tp["active_fraction"], restab)

    def load_state(self, state, time: float | None = None, frame: int | None = None, convert: bool = True) -> dict:
        """Replace the particles with ``state`` (x, v, level as from :meth:`state`, or a
        :class:`~vipfluid.state.State` of any method, or its file) at ``time`` (default: the
        State's, else 0). Only x, v and level are read: every other registered field takes its
        reset rule (docs/decisions/field-registry.md); :meth:`set_state` restores a whole state.

        With ``convert`` the set becomes this method's (§5.2.1's checkpoint conversion,
        adaptivity/convert.py): a fixed-level method merges it towards its level, an adaptive one
        towards the target levels its saliency (or fovea) gives this state; the conversion is then
        an adaptivity event like a frame's merges: every particle reads the constraint it read
        before it (δ, decaying over the blend time) and the merged ones get the XSPH boost
        (docs/decisions/eval-conversion.md). Every emitter takes up its phase from the state: its
        next layer leaves one layer spacing after the last one in the nozzle. Returns
        {"particles", "unconverted"} (particles finer than asked: no partner within reach) and,
        after a conversion, "relax_iterations" (the settling projections it took)."""
        from .adaptivity.convert import coarsen
        from .state import State
        if isinstance(state, (str, Path)):
            state = State.load(state)
        if isinstance(state, State):
            time = state.time if time is None else time
            frame = state.frame if frame is None else frame
            state = state.particles()
        time, frame = (0.0 if time is None else time), (0 if frame is None else frame)
        x, v, level = (np.asarray(state[k]) for k in ("x", "v", "level"))
        N = self.cfg.n_levels
        lo, hi = self.method.level_range(N)
        self._set_particles(x, v, level, time, frame)
        target, relaxed = np.full(len(x), lo), 0
        if convert and self.method.adaptive:
            self.solver.relax(1)                                  # densities of this state (f_T, Eq. 6)
            target = self.evaluate_targets()
            order = self.particles.pid.to_numpy()[: len(x)]       # the relaxation sorted the particles:
            x, v, level = x[order], v[order], level[order]        # the targets are in that order (pid = input index)
        if convert and (target > level).any():
            x, v, level, made = coarsen(x, v, level, target, self.table.radius, merged=True)
            self._set_particles(x, v, level, time, frame)
            # merged pairs overlap their neighbours and s_corr's pair repulsion is out of balance:
            # settle both without velocity (docs/decisions/conversion-settle.md)
            self.solver.relax(self.cfg.convert_relax_iterations, settle=self.cfg.convert_settle)
            relaxed = self.solver.relax_iterations_run
            self._blend_conversion(made)
        self._sync_emitters()
        self.initial_mass = self.solver.total_mass()
        lv = self.particles.level.to_numpy()[: self.particles.n]
        return {"particles": int(self.particles.n), "unconverted": int(np.sum(lv < lo)) if not self.method.adaptive else 0,
                "relax_iterations": relaxed}

    def _blend_conversion(self, made: np.ndarray) -> None:
        """The conversion as an event (pbf.py's blending): the state before it was a solved HiRes
        frame, so each particle read no constraint before it: its reference is min(ρ_i/ρ0 - 1, 0)
        and δ_i = max(ρ_i/ρ0 - 1, 0), the compression the conversion made, decaying over the blend
        time; the particles merges made get the XSPH boost. Without it the merged state's
        compression (2-3 % of it at the interfaces, the leftovers' neighbourhoods) is corrected in
        one substep, which sprays. An under-dense particle (the free surface, where the coarse
        kernel reaches further into the air) keeps δ = 0: the constraint is compression only, and
        a negative δ would make it resist compression from its deficit on (a stiffer surface).
        ``made`` is in coarsen's order, which the relaxation's sort changed: it follows the pids
        (docs/decisions/eval-conversion.md)."""
        from .adaptivity.config import AdaptivityConfig
        cap = self.capacity
        ref, since = self._conversion_blend_fields()
        self.solver.measure_density()                          # ρ at x, in the particles' present order
        n = self.particles.n
        made = np.asarray(made, bool)[self.particles.pid.to_numpy()[:n]]   # pid = index in coarsen's output
        r = np.zeros(cap, np.float32)
        r[:n] = np.minimum(self.solver.rho.to_numpy()[:n] / self.table.rest_density - 1.0, 0.0)
        ref.from_numpy(r)
        s = np.ones(cap, np.int32)
        s[:n] = np.where(made, 0, 1)
        since.from_numpy(s)
        boost = self.adapt.cfg.blend_xsph if self.adapt else AdaptivityConfig().blend_xsph
        self.solver.defer_blend(ref, since, boost)

    def _conversion_blend_fields(self):
        """The (ref, since) fields of a conversion's blend: once per Simulation, not per load."""
        import taichi as ti
        if getattr(self, "_conversion_fields", None) is None:
            self._conversion_fields = (ti.field(ti.f32, self.capacity), ti.field(ti.i32, self.capacity))
        return self._conversion_fields

    def _sync_emitters(self) -> None:
        """Each emitter's phase from the particles: ``travel`` is how far the layer nearest the
        nozzle has moved out along the jet (the next layer leaves at one layer spacing), so a
        loaded state's last layer and the first emitted one do not overlap. A nozzle with no
        particle in front of it within a few layers emits at once, as at the start."""
        n = self.particles.n
        if not self.emitters or n == 0:
            return
        xs = self.particles.x.to_numpy()[:n].astype(np.float64)
        for e in self.emitters:
            d = xs - np.asarray(e.spec.center, np.float64)
            along = d @ e.dir
            across = np.linalg.norm(d - along[:, None] * e.dir, axis=1)
            near = (across <= 1.05 * e.spec.radius) & (along >= -1e-6) & (along < 4.0 * e.due)
            e.travel = float(max(along[near].min(), 0.0)) if near.any() else e.due
            e.recent = []                                     # pids of another particle set

    def _set_particles(self, x, v, level, time: float, frame: int) -> None:
        if len(x) > self.capacity:
            raise ConfigError(f"state: {len(x)} particles exceed this simulation's capacity {self.capacity}")
        self.particles.set(x, v, level, self.table)
        self.particles.fields.reset()                         # every field's reset rule (its registry entry)
        self.solver.set_active(None)
        self.solver.clear_particle_state()                    # and the solver's host side: a pending blend, the lists
        present = sorted(set(np.asarray(level).tolist())) or [0]
        coarsest = max(present[-1], self.method.level_range(self.cfg.n_levels)[0])   # the grid's allocated cells
        self.solver.set_level_range(present[0], coarsest)
        self.time, self.frame = float(time), int(frame)
        self.clock.window.reset()
        if self.method.adaptive:
            self.adapt.reset_history()
            self.saliency.set_level_range(present[0], coarsest)
            self.saliency.reset()
            self._last_eval = None      # the new particles carry no saliency: evaluate next frame

    def levels_histogram(self) -> list[int]:
        lv = self.particles.level.to_numpy()[: self.particles.n]
        return np.bincount(lv, minlength=self.cfg.n_levels).tolist()

    def run(self, frames: int, callback=None) -> list[FrameStats]:
        out = []
        for _ in range(frames):
            s = self.step()
            out.append(s)
            if callback:
                callback(self, s)
        return out

    def _emit(self, t: float, dt: float) -> int:
        total = 0
        p = self.particles
        for e in self.emitters:
            for travel in e.layers_due(t, dt):
                k = len(e.disc)
                if p.n + k > p.capacity:
                    e.refused += k
                    if not self._capacity_warned:
                        log.warning("capacity %d reached at t=%.3f s: emitter paused (raise capacity_factor)",
                                    p.capacity, self.time)
                        self._capacity_warned = True
                    continue
                e.recent = (e.recent + [(p.next_pid, k)])[-EMIT_MEMORY:]
                self.solver.emit(k, e.offset, np.asarray(e.spec.center) + e.dir * travel, e.dir * e.spec.speed, e.level)
                e.emitted += k
                total += k
        return total

    def _max_speed(self) -> float:
        n = self.particles.n
        if n == 0:
            return 0.0
        v = self.particles.v.to_numpy()[:n]
        return float(np.sqrt(np.max(np.einsum("ij,ij->i", v, v))))

    # ------------------------------------------------------------------ access
    def evaluate_targets(self) -> np.ndarray:
        """A fresh Eq. 9 target level of every live particle, in the particles' current order
        (``state()``'s): vip evaluates its saliency model now (the previous frame's G-buffer
        rendered anew, Eq. 1-8, no coarsening hysteresis), fovfluid its fovea. The model's
        per-particle fields (``saliency.numpy``) then belong to this order; between evaluations
        they keep the order of the last one. Like a frame's evaluation it advances the model's
        running normalisation. For diagnostics (scripts/saliency_terms.py) and conversions."""
        if not self.method.adaptive:
            raise ConfigError(f"method: expected an adaptive method (vip, fovfluid) for target levels, got {self.method.name}")
        gs = self.gaze.sample(self.time, self.camera)
        return self._targets(gs, hysteresis=False).to_numpy()[: self.particles.n]

    def state(self) -> dict[str, np.ndarray]:
        """Copies of the live particles: x (n,3) m, v (n,3) m/s, m (n) kg, r (n) m, h, level, pid,
        then every other per-particle field registered with ``snapshot=True``
        (``particles.fields``, docs/decisions/field-registry.md)."""
        return self.particles.numpy()

    def get_state(self):
        """The whole state now (:class:`vipfluid.state.State`): every registered per-particle
        field marked ``saved`` (live rows), each component's host state and the Taichi data
        that carries over a frame. :meth:`set_state` on a simulation of the same configuration
        (or :meth:`from_state`) gives the bits of the run that never stopped."""
        from .state import State
        p = self.particles
        n = p.n
        arrays: dict = {}
        host = {
            "simulation": {"frame": self.frame, "time": self.time, "emitted_total": self.emitted_total,
                           "removed_total": self.removed_total, "capacity_warned": self._capacity_warned,
                           "initial_mass": self.initial_mass, "rng": self.rng.bit_generator.state,
                           "last_eval": getattr(self, "_last_eval", None),
                           "last_targets": dict(getattr(self, "last_targets", {}) or {})},
            "particles": p.state_dict(),
            "solver": self.solver.state_dict(arrays),
            "clock": {"fps": list(self.clock.window._fps)},
            "emitters": [e.state_dict() for e in self.emitters],
        }
        if self.method.adaptive:
            host["adaptivity"] = self.adapt.state_dict()
            host["saliency"] = self.saliency.state_dict()
        if self.tsp is not None:
            host["temporal"] = self.tsp.state_dict(arrays)
        fields = {e.name: e.field.to_numpy()[:n] for e in p.fields if e.saved}
        return State(fields, host, arrays, self.describe())

    def set_state(self, state) -> None:
        """Put ``state`` (a :class:`~vipfluid.state.State` or a path to its file) back. It must
        come from a simulation of this method, scene, n* and capacity with the same registered
        fields; a partial state (an old eval checkpoint) is refused: :meth:`load_state` converts
        one."""
        from .state import State
        if not isinstance(state, State):
            state = State.load(state)
        if not state.complete:
            raise ConfigError("state: a partial state (x, v, level only): use load_state to convert it")
        cfg = state.config or {}
        for k, mine in (("method", self.method.name), ("n_star", self.n_star), ("capacity", self.capacity)):
            if k in cfg and cfg[k] != mine:
                raise ConfigError(f"state: {k} {cfg[k]!r} does not match this simulation's {mine!r}")
        want = [e.name for e in self.particles.fields if e.saved]
        missing = [k for k in want if k not in state.fields]
        if missing:
            raise ConfigError(f"state: missing per-particle field {missing[0]!r} (saved by this simulation)")
        h = state.host
        self.particles.load_state_dict(h["particles"], state.fields)
        sim = h["simulation"]
        self.frame, self.time = int(sim["frame"]), float(sim["time"])
        self.emitted_total, self.removed_total = int(sim["emitted_total"]), int(sim["removed_total"])
        self._capacity_warned, self.initial_mass = bool(sim["capacity_warned"]), float(sim["initial_mass"])
        self.rng.bit_generator.state = sim["rng"]
        self.last_targets = dict(sim.get("last_targets") or {})
        self.clock.window.reset()
        for f in h["clock"]["fps"]:
            self.clock.window._fps.append(f)
        if len(h["emitters"]) != len(self.emitters):
            raise ConfigError(f"state: {len(h['emitters'])} emitters, this scene has {len(self.emitters)}")
        for e, d in zip(self.emitters, h["emitters"], strict=True):
            e.load_state_dict(d)
        blend = self._conversion_blend_fields() if h["solver"].get("pending_blend") is not None else None
        self.solver.load_state_dict(h["solver"], state.arrays, blend)
        if self.method.adaptive:
            self._last_eval = sim.get("last_eval")
            self.adapt.load_state_dict(h["adaptivity"])
            self.saliency.load_state_dict(h["saliency"])
        if self.tsp is not None:
            self.tsp.load_state_dict(h["temporal"], state.arrays)

    @classmethod
    def from_state(cls, state, arch: str | None = None) -> Simulation:
        """The simulation a state (or its file) was saved from, at that state: its recorded
        configuration (:meth:`from_config`), then :meth:`set_state`."""
        from .state import State
        if not isinstance(state, State):
            state = State.load(state)
        if state.config is None:
            raise ConfigError("state: no configuration recorded (expected a state file from get_state)")
        sim = cls.from_config(state.config, arch=arch)
        sim.set_state(state)
        return sim

    def outside_domain(self) -> int:
        return int(self.boundary.outside(self.state()["x"], tol=1e-5).sum())

    def describe(self) -> dict:
        """The resolved configuration (for manifests)."""
        return {
            "scene": self.scene.model_dump(mode="json"),
            "method": self.method.name,
            "n_star": self.n_star,
            "seed": self.seed,
            "arch": self.arch,
            "solver": self.cfg.model_dump(mode="json"),
            "levels": self.table.as_dict(),
            "capacity": self.capacity,
            "gaze": self.gaze_spec if self.method.adaptive else None,
            "saliency": self.saliency.cfg.model_dump(mode="json") if self.saliency else None,
            "adaptivity": ({**self.adapt.cfg.model_dump(mode="json"), "level_hysteresis": self.level_hysteresis}
                           if self.adapt else None),
            "fovea_deg": self.fovea_deg if self.method.policy == "fovfluid" else None,
            "band_deg": self.band_deg if self.method.policy == "fovfluid" else None,
            "temporal": self.temporal_cfg.model_dump(mode="json"),
            "view_size": list(self.view_size),
            "initial_particles": int(self.particles.n),
            "initial_mass": self.initial_mass,
        }

    @classmethod
    def from_config(cls, config: dict, arch: str | None = None) -> Simulation:
        """The Simulation a manifest's ``config`` (:meth:`describe`) describes: the same scene,
        method, seed and every setting, so its frames are the same bits on the same machine and
        backend (tests/test_manifest_rebuild.py). ``arch`` overrides the recorded backend."""
        from .scenes import scene_from_dict
        c = dict(config)
        for k in ("scene", "method", "n_star", "seed", "arch", "solver", "capacity"):
            if k not in c:
                raise ConfigError(f"config: missing field {k!r} (expected a manifest's config section)")
        try:
            scene = scene_from_dict(c["scene"], "config.scene")
            ad = c.get("adaptivity")
            if ad is not None:
                ad = {k: v for k, v in ad.items() if k != "seed"}
            kw = dict(n_star=int(c["n_star"]), method=c["method"], seed=int(c["seed"]), arch=arch or c["arch"],
                      solver=c["solver"], saliency=c.get("saliency"), temporal=c.get("temporal"),
                      capacity=int(c["capacity"]), adaptivity=ad)
        except KeyError as err:
            raise ConfigError(f"config: missing field {err.args[0]!r} (expected a manifest's config section)") from None
        if c.get("gaze") is not None:
            kw["gaze"] = c["gaze"]
        if c.get("view_size") is not None:
            kw["view_size"] = tuple(int(v) for v in c["view_size"])
        for k in ("fovea_deg", "band_deg"):
            if c.get(k) is not None:
                kw[k] = float(c[k])
        if kw["saliency"] is not None:
            kw["saliency"] = {k: v for k, v in kw["saliency"].items() if k != "n_levels"}
        return cls(scene, **kw)
