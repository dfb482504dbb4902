"""Typed, validated settings of the saliency model (paper Sec. 3.2, Eq. 1-9).

Readings of the paper's ambiguous points are written down in docs/decisions/saliency-*.md; the
field docstrings name the decision that sets each default.
"""
from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field

from ..config import StrictModel, validate


class SaliencyConfig(StrictModel):
    """Saliency model settings. Units: SI (m, s, kg/m^3), angles in degrees."""

    alpha: Annotated[float, Field(ge=0.0, le=1.0)] = 2.0 / 3.0
    """Eq. 1 weight of the temporal feature f_T (paper Sec. 5.1: 2/3)."""
    n_levels: Annotated[int, Field(ge=1, le=8)] = 4
    """Eq. 9's N, number of granularity levels (paper: 4)."""

    # --- f_a, Eq. 3-4 (docs/decisions/saliency-acuity.md)
    mar0_deg: Annotated[float, Field(gt=0.0, le=1.0)] = 1.0 / 48.0
    """Foveal minimum angle of resolution ω0 (deg) of the linear MAR model MAR(θ) = ω0 + m θ
    (Guenter et al. 2012, used by Stengel et al. 2016 [35]); 1/48 deg = 20/20 vision."""
    mar_slope: Annotated[float, Field(gt=0.0, le=1.0)] = 0.0275
    """MAR slope m (deg of MAR per deg of eccentricity); Guenter et al.'s study: 0.022-0.0275."""
    display_limited: bool = True
    """Floor the MAR at the display's pixel angle: the eye cannot see detail finer than a pixel,
    which gives e(.) a plateau of 1 over the display-limited fovea (a few degrees)."""
    image_plane_distance: Annotated[float, Field(gt=0.0, le=1.0e4)] | None = None
    """Distance of the image plane Π from the eye along the optical axis (m), Eq. 4; None: the
    camera's |look_at - eye| (particles at the looked-at depth get γ_d = 1)."""

    # --- f_m, Eq. 5 (docs/decisions/saliency-manifold.md)
    manifold_radius: Annotated[float, Field(gt=0.0, le=50.0)] = 5.0
    """Neighbourhood radius of the normal-buffer gradient, in particle radii (paper: 5)."""
    manifold_max_px: Annotated[int, Field(ge=1, le=256)] = 32
    """Upper bound of that radius in pixels (particles very close to the eye)."""

    # --- f_T, Eq. 6-8 (docs/decisions/saliency-temporal.md, saliency-thickness.md)
    gradient_support: Annotated[float, Field(gt=0.0, le=8.0)] = 2.0
    """Support of the gradient estimates, in support radii h_i (paper: 2 h_i)."""
    eps_rho: Annotated[float, Field(gt=0.0, le=1.0e4)] = 1.0
    """ε of Eq. 6's density term (kg/m^3)."""
    density_term: Literal["compression", "raw"] = "compression"
    """Eq. 6's density gradient of max(ρ, ρ0) (``compression``: only compression varies, so the
    kernel deficiency of every free surface does not read as a density change) or of ρ (``raw``)."""
    eps_v: Annotated[float, Field(gt=0.0, le=100.0)] = 0.1
    """ε of Eq. 6's velocity term (m/s): a velocity scale below which relative shear is damped,
    so that jitter of fluid at rest does not count as turbulence."""
    temporal_length: Annotated[float, Field(gt=0.0, le=100.0)] | None = None
    """Length (m) that makes Eq. 6 dimensionless (||∇ρ||/ρ and ||∇v||/|v| are 1/m); None: the
    finest support radius h* of the level table (fixed, so it does not feed back on levels)."""
    thickness_unit: Annotated[float, Field(gt=0.0, le=100.0)] | None = None
    """Unit of the thickness d_i in Eq. 7 (m); None: the finest particle radius r*."""
    gamma_floor: Annotated[float, Field(ge=1.0, le=1.0e3)] = 5.0
    """Lower bound of the thickness trim γ, Eq. 7's max(., 5)."""

    # --- normalisation to s (docs/decisions/saliency-normalisation.md, saliency-term-balance.md)
    term_balance: Literal["per_term", "raw"] = "per_term"
    """``per_term``: f_S = f_a + f_m and f_T are each divided by their own running ``percentile``
    before Eq. 1 weighs them, so α sets their share of F; ``raw``: Eq. 1 on the raw terms (f_T is
    then ~10x smaller than f_S on single-dam and α barely matters)."""
    normalisation: Literal["running_percentile", "fixed"] = "running_percentile"
    """``running_percentile``: s = clamp(F / S, 0, 1) with S a running high percentile of F over
    the live particles; ``fixed``: S = ``fixed_scale``."""
    percentile: Annotated[float, Field(gt=0.5, le=1.0)] = 0.8
    """Quantile of F that maps to s = 1 (running_percentile); saliency-normalisation.md."""
    smoothing: Annotated[float, Field(gt=0.0, le=1.0)] = 0.2
    """Weight of the current frame in the running scale S (1 = no memory)."""
    fixed_scale: Annotated[float, Field(gt=0.0, le=1.0e6)] = 1.0
    """S of the ``fixed`` normalisation."""

    @classmethod
    def from_dict(cls, data: dict | None, source: str = "saliency") -> SaliencyConfig:
        """Validate ``data``; a bad value raises ConfigError with one line naming the field."""
        return validate(cls, dict(data or {}), source)
