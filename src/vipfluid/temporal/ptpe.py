"""PTPE: the Perception Threshold for Physical Process Elapsing (§4.1-4.2, Eq. 11).

``tau = mu - a * exp(b * delta)``: mu is the mean frame rate (fps) and delta its standard
deviation over a sliding window of recent frames. tau < 0 means the viewer would notice the
simulation's pace (a PTPE score below 4 on the paper's 7-point scale), and the temporal
acceleration of Alg. 3 switches on with ``beta = exp(2 b tau)`` (the smallest activation
probability). The defaults a = 23.68, b = 0.02 are the paper's PTPE@4.0 fit.
"""
from __future__ import annotations

import math
from collections import deque
from dataclasses import dataclass

import numpy as np

PAPER_A = 23.68
PAPER_B = 0.02
DEFAULT_WINDOW = 30   # frames: half a second at 60 fps (see docs/decisions/temporal-clock.md)


def tau(mu, delta, a: float = PAPER_A, b: float = PAPER_B):
    """Eq. 11, on scalars or numpy arrays (fps mean mu, fps standard deviation delta)."""
    t = np.asarray(mu, dtype=float) - a * np.exp(b * np.asarray(delta, dtype=float))
    return float(t) if t.ndim == 0 else t


def beta(t, b: float = PAPER_B):
    """Alg. 3 line 8: the floor of the activation probability, exp(2 b tau) for tau < 0, else 1."""
    t = np.asarray(t, dtype=float)
    out = np.where(t < 0, np.exp(2.0 * b * np.minimum(t, 0.0)), 1.0)
    return float(out) if out.ndim == 0 else out


def contour_mu(delta, a: float = PAPER_A, b: float = PAPER_B):
    """The frame-rate mean on the PTPE threshold (tau = 0) for a given standard deviation."""
    return a * np.exp(b * np.asarray(delta, dtype=float))


@dataclass
class PTPEState:
    mu: float       # mean fps over the window
    delta: float    # fps standard deviation over the window (population, ddof=0)
    tau: float
    beta: float
    frames: int     # frames in the window


class FrameRateWindow:
    """A sliding window of frame times feeding Eq. 11.

    ``push(ms)`` adds a frame's time; ``state()`` gives mu, delta (of the per-frame fps 1000/ms),
    tau and beta. Until ``min_frames`` frames are in the window tau is reported as +inf (no
    acceleration is decided on too little evidence).
    """

    def __init__(self, window: int = DEFAULT_WINDOW, a: float = PAPER_A, b: float = PAPER_B, min_frames: int = 2):
        if window < 2:
            raise ValueError(f"window: expected at least 2 frames, got {window}")
        self.window, self.a, self.b, self.min_frames = int(window), float(a), float(b), int(min_frames)
        self._fps: deque[float] = deque(maxlen=self.window)

    def push(self, frame_ms: float) -> None:
        if not (frame_ms > 0 and math.isfinite(frame_ms)):
            raise ValueError(f"frame time: expected a positive finite number of ms, got {frame_ms}")
        self._fps.append(1000.0 / frame_ms)

    def reset(self) -> None:
        self._fps.clear()

    def state(self) -> PTPEState:
        k = len(self._fps)
        if k < self.min_frames:
            return PTPEState(float("nan") if k == 0 else self._fps[0], 0.0, math.inf, 1.0, k)
        f = np.fromiter(self._fps, float, k)
        mu, delta = frames_per_second(f), float(f.std())
        t = tau(mu, delta, self.a, self.b)
        return PTPEState(mu, delta, t, beta(t, self.b), k)


def frames_per_second(fps) -> float:
    """Eq. 11's mean frame rate mu of frames with rates ``fps``: frames over their total time,
    1000 / (mean frame ms), the harmonic mean of the rates, as the paper's Table 2 has it (its tau
    from its mean ms and delta: HiRes SingleDam 16k, 36.6 ms and 7.2 fps, tau = -0.03).
    docs/decisions/temporal-clock-noise.md"""
    f = np.asarray(fps, float)
    return float(len(f) / np.sum(1.0 / f))


def frame_rate_stats(ms, a: float, b: float) -> dict:
    """fps mean (:func:`frames_per_second`) and standard deviation of per-frame times (ms) and Eq. 11's tau over the run
    (non-finite and non-positive times are left out); all None when no time is left."""
    ms = np.asarray(ms, float)
    ms = ms[np.isfinite(ms) & (ms > 0)]
    if len(ms) == 0:
        return {"fps_mean": None, "fps_std": None, "tau": None}
    fps = 1000.0 / ms
    mu, delta = frames_per_second(fps), float(fps.std())
    return {"fps_mean": mu, "fps_std": delta, "tau": tau(mu, delta, a, b)}
