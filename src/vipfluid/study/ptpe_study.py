"""The pilot PTPE study (§4.2) that calibrates a and b of Eq. 11.

Each condition is a (mean fps mu, fps standard deviation delta) pair. A trial shows the SingleDam
clip for ``duration`` seconds with every frame held for an interval of :func:`pacing_schedule`,
then asks for a 7-point rating of the step speed and smoothness. Conditions come in an order
seeded by (seed, participant, session); each answer is appended to the responses CSV at once, and
a rerun with the same participant and session skips the conditions already answered.

mu and delta are the mean and standard deviation of the per-frame rates 1/interval, the
statistics the runtime PTPE window (:class:`vipfluid.temporal.FrameRateWindow`) computes, so the
fitted a and b apply to what the solver measures.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..config import ConfigError
from .present import FrameList, Presenter, ResponseLog, fmt_cell, play, rate_stats, stable_seed, utc_now

PAPER_MU = (10.0, 20.0, 30.0, 40.0, 50.0)      # §4.2: 10..50 fps in steps of 10
PAPER_DELTA = (0.0, 5.0, 10.0, 15.0, 20.0)     # §4.2: 0..20 fps in steps of 5
PTPE_COLUMNS = ["participant", "session", "trial", "mu", "delta", "rating", "started_utc", "rated_utc",
                "frames", "realised_mu", "realised_delta", "realised_s"]
LIKERT_POINTS = 7
PROMPT = "How satisfied are you with the simulation's step speed and smoothness?"
CHOICES = ["very dissatisfied", "dissatisfied", "somewhat dissatisfied", "neutral", "somewhat satisfied",
           "satisfied", "very satisfied"]


def grid(mus=PAPER_MU, deltas=PAPER_DELTA) -> list[tuple[float, float]]:
    """All (mu, delta) combinations. The paper's grid has 25; it reports 21 configurations
    without saying which four were left out (see docs/study.md)."""
    return [(float(m), float(d)) for m in mus for d in deltas]


def _standardised(z: np.ndarray, mu: float, delta: float, min_fps: float, max_iter: int) -> np.ndarray | None:
    """Rates with mean exactly mu and std exactly delta, all >= min_fps: rescale, clip, repeat.
    None when ``len(z)`` rates cannot reach it (too few frames for a strongly skewed condition)."""
    f = z.copy()
    for _ in range(max_iter):
        f -= f.mean()
        s = math.sqrt(np.dot(f, f) / len(f))
        f = mu + delta * f / s if s > 0 else np.full_like(f, mu)
        if f.min() >= min_fps * (1 - 1e-12):
            return np.maximum(f, min_fps)
        f = np.maximum(f, min_fps)
    return None


def check_condition(mu: float, delta: float, duration: float, min_fps: float = 1.0) -> None:
    if not (math.isfinite(mu) and mu >= min_fps > 0):
        raise ConfigError(f"mu: expected a frame rate >= {min_fps:g} fps, got {mu}")
    if not (math.isfinite(delta) and delta >= 0) or (delta > 0 and mu <= min_fps):
        raise ConfigError(f"delta: expected 0 <= delta (and mu > {min_fps:g} when delta > 0), got mu={mu}, delta={delta}")
    if not (math.isfinite(duration) and duration > 0):
        raise ConfigError(f"duration: expected a positive number of seconds, got {duration}")


def pacing_schedule(mu: float, delta: float, duration: float, seed: int = 0, min_fps: float = 1.0,
                    max_iter: int = 2000) -> np.ndarray:
    """Per-frame presentation intervals (s) for a trial of condition (mu, delta) (§4.2).

    The rates 1/interval are seeded normal draws N(mu, delta^2), clipped to >= ``min_fps`` and
    rescaled until their mean and standard deviation (ddof 0) are exactly mu and delta. They are
    the first n of one seeded stream of draws, with n stepped from the estimate that the full
    ceil(duration * mu) draws give (enough, as the mean interval is >= 1/mu) to where the
    intervals first add up to at least ``duration``.
    """
    check_condition(mu, delta, duration, min_fps)
    n_hi = max(2, math.ceil(duration * mu - 1e-9))
    z = np.random.default_rng(seed).standard_normal(n_hi)

    def fills(n):                        # the rates of n frames, if they reach the statistics and the duration
        f = _standardised(z[:n], mu, delta, min_fps, max_iter)
        return f if f is not None and (1.0 / f).sum() >= duration * (1 - 1e-12) else None

    f = fills(n_hi)
    if f is None:
        raise ConfigError(f"pacing: cannot realise mu={mu:g}, delta={delta:g} fps within {duration:g} s")
    n = min(n_hi, max(2, int(n_hi * duration / (1.0 / f).sum())))
    while n < n_hi and fills(n) is None:
        n += 1
    while n > 2 and fills(n - 1) is not None:
        n -= 1
    return 1.0 / fills(n)


def trial_order(conditions: list[tuple[float, float]], seed: int, participant: str, session: str) -> list:
    """The conditions in an order drawn from (seed, participant, session)."""
    rng = np.random.default_rng(stable_seed("ptpe-order", seed, participant, session))
    return [conditions[i] for i in rng.permutation(len(conditions))]


@dataclass
class PTPEStudy:
    conditions: list[tuple[float, float]]
    duration: float = 10.0          # §4.2: 10 s per setting
    seed: int = 0
    rest: float = 0.0               # black screen between trials (s)
    advance: str = "step"           # step: one clip frame per shown frame; realtime: the frame due at the elapsed time
    min_fps: float = 1.0

    def run(self, presenter: Presenter, source: FrameList, log: ResponseLog, participant: str, session: str,
            say=print) -> int:
        """Run the trials not yet in ``log`` for this participant and session; returns how many ran."""
        done = {(r["mu"], r["delta"]) for r in log.rows() if r["participant"] == participant and r["session"] == session}
        order = trial_order(self.conditions, self.seed, participant, session)
        todo = [(k, c) for k, c in enumerate(order, 1) if (fmt_cell(c[0]), fmt_cell(c[1])) not in done]
        if len(todo) < len(order):
            say(f"{participant}/{session}: {len(order) - len(todo)} of {len(order)} conditions already answered in "
                f"{log.path}; running the other {len(todo)}")
        for n, (trial, (mu, delta)) in enumerate(todo):
            dt = pacing_schedule(mu, delta, self.duration, stable_seed("ptpe-pace", self.seed, participant, session, mu, delta),
                                 self.min_fps)
            if self.advance == "realtime":
                due = np.concatenate([[0.0], np.cumsum(dt[:-1])])
                frames = (source.frame(int(t * source.fps + 1e-9)) for t in due)
            else:
                frames = (source.frame(k) for k in range(len(dt)))
            started = utc_now()
            times = play(presenter, frames, dt)
            rmu, rdelta = rate_stats(times)
            context = {"mu": mu, "delta": delta, "realised_mu": rmu, "realised_delta": rdelta,
                       "participant": participant, "trial": trial}
            rating = presenter.ask(PROMPT, CHOICES, context) + 1
            log.append({"participant": participant, "session": session, "trial": trial, "mu": mu, "delta": delta,
                        "rating": rating, "started_utc": started, "rated_utc": utc_now(), "frames": len(dt),
                        "realised_mu": rmu, "realised_delta": rdelta, "realised_s": float(times[-1] - times[0])})
            say(f"trial {trial}/{len(order)}: mu={mu:g} delta={delta:g} fps -> rating {rating} "
                f"(realised {rmu:.1f} +- {rdelta:.1f} fps over {times[-1] - times[0]:.1f} s)")
            if self.rest > 0 and n < len(todo) - 1:
                presenter.message("Rest", self.rest)
        return len(todo)
