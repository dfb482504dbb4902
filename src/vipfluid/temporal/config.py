"""Typed, validated settings of the temporal acceleration (§4, Eq. 11-14, Alg. 3).

Readings of the paper's open points: docs/decisions/temporal-*.md.
"""
from __future__ import annotations

from typing import Annotated, Literal

import numpy as np
from pydantic import Field

from ..config import ConfigError, StrictModel, validate
from .ptpe import DEFAULT_WINDOW, PAPER_A, PAPER_B

# The default model clock: a least-squares line through the paper's Table 2 LoRes and HiRes
# frame times (12 points, RTX 3080 Ti), 15.46 ms + 0.151 us per particle, split 2:1 between
# solved particles and all particles (our CPU profile: the solver is ~2/3 of a vip frame and
# the rest, G-buffer, saliency, split/merge, sort, is paid for every particle).
PAPER_GPU_CLOCK = {"clock_c0_ms": 15.46, "clock_c1_us": 0.1005, "clock_c2_us": 0.0503}
# The model clock's timing noise: a frame's time is the line above times a seeded, mean-preserving
# log-normal factor whose log-sd grows with the frame time, sd = s0 + s1 * ms, fitted to the fps
# standard deviations delta of the paper's LoRes and HiRes runs (Table 2: constant particle counts,
# so their delta is the machine's timing noise alone; 12 points, residual 0.039 in the log-sd, about
# 1.4 fps in delta). docs/decisions/temporal-clock-noise.md
PAPER_GPU_NOISE = {"clock_noise_sd0": 0.0915, "clock_noise_sd_per_ms": 0.00329}


class TemporalConfig(StrictModel):
    """Temporal acceleration settings (the ``[temporal]`` table of a scene or a --temporal file)."""

    controller: Literal["ptpe", "off"] = "ptpe"
    """``ptpe``: Alg. 3 switches on when Eq. 11's tau < 0; ``off``: every frame is a plain vip frame."""
    window: Annotated[int, Field(ge=2, le=10_000)] = DEFAULT_WINDOW
    """Frames in the sliding window of the frame-rate mean mu and standard deviation delta."""
    ptpe_a: Annotated[float, Field(gt=0.0, le=1.0e3)] = PAPER_A
    """Eq. 11's a (fps): the paper's PTPE@4.0 fit."""
    ptpe_b: Annotated[float, Field(gt=0.0, le=1.0)] = PAPER_B
    """Eq. 11's b (1/fps)."""
    grid: tuple[Annotated[int, Field(ge=1, le=256)], Annotated[int, Field(ge=1, le=256)],
                Annotated[int, Field(ge=1, le=256)]] = (10, 10, 10)
    """Cells of the coarse velocity / kinetic-energy grids over the domain (§4.3: 10 x 10 x 10)."""
    passive_no_inflow: bool = True
    """Alg. 3 l. 15: an unsolved particle within its support of a solid takes no grid velocity
    into it (a cell's mean carries the flow past a wall into it; docs/decisions/temporal-no-inflow.md);
    False: the cell's mean as it is."""
    grid_share: Annotated[float, Field(ge=0.0, le=1.0)] = 0.0
    """Alg. 3 l. 15: the share of the coarse grid's velocity in an unsolved particle's velocity over
    one frame (per substep 1 - (1 - share)^(dt/frame_dt)); the rest is its own, gravity and its
    solved neighbours' reactions included. 1: the grid's trilinear mean replaces it at every
    substep (PIC, the reading before 2026-12-24: it damped single-dam to an eighth of vip's energy);
    0: it keeps its own (docs/decisions/temporal-passive-velocity.md)."""
    restabilise: bool = True
    """At the start of a frame after one with unsolved particles, a position-only density
    projection (PBD pre-stabilisation) removes the compression they gathered with no constraint of
    their own; solved in a substep, it turned into velocity (docs/decisions/temporal-passive-velocity.md)."""
    restabilise_iterations: Annotated[int, Field(ge=1, le=1000)] = 4
    """The most iterations of that projection; it stops once no particle is compressed by more than
    10 x solver.density_tolerance."""
    clock: Literal["model", "wall"] = "model"
    """Frame clock feeding Eq. 11: ``model`` (deterministic cost model below) or ``wall`` (measured)."""
    clock_c0_ms: Annotated[float, Field(ge=0.0, le=1.0e6)] = PAPER_GPU_CLOCK["clock_c0_ms"]
    """Model clock: fixed cost per frame (ms)."""
    clock_c1_us: Annotated[float, Field(ge=0.0, le=1.0e6)] = PAPER_GPU_CLOCK["clock_c1_us"]
    """Model clock: cost per solved (active) particle (us)."""
    clock_c2_us: Annotated[float, Field(ge=0.0, le=1.0e6)] = PAPER_GPU_CLOCK["clock_c2_us"]
    """Model clock: cost per live particle, solved or not (us)."""
    clock_noise_sd0: Annotated[float, Field(ge=0.0, le=2.0)] | None = None
    """Model clock's timing noise: the log-sd of a frame's time at 0 ms. None (default): the fit to
    the paper's Table 2 (0.0915) where the cost line is the paper's GPU (``PAPER_GPU_CLOCK``), else 0,
    since that noise is the paper's machine's (a line of another machine brings its own, e.g.
    ``benchmarks/methods.py --calibrate``). 0 with ``clock_noise_sd_per_ms`` 0: the deterministic
    clock of before 2026-12-24."""
    clock_noise_sd_per_ms: Annotated[float, Field(ge=0.0, le=0.1)] | None = None
    """Model clock's timing noise: the growth of that log-sd per ms of the frame's modelled time;
    None: as ``clock_noise_sd0`` (the paper's fit 0.00329 / ms on the paper's line, else 0)."""
    importance_percentile: Annotated[float, Field(gt=0.5, le=1.0)] = 0.95
    """normalize(F_pim) of Alg. 3 l. 8: F_pim over this quantile of the live particles, clamped to 1."""
    eps_v: Annotated[float, Field(gt=0.0, le=100.0)] = 0.1
    """epsilon of Eq. 13-14's velocity ratios (m/s)."""
    eps_e: Annotated[float, Field(gt=0.0, le=1.0)] = 0.01
    """epsilon of Eq. 14's energy ratio, relative to the mean kinetic energy of the occupied cells."""

    @classmethod
    def from_dict(cls, data: dict | None, source: str = "temporal") -> TemporalConfig:
        return validate(cls, dict(data or {}), source)

    def clock_ms(self, solved, total, frame=None, seed: int | None = None):
        """The model clock's frame time (ms): the cost line, times the timing noise of
        :meth:`clock_noise` where ``frame`` and ``seed`` are given (scalars or arrays)."""
        ms = self.clock_c0_ms + 1e-3 * (self.clock_c1_us * np.asarray(solved, float) + self.clock_c2_us * np.asarray(total, float))
        if frame is not None and seed is not None and any(self.noise_sd()):
            ms = ms * self.clock_noise(ms, frame, seed)
        return float(ms) if np.ndim(ms) == 0 else ms

    def noise_sd(self) -> tuple[float, float]:
        """(sd0, sd_per_ms) of the timing noise in force, the defaults resolved (see the fields)."""
        paper = all(getattr(self, k) == v for k, v in PAPER_GPU_CLOCK.items())
        sd0, s1 = self.clock_noise_sd0, self.clock_noise_sd_per_ms
        return (float(sd0 if sd0 is not None else PAPER_GPU_NOISE["clock_noise_sd0"] if paper else 0.0),
                float(s1 if s1 is not None else PAPER_GPU_NOISE["clock_noise_sd_per_ms"] if paper else 0.0))

    def clock_noise(self, ms, frame, seed: int):
        """The timing noise's factor on a frame of modelled time ``ms``: exp(sd z - sd^2 / 2), mean 1,
        sd = clock_noise_sd0 + clock_noise_sd_per_ms * ms, z a standard normal drawn from (seed,
        frame) alone, so every method of one seed sees the same noise frame by frame and a frame's
        time can be recomputed from its record."""
        ms = np.asarray(ms, float)
        sd0, s1 = self.noise_sd()
        sd = sd0 + s1 * ms
        frames = np.atleast_1d(np.asarray(frame, dtype=np.int64))
        z = np.array([np.random.default_rng([int(seed) & 0xFFFFFFFF, int(f), 0x7C10C]).standard_normal()
                      for f in frames.ravel()]).reshape(frames.shape)
        if np.ndim(frame) == 0:
            z = z[0]
        return np.exp(sd * z - 0.5 * sd * sd)

    def frames_ms(self, particles, active_fraction, frames=None, seed: int | None = None) -> np.ndarray:
        """:meth:`clock_ms` of recorded frames, from their live counts and active fractions
        (solved = the rounded product, as the frame counted it), with the timing noise of their
        frame numbers where ``frames`` and ``seed`` are given."""
        n = np.asarray(particles, dtype=float)
        return np.asarray(self.clock_ms(np.round(n * np.asarray(active_fraction, dtype=float)), n, frames, seed), float)


def load_temporal(path) -> dict:
    """Temporal settings from a TOML file (``--temporal``, a `study fit` result): its
    ``[temporal]`` table, or its top-level keys. ``None`` gives ``{}``. Validated by
    :meth:`TemporalConfig.from_dict` where they are used."""
    if path is None:
        return {}
    import tomllib
    from pathlib import Path
    try:
        data = tomllib.loads(Path(path).read_text())
    except FileNotFoundError:
        raise ConfigError(f"--temporal: no such file {path}") from None
    except (tomllib.TOMLDecodeError, UnicodeDecodeError) as err:
        raise ConfigError(f"--temporal: {path} is not valid TOML ({err})") from None
    data = data.get("temporal", data)
    if not isinstance(data, dict):
        raise ConfigError(f"--temporal: {path}: expected a [temporal] table")
    return dict(data)
