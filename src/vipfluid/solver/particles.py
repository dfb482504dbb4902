"""Particle storage: struct-of-arrays Taichi fields of fixed capacity with a live count, and the
one registry of every per-particle field (``Particles.fields``).

Multi-level particles (§3.3, Eq. 10): level l has radius r_l = 2^(l/3) r*, mass m_l = 2^l m*
and support radius h_l = support_factor * r_l. Level 0 is the finest. Every particle carries
its own m, r, h so that pair terms can use the symmetric h_ij = (h_i + h_j)/2.

Every field that holds one value per particle slot, whoever owns it (the store's x, v, ..., the
solver's x* and blending state, the adaptivity's history, a held saliency), is registered in
``Particles.fields`` with what each event does to it; the spatial sort, the split/merge
compaction, split, merge, emission and the snapshot walk that one list
(docs/decisions/field-registry.md).
"""

from dataclasses import dataclass

import numpy as np
import taichi as ti


@dataclass(frozen=True)
class LevelTable:
    """Per-level geometry: spacing dx, radius r = dx/2, mass m = ρ0 dx^3, support h."""

    n_levels: int
    r_star: float
    rest_density: float
    support_factor: float

    @classmethod
    def from_baseline(cls, reference_volume: float, n_star: int, n_levels: int, rest_density: float,
                      support_factor: float) -> "LevelTable":
        """n* particles of the coarsest level (l = N-1) fill ``reference_volume`` (§5.2.1)."""
        dx_coarse = (reference_volume / n_star) ** (1.0 / 3.0)
        dx0 = dx_coarse / 2.0 ** ((n_levels - 1) / 3.0)
        return cls(n_levels, dx0 / 2.0, rest_density, support_factor)

    def radius(self, level) -> np.ndarray:
        return self.r_star * 2.0 ** (np.asarray(level, dtype=np.float64) / 3.0)  # Eq. 10

    def spacing(self, level) -> np.ndarray:
        return 2.0 * self.radius(level)

    def mass(self, level) -> np.ndarray:
        return self.m_star * 2.0 ** np.asarray(level, dtype=np.float64)

    def support(self, level) -> np.ndarray:
        return self.support_factor * self.radius(level)

    @property
    def m_star(self) -> float:
        return self.rest_density * (2.0 * self.r_star) ** 3

    def as_dict(self) -> dict:
        lv = np.arange(self.n_levels)
        return {"r": self.radius(lv).tolist(), "m": self.mass(lv).tolist(), "h": self.support(lv).tolist(),
                "dx": self.spacing(lv).tolist()}


# ---------------------------------------------------------------------------------- field registry
# What an event does to a registered per-particle field. A number instead of a name: the event
# sets the field to it (split: on every child; merge: on the merged particle; emit: on every new
# particle). Every registered field is moved by every permutation (the solver's sort, the
# compaction after a merge, Adaptivity.reorder); there is no rule for that.
COMPUTED = "computed"   # written by the event's own code (a split child's x, v, m, ...): named, not generated
COPY = "copy"           # split: every child takes its parent's value
MASS = "mass"           # merge: the mass-weighted mean of the pair, w_i f_i + (1 - w_i) f_j (float fields)
MAX = "max"             # merge: the larger of the two values
MIN = "min"             # merge: the smaller of the two values
KEEP = "keep"           # merge: the merged particle keeps the value of the pair's owner slot
IGNORE = "ignore"       # the event leaves the slot as it is (rewritten before it is next read)

_SPLIT_RULES = (COMPUTED, COPY, IGNORE)
_RESET_RULES = (COMPUTED, IGNORE)      # reset: the particles were replaced (Simulation.load_state)
_MERGE_RULES = (COMPUTED, MASS, MAX, MIN, KEEP, IGNORE)
_EMIT_RULES = (COMPUTED, IGNORE)


def _is_value(rule) -> bool:
    return isinstance(rule, (int, float, np.integer, np.floating)) and not isinstance(rule, bool)


def _scratch_like(field, capacity: int):
    if isinstance(field, ti.MatrixField):
        if field.m > 1:
            return ti.Matrix.field(field.n, field.m, field.dtype, capacity)
        return ti.Vector.field(field.n, field.dtype, capacity)
    return ti.field(field.dtype, capacity)


@dataclass(eq=False)
class ParticleField:
    """One registered per-particle field and its rules (see the constants above)."""

    name: str
    field: object           # the Taichi field, shape (capacity,); owned by ``owner``
    owner: str              # "particles", "solver", "adaptivity", "saliency", ... (who allocates and documents it)
    split: object           # COMPUTED | COPY | IGNORE | a value
    merge: object           # COMPUTED | MASS | MAX | MIN | KEEP | IGNORE | a value
    emit: object            # COMPUTED | IGNORE | a value
    snapshot: bool          # in ``Particles.numpy()`` (``Simulation.state()``, the run's particle files)
    scratch: object         # the one permutation scratch copy of this field (sort, compaction, reorder)
    saved: bool = True      # in the full state (``Simulation.get_state``, vipfluid/state.py)
    reset: object = IGNORE  # COMPUTED | IGNORE | a value: what replacing the particles does to it

    def describe(self) -> dict:
        return {"name": self.name, "owner": self.owner, "split": self.split, "merge": self.merge,
                "emit": self.emit, "snapshot": self.snapshot, "saved": self.saved, "reset": self.reset}


class FieldRegistry:
    """Every per-particle field of one particle store, with what sort, split, merge, compaction,
    emission, the snapshot, the saved state and a reset do to it (docs/decisions/field-registry.md).

    Kernels walk the lists below with ``ti.static``, so the list is fixed once the first of them
    is compiled (:meth:`freeze`); register fields before the first step. Scratch (values that are
    recomputed after every sort: ρ, λ, Δx, a frame's target level) is not registered.
    """

    def __init__(self, capacity: int):
        self.capacity = int(capacity)
        self._entries: list[ParticleField] = []
        self._frozen_by: str | None = None
        # host bookkeeping run after each permutation of every field, with the count permuted
        self.on_permute: list = []

    # ------------------------------------------------------------------ registration
    def add(self, name: str, field, owner: str = "user", *, split=COPY, merge=None, emit=IGNORE,
            snapshot: bool = False, saved: bool = True, reset=IGNORE) -> ParticleField:
        """Register ``field`` (capacity-long). Defaults: children copy it, a merge takes the
        mass-weighted mean (float fields) or the owner slot's value (integer fields), an emitted
        particle's slot is left as it is, not in the snapshot, in the saved state (``saved``:
        False for a field every step rewrites before reading it), left as it is when the
        particles are replaced (``reset``: a value to set it to, or "computed": its owner's
        reset writes it)."""
        if self._frozen_by is not None:
            raise RuntimeError(f"per-particle field {name!r}: the fields are fixed, the {self._frozen_by} kernels are "
                               "compiled with the list; register fields before the first step")
        if field.shape != (self.capacity,):
            raise ValueError(f"per-particle field {name!r}: expected shape ({self.capacity},), got {field.shape}")
        if any(e.name == name for e in self._entries):
            raise ValueError(f"per-particle field {name!r} is already registered")
        if self.entry(field) is not None:
            raise ValueError(f"per-particle field {name!r} is already registered as {self.entry(field).name!r}")
        floating = field.dtype in (ti.f32, ti.f64)
        if merge is None:
            merge = MASS if floating else KEEP
        self._check(name, "split", split, _SPLIT_RULES)
        self._check(name, "merge", merge, _MERGE_RULES)
        self._check(name, "emit", emit, _EMIT_RULES)
        self._check(name, "reset", reset, _RESET_RULES)
        if merge == MASS and not floating:
            raise ValueError(f"per-particle field {name!r}: merge='mass' needs a float field, got {field.dtype}")
        e = ParticleField(name, field, owner, split, merge, emit, bool(snapshot), _scratch_like(field, self.capacity),
                          bool(saved), reset)
        self._entries.append(e)
        return e

    def new(self, name: str, dtype=ti.f32, n: int | None = None, owner: str = "user", **rules):
        """Allocate a per-particle field (a scalar, or an ``n``-vector), register it with
        ``rules`` (as :meth:`add`) and return it."""
        f = ti.field(dtype, self.capacity) if n is None else ti.Vector.field(int(n), dtype, self.capacity)
        self.add(name, f, owner, **rules)
        return f

    def set_rules(self, field, **rules) -> ParticleField:
        """Change the split / merge / emit / snapshot / saved / reset rules of a registered field
        (split, merge and emit before the first step)."""
        e = self.entry(field)
        if e is None:
            raise KeyError("set_rules: the field is not registered")
        if self._frozen_by is not None and set(rules) & {"split", "merge", "emit"}:
            raise RuntimeError(f"per-particle field {e.name!r}: the fields are fixed, the {self._frozen_by} kernels "
                               "are compiled with the list; change the rules before the first step")
        for k, v in rules.items():
            if k not in ("split", "merge", "emit", "snapshot", "saved", "reset"):
                raise TypeError(f"set_rules: unknown rule {k!r}")
            allowed = {"split": _SPLIT_RULES, "merge": _MERGE_RULES, "emit": _EMIT_RULES, "reset": _RESET_RULES}.get(k)
            if allowed is not None:
                self._check(e.name, k, v, allowed)
            if k == "merge" and v == MASS and e.field.dtype not in (ti.f32, ti.f64):
                raise ValueError(f"per-particle field {e.name!r}: merge='mass' needs a float field")
            setattr(e, k, bool(v) if k in ("snapshot", "saved") else v)
        return e

    @staticmethod
    def _check(name, event, rule, allowed) -> None:
        if not (_is_value(rule) or (isinstance(rule, str) and rule in allowed)):
            raise ValueError(f"per-particle field {name!r}: {event} rule {rule!r} is not one of {allowed} or a number")

    def freeze(self, by: str) -> None:
        """Called by every kernel that walks the lists, before its first compile."""
        if self._frozen_by is None:
            self._frozen_by = by

    @property
    def frozen(self) -> bool:
        return self._frozen_by is not None

    def reset(self, owner: str | None = None) -> None:
        """The particles were replaced: every field (of ``owner``, or all) whose reset rule is
        a value is set to it in every slot; "computed" and "ignore" fields are left to their
        owners."""
        for e in self._entries:
            if (owner is None or e.owner == owner) and _is_value(e.reset):
                e.field.fill(e.reset)

    def permuted(self, n: int) -> None:
        """Tell the owners' host bookkeeping that every field was permuted over the first ``n`` slots."""
        for cb in self.on_permute:
            cb(n)

    # ------------------------------------------------------------------ lookup
    def __iter__(self):
        return iter(self._entries)

    def __len__(self) -> int:
        return len(self._entries)

    def __getitem__(self, name: str) -> ParticleField:
        for e in self._entries:
            if e.name == name:
                return e
        raise KeyError(name)

    def entry(self, field) -> ParticleField | None:
        for e in self._entries:
            if e.field is field:
                return e
        return None

    def describe(self) -> list[dict]:
        return [e.describe() for e in self._entries]

    # ------------------------------------------------------------------ lists the kernels walk (ti.static)
    @property
    def pairs(self) -> list:
        """(field, scratch) of every field: what a permutation or compaction moves."""
        return [(e.field, e.scratch) for e in self._entries]

    def owned_pairs(self, owner: str) -> list:
        return [(e.field, e.scratch) for e in self._entries if e.owner == owner]

    @property
    def split_copy(self) -> list:
        return [e.field for e in self._entries if e.split == COPY]

    @property
    def split_set(self) -> list:
        return [(e.field, e.split) for e in self._entries if _is_value(e.split)]

    def merge_with(self, rule: str) -> list:
        return [e.field for e in self._entries if e.merge == rule]

    @property
    def merge_set(self) -> list:
        return [(e.field, e.merge) for e in self._entries if _is_value(e.merge)]

    @property
    def emit_set(self) -> list:
        return [(e.field, e.emit) for e in self._entries if _is_value(e.emit)]


@ti.data_oriented
class Particles:
    """Fixed-capacity SoA particle arrays; ``n`` (host int, read-only) is the live count.

    Fields: x, v (m, m/s), m (kg), r, h (m), level, pid (persistent id). Solver scratch lives in
    the solver, not here (docs/conventions.md 3). ``fields`` lists these and every other
    per-particle field (:class:`FieldRegistry`).

    The live count and the next pid have one owner, this class: :meth:`set` replaces the
    particles, :meth:`grow` appends (emission, split children), :meth:`truncate` drops the tail
    (sinks, merge compaction).
    """

    def __init__(self, capacity: int):
        self.capacity = int(capacity)
        c = self.capacity
        self.x = ti.Vector.field(3, ti.f32, c)
        self.v = ti.Vector.field(3, ti.f32, c)
        self.m = ti.field(ti.f32, c)
        self.r = ti.field(ti.f32, c)
        self.h = ti.field(ti.f32, c)
        self.level = ti.field(ti.i32, c)
        self.pid = ti.field(ti.i32, c)
        self._n = 0
        self.next_pid = 0
        # bumped whenever the live set or its order changes (grow, truncate, set, any permutation
        # of the registered fields): neighbour lists built at an epoch are valid while it lasts
        self.epoch = 0
        self.fields = FieldRegistry(c)
        self.fields.on_permute.append(self._bump)
        # written by split, merge and emission themselves; a merged particle keeps its owner's pid
        for name in ("x", "v", "m", "r", "h", "level", "pid"):
            self.fields.add(name, getattr(self, name), "particles", split=COMPUTED,
                            merge=KEEP if name == "pid" else COMPUTED, emit=COMPUTED, snapshot=True, reset=COMPUTED)

    # ------------------------------------------------------------------ the live count
    def _bump(self, *_):
        self.epoch += 1

    @property
    def n(self) -> int:
        """Live particles: slots 0..n-1."""
        return self._n

    def grow(self, count: int) -> None:
        """``count`` particles were written at slots n..n+count-1 with pids next_pid..next_pid+count-1."""
        count = int(count)
        if count < 0 or self._n + count > self.capacity:
            raise ValueError(f"grow: {self._n} + {count} particles exceed the capacity {self.capacity}")
        self._n += count
        self.next_pid += count
        if count:
            self._bump()

    def truncate(self, n: int) -> None:
        """The first ``n`` slots now hold every live particle (after a sink or a compaction)."""
        n = int(n)
        if not 0 <= n <= self._n:
            raise ValueError(f"truncate: expected 0 <= n <= {self._n}, got {n}")
        if n != self._n:
            self._bump()
        self._n = n

    # ------------------------------------------------------------------ host access
    def set(self, x: np.ndarray, v: np.ndarray, level: np.ndarray, table: LevelTable) -> None:
        """Replace the contents with ``len(x)`` particles at the given levels (x, v, m, r, h,
        level, pid; the other registered fields are their owners' to reset)."""
        n = len(x)
        if n > self.capacity:
            raise ValueError(f"{n} particles exceed the capacity {self.capacity}")
        level = np.asarray(level, dtype=np.int32)
        pad = self.capacity - n

        def full(a, dtype):
            a = np.asarray(a, dtype=dtype)
            return np.concatenate([a, np.zeros((pad,) + a.shape[1:], dtype)]) if pad else a

        self.x.from_numpy(full(x, np.float32))
        self.v.from_numpy(full(v, np.float32))
        self.m.from_numpy(full(table.mass(level), np.float32))
        self.r.from_numpy(full(table.radius(level), np.float32))
        self.h.from_numpy(full(table.support(level), np.float32))
        self.level.from_numpy(full(level, np.int32))
        self.pid.from_numpy(full(np.arange(n, dtype=np.int32), np.int32))
        self._n = n
        self.next_pid = n
        self._bump()

    def state_dict(self) -> dict:
        """The host side of the store (vipfluid/state.py): the live count, the next pid, the epoch."""
        return {"n": self._n, "next_pid": self.next_pid, "epoch": self.epoch}

    def load_state_dict(self, d: dict, fields: dict[str, np.ndarray]) -> None:
        """Every saved registered field from ``fields`` (live rows; the other slots zero), then
        the host side. A saved field missing from ``fields`` is refused by name."""
        n = int(d["n"])
        if n > self.capacity:
            raise ValueError(f"state: {n} particles exceed the capacity {self.capacity}")
        for e in self.fields:
            if not e.saved:
                continue
            if e.name not in fields:
                raise KeyError(e.name)
            fill_rows(e.field, np.asarray(fields[e.name])[:n])
        self._n, self.next_pid, self.epoch = n, int(d["next_pid"]), int(d["epoch"])

    def numpy(self) -> dict[str, np.ndarray]:
        """Copies of the live particles, every field registered with ``snapshot``: x (n,3),
        v (n,3), m, r, h, level, pid (n,), then any other in registration order."""
        n = self._n
        return {e.name: e.field.to_numpy()[:n] for e in self.fields if e.snapshot}


def save_fields(arrays: dict, prefix: str, obj, names, rows: int | None = None) -> None:
    """Copy the Taichi fields ``obj.<name>`` into ``arrays['prefix.name']`` (the first ``rows``
    rows where given)."""
    for k in names:
        f = getattr(obj, k)
        if f is None:
            continue
        a = f.to_numpy()
        arrays[f"{prefix}.{k}"] = a[:rows] if rows is not None else a


def load_fields(arrays: dict, prefix: str, obj, names) -> None:
    """The inverse of :func:`save_fields`: rows beyond the saved ones are zero."""
    for k in names:
        f = getattr(obj, k)
        key = f"{prefix}.{k}"
        if f is None or key not in arrays:
            continue
        fill_rows(f, np.asarray(arrays[key]))


def fill_rows(f, a: np.ndarray) -> None:
    """Write ``a`` into the leading rows (and columns) of Taichi field ``f``, zero elsewhere."""
    full = np.zeros_like(f.to_numpy())
    full[tuple(slice(0, s) for s in a.shape)] = a
    f.from_numpy(full)
