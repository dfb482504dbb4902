"""Multi-level particles: Alg. 1 split, Alg. 2 merge, rollback and compaction (§3.3).

One frame (``Adaptivity.update``), the host step::

    begin()      history follows the particles (pid check), frames-since-split/-change += 1
    gate()       churn limits: persistence, change guard, one level per event, neighbour gap
    split()      Alg. 1: k = level - target levels finer -> 2^k children, appended after n
    merge()      Alg. 2: same-level pairs -> one particle a level coarser, with rollback
    compact()    drop the merged-away slots, stable (same order on every run)

The gate is where we depart from Alg. 1-2 (docs/decisions/adaptivity-churn.md): a level changes
only after its target has pointed the same way for ``persist_*`` frames, not again within
``change_guard_frames``, one level per event, splits and merges on alternate frames, and never
so that two neighbours end up more than ``level_gap`` levels apart. ``AdaptivityConfig.paper()``
switches all of it off.

Levels follow Eq. 10 through :class:`LevelTable`: level 0 is the finest, r_l = 2^(l/3) r*,
m_l = 2^l m*, h_l = support_factor r_l. Every particle written here takes m, r, h from the
table, so masses stay exact multiples of m* and a split or merge conserves mass exactly.

State owned here (capacity-sized, index-aligned with the particle arrays): ``since_split``
(frames since the particle, or the particle it was split from, was split; saturates) and
``hist_pid`` (the pid that history belongs to), the churn state, ``carry`` and ``ref``. They are
registered in the particles' one field registry (``particles.fields``, with what split and
merge do to each), which the solver's sort, this module's split, merge and compaction and
every other event walk (docs/decisions/field-registry.md). If something permutes the particle
arrays without moving the registered fields, the pid check notices and remaps on the host.
"""

import logging
import time

import numpy as np
import taichi as ti

from ..solver.grid import Cells, NeighborGrid, cell_size_for, for_all_in_reach, for_all_neighbors
from ..solver.kernels import CUBIC, density_pair_ih, density_terms_ti
from ..solver.particles import COMPUTED, COPY, IGNORE, KEEP, MASS, MAX, MIN, LevelTable, Particles
from .config import AdaptivityConfig
from ..solver.scan import BlockScan

log = logging.getLogger("vipfluid")

SINCE_MAX = 1 << 30          # "never split": saturation of the frames-since-split counter
INV_SQRT3 = 0.5773502691896258

# the history a pid carries: the value of a pid without history (new, or after reset_history),
# used by the host remap and reset_history (hist_pid itself: -1)
HISTORY_FRESH = {"since_split": SINCE_MAX, "since_change": SINCE_MAX, "persist": 0, "last_dir": 0}

# merge state per particle
OPEN, MATCHED, REJECTED, NOT_CAND = 1, 2, 3, 0

# counters (indices into _ctr)
C_SPLIT, C_CHILDREN, C_REFUSED, C_MERGE, C_RB_OVERLAP, C_RB_RECENT, C_UNPAIRED, C_MISMATCH, C_WANT_MERGE, C_BALANCE = range(10)
N_CTR = 10


@ti.func
def _mix32(x):
    # lowbias32 (C. Wellons): a cheap, well-mixed u32 -> u32 hash, identical on every backend
    x ^= x >> ti.u32(16)
    x *= ti.u32(0x7FEB352D)
    x ^= x >> ti.u32(15)
    x *= ti.u32(0x846CA68B)
    x ^= x >> ti.u32(16)
    return x


@ti.func
def _diagonal(q):
    """Unit body diagonal q in 0..3 of the axis-aligned cube: (1,1,1), (1,1,-1), (1,-1,1), (-1,1,1)."""
    sx = 1.0 - 2.0 * ti.cast(q == 3, ti.f32)
    sy = 1.0 - 2.0 * ti.cast(q == 2, ti.f32)
    sz = 1.0 - 2.0 * ti.cast(q == 1, ti.f32)
    return ti.Vector([sx, sy, sz]) * INV_SQRT3


@ti.data_oriented
class Adaptivity:
    """Split and merge particles towards per-particle target levels, once per frame.

    Args:
        particles: the store to update in place (``n``, ``next_pid`` are updated too).
        table: level geometry (Eq. 10).
        config: :class:`AdaptivityConfig`.
        capacity: most live particles allowed (<= ``particles.capacity``); splits that would
            exceed it are refused, counted and logged once.
        domain: (lo, hi) corners (m) of the merge search grid; default the particles' bounding
            box at the first merge, padded by the coarsest support radius (particles outside
            still work: the grid clamps them into its border cells).
        boundary: the solids (:class:`vipfluid.solver.boundary.Boundary`), so that the split fit
            counts the density they add and does not put children into a wall.
    """

    def __init__(self, particles: Particles, table: LevelTable, config: AdaptivityConfig | None = None,
                 capacity: int | None = None, domain=None, boundary=None):
        self.p = particles
        self.table = table
        self.cfg = config if config is not None else AdaptivityConfig()
        self.capacity = min(int(capacity if capacity is not None else particles.capacity), particles.capacity)
        self.n_levels = int(table.n_levels)
        self.frame = 0
        self._warned_capacity = False
        self._warned_remap = False
        self._n_known = 0            # live count when the history was last written
        c = particles.capacity
        # per-level geometry in f32 (Eq. 10): m_l = 2^l m* is exact in f32
        lv = np.arange(self.n_levels)
        self.lv_m = ti.field(ti.f32, self.n_levels); self.lv_m.from_numpy(table.mass(lv).astype(np.float32))
        self.lv_r = ti.field(ti.f32, self.n_levels); self.lv_r.from_numpy(table.radius(lv).astype(np.float32))
        self.lv_h = ti.field(ti.f32, self.n_levels); self.lv_h.from_numpy(table.support(lv).astype(np.float32))
        # history (owned here; registered below, so every permutation moves it)
        self.since_split = ti.field(ti.i32, c)
        self.hist_pid = ti.field(ti.i32, c)
        self.hist_pid.fill(-1)
        self.since_split.fill(SINCE_MAX)
        # a per-particle scalar that follows the particles through split (children inherit),
        # merge (the larger of the two), compaction and reorders: vip-tsp's saliency s (Eq. 12)
        self.carry = ti.field(ti.f32, c)
        # churn state: frames since the level last changed (split or merge), and the signed count
        # of consecutive frames the target pointed finer (< 0) or coarser (> 0)
        self.since_change = ti.field(ti.i32, c)
        self.since_change.fill(SINCE_MAX)
        self.persist = ti.field(ti.i32, c)
        self.last_dir = ti.field(ti.i32, c)      # -1 last change was a split, +1 a merge, 0 none
        # the constraint C = ρ/ρ0 - 1 - δ each particle read before this frame's events: children
        # inherit it, a merged particle takes the mean (the solver's blending, pbf.py)
        self.ref = ti.field(ti.f32, c)
        # per-frame scratch
        self.tgt = ti.field(ti.i32, c)           # clamped target level
        self.ksplit = ti.field(ti.i32, c)        # levels this particle descends this frame
        self.fitq = ti.field(ti.i32, c)          # body diagonal of a fitted 1-level split (-1: random)
        self.state = ti.field(ti.i32, c)         # merge state (OPEN, MATCHED, ...)
        self.best = ti.field(ti.i32, c)          # proposed partner (index) or -1
        self.partner = ti.field(ti.i32, c)
        self.alive = ti.field(ti.i32, c)
        self.scan = BlockScan(c)
        self._ctr = ti.field(ti.i32, N_CTR)
        self._lvl_count = ti.field(ti.i32, max(self.n_levels, 1))
        self._tgt_stage = None                   # staging field for numpy targets
        self._domain = domain
        self.boundary = boundary  # solver.boundary.Boundary: the solids' density in the split fit
        self._has_boundary = boundary is not None
        self.grid = None  # NeighborGrid, made at the first merge
        # the per-particle state above, in the particles' one registry: what split and merge do
        # to each (the compaction, the solver's sort and ``reorder`` move all of them); an
        # emitted particle's slot is left as it is (the pid check gives its pid fresh history;
        # carry and ref are written for the current particles before each update)
        reg = particles.fields
        # (reset: no history, HISTORY_FRESH; carry and ref are rewritten before they are read)
        fresh = {**HISTORY_FRESH, "hist_pid": -1}
        for name, split, merge in (("since_split", 0, MIN), ("hist_pid", COMPUTED, KEEP), ("carry", COPY, MAX),
                                   ("since_change", 0, 0), ("persist", 0, 0), ("last_dir", -1, 1),
                                   ("ref", COPY, MASS)):
            reg.add(name, getattr(self, name), "adaptivity", split=split, merge=merge, emit=IGNORE,
                    reset=fresh.get(name, IGNORE))
        reg.on_permute.append(self._permuted)

    def follow(self, field, name: str | None = None) -> None:
        """Carry ``field`` (capacity-sized) through split (children inherit), merge (mass-weighted
        mean) and compaction, and every sort: it is registered in ``particles.fields`` (or, if
        it is already, given those two rules). Call before the first update: the kernels are
        compiled with the list as it is then."""
        reg = self.p.fields
        if self.frame > 0 or reg.frozen:
            raise RuntimeError("Adaptivity.follow: register fields before the first update")
        if reg.entry(field) is None:
            reg.add(name or f"followed{len(reg)}", field, "user", split=COPY, merge=MASS)
        else:
            reg.set_rules(field, split=COPY, merge=MASS)

    # ================================================================== public
    @property
    def history_fields(self) -> dict:
        """This stage's per-particle fields (registered in ``particles.fields``, owner "adaptivity")."""
        return {e.name: e.field for e in self.p.fields if e.owner == "adaptivity"}

    def reorder(self, order, n: int) -> None:
        """Permute this stage's per-particle fields like the particles: new slot i takes old
        slot ``order[i]`` (``order`` an i32 field).

        The solver's sort moves every registered field, these included: call this only where
        other code permuted the particle arrays itself, or the pid check in :meth:`update`
        remaps the history by pid on the host.
        """
        self.p.fields.freeze("adaptivity reorder")
        self._k_reorder(order, n)
        self._permuted(n)

    def _permuted(self, n: int) -> None:
        # the history of the first n slots is valid (it moved with the particles)
        self._n_known = max(self._n_known, int(n))

    def state_dict(self) -> dict:
        """The host side of the stage (its per-particle history is in the registry)."""
        return {"frame": self.frame, "n_known": self._n_known, "warned_capacity": self._warned_capacity,
                "warned_remap": self._warned_remap}

    def load_state_dict(self, d: dict) -> None:
        self.frame, self._n_known = int(d["frame"]), int(d["n_known"])
        self._warned_capacity, self._warned_remap = bool(d["warned_capacity"]), bool(d["warned_remap"])

    def reset_history(self) -> None:
        """Forget all split history (e.g. after ``Particles.set`` replaced the particles)."""
        self.p.fields.reset(owner="adaptivity")   # each field's reset rule: HISTORY_FRESH, hist_pid -1
        self._n_known = 0

    def update(self, target_level, n: int | None = None, neighbors=None) -> dict:
        """One frame of Alg. 1 then Alg. 2 towards ``target_level``; returns statistics.

        Args:
            target_level: i32 Taichi field or array, shape (>= n,): target level per particle
                (Eq. 9), clamped to [0, n_levels - 1].
            n: live count (default ``particles.n``).
            neighbors: a :class:`NeighborGrid` whose lists (``nbr``, ``n_nbr``) are valid for the
                current particle order; needed for ``level_gap`` (ignored without it).

        Returns a dict: frame, n_before, n_after, splits (parents split), split_children
        (particles added by splits), capacity_refusals (parents not split), merges (pairs
        merged), merge_candidates, balance_splits (parents split by ``balance``), unpaired
        (candidates without a partner), rollbacks
        {overlap, recent_split}, particles_per_level (list), total_mass (kg, float64),
        time_ms.
        """
        t0 = time.perf_counter()
        p = self.p
        n = int(p.n if n is None else n)
        if n != p.n:
            raise ValueError(f"n ({n}) is not the live count ({p.n}): the particles own it")
        if n > self.capacity:
            raise ValueError(f"n ({n}) exceeds the adaptivity capacity ({self.capacity})")
        p.fields.freeze("adaptivity")
        self._ctr.fill(0)
        self._begin(n)
        self._load_target(target_level, n)
        n_before = n
        cfg = self.cfg
        do_split = cfg.split and (not cfg.alternate or self.frame % 2 == 0)
        do_merge = cfg.merge and (not cfg.alternate or self.frame % 2 == 1)
        gap = cfg.level_gap if neighbors is not None else 0
        nb = neighbors if neighbors is not None else self._no_nbr()
        self._k_gate(n, cfg.persist_refine, cfg.persist_coarsen, cfg.change_guard_frames, cfg.split_guard_frames,
                     cfg.cascade_guard_frames, gap, int(cfg.balance), int(do_split),
                     int(do_merge), cfg.max_split_levels, nb.nbr, nb.n_nbr)
        if do_split and self.n_levels > 1:
            n = self._split(n, nb, int(neighbors is not None))
        if do_merge and self.n_levels > 1:
            n = self._merge(n)
        assert p.n == n
        self._n_known = n
        self._k_level_count(n)
        ctr = self._ctr.to_numpy()
        lvl = self._lvl_count.to_numpy()[: self.n_levels]
        self.frame += 1
        return {
            "frame": self.frame - 1,
            "n_before": n_before,
            "n_after": n,
            "splits": int(ctr[C_SPLIT]),
            "split_children": int(ctr[C_CHILDREN]),
            "capacity_refusals": int(ctr[C_REFUSED]),
            "merges": int(ctr[C_MERGE]),
            "merge_candidates": int(ctr[C_WANT_MERGE]),
            "balance_splits": int(ctr[C_BALANCE]),
            "unpaired": int(ctr[C_UNPAIRED]),
            "rollbacks": {"overlap": int(ctr[C_RB_OVERLAP]), "recent_split": int(ctr[C_RB_RECENT])},
            "particles_per_level": [int(c) for c in lvl],
            "total_mass": float(np.dot(lvl.astype(np.float64), self.table.mass(np.arange(self.n_levels)))),
            "time_ms": (time.perf_counter() - t0) * 1e3,
        }

    def _no_nbr(self):
        """A stand-in neighbour list (empty) for frames without one (``level_gap`` off)."""
        if getattr(self, "_nbr0", None) is None:
            class _Empty:
                pass
            e = _Empty()
            e.nbr = ti.field(ti.i32, (1, 1))
            e.n_nbr = ti.field(ti.i32, 1)
            self._nbr0 = e
        return self._nbr0

    # ================================================================== host steps
    def _begin(self, n: int) -> None:
        # the history belongs to pids: a slot whose pid changed (reorder not carried, emitter,
        # Particles.set) gets its history back by pid, or "never split" if the pid is new
        self._k_check_history(n)
        if int(self._ctr[C_MISMATCH]) > 0:
            self._remap_history(n)
        self._k_age(n)

    def _remap_history(self, n: int) -> None:
        """Host fallback: look each live pid up among the last known (pid, since_split) pairs."""
        pid = self.p.pid.to_numpy()
        hp = self.hist_pid.to_numpy()
        k = self._n_known
        known_pid = hp[:k]
        ok = known_pid >= 0
        srt = np.argsort(known_pid[ok], kind="stable")
        known_pid = known_pid[ok][srt]
        want = pid[:n]
        pos = np.minimum(np.searchsorted(known_pid, want), max(len(known_pid) - 1, 0))
        hit = known_pid[pos] == want if len(known_pid) else np.zeros(n, bool)
        # every history field by pid; new pids get "never changed" and zeros. ``ref`` and ``carry``
        # are not history: they are written for the current order just before the update
        for name, fill in HISTORY_FRESH.items():
            f = getattr(self, name)
            a = f.to_numpy()
            known = a[:k][ok][srt]
            new = np.full(n, fill, a.dtype)
            new[hit] = known[pos[hit]]
            a[:n] = new
            f.from_numpy(a)
        hp[:n] = want
        self.hist_pid.from_numpy(hp)
        if not self._warned_remap and self._n_known > 0:
            log.debug("adaptivity: particle order changed without reorder(); split history remapped by pid")
            self._warned_remap = True

    def _load_target(self, target_level, n: int) -> None:
        if isinstance(target_level, (np.ndarray, list, tuple)):
            a = np.asarray(target_level, dtype=np.int32).reshape(-1)
            if a.shape[0] < n:
                raise ValueError(f"target_level: expected at least {n} entries, got {a.shape[0]}")
            if self._tgt_stage is None:
                self._tgt_stage = ti.field(ti.i32, self.p.capacity)
            full = np.zeros(self.p.capacity, np.int32)
            full[:n] = a[:n]
            self._tgt_stage.from_numpy(full)
            target_level = self._tgt_stage
        self._k_load_target(self.n_levels - 1, target_level, n)

    def _split(self, n: int, nb, use_nbr: int) -> int:
        """Alg. 1: every particle with target < level splits into 2^k children (k <= max_split_levels)."""
        p = self.p
        self._k_split_count(self.cfg.max_split_levels, n)
        want = self.scan.run(n)
        if want == 0:
            return n
        free = self.capacity - n
        # the fit reads the neighbours' positions before any particle is replaced by its child
        # (in one kernel the result would depend on the threads' order: not reproducible)
        self._k_split_fit(n, self.frame, self.cfg.seed, nb.nbr, nb.n_nbr,
                          use_nbr * int(self.cfg.fit_split), 1.0 / self.table.rest_density)
        self._k_split_apply(n, free, p.next_pid, self.frame, self.cfg.seed)
        added = int(self._ctr[C_CHILDREN])
        refused = int(self._ctr[C_REFUSED])
        if refused and not self._warned_capacity:
            log.warning("adaptivity: capacity %d reached at frame %d: %d particle splits skipped "
                        "(counted in the stats as capacity_refusals; warned once)",
                        self.capacity, self.frame, refused)
            self._warned_capacity = True
        # the accepted splits are a prefix in index order, so their children fill n..n+added-1
        p.grow(added)
        return n + added

    def _merge(self, n: int) -> int:
        """Alg. 2, one level per frame: mutual-nearest same-level pairs -> one coarser particle."""
        self._k_merge_init(self.n_levels - 1, self.cfg.merge_guard_frames, n)
        if int(self._ctr[C_WANT_MERGE]) - int(self._ctr[C_RB_RECENT]) < 2:
            self._k_count_unpaired(n)
            return n
        g = self._grid(n)
        o = g.origin.astype(np.float32)
        gp = (o[0], o[1], o[2], 1.0 / g.cell_size, g.dims[0], g.dims[1], g.dims[2])
        # the pairing does not depend on the order within a cell (strict keys, "exists" tests),
        # so the parallel (atomic) scatter is fine on every backend
        g.sort(self.p.x, self.alive, n, stable=False)
        use_support = 1 if self.cfg.overlap == "support" else 0
        for _ in range(self.cfg.merge_rounds):
            self._k_propose(*gp, n)
            self._k_decide(*gp, use_support, self.n_levels - 1, n)
        self._k_count_unpaired(n)
        if int(self._ctr[C_MERGE]) == 0:
            return n
        self._k_merge_apply(n)
        return self._compact(n)

    def _grid(self, n: int) -> NeighborGrid:
        if self.grid is None:
            h_max = float(self.table.support(self.n_levels - 1))
            if self._domain is None:
                x = self.p.x.to_numpy()[:n].astype(np.float64)
                lo, hi = x.min(0) - h_max, x.max(0) + h_max
            else:
                lo, hi = (np.asarray(a, np.float64) for a in self._domain)
            # the query reaches (h* + h_q)/2 <= h_max around a merged particle
            self.grid = NeighborGrid(lo, hi, cell_size_for(h_max), self.p.capacity, 1)
        return self.grid

    def _compact(self, n: int) -> int:
        """Stable compaction of the live slots (count, scan, scatter, copy back)."""
        self._k_alive_count(n)
        kept = self.scan.run(n)
        self._k_compact_scatter(n)
        self._k_compact_copy(kept)
        self.p.truncate(kept)
        return kept

    # ================================================================== kernels: history
    @ti.kernel
    def _k_check_history(self, n: ti.i32):
        for i in range(n):
            if self.hist_pid[i] != self.p.pid[i]:
                ti.atomic_add(self._ctr[C_MISMATCH], 1)

    @ti.kernel
    def _k_age(self, n: ti.i32):
        for i in range(n):
            s = self.since_split[i]
            if s < SINCE_MAX:
                self.since_split[i] = s + 1
            c = self.since_change[i]
            if c < SINCE_MAX:
                self.since_change[i] = c + 1

    @ti.kernel
    def _k_reorder(self, order: ti.template(), n: ti.i32):
        for i in range(n):
            o = order[i]
            for f, sc in ti.static(self.p.fields.owned_pairs("adaptivity")):
                sc[i] = f[o]
        for i in range(n):
            for f, sc in ti.static(self.p.fields.owned_pairs("adaptivity")):
                f[i] = sc[i]

    @ti.kernel
    def _k_load_target(self, lmax: ti.i32, target_in: ti.template(), n: ti.i32):
        for i in range(n):
            self.tgt[i] = ti.min(ti.max(target_in[i], 0), lmax)

    @ti.kernel
    def _k_gate(self, n: ti.i32, p_ref: ti.i32, p_coarse: ti.i32, guard: ti.i32, guard_split: ti.i32, cascade: ti.i32,
                gap: ti.i32,
                balance: ti.i32, split_ok: ti.i32, merge_ok: ti.i32, kmax: ti.i32, nbr: ti.template(),
                n_nbr: ti.template()):
        """Churn limits (module doc): leave in ``tgt`` the level each particle may reach this frame."""
        for i in range(n):
            L = self.p.level[i]
            t = self.tgt[i]
            ps = self.persist[i]
            if t < L:
                ps = ti.max(ti.min(ps, 0) - 1, -SINCE_MAX)
            elif t > L:
                ps = ti.min(ti.max(ps, 0) + 1, SINCE_MAX)
            else:
                ps = 0
            self.persist[i] = ps
            out = L
            sc = self.since_change[i]
            ld = self.last_dir[i]
            # a reversal waits `guard` frames (merge after split) or `guard_split` (split after
            # merge), a second step the same way (a cascade towards the target) `cascade` frames
            if t < L and split_ok != 0 and -ps >= p_ref:
                wait = cascade
                if ld > 0:
                    wait = guard_split
                if sc > wait:
                    out = ti.max(t, L - kmax)
            if t > L and merge_ok != 0 and ps >= p_coarse:
                wait = cascade
                if ld < 0:
                    wait = guard
                if sc > wait:
                    out = L + 1
            if gap > 0 and (out != L or balance != 0):
                lv = ti.Struct(lmin=L, lmax=L)
                for_all_neighbors(nbr, n_nbr, i, self._task_levels, lv)
                lmin = lv.lmin
                lmax = lv.lmax
                if balance != 0 and split_ok != 0 and out >= L and L - lmin > gap and (ld <= 0 or sc > guard):
                    # 2:1 balance (opt-in): the flow put a neighbour more than `gap` levels finer;
                    # split one level now, whatever the target and the coarser neighbours (the gap
                    # this opens to them closes the same way at the next split frame)
                    out = L - 1
                    self._ctr[C_BALANCE] += 1
                elif out < L:
                    out = ti.max(out, lmax - gap)      # the children stay within gap of every neighbour
                    if out > L:
                        out = L
                elif out > L and out - lmin > gap:
                    out = L
            self.tgt[i] = out

    # ================================================================== kernels: Alg. 1 split
    @ti.kernel
    def _k_split_count(self, kmax: ti.i32, n: ti.i32):
        for i in range(n):
            # Alg. 1 l. 2-3: k = current level - target level (see adaptivity-alg1-levels.md)
            k = ti.min(ti.max(self.p.level[i] - self.tgt[i], 0), kmax)
            self.ksplit[i] = k
            self.scan.count[i] = (1 << k) - 1   # slots needed beyond the parent's own

    @ti.kernel
    def _k_split_apply(self, n: ti.i32, free: ti.i32, pid0: ti.i32, frame: ti.i32, seed: ti.i32):
        for i in range(n):
            k = self.ksplit[i]
            if k > 0:
                extra = self.scan.count[i]
                off = self.scan.offset[i]
                if off + extra > free:
                    # capacity: prefix sums grow with i, so the accepted splits are exactly
                    # the first ones in index order (deterministic)
                    ti.atomic_add(self._ctr[C_REFUSED], 1)
                else:
                    ti.atomic_add(self._ctr[C_SPLIT], 1)
                    ti.atomic_add(self._ctr[C_CHILDREN], extra)
                    self._split_one(i, k, n + off, pid0 + off, frame, seed)

    @ti.func
    def _diagonals(self, i, frame, seed):
        """Alg. 1 l. 4: random diagonals of the circumscribing cube, one per split depth and all
        different (an ordered choice of k of the 4 body diagonals; k <= 3). Independent
        choices per node would let grandchildren overlap (adaptivity-split-geometry.md)."""
        pid = self.p.pid[i]
        hs = _mix32(ti.cast(pid, ti.u32) ^ _mix32(ti.cast(frame, ti.u32) * ti.u32(0x9E3779B9)
                                                 ^ _mix32(ti.cast(seed, ti.u32) + ti.u32(0x632BE5AB))))
        d0 = ti.cast(hs % ti.u32(4), ti.i32)
        r1 = ti.cast((hs >> ti.u32(2)) % ti.u32(3), ti.i32)
        d1 = r1 + ti.cast(r1 >= d0, ti.i32)        # r1-th of {0..3} \ {d0}
        r2 = ti.cast((hs >> ti.u32(4)) % ti.u32(2), ti.i32)
        lo2 = ti.min(d0, d1)
        hi2 = ti.max(d0, d1)
        d2 = r2                                    # r2-th of {0..3} \ {d0, d1}
        if d2 >= lo2:
            d2 += 1
        if d2 >= hi2:
            d2 += 1
        return d0, d1, d2

    @ti.func
    def _task_levels(self, i, j, ret: ti.template()):
        """The finest and coarsest level among i's neighbours (the level gap)."""
        lj = self.p.level[j]
        ret.lmin = ti.min(ret.lmin, lj)
        ret.lmax = ti.max(ret.lmax, lj)

    @ti.func
    def _task_child_density(self, i, j, ret: ti.template()):
        """A split child's density at ret.x (support ret.h) from its parent's neighbour j."""
        dd = ret.x - self.p.x[j]
        w, _gg = density_terms_ti(dd, dd.dot(dd), density_pair_ih(ret.h, ret.ih, self.p.h[j]))
        ret.rho += self.p.m[j] * w

    @ti.kernel
    def _k_split_fit(self, n: ti.i32, frame: ti.i32, seed: ti.i32, nbr: ti.template(), n_nbr: ti.template(),
                     fit: ti.i32, inv_rho0: ti.f32):
        """For each 1-level split, the body diagonal whose two children read the density closest
        to the constraint the parent read (ties: the random one first); -1 = keep the random
        one. Reads only, so the choice does not depend on which splits ran first."""
        for i in range(n):
            self.fitq[i] = -1
            if fit != 0 and self.ksplit[i] == 1:
                d0, _d1, _d2 = self._diagonals(i, frame, seed)
                x0 = self.p.x[i]
                ref0 = self.ref[i]
                Lc = self.p.level[i] - 1
                best = 3.0e38
                bq = d0
                mcf = self.lv_m[Lc]
                hcf = self.lv_h[Lc]
                ihc = 1.0 / hcf
                rcf = self.lv_r[Lc]
                base = mcf * CUBIC * ihc * ihc * ihc      # self
                w_sib, _g = density_terms_ti(ti.Vector([2.0 * rcf, 0.0, 0.0]), 4.0 * rcf * rcf, ihc)
                base += mcf * w_sib                        # the sibling, 2 r_child away
                for t in range(4):
                    q = (d0 + t) % 4
                    u = _diagonal(q)
                    e = 0.0
                    for side in ti.static((-1.0, 1.0)):
                        xc = x0 + side * rcf * u
                        dens = ti.Struct(x=xc, h=hcf, ih=ihc, rho=base)
                        for_all_neighbors(nbr, n_nbr, i, self._task_child_density, dens)
                        rho = dens.rho
                        if ti.static(self._has_boundary):
                            rb, _gb = self.boundary.density(xc, hcf, 1.0 / inv_rho0, self.boundary.n_planes,
                                                            self.boundary.n_boxes)
                            rho += rb
                        c = rho * inv_rho0 - 1.0 - ref0
                        e += c * c
                    if e < best:
                        best = e
                        bq = q
                self.fitq[i] = bq

    @ti.func
    def _split_one(self, i, k, slot0, pid_base, frame, seed):
        L = self.p.level[i]
        x0 = self.p.x[i]
        v0 = self.p.v[i]
        pid = self.p.pid[i]
        d0, d1, d2 = self._diagonals(i, frame, seed)
        Lc = L - k
        if self.fitq[i] >= 0:
            d0 = self.fitq[i]
        u0 = _diagonal(d0)
        u1 = _diagonal(d1)
        u2 = _diagonal(d2)
        mc = self.lv_m[Lc]
        rc = self.lv_r[Lc]
        hc = self.lv_h[Lc]
        for c in range(1 << k):
            # child c: bit d (most significant first) chooses the side of the depth-d split.
            # Each binary split places its two halves at -+ r_child along its diagonal, so they
            # sit 2 r_child = 1.587 r_pre apart (§3.3.1) and their centre of mass is the parent's.
            off = ti.Vector([0.0, 0.0, 0.0])
            for d in ti.static(range(3)):
                if d < k:
                    s = 2.0 * ti.cast((c >> (k - 1 - d)) & 1, ti.f32) - 1.0
                    u = u0
                    if ti.static(d == 1):
                        u = u1
                    if ti.static(d == 2):
                        u = u2
                    off += s * self.lv_r[L - d - 1] * u
            slot = i
            cpid = pid
            if c > 0:
                slot = slot0 + c - 1
                cpid = pid_base + c - 1
            # the fields the registry names "computed" for a split
            self.p.x[slot] = x0 + off
            self.p.v[slot] = v0                   # same velocity: momentum exact
            self.p.m[slot] = mc                   # 2^(L-k) m*: masses sum to 2^L m* exactly
            self.p.r[slot] = rc
            self.p.h[slot] = hc
            self.p.level[slot] = Lc
            self.p.pid[slot] = cpid
            self.hist_pid[slot] = cpid
            # every other registered field by its split rule (child 0 is the parent's slot:
            # a copy reads the parent's value, which no rule here has changed)
            for f in ti.static(self.p.fields.split_copy):
                f[slot] = f[i]
            for f, val in ti.static(self.p.fields.split_set):
                f[slot] = val
            # children keep the parent's target: below their level only if k was capped, and
            # never coarser, so no child is a merge candidate in the frame it was made
            if c > 0:
                self.tgt[slot] = self.tgt[i]

    # ================================================================== kernels: Alg. 2 merge
    @ti.kernel
    def _k_merge_init(self, lmax: ti.i32, guard: ti.i32, n: ti.i32):
        for i in range(n):
            st = NOT_CAND
            L = self.p.level[i]
            # Alg. 2 l. 2: the target is coarser than the current level
            if self.tgt[i] > L and L < lmax:  # noqa: SIM300 - L is the level, not a constant
                ti.atomic_add(self._ctr[C_WANT_MERGE], 1)
                if self.since_split[i] <= guard:
                    # Alg. 2 l. 7-8: split within the last `guard` frames -> rolled back
                    # (decided before pairing so the neighbours can pair with others)
                    ti.atomic_add(self._ctr[C_RB_RECENT], 1)
                    st = REJECTED
                else:
                    st = OPEN
            self.state[i] = st
            self.best[i] = -1
            self.partner[i] = -1
            self.alive[i] = 1

    @ti.func
    def _task_propose(self, s, ret: ti.template(), data: ti.template()):
        """findSameNeighbors' candidate j (slot s): the nearest open particle of the same level
        within h_ij, by the key (d^2, min pid, max pid)."""
        j = self.grid.order[s]
        if j != ret.i and self.state[j] == OPEN and self.p.level[j] == ret.L:
            d = ret.xi - self.p.x[j]
            d2 = d.dot(d)
            hij = 0.5 * (ret.hi + self.p.h[j])
            if d2 < hij * hij:
                pj = self.p.pid[j]
                lo = ti.min(ret.pi, pj)
                hp = ti.max(ret.pi, pj)
                if d2 < ret.bd or (d2 == ret.bd and (lo < ret.blo or (lo == ret.blo and hp < ret.bhi))):
                    ret.bd = d2
                    ret.blo = lo
                    ret.bhi = hp
                    ret.b = j

    @ti.func
    def _task_overlap(self, s, ret: ti.template(), data: ti.template()):
        """Fig. 5 d2's rollback test: particle q (slot s), at least as coarse as the merged one,
        overlaps it (radii, or supports with use_support)."""
        q = self.grid.order[s]
        if self.p.level[q] >= ret.L1:
            d = ret.xs - self.p.x[q]
            thr = self.p.r[q] + ret.rs
            if ret.use_support != 0:
                thr = 0.5 * (ret.hs + self.p.h[q])
            if d.dot(d) < thr * thr:
                ret.hit = 1

    @ti.kernel
    def _k_propose(self, ox: ti.f32, oy: ti.f32, oz: ti.f32, inv: ti.f32, nx: ti.i32, ny: ti.i32, nz: ti.i32,
                   n: ti.i32):
        # Alg. 2 l. 5 (findSameNeighbors): each open candidate proposes its nearest open
        # candidate of the same level within h_ij. The pair key (d^2, min pid, max pid) is a
        # strict total order and symmetric, so proposals that meet (mutual nearest
        # neighbours) never conflict, and the result does not depend on the scan order.
        R = ti.static(self.grid.reach)
        cg = Cells(ox, oy, oz, inv, nx, ny, nz, 0)
        for i in range(n):
            b = -1
            if self.state[i] == OPEN:
                xi = self.p.x[i]
                L = self.p.level[i]
                hi = self.p.h[i]
                pi = self.p.pid[i]
                # same level: h_ij = h_i, so cells within h_i of x_i suffice
                ret = ti.Struct(i=i, xi=xi, L=L, hi=hi, pi=pi, bd=3.0e38, blo=2147483647, bhi=2147483647, b=-1)
                for_all_in_reach(xi, hi, self.grid.start, cg, R, True, self._task_propose, ret, ())
                b = ret.b
            self.best[i] = b

    @ti.kernel
    def _k_decide(self, ox: ti.f32, oy: ti.f32, oz: ti.f32, inv: ti.f32, nx: ti.i32, ny: ti.i32, nz: ti.i32,
                  use_support: ti.i32, lmax: ti.i32, n: ti.i32):
        # mutual proposals become pairs; the lower index owns the pair and decides (Alg. 2 l. 6-10)
        R = ti.static(self.grid.reach)
        cg = Cells(ox, oy, oz, inv, nx, ny, nz, 0)
        for i in range(n):
            j = self.best[i]
            if j > i and self.state[i] == OPEN:  # noqa: SIM102 - no short-circuit in Taichi: j > i guards best[j]
                if self.best[j] == i:
                    mi = self.p.m[i]
                    mj = self.p.m[j]
                    wi = mi / (mi + mj)           # 1/2 exactly for equal levels
                    xs = wi * self.p.x[i] + (1.0 - wi) * self.p.x[j]   # combined centre of mass
                    L1 = self.p.level[i] + 1
                    hs = self.lv_h[L1]
                    rs = self.lv_r[L1]
                    # rollback: the merged particle overlaps a particle at least as coarse as
                    # itself (Fig. 5 d2; read from the pre-merge state only)
                    rad = rs + self.lv_r[lmax]               # largest radius test
                    if use_support != 0:
                        rad = 0.5 * (hs + self.lv_h[lmax])   # largest support test
                    ret = ti.Struct(xs=xs, L1=L1, hs=hs, rs=rs, use_support=use_support, hit=0)
                    for_all_in_reach(xs, rad, self.grid.start, cg, R, True, self._task_overlap, ret, ())
                    hit = ret.hit
                    if hit != 0:
                        self.state[i] = REJECTED
                        self.state[j] = REJECTED
                        ti.atomic_add(self._ctr[C_RB_OVERLAP], 1)
                    else:
                        self.state[i] = MATCHED
                        self.state[j] = MATCHED
                        self.partner[i] = j
                        self.partner[j] = i
                        ti.atomic_add(self._ctr[C_MERGE], 1)

    @ti.kernel
    def _k_count_unpaired(self, n: ti.i32):
        for i in range(n):
            if self.state[i] == OPEN:
                ti.atomic_add(self._ctr[C_UNPAIRED], 1)

    @ti.kernel
    def _k_merge_apply(self, n: ti.i32):
        for i in range(n):
            j = self.partner[i]
            if self.state[i] == MATCHED and j > i:
                # Alg. 2 l. 11: the owner slot becomes i*, the partner slot is dropped
                mi = self.p.m[i]
                mj = self.p.m[j]
                wi = mi / (mi + mj)
                L1 = self.p.level[i] + 1
                self.p.x[i] = wi * self.p.x[i] + (1.0 - wi) * self.p.x[j]
                # (m_i v_i + m_j v_j)/(m_i + m_j): momentum kept to one f32 rounding
                self.p.v[i] = wi * self.p.v[i] + (1.0 - wi) * self.p.v[j]
                self.p.m[i] = self.lv_m[L1]           # = m_i + m_j exactly
                self.p.r[i] = self.lv_r[L1]
                self.p.h[i] = self.lv_h[L1]
                self.p.level[i] = L1
                # every other registered field by its merge rule (pid: the owner's)
                for f in ti.static(self.p.fields.merge_with(MASS)):
                    f[i] = wi * f[i] + (1.0 - wi) * f[j]
                for f in ti.static(self.p.fields.merge_with(MAX)):
                    f[i] = ti.max(f[i], f[j])
                for f in ti.static(self.p.fields.merge_with(MIN)):
                    f[i] = ti.min(f[i], f[j])
                for f, val in ti.static(self.p.fields.merge_set):
                    f[i] = val
                self.alive[j] = 0

    # ================================================================== kernels: compaction
    @ti.kernel
    def _k_alive_count(self, n: ti.i32):
        for i in range(n):
            self.scan.count[i] = self.alive[i]

    @ti.kernel
    def _k_compact_scatter(self, n: ti.i32):
        # every registered per-particle field, into its one scratch copy (particles.fields)
        for i in range(n):
            if self.alive[i] != 0:
                d = self.scan.offset[i]
                for f, sc in ti.static(self.p.fields.pairs):
                    sc[d] = f[i]

    @ti.kernel
    def _k_compact_copy(self, m: ti.i32):
        for i in range(m):
            for f, sc in ti.static(self.p.fields.pairs):
                f[i] = sc[i]

    # ================================================================== kernels: stats
    @ti.kernel
    def _k_level_count(self, n: ti.i32):
        for l in range(self.n_levels):
            self._lvl_count[l] = 0
        for i in range(n):
            ti.atomic_add(self._lvl_count[self.p.level[i]], 1)


__all__ = ["Adaptivity", "SINCE_MAX"]
