import os

import numpy as np
import pytest

# Under pytest-xdist (make test runs two workers) each worker gets one of the two cores.
os.environ.setdefault("VIPFLUID_THREADS", "1" if os.environ.get("PYTEST_XDIST_WORKER") else "2")
# The suite's time is mostly kernel compilation: skip Taichi's advanced IR passes (same values,
# about a third less compile time; docs/decisions/test-suite-time.md). Inherited by the CLI
# subprocesses the tests start.
os.environ.setdefault("VIPFLUID_FAST_COMPILE", "1")


@pytest.fixture(scope="module", autouse=True)
def taichi_cpu(request):
    """A fresh Taichi runtime for every test module: the suite builds a few hundred
    simulations, and one runtime accumulating all their fields crashed (a segfault in
    to_numpy) once the adaptive methods carried more per-particle state. A module that sets
    ``TAICHI_THREADS`` gets that many threads even under an xdist worker (bit-for-bit tests
    that must see thread-order races)."""
    _fresh_runtime(request)
    yield


def _fresh_runtime(request):
    fresh_taichi(getattr(request.module, "TAICHI_THREADS", None))


def fresh_taichi(threads=None):
    """A fresh Taichi runtime now (every field and kernel of the old one is gone). A test that
    builds several simulations one after the other calls it before each, once it has kept what
    it checks of the previous one as numpy: each is then first in its runtime and Taichi's
    offline cache serves its kernels (docs/decisions/test-suite-time.md)."""
    from vipfluid import backend
    backend.reset()
    backend.init("cpu", threads=threads)


@pytest.fixture(autouse=True)
def taichi_fresh_per_test(request):
    """Modules that set ``FRESH_RUNTIME_PER_TEST = True`` (no Taichi objects in module-scoped
    fixtures) get a fresh runtime before every test: a Simulation built first in a fresh runtime
    allocates the same fields with the same ids as the same Simulation built first in any other,
    so Taichi's offline cache serves its kernels instead of compiling them again
    (docs/decisions/test-suite-time.md)."""
    if getattr(request.module, "FRESH_RUNTIME_PER_TEST", False):
        _fresh_runtime(request)
    yield


def box_scene(domain, blocks, **extra):
    """A scene dict for tests: a box domain with fluid blocks."""
    from vipfluid.scenes import scene_from_dict
    d = {"name": extra.pop("name", "test"), "description": "test scene",
         "domain": {"min": list(domain[0]), "max": list(domain[1])},
         "fluid": {"blocks": [{"min": list(a), "max": list(b)} for a, b in blocks]},
         "camera": {"eye": [0.5, 0.5, 3.0], "look_at": [0.5, 0.5, 0.5]}}
    d.update(extra)
    return scene_from_dict(d)


def n_star_for(volume, dx_fine, n_levels=4):
    """n* that gives a finest spacing of dx_fine for this reference volume."""
    return max(8, int(round(volume / dx_fine**3 / 2 ** (n_levels - 1))))


@pytest.fixture
def rng():
    return np.random.default_rng(1234)


# Modules that take longest (measured with --durations, 2-core machine), started first: pytest-xdist
# (--dist loadfile) hands modules to the two workers in collection order, and a long module
# handed out last leaves one worker idle at the end (docs/decisions/test-suite-time.md).
SLOW_FIRST = ("test_eval.py", "test_temporal.py", "test_physics.py", "test_timestep.py", "test_neutral_adaptivity.py",
              "test_adaptivity.py", "test_methods.py", "test_sources.py", "test_state.py", "test_eval_dask.py",
              "test_viewer.py", "test_cli.py")


def pytest_collection_modifyitems(config, items):
    """Slow modules first (the order of tests within a module is kept). Tests marked `gpu` run
    only where a CUDA or Vulkan device can be initialised."""
    rank = {name: k for k, name in enumerate(SLOW_FIRST)}
    items.sort(key=lambda it: rank.get(it.path.name, len(rank)))       # stable: the rest keep their order
    if not any("gpu" in item.keywords for item in items):
        return
    from vipfluid.backend import gpu_available
    if gpu_available():
        return
    skip = pytest.mark.skip(reason="no CUDA or Vulkan device on this machine")
    for item in items:
        if "gpu" in item.keywords:
            item.add_marker(skip)
