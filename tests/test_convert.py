"""The checkpoint conversion of Table 1 (adaptivity/convert.py, docs/decisions/eval-conversion.md):
mass and momentum exact, no fine particle left inside the bulk, an isolated one left alone."""
import numpy as np

from vipfluid.adaptivity.convert import coarsen

R0 = 0.01


def radius(level):
    return R0 * 2.0 ** (level / 3.0)


def _block(n=12, seed=0):
    """A jittered cubic lattice of level-0 particles at spacing 2 r0 (a HiRes bulk)."""
    g = np.stack(np.meshgrid(*[np.arange(n)] * 3, indexing="ij"), -1).reshape(-1, 3) * 2 * R0
    rng = np.random.default_rng(seed)
    x = g + rng.uniform(-0.2, 0.2, g.shape) * R0
    v = rng.normal(size=g.shape)
    return x, v, np.zeros(len(x), int)


def test_mass_centre_and_momentum_are_kept():
    x, v, lv = _block()
    X, V, L = coarsen(x, v, lv, 3, radius)
    m, M = 2.0 ** lv, 2.0 ** L                              # level masses m_l = 2^l m*
    assert M.sum() == m.sum()                               # exact: integers in float64
    np.testing.assert_allclose((M[:, None] * X).sum(0), (m[:, None] * x).sum(0), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose((M[:, None] * V).sum(0), (m[:, None] * v).sum(0), rtol=1e-12, atol=1e-10)
    assert L.max() == 3 and L.min() >= 0


def test_no_fine_particle_is_left_inside_the_bulk():
    """The mutual-nearest matching at the first merge distance alone (reach=0, the conversion
    before eval-conversion.md) leaves bulk particles whose neighbours were all taken; the longer
    distances pair them, leaving a few per level (their last partners farther apart than 8 radii
    of level 3, across the block)."""
    x, v, lv = _block()
    _, _, old = coarsen(x, v, lv, 3, radius, reach=0.0)
    _, _, new = coarsen(x, v, lv, 3, radius)
    share = lambda L: float((2.0 ** L[L < 3]).sum() / (2.0 ** L).sum())   # noqa: E731
    assert share(old) > 0.005                                # the defect the change is about
    assert (new < 3).sum() <= 9 and share(new) < share(old) / 3


def test_an_isolated_particle_stays_finer_and_targets_are_per_particle():
    x, v, lv = _block(n=6)
    lone = np.array([[1.0, 1.0, 1.0]])                      # far beyond 8 radii of level 3
    x2, v2, lv2 = np.vstack([x, lone]), np.vstack([v, [[0.0, 0.0, 1.0]]]), np.append(lv, 0)
    X, V, L = coarsen(x2, v2, lv2, 3, radius)
    i = np.flatnonzero(np.all(lone == X, axis=1))
    assert len(i) == 1 and L[i[0]] == 0 and np.all(V[i[0]] == [0.0, 0.0, 1.0])
    # per-particle targets: the left half stays fine, the right half merges towards level 2
    target = np.where(x[:, 0] < x[:, 0].mean(), 0, 2)
    X, V, L = coarsen(x, v, lv, target, radius)
    left = X[:, 0] < x[:, 0].mean() - 2 * R0
    assert np.all(L[left] == 0) and (L == 2).sum() >= 0.9 * (target == 2).sum() / 4
    assert coarsen(x[:0], v[:0], lv[:0], 3, radius)[0].shape == (0, 3)
