"""Taichi backend selection. Nothing in vipfluid initialises Taichi at import; call :func:`init`.

``init(arch)`` is idempotent for the same arch; asking for a different arch after initialisation
re-initialises Taichi (all fields allocated before are invalidated, as Taichi documents).
"""
from __future__ import annotations

import contextlib
import io
import os

ARCHES = ("cpu", "cuda", "vulkan", "auto")

_current: str | None = None


class BackendError(RuntimeError):
    """The requested Taichi backend is unknown or unavailable."""


def fast_compile() -> bool:
    """Whether ``VIPFLUID_FAST_COMPILE`` asks for fast compiles (set and not "0"; see :func:`init`)."""
    return os.environ.get("VIPFLUID_FAST_COMPILE", "") not in ("", "0")


def init(arch: str = "cpu", *, threads: int | None = None, debug: bool = False, quiet: bool = True) -> str:
    """Initialise Taichi on ``arch`` (cpu|cuda|vulkan|auto) once; return the arch actually used.

    ``threads`` caps CPU threads (default: ``VIPFLUID_THREADS`` or all cores).
    ``VIPFLUID_FAST_COMPILE=1`` turns off Taichi's advanced IR optimisation and walks the
    neighbour cells' rows in a runtime loop instead of unrolled (``solver.grid.UNROLL_ROWS``):
    kernels compile faster. The rows change no bit; the IR optimisation changes
    float rounding (other bits, the same flow). The test suite sets it; measured in
    docs/decisions/test-suite-time.md.
    ``auto`` tries CUDA, then Vulkan, then falls back to CPU.
    ``quiet`` (the default) sets Taichi's log level to ERROR and drops its "Starting on arch" line.
    """
    global _current
    if arch not in ARCHES:
        raise BackendError(f"arch: expected one of {', '.join(ARCHES)}, got {arch!r}")
    if _current is not None and (arch == _current or arch == "auto"):
        return _current
    import taichi as ti

    if threads is None and os.environ.get("VIPFLUID_THREADS"):
        threads = int(os.environ["VIPFLUID_THREADS"])
    kwargs = dict(default_fp=ti.f32, default_ip=ti.i32, debug=debug,
                  log_level=ti.ERROR if quiet else ti.INFO, offline_cache=True,
                  offline_cache_max_size_of_files=cache_limit_bytes())
    if threads:
        kwargs["cpu_max_num_threads"] = int(threads)
    from vipfluid.solver import grid
    fast = fast_compile()
    grid.UNROLL_ROWS = not fast
    if fast:
        kwargs["advanced_optimization"] = False
        _short_debug_info()
        _cached_kernel_source()
    tried = {"cpu": [ti.cpu], "cuda": [ti.cuda], "vulkan": [ti.vulkan],
             "auto": [ti.cuda, ti.vulkan, ti.cpu]}[arch]
    for a in tried:
        if quiet:       # ti.init prints "[Taichi] Starting on arch=..." on stdout whatever the log level
            with contextlib.redirect_stdout(io.StringIO()):
                ti.init(arch=a, **kwargs)
        else:
            ti.init(arch=a, **kwargs)
        got = _arch_name(ti.lang.impl.current_cfg().arch)
        if got == _arch_name(a) or a == ti.cpu:
            _current = got if got in ("cuda", "vulkan") else "cpu"
            if arch in ("cuda", "vulkan") and _current != arch:
                raise BackendError(f"arch: {arch} requested but not available on this machine")
            return _current
    raise BackendError(f"arch: {arch} requested but not available on this machine")


CACHE_MB = 1024


def cache_limit_bytes() -> int:
    """Size cap of Taichi's offline kernel cache (bytes): ``VIPFLUID_CACHE_MB`` or 1024 MB.

    Taichi's default, 100 MB with a least-recently-used clean-up of a quarter of the files each
    time it is exceeded, is smaller than the kernels of the methods at a few n* and views (the
    test suite writes about 100 MB): past it, every exit evicts kernels the next run compiles
    again (docs/decisions/test-suite-time.md)."""
    mb = os.environ.get("VIPFLUID_CACHE_MB", "")
    try:
        v = int(mb) if mb else CACHE_MB
    except ValueError:
        raise BackendError(f"VIPFLUID_CACHE_MB: expected a whole number of megabytes, got {mb!r}") from None
    if v < 1:
        raise BackendError(f"VIPFLUID_CACHE_MB: expected at least 1 MB, got {v}")
    return v * 1024 * 1024


def _short_debug_info() -> None:
    """Taichi's frontend builds, for every AST node of every kernel, an error-message snippet
    with the source wrapped by textwrap and a caret line under the node: about half of the
    Python time of turning a kernel into IR, paid again on every offline-cache hit (profiled in
    docs/decisions/test-suite-time.md). Under VIPFLUID_FAST_COMPILE the snippet is the file,
    line, function and that source line, without the carets. Only Taichi's compile-error text
    changes; a Taichi without that method is left as it is."""
    try:
        from taichi.lang.ast.ast_transformer_utils import ASTTransformerContext
    except ImportError:
        return
    if not hasattr(ASTTransformerContext, "get_pos_info") or getattr(ASTTransformerContext, "_vipfluid_short", False):
        return

    def get_pos_info(self, node):
        i = node.lineno - 1
        src = self.src[i] if 0 <= i < len(self.src) else ""
        return f'File "{self.file}", line {node.lineno + self.lineno_offset}, in {self.func.func.__name__}:\n{src}\n'

    ASTTransformerContext.get_pos_info = get_pos_info
    ASTTransformerContext._vipfluid_short = True


def _cached_kernel_source() -> None:
    """Taichi's frontend reads a kernel's source again (inspect.getsourcelines: a walk over
    sys.modules, then tokenizing the file's block) and re-wraps every line with textwrap each time
    it instantiates the kernel: for every Simulation, since a kernel's instance key holds the
    object and the fields it reads. About 40 % of the frontend's time in an eval job
    (docs/decisions/test-suite-time.md). Under VIPFLUID_FAST_COMPILE these lookups are memoised
    per function and per line; the source, the IR and the values are the same. A Taichi whose
    frontend does not look them up that way is left as it is."""
    import functools
    import textwrap
    import types
    try:
        from taichi.lang import kernel_impl
    except ImportError:
        return
    if getattr(kernel_impl, "_vipfluid_cached", False) or not all(
            hasattr(kernel_impl, a) for a in ("getsourcelines", "getsourcefile", "textwrap")):
        return
    lines_of, file_of = functools.lru_cache(maxsize=None)(kernel_impl.getsourcelines), \
        functools.lru_cache(maxsize=None)(kernel_impl.getsourcefile)

    def getsourcelines(obj):
        lines, start = lines_of(obj)
        return list(lines), start

    kernel_impl.getsourcelines = getsourcelines
    kernel_impl.getsourcefile = file_of
    kernel_impl.textwrap = types.SimpleNamespace(fill=functools.lru_cache(maxsize=None)(textwrap.fill),
                                                 dedent=textwrap.dedent)
    kernel_impl._vipfluid_cached = True


def reset() -> None:
    """Drop the Taichi runtime and every field and kernel in it; the next :func:`init` starts a
    fresh one. Long test sessions use it between modules: each Simulation allocates its fields
    as new SNode trees, which a single runtime only holds so many of."""
    global _current
    if _current is None:
        return
    import taichi as ti
    ti.reset()
    _current = None


def _arch_name(a) -> str:
    s = str(a).split(".")[-1].lower()
    return "cpu" if s in ("x64", "arm64", "cpu") else s


def current() -> str | None:
    """The arch Taichi was initialised on by :func:`init`, or None."""
    return _current


def gpu_available() -> bool:
    """True when a CUDA or Vulkan device can be initialised (checked in a subprocess)."""
    import subprocess, sys
    code = ("import taichi as ti\nti.init(arch=ti.gpu, log_level=ti.ERROR)\n"
            "import sys; sys.exit(0 if str(ti.lang.impl.current_cfg().arch).split('.')[-1] in ('cuda','vulkan') else 1)")
    try:
        return subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=120).returncode == 0
    except Exception:
        return False
