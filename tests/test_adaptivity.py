"""Alg. 1 split and Alg. 2 merge (§3.3): conservation, geometry, rollback, capacity, determinism."""
import logging

import numpy as np
import pytest
import taichi as ti

from vipfluid.adaptivity import Adaptivity, AdaptivityConfig
from vipfluid.solver.particles import LevelTable, Particles

from conftest import fresh_taichi

FRESH_RUNTIME_PER_TEST = True   # a fresh Taichi runtime per test: kernels from the offline cache (conftest)

R_STAR = 0.01
DOMAIN = ((0.0, 0.0, 0.0), (1.5, 1.5, 1.5))   # holds every test's particles (0.3-1.0)
SMALL_CAPACITY = 512    # particle slots of every test that does not choose its own (8 x the 64 parents of the largest)
EPS32 = float(np.finfo(np.float32).eps)


def _table(n_levels=4):
    return LevelTable(n_levels, R_STAR, 1000.0, 4.2)


def _setup(x, v, level, capacity=None, n_levels=4, **cfg):
    """Particles and Alg. 1-2's Adaptivity, first in a fresh Taichi runtime and of one capacity
    (unless a test needs its own) over one box: the same fields with the same ids and shapes as
    every other test's, so Taichi's offline cache serves their kernels (docs/decisions/test-suite-time.md).
    Objects of an earlier call are gone once it returns."""
    fresh_taichi()
    t = _table(n_levels)
    p = Particles(capacity or max(8 * len(x), SMALL_CAPACITY))
    p.set(np.asarray(x, float), np.asarray(v, float), level, t)
    # Alg. 1-2 mechanics as printed; the merge grid over a fixed box, as a Simulation gives it its domain
    return p, t, Adaptivity(p, t, AdaptivityConfig.paper(**cfg), domain=DOMAIN)


def _parents(rng, count, spacing=0.2):
    """Well separated parents on a jittered lattice (children of different parents never mix)."""
    g = np.arange(int(np.ceil(count ** (1 / 3)))) * spacing
    lat = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)[:count]
    return lat + rng.uniform(-0.01, 0.01, lat.shape) + 0.3


def _group(x_children, x_parents):
    d = np.linalg.norm(x_children[:, None, :] - x_parents[None, :, :], axis=-1)
    return d.argmin(1)


def _momentum(d):
    return (d["m"][:, None].astype(np.float64) * d["v"].astype(np.float64)).sum(0)


# ---------------------------------------------------------------------------------- split
@pytest.mark.parametrize("k", [1, 2, 3])
def test_split_conserves_mass_momentum_centre_and_spacing(k, rng):
    npar = 40
    L = 3
    x = _parents(rng, npar)
    v = rng.normal(0, 1, (npar, 3))
    p, t, ad = _setup(x, v, np.full(npar, L))
    before = p.numpy()
    s = ad.update(np.full(npar, L - k), p.n)
    d = p.numpy()
    assert s["splits"] == npar and s["split_children"] == npar * (2**k - 1)
    assert p.n == npar * 2**k and s["n_after"] == p.n
    assert s["particles_per_level"][L - k] == p.n
    assert np.all(d["level"] == L - k)
    # children take m, r, h from Eq. 10
    assert np.all(d["m"] == np.float32(t.mass(L - k)))
    assert np.all(d["r"] == np.float32(t.radius(L - k)))
    assert np.all(d["h"] == np.float32(t.support(L - k)))
    # persistent ids stay unique; the new ones come from next_pid
    assert len(np.unique(d["pid"])) == p.n and p.next_pid == p.n
    grp = _group(d["x"].astype(np.float64), before["x"].astype(np.float64))
    r_child = float(t.radius(L - k))
    for a in range(npar):
        c = grp == a
        assert c.sum() == 2**k
        # mass and momentum exactly (f32 masses are m* 2^l, velocities copied)
        assert d["m"][c].astype(np.float64).sum() == np.float64(before["m"][a])
        pm = before["m"][a].astype(np.float64) * before["v"][a].astype(np.float64)
        assert np.array_equal(_momentum({"m": d["m"][c], "v": d["v"][c]}), pm)
        # centre of mass: to float32 rounding of the positions
        com = (d["m"][c][:, None].astype(np.float64) * d["x"][c]).sum(0) / d["m"][c].sum(dtype=np.float64)
        np.testing.assert_allclose(com, before["x"][a], rtol=0, atol=4 * EPS32 * 1.0)
        # §3.3.1: children no closer than 2 r_child (= 1.587 r_pre of each binary split)
        xc = d["x"][c].astype(np.float64)
        dist = np.linalg.norm(xc[:, None] - xc[None], axis=-1) + np.eye(len(xc)) * 1e9
        assert dist.min() >= 2 * r_child * (1 - 1e-5)
        # and within the parent's reach: no child further than the sum of the split offsets
        reach = sum(float(t.radius(L - dd - 1)) for dd in range(k))
        assert np.linalg.norm(xc - before["x"][a], axis=1).max() <= reach * (1 + 1e-5)


def test_split_axis_is_a_random_cube_diagonal(rng):
    npar = 64
    x = _parents(rng, npar)
    p, t, ad = _setup(x, np.zeros((npar, 3)), np.full(npar, 2), seed=7)
    ad.update(np.full(npar, 1), p.n)
    d = p.numpy()
    grp = _group(d["x"].astype(np.float64), x)
    seen = set()
    for a in range(npar):
        xc = d["x"][grp == a].astype(np.float64)
        ax = xc[1] - xc[0]
        # 1.587 times the pre-split radius apart (§3.3.1)
        assert np.linalg.norm(ax) == pytest.approx(2 ** (2 / 3) * float(t.radius(2)), rel=1e-5)
        u = np.abs(ax / np.linalg.norm(ax))
        np.testing.assert_allclose(u, np.full(3, 3 ** -0.5), rtol=1e-5)
        s = np.sign(ax) * np.sign(ax[0])
        seen.add(tuple(s))
    assert len(seen) == 4  # all four diagonals drawn: isotropic


def test_split_more_than_three_levels_takes_more_frames():
    p, t, ad = _setup([[0.5, 0.5, 0.5]], [[0, 0, 0]], [4], n_levels=5, capacity=64)
    s = ad.update(np.array([0]), 1)
    assert p.n == 8 and set(p.numpy()["level"]) == {1}
    s = ad.update(np.zeros(8, np.int32), p.n)
    assert p.n == 16 and set(p.numpy()["level"]) == {0}
    assert s["total_mass"] == pytest.approx(float(t.mass(4)), rel=1e-12)


# ---------------------------------------------------------------------------------- merge
def _pairs(rng, npairs, level, t, spacing=0.2):
    c = _parents(rng, npairs, spacing)
    u = rng.normal(size=(npairs, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    dx = float(t.spacing(level))
    x = np.concatenate([c - 0.5 * dx * u, c + 0.5 * dx * u])
    return x, c


def test_merge_conserves_mass_and_momentum(rng):
    t = _table()
    x, c = _pairs(rng, 30, 0, t)
    v = rng.normal(0, 2, (len(x), 3))
    p, t, ad = _setup(x, v, np.zeros(len(x), int))
    before = p.numpy()
    s = ad.update(np.ones(len(x), np.int32), p.n)
    d = p.numpy()
    assert s["merges"] == 30 and p.n == 30 and s["unpaired"] == 0
    assert np.all(d["level"] == 1) and np.all(d["m"] == np.float32(t.mass(1)))
    assert np.all(d["r"] == np.float32(t.radius(1))) and np.all(d["h"] == np.float32(t.support(1)))
    assert d["m"].astype(np.float64).sum() == before["m"].astype(np.float64).sum()
    p0, p1 = _momentum(before), _momentum(d)
    scale = np.abs(before["m"][:, None] * before["v"]).sum(0)
    assert np.all(np.abs(p1 - p0) <= 2 * EPS32 * scale)
    # merged particle at the combined centre of mass of its pair
    grp = _group(d["x"].astype(np.float64), c)
    assert sorted(grp.tolist()) == list(range(30))
    np.testing.assert_allclose(d["x"], c[grp], atol=4 * EPS32)
    # the owner's pid survives, ids stay unique, arrays dense
    assert len(np.unique(d["pid"])) == 30 and d["pid"].max() < 60


@pytest.mark.slow   # not one of the physics checks the brief names (docs/decisions/test-suite-time.md)
def test_merge_needs_same_level_partner_within_support(rng):
    t = _table()
    h0 = float(t.support(0))
    x = np.array([[0.5, 0.5, 0.5], [0.5 + 1.01 * h0, 0.5, 0.5],      # too far apart
                  [0.8, 0.5, 0.5], [0.8 + 0.5 * h0, 0.5, 0.5]])       # partner, other level
    p, t, ad = _setup(x, np.zeros((4, 3)), [0, 0, 0, 1])
    s = ad.update(np.array([1, 1, 1, 2]), p.n)
    assert s["merges"] == 0 and p.n == 4 and s["unpaired"] == 4


@pytest.mark.parametrize("mode", [pytest.param("support", marks=pytest.mark.slow), "radius"])   # radius: the default
def test_merge_rollback_when_overlapping_a_coarser_particle(mode):
    t = _table()
    dx0 = float(t.spacing(0))
    mid = np.array([0.5, 0.5, 0.5])
    pair = [mid - [0.5 * dx0, 0, 0], mid + [0.5 * dx0, 0, 0]]
    r1, h1, h2 = float(t.radius(1)), float(t.support(1)), float(t.support(2))
    # a level-2 particle between the radius and support tests: r1 + r2 < dist < (h1 + h2)/2
    dist = 0.5 * (float(t.radius(1) + t.radius(2)) + 0.5 * (h1 + h2))
    far = mid + [0, dist, 0]
    p, t, ad = _setup(pair + [far], np.zeros((3, 3)), [0, 0, 2], overlap=mode)
    s = ad.update(np.array([1, 1, 2]), p.n)
    if mode == "support":
        assert s["merges"] == 0 and s["rollbacks"]["overlap"] == 1 and p.n == 3
    else:
        assert s["merges"] == 1 and s["rollbacks"]["overlap"] == 0 and p.n == 2
    # a coarser particle overlapping the merged sphere is refused in both modes
    near = mid + [0, 0.9 * (r1 + float(t.radius(2))), 0]
    p, t, ad = _setup(pair + [near], np.zeros((3, 3)), [0, 0, 2], overlap=mode)
    s = ad.update(np.array([1, 1, 2]), p.n)
    assert s["merges"] == 0 and s["rollbacks"]["overlap"] == 1
    # a finer neighbour (level 0) does not block the merge
    p, t, ad = _setup(pair + [near], np.zeros((3, 3)), [0, 0, 0], overlap=mode)
    s = ad.update(np.array([1, 1, 0]), p.n)
    assert s["merges"] == 1 and s["rollbacks"]["overlap"] == 0


@pytest.mark.slow   # not one of the physics checks the brief names (docs/decisions/test-suite-time.md)
def test_split_then_merge_restores_count_and_mass_after_guard(rng):
    """Alg. 2 l. 7-8: children split within the last 3 frames do not merge back."""
    npar = 12
    x = _parents(rng, npar)
    v = rng.normal(0, 1, (npar, 3))
    p, t, ad = _setup(x, v, np.full(npar, 3))
    before = p.numpy()
    ad.update(np.full(npar, 0), p.n)            # frame 0: k = 3, 8 children each
    assert p.n == 8 * npar
    for f in (1, 2, 3):                          # frames 1-3: guarded
        s = ad.update(np.full(p.n, 3, np.int32), p.n)
        assert s["merges"] == 0 and s["rollbacks"]["recent_split"] == 8 * npar, f
    history = []
    for _frame in range(4, 10):                  # one level a frame
        s = ad.update(np.full(p.n, 3, np.int32), p.n)
        history.append(p.n)
    assert history[:3] == [4 * npar, 2 * npar, npar]
    d = p.numpy()
    assert p.n == npar and np.all(d["level"] == 3)
    assert d["m"].astype(np.float64).sum() == before["m"].astype(np.float64).sum()
    grp = _group(d["x"].astype(np.float64), before["x"].astype(np.float64))
    assert sorted(grp.tolist()) == list(range(npar))
    # merges at the centre of mass recover the parent's position and velocity to rounding
    np.testing.assert_allclose(d["x"], before["x"][grp], atol=16 * EPS32)
    np.testing.assert_allclose(d["v"], before["v"][grp], atol=16 * EPS32 * 4)


@pytest.mark.slow   # not one of the physics checks the brief names (docs/decisions/test-suite-time.md)
def test_guard_frames_zero_merges_next_frame():
    p, t, ad = _setup([[0.5, 0.5, 0.5]], [[1, 0, 0]], [1], merge_guard_frames=0)
    ad.update(np.array([0]), 1)
    assert p.n == 2
    s = ad.update(np.array([1, 1]), 2)
    assert s["merges"] == 1 and p.n == 1


@pytest.mark.slow
def test_history_follows_particles_through_a_reorder(rng):
    """The solver permutes the arrays every substep; the split guard must move along."""
    npar = 6
    x = _parents(rng, npar)
    for carry in (True, False):
        p, t, ad = _setup(x, np.zeros((npar, 3)), np.full(npar, 1), capacity=64)
        ad.update(np.zeros(npar, np.int32), npar)
        # add three untouched level-1 pairs and shuffle everything (like an emitter + sort)
        d = p.numpy()
        extra = _pairs(rng, 3, 1, t)[0] + 3.0
        allx = np.concatenate([d["x"], extra]); lv = np.concatenate([d["level"], np.ones(6, int)])
        pid = np.concatenate([d["pid"], p.next_pid + np.arange(6)])
        perm = rng.permutation(len(allx))
        order = ti.field(ti.i32, p.capacity)
        o = np.zeros(p.capacity, np.int32); o[: len(perm)] = perm; order.from_numpy(o)
        p.set(allx[perm], np.zeros_like(allx), lv[perm], t)
        pf = np.zeros(p.capacity, np.int32); pf[: len(perm)] = pid[perm]
        p.pid.from_numpy(pf); p.next_pid = int(pid.max()) + 1
        if carry:
            ad.reorder(order, len(perm))   # what the solver's gather should do
        tgt = np.where(lv[perm] == 0, 1, 2).astype(np.int32)
        s = ad.update(tgt, p.n)
        # the 12 fresh children are guarded; the three new pairs (unknown pids) merge
        assert s["rollbacks"]["recent_split"] == 2 * npar
        assert s["merges"] == 3


# ---------------------------------------------------------------------------------- capacity
@pytest.mark.slow   # not one of the physics checks the brief names (docs/decisions/test-suite-time.md)
def test_capacity_is_never_exceeded_and_logged_once(rng, caplog):
    npar = 20
    x = _parents(rng, npar)
    cap = 50
    p, t, ad = _setup(x, np.zeros((npar, 3)), np.full(npar, 3), capacity=cap)
    with caplog.at_level(logging.WARNING, logger="vipfluid"):
        s = ad.update(np.zeros(npar, np.int32), p.n)     # 20 parents x 8 children: too many
        assert p.n <= cap
        # the first parents in index order split: 20 + 7 * 4 = 48 <= 50 < 55
        assert s["splits"] == 4 and s["capacity_refusals"] == 16 and p.n == 48
        assert s["total_mass"] == pytest.approx(npar * float(t.mass(3)), rel=1e-12)
        s = ad.update(np.zeros(p.n, np.int32), p.n)
        assert s["capacity_refusals"] == 16 and p.n <= cap
    warnings = [r for r in caplog.records if "capacity" in r.getMessage()]
    assert len(warnings) == 1
    d = p.numpy()
    assert d["m"].astype(np.float64).sum() == npar * np.float64(np.float32(t.mass(3)))


# ---------------------------------------------------------------------------------- whole frames
def _block(rng, n_side, level, t):
    dx = float(t.spacing(level))
    g = np.arange(n_side) * dx + 0.3
    x = np.stack(np.meshgrid(g, g, g, indexing="ij"), -1).reshape(-1, 3)
    return x + rng.uniform(-1e-3, 1e-3, x.shape) * dx


def _run_frames(seed, frames=6):
    rng = np.random.default_rng(5)
    t = _table()
    x = _block(rng, 8, 1, t)
    n = len(x)
    lv = rng.integers(0, 4, n)
    p, t, ad = _setup(x, rng.normal(size=(n, 3)), lv, capacity=8 * n, seed=seed, merge_guard_frames=1)
    out = []
    for f in range(frames):
        d = p.numpy()
        # a moving "fovea": fine near a plane that sweeps through the block, coarse elsewhere
        c = 0.3 + 0.03 * f
        tgt = np.clip((np.abs(d["x"][:, 0] - c) / 0.02).astype(np.int32), 0, 3)
        s = ad.update(tgt, p.n)
        out.append(s)
    return p.numpy(), out


@pytest.mark.slow
def test_same_seed_same_bits_different_seed_differs():
    a, sa = _run_frames(11)
    b, sb = _run_frames(11)
    c, _ = _run_frames(12)
    for k in a:
        assert np.array_equal(a[k], b[k]), k
    assert [s["n_after"] for s in sa] == [s["n_after"] for s in sb]
    assert a["x"].shape != c["x"].shape or not np.array_equal(a["x"], c["x"])


def test_frames_conserve_mass_and_momentum_and_keep_ids_unique():
    rng = np.random.default_rng(3)
    t = _table()
    x = _block(rng, 8, 1, t)
    n = len(x)
    p, t, ad = _setup(x, rng.normal(size=(n, 3)), rng.integers(0, 4, n), capacity=8 * n, merge_guard_frames=1)
    m0 = p.numpy()["m"].astype(np.float64).sum()
    q0 = _momentum(p.numpy())
    merges = splits = 0
    for _frame in range(6):
        tgt = rng.integers(0, 4, p.n).astype(np.int32)
        s = ad.update(tgt, p.n)
        merges += s["merges"]; splits += s["splits"]
        d = p.numpy()
        assert d["m"].astype(np.float64).sum() == m0
        assert sum(s["particles_per_level"]) == p.n
        assert len(np.unique(d["pid"])) == p.n
        assert np.all(np.isfinite(d["x"])) and np.all(np.isfinite(d["v"]))
        assert np.all(d["m"] == t.mass(d["level"]).astype(np.float32))
    assert merges > 0 and splits > 0
    scale = np.abs(d["m"][:, None] * d["v"]).sum(0)
    assert np.all(np.abs(_momentum(d) - q0) <= 64 * EPS32 * scale)


@pytest.mark.slow   # not one of the physics checks the brief names (docs/decisions/test-suite-time.md)
def test_off_switches_and_target_as_field():
    def target_field(p):         # made after _setup, whose fresh runtime would drop an earlier one
        tf = ti.field(ti.i32, p.capacity)
        tf.from_numpy(np.array([0, 3] + [0] * (p.capacity - 2), np.int32))
        return tf
    p, t, ad = _setup([[0.5, 0.5, 0.5], [0.52, 0.5, 0.5]], np.zeros((2, 3)), [2, 2], split=False, merge=False)
    s = ad.update(target_field(p), p.n)
    assert p.n == 2 and s["splits"] == 0 and s["merges"] == 0
    p, t, ad = _setup([[0.5, 0.5, 0.5]], np.zeros((1, 3)), [2])
    s = ad.update(target_field(p), p.n)
    assert p.n == 4 and s["splits"] == 1
