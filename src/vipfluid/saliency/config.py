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
    acuity: Literal["level", "fovea", "display"] = "level"
    """e(.) of Eq. 3 (docs/decisions/saliency-absolute.md). ``level``: 1 inside the foveated area
    (``fovea_deg``, the same 7.5° as FovFluid's fovea and Table 1's), outside it the s that Eq. 9
    maps to the level whose radius (Eq. 10) grows with the MAR, 1 - (3/N) log2(MAR(θ) / MAR(θ_f));
    ``fovea``: the same plateau, then the ratio MAR(θ_f) / MAR(θ); ``display``: the ratio
    floor / MAR(θ) with the floor the display's pixel angle (``display_limited``) or ω0, a
    plateau of a few degrees."""
    fovea_deg: Annotated[float, Field(gt=0.0, lt=90.0)] = 7.5
    """Radius of the foveated area of ``acuity = "fovea"`` (degrees of eccentricity)."""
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
    manifold_occlusion: bool = True
    """f_m fades with the fluid in front of the particle, exp(-d_i / (2 ``thickness_unit``)) (Eq. 7's
    exponential, docs/decisions/saliency-absolute.md): the surface's ripples are seen on the
    surface, not under it. False: Eq. 5 as printed (every particle behind a pixel reads its f_m)."""

    # --- f_T, Eq. 6-8 (docs/decisions/saliency-temporal.md, saliency-thickness.md)
    gradient_support: Annotated[float, Field(gt=0.0, le=8.0)] = 2.0
    """Support of the gradient estimates, in support radii h_i (paper: 2 h_i)."""
    eps_rho: Annotated[float, Field(gt=0.0, le=1.0e4)] = 1.0
    """ε of Eq. 6's density term (kg/m^3)."""
    density_term: Literal["compression", "raw"] = "compression"
    """Eq. 6's density gradient of max(ρ, ρ0) (``compression``: only compression varies, so the
    kernel deficiency of every free surface does not read as a density change) or of ρ (``raw``)."""
    velocity_term: Literal["frame", "relative"] = "frame"
    """Eq. 6's velocity term (docs/decisions/saliency-absolute.md). ``frame``: ||∇v|| times
    ``velocity_time``, the fluid's deformation over one displayed frame (a fast jet's shear and
    impact read as what they are); ``relative``: h* ||∇v|| / (|v| + ε_v), divided by the particle's
    own speed (a fast jet then reads as the least salient fluid)."""
    velocity_time: Annotated[float, Field(gt=0.0, le=10.0)] = 1.0 / 60.0
    """Time (s) of the ``frame`` velocity term: one frame at 60 fps."""
    eps_v: Annotated[float, Field(gt=0.0, le=100.0)] = 0.1
    """ε of Eq. 6's ``relative`` velocity term (m/s): a velocity scale below which relative shear
    is damped, so that jitter of fluid at rest does not count as turbulence."""
    temporal_length: Annotated[float, Field(gt=0.0, le=100.0)] | None = None
    """Length (m) that makes Eq. 6 dimensionless (||∇ρ||/ρ and ||∇v||/|v| are 1/m); None: the
    finest support radius h* of the level table (fixed, so it does not feed back on levels)."""
    thickness_unit: Annotated[float, Field(gt=0.0, le=100.0)] | None = None
    """Unit of the thickness d_i in Eq. 7 (m); None: the finest particle radius r*."""
    gamma_floor: Annotated[float, Field(ge=1.0, le=1.0e3)] = 5.0
    """Lower bound of the thickness trim γ, Eq. 7's max(., 5)."""

    # --- normalisation to s (docs/decisions/saliency-normalisation.md, saliency-term-balance.md)
    term_balance: Literal["fixed", "per_term", "raw"] = "fixed"
    """How Eq. 1 puts f_S and f_T on one scale. ``fixed`` (docs/decisions/saliency-absolute.md):
    f_T is divided by the fixed ``temporal_scale`` (f_S is 1 at the gaze), the same for every
    frame, scene and n*; ``per_term``: f_S and f_T are each divided by their own running
    ``percentile`` (relative: a fixed share of the particles is salient whatever the frame);
    ``raw``: Eq. 1 on the raw terms."""
    temporal_scale: Annotated[float, Field(gt=0.0, le=1.0e6)] = 0.025
    """f_T that counts as much as f_a = 1 in Eq. 1 (``term_balance = "fixed"``)."""
    manifold_scale: Annotated[float, Field(gt=0.0, le=1.0e6)] = 0.5
    """f_m that counts as much as f_a = 1 in Eq. 2 (``term_balance = "fixed"``)."""
    normalisation: Literal["absolute", "running_percentile", "fixed"] = "absolute"
    """``absolute`` (docs/decisions/saliency-absolute.md): s = clamp(F / (1 - α), 0, 1), so that a
    particle at the gaze point on Π with no other feature (f_a = 1) has s = 1 (α = 1: F alone);
    ``running_percentile``: S a running high percentile of F over the live particles (relative);
    ``fixed``: S = ``fixed_scale``."""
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
