"""The one registry of per-particle fields (docs/decisions/field-registry.md): a field added
through ``Particles.fields`` follows its particles through the solver's sort, a split, a merge
(by its rule), the compaction, emission, the snapshot and a checkpoint round trip; every
capacity-sized field of the solver and the adaptivity is registered or named scratch here."""
from types import SimpleNamespace

import numpy as np
import pytest
import taichi as ti

from vipfluid.adaptivity import Adaptivity, AdaptivityConfig
from vipfluid.config import SolverConfig
from vipfluid.solver.boundary import Boundary
from vipfluid.solver.particles import KEEP, MAX, LevelTable, Particles
from vipfluid.solver.pbf import PBFSolver
from vipfluid.viewer.checkpoint import Checkpoint

FRESH_RUNTIME_PER_TEST = True   # a fresh Taichi runtime per test: kernels from the offline cache (conftest)

R_STAR = 0.01
# capacity-sized fields that are per-substep or per-frame scratch, rewritten before they are read
SOLVER_SCRATCH = {"dx", "lam", "rho", "err", "omega", "v2", "alive", "hq", "ihq", "xsph_e", "react"}
ADAPT_SCRATCH = {"tgt", "ksplit", "fitq", "state", "best", "partner", "alive"}


def _setup():
    t = LevelTable(4, R_STAR, 1000.0, 4.2)
    p = Particles(64)
    sv = PBFSolver(p, Boundary((0, 0, 0), (1, 1, 1), [], []), t, SolverConfig(max_neighbors=64))
    # four level-1 particles at the centres of every other cell of the sort's grid (a split's
    # children stay in their parent's cell), x decreasing with pid: the sort reverses them
    g = sv.grid
    centre = lambda a, i: g.origin[a] + (np.floor((0.5 - g.origin[a]) / g.cell_size) + i + 0.5) * g.cell_size
    x = np.array([[centre(0, 3 - 2 * k), centre(1, 0), centre(2, 0)] for k in range(4)])
    p.set(x, np.zeros_like(x), np.ones(4, np.int32), t)
    ad = Adaptivity(p, t, AdaptivityConfig.paper(merge_guard_frames=0))
    # the new fields, through the public API: a scalar kept through a merge as the larger value
    # and in the snapshot, a vector mass-averaged (the default for floats) and zeroed on emit,
    # an integer that a merge takes from the owner slot and an emitter sets to -7
    tag = p.fields.new("tag", ti.f32, merge=MAX, snapshot=True)
    w = p.fields.new("w", ti.f32, n=3, emit=0)
    k = p.fields.new("k", ti.i32, merge=KEEP, emit=-7)
    return t, p, sv, ad, tag, w, k


def _write(p, f, values_of_pid):
    """Write values_of_pid(pid) into the live slots of f."""
    pid = p.pid.to_numpy()[: p.n]
    a = f.to_numpy()
    a[: p.n] = values_of_pid(pid)
    f.from_numpy(a)


def _by_pid(p, *fields):
    pid = p.pid.to_numpy()[: p.n]
    return {int(q): tuple(f.to_numpy()[i] for f in fields) for i, q in enumerate(pid[: p.n])}


@pytest.mark.slow
def test_a_new_field_follows_its_particles_through_every_event():
    t, p, sv, ad, tag, w, k = _setup()
    assert [e.name for e in p.fields][:7] == ["x", "v", "m", "r", "h", "level", "pid"]
    _write(p, tag, lambda q: 10.0 + q)
    _write(p, w, lambda q: np.stack([q, 2 * q, 3 * q], 1))
    _write(p, k, lambda q: 100 + q)

    # the solver's sort
    sv.measure_density()
    pid = p.pid.to_numpy()[: p.n]
    assert not np.array_equal(pid, np.arange(4))          # the sort did move the particles
    np.testing.assert_array_equal(tag.to_numpy()[: p.n], 10.0 + pid)
    np.testing.assert_array_equal(w.to_numpy()[: p.n], np.stack([pid, 2 * pid, 3 * pid], 1).astype(np.float32))
    np.testing.assert_array_equal(k.to_numpy()[: p.n], 100 + pid)

    # a split (COPY, the default): each child holds its parent's values
    parent_x = {int(q): xx for q, xx in zip(pid, p.x.to_numpy()[: p.n], strict=True)}
    s = ad.update(np.zeros(p.n, np.int32))
    assert s["splits"] == 4 and p.n == 8
    x = p.x.to_numpy()[: p.n]
    owner = [min(parent_x, key=lambda q: np.linalg.norm(parent_x[q] - xi)) for xi in x]
    owner = np.array(owner)
    assert np.bincount(owner).tolist() == [2, 2, 2, 2]
    np.testing.assert_array_equal(tag.to_numpy()[: p.n], 10.0 + owner)
    np.testing.assert_array_equal(w.to_numpy()[: p.n], np.stack([owner, 2 * owner, 3 * owner], 1).astype(np.float32))
    np.testing.assert_array_equal(k.to_numpy()[: p.n], 100 + owner)

    # a merge of the siblings, after new distinct values: MAX, mass-weighted mean (equal
    # masses: the plain mean) and the owner's value; the compaction keeps them with their pids
    # (sorted first, so that siblings sit side by side and the compaction moves particles)
    sv.measure_density()
    _write(p, tag, lambda q: 1000.0 + q)
    _write(p, w, lambda q: np.stack([q, -q, np.full(len(q), 0.5)], 1))
    _write(p, k, lambda q: 2000 + q)
    before = _by_pid(p, p.x, tag, w, k)
    sibling = {}
    for q, (xq, *_r) in before.items():
        sibling[q] = min((o for o in before if o != q), key=lambda o: np.linalg.norm(before[o][0] - xq))
    slot = {int(q): i for i, q in enumerate(p.pid.to_numpy()[: p.n])}
    dropped = {max(slot[q], slot[sibling[q]]) for q in slot}      # the pair's higher slot goes
    s = ad.update(np.ones(p.n, np.int32))
    assert s["merges"] == 4 and p.n == 4
    assert min(dropped) < p.n                             # a slot below the new count was dropped
    after = _by_pid(p, tag, w, k, p.level)
    for q, (tg, ww, kk, lv) in after.items():
        o = sibling[q]
        assert lv == 1 and o not in after
        assert tg == max(before[q][1], before[o][1])
        np.testing.assert_array_equal(ww, 0.5 * before[q][2] + 0.5 * before[o][2])
        assert kk == before[q][3]

    # emission: the emit rules (w zeroed, k set, tag left as the slot held it)
    sv.set_disc(np.array([[0.0, 0.0, 0.0], [0.05, 0.0, 0.0]]))
    n0 = p.n
    sv.emit(2, 0, (0.5, 0.3, 0.5), (0.0, 0.0, 0.0), 1)
    assert p.n == n0 + 2
    np.testing.assert_array_equal(w.to_numpy()[n0:p.n], 0.0)
    np.testing.assert_array_equal(k.to_numpy()[n0:p.n], -7)

    # the snapshot holds the fields registered with snapshot=True, aligned with pid
    sv.measure_density()
    snap = p.numpy()
    assert list(snap)[:7] == ["x", "v", "m", "r", "h", "level", "pid"] and "tag" in snap and "w" not in snap
    live = _by_pid(p, tag)
    assert {int(q): v for q, v in zip(snap["pid"], snap["tag"], strict=True)} == {q: v[0] for q, v in live.items()}

    # a checkpoint round trip: the registered fields and the live count come back
    root = SimpleNamespace(particles=p, solver=sv, adapt=ad)
    ck = Checkpoint(root)
    assert {"tag", "w", "k", "xp", "rho_off", "since_split", "ref"} <= set(ck.particle_fields)
    saved = {f: f.to_numpy() for f in (p.pid, p.x, tag, w, k)}
    n_saved = p.n
    ad.update(np.zeros(p.n, np.int32))                   # splits: more particles, new values
    sv.measure_density()
    tag.fill(-1.0)
    assert p.n != n_saved
    ck.restore()
    assert p.n == n_saved
    for f, a in saved.items():
        np.testing.assert_array_equal(f.to_numpy(), a)

    # the list is fixed once the kernels that walk it are compiled
    with pytest.raises(RuntimeError, match="register fields before the first step"):
        p.fields.new("late", ti.f32)
    with pytest.raises(AttributeError):
        p.n = 3                                          # the live count has one owner


def test_every_per_particle_field_is_registered_or_named_scratch():
    t, p, sv, ad, tag, w, k = _setup()
    reg = {id(e.field) for e in p.fields}
    for obj, scratch in ((p, set()), (sv, SOLVER_SCRATCH), (ad, ADAPT_SCRATCH)):
        for name, f in vars(obj).items():
            if isinstance(f, ti.Field) and f.shape == (p.capacity,):
                assert (id(f) in reg) != (name in scratch), f"{type(obj).__name__}.{name}"
    assert set(ad.history_fields) == {"since_split", "hist_pid", "carry", "since_change", "persist", "last_dir",
                                      "ref"}
    # one permutation scratch per field, no second copy in the adaptivity
    assert not [n for n, f in vars(ad).items() if n.startswith("_s") and isinstance(f, ti.Field)]
    with pytest.raises(ValueError, match="mass"):
        p.fields.new("bad", ti.i32, merge="mass")
    with pytest.raises(ValueError, match="already registered"):
        p.fields.add("tag2", tag)
    with pytest.raises(ValueError, match="rule"):
        p.fields.new("bad2", ti.f32, split="mean")
