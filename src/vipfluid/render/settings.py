"""Typed, validated configuration of the SSF renderer (static per Renderer; docs/conventions.md 1, 4)."""
from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, field_validator

Vec3 = tuple[float, float, float]
Box = tuple[Vec3, Vec3]

MODES = ("shaded", "depth", "normal", "thickness", "level", "scalar")
FILTERS = ("narrow_range", "bilateral", "none")


class Environment(BaseModel):
    """What the fluid is drawn over: a checkered floor plane, a sky gradient and static
    axis-aligned boxes (the scene's colliders) drawn as solids. Lengths in metres.

    ``boxes``: list of ((x0, y0, z0), (x1, y1, z1)) opposite corners (any order per axis).
    A box that contains the eye is not drawn (it would hide everything; a scene's domain walls are
    such boxes). ``floor_y=None`` draws no floor."""

    model_config = ConfigDict(frozen=True)

    floor_y: float | None = 0.0
    boxes: list[Box] = Field(default_factory=list, max_length=64)
    checker_size: float = Field(0.25, gt=0.0)
    floor_colors: tuple[Vec3, Vec3] = ((0.62, 0.62, 0.60), (0.30, 0.30, 0.32))
    box_color: Vec3 = (0.72, 0.50, 0.32)
    sky_horizon: Vec3 = (0.85, 0.90, 0.95)
    sky_zenith: Vec3 = (0.25, 0.45, 0.80)
    light_dir: Vec3 = (0.4, 1.0, 0.3)     # towards the light (normalised in the renderer)
    fog_distance: float = Field(30.0, gt=0.0)  # floor fades to the horizon colour (anti-aliasing)
    # the liquid's container (a scene's domain), drawn or not: splats are clipped to it, so liquid
    # resting against a wall ends at the wall, and the anisotropy treats its faces as solid
    container: Box | None = None

    @field_validator("boxes")
    @classmethod
    def _order_corners(cls, v: list[Box]) -> list[Box]:
        return [_ordered_box(a, b, f"boxes[{k}]") for k, (a, b) in enumerate(v)]

    @field_validator("container")
    @classmethod
    def _order_container(cls, v: Box | None) -> Box | None:
        return None if v is None else _ordered_box(v[0], v[1], "container")


def _ordered_box(a: Vec3, b: Vec3, what: str) -> Box:
    lo = tuple(min(p, q) for p, q in zip(a, b, strict=True))
    hi = tuple(max(p, q) for p, q in zip(a, b, strict=True))
    if any(h - l <= 0 for l, h in zip(lo, hi, strict=True)):
        raise ValueError(f"{what}: zero extent along an axis ({a}, {b})")
    return (lo, hi)


class RenderSettings(BaseModel):
    """Renderer configuration. Ratios are in units of the particle radius r of the particle seen at
    the pixel, so that small and large particles are smoothed alike (van der Laan et al. 2009;
    Truong & Yuksel 2018, the paper's refs. [39], [38])."""

    model_config = ConfigDict(frozen=True)

    mode: Literal["shaded", "depth", "normal", "thickness", "level", "scalar"] = "shaded"
    stereo: bool = False
    # only the G-buffer the saliency model reads (depth, smoothed depth, normals, particle id):
    # no thickness and no shading pass, ``image`` is left as it was (Simulation.gbuf)
    gbuffer_only: bool = False
    ipd: float = Field(0.064, gt=0.0, le=1.0)            # interpupillary distance (m)

    # depth smoothing
    filter: Literal["narrow_range", "bilateral", "none"] = "narrow_range"
    filter_iterations: int = Field(1, ge=1, le=8)        # (x pass, y pass) pairs
    filter_radius_ratio: float = Field(4.0, gt=0.0, le=50.0)   # half-width in r (world) -> pixels
    max_filter_px: int = Field(32, ge=1, le=128)         # cap on the projected half-width
    filter_2d_px: int = Field(4, ge=0, le=16)            # final 2D narrow-range pass half-width cap
    nr_threshold_ratio: float = Field(8.0, gt=0.0)       # narrow range delta = ratio * r
    nr_clamp_ratio: float = Field(1.0, ge=0.0)           # far samples clamped to z + ratio * r
    bilateral_range_ratio: float = Field(2.0, gt=0.0)    # bilateral sigma_z = ratio * r
    thickness_blur_ratio: float = Field(2.0, ge=0.0, le=20.0)  # 0: no thickness blur
    # narrow range: a pixel without fluid whose environment surface is not far behind the liquid
    # (a wall hiding it, or the wall it rests against) is dropped rather than clamped to z + mu as
    # background, so the liquid's edge at a wall is not rounded off. scene_view.renderer_for turns it on with
    # the anisotropic path.
    filter_occluders: bool = False

    # anisotropic splats (Yu & Turk 2013): ellipsoids from each particle's neighbour covariance
    anisotropic: bool = False                            # False: spheres of radius r (the isotropic path)
    aniso_support_ratio: float = Field(6.0, gt=0.0, le=16.0)   # neighbourhood h = ratio * r (own level)
    aniso_max_ratio: float = Field(4.0, ge=1.0, le=16.0)       # k_r: largest / smallest axis (variance)
    aniso_min_neighbors: int = Field(12, ge=0, le=1000)        # fewer neighbours: a sphere (spray)
    aniso_smoothing: float = Field(0.9, ge=0.0, le=1.0)        # lambda: how far centres move (see aniso_centres)
    # "surface": exposed surface particles move along their normal towards their exposed neighbours'
    # mean height (the outer layer stays where it is); "laplacian": Yu & Turk's x + lambda (mean - x),
    # which pulls the outer layer in by ~1 r; "none": the particle positions
    aniso_centres: Literal["surface", "laplacian", "none"] = "surface"
    # "surface": smallest semi-axis r, the others r sqrt(s_k / s_min) (a flat layer's top stays at
    # x + r, half the spacing); "volume": Yu & Turk's r s_k / cbrt(s1 s2 s3) (the sphere's volume)
    aniso_axes: Literal["surface", "volume"] = "surface"

    # diffuse particles (spray, foam, bubbles; Ihmsen et al. 2012), drawn white in shaded mode
    diffuse_radius_ratio: float = Field(0.35, gt=0.0, le=4.0)  # splat radius in fluid r
    diffuse_opacity: float = Field(0.8, ge=0.0, le=4.0)       # per particle, at the splat centre
    diffuse_absorption: float = Field(30.0, ge=0.0)            # 1/m: bubbles fade with depth below the surface

    # shading (shaded mode)
    ior: float = Field(1.33, ge=1.0, le=3.0)
    absorption: Vec3 = (6.0, 2.0, 1.0)                   # Beer-Lambert coefficients (1/m), RGB
    water_color: Vec3 = (0.04, 0.25, 0.45)               # in-scattered colour of thick water
    refraction_strength: float = Field(1.0, ge=0.0, le=20.0)
    refraction_thickness_ratio: float = Field(10.0, ge=0.0)  # thickness (in r) that shifts at most
    shininess: float = Field(120.0, gt=0.0)
    specular: float = Field(0.8, ge=0.0)

    # visualisation modes
    n_levels: int = Field(4, ge=1, le=64)                # level mode: 0 = finest = white ... N-1 = blue
    colormap: str = "inferno"                            # scalar mode (a matplotlib colormap name)
    scalar_range: tuple[float, float] | None = None      # None: min / max of the given values
    depth_range: tuple[float, float] | None = None       # depth mode; None: min / max on screen
    thickness_range: float | None = Field(None, gt=0.0)  # thickness mode; None: max on screen
    fovea_radius_deg: float = Field(7.5, ge=0.0, le=90.0)  # overlay circle (paper 5.1: 15 deg FOV)
    gamma: float = Field(2.2, gt=0.0)
    timing: bool = True                                  # ti.sync() between passes for timings
