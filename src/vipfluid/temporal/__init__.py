"""Temporal acceleration (§4): the PTPE metric (Eq. 11), frame clocks, coarse grids and activation sampling (Alg. 3)."""
from .config import PAPER_GPU_CLOCK, TemporalConfig, load_temporal
from .ptpe import PAPER_A, PAPER_B, FrameRateWindow, PTPEState, beta, contour_mu, frame_rate_stats, tau

__all__ = ["PAPER_GPU_CLOCK", "TemporalConfig", "load_temporal", "PAPER_A", "PAPER_B", "FrameRateWindow", "PTPEState",
           "beta", "contour_mu", "frame_rate_stats", "tau"]
