"""Scene schema: domain box, fluid blocks, colliders, emitters, sinks, camera, defaults.

A scene is parameterised by the baseline count n* (§5.2.1): the number of particles when the
reference volume is filled at the coarsest level; the finest level has 2^(N-1) n* (8 n* for
N = 4). Units: metres, seconds, kg/m^3.
"""
from __future__ import annotations

import math
import tomllib
from importlib import resources
from pathlib import Path
from typing import Annotated, Literal

from pydantic import Field, model_validator

from ..config import ConfigError, SolverConfig, StrictModel, Vec3, validate

Positive = Annotated[float, Field(gt=0)]


class Box(StrictModel):
    min: Vec3
    max: Vec3

    @model_validator(mode="after")
    def _ordered(self):
        for a, lo, hi in zip("xyz", self.min, self.max, strict=True):
            if not hi > lo:
                raise ValueError(f"max.{a} ({hi}) must be greater than min.{a} ({lo})")
        return self

    @property
    def volume(self) -> float:
        return math.prod(h - l for l, h in zip(self.min, self.max, strict=True))

    def contains_box(self, o: Box, tol: float = 1e-9) -> bool:
        return all(l - tol <= ol and oh <= h + tol for l, h, ol, oh in zip(self.min, self.max, o.min, o.max, strict=True))

    def contains_point(self, p, tol: float = 1e-9) -> bool:
        return all(l - tol <= x <= h + tol for l, h, x in zip(self.min, self.max, p, strict=True))


class BoxCollider(Box):
    type: Literal["box"] = "box"


class PlaneCollider(StrictModel):
    """A solid half-space: everything on the side opposite ``normal`` is solid."""
    type: Literal["plane"] = "plane"
    point: Vec3
    normal: Vec3

    @model_validator(mode="after")
    def _unit(self):
        n = math.sqrt(sum(c * c for c in self.normal))
        if n < 1e-9:
            raise ValueError("normal must be a non-zero vector")
        return self


Collider = Annotated[BoxCollider | PlaneCollider, Field(discriminator="type")]


class Emitter(StrictModel):
    """A circular nozzle emitting fluid at ``speed`` along ``direction`` (a jet or a faucet)."""
    center: Vec3
    direction: Vec3
    speed: Positive
    radius: Positive
    start: Annotated[float, Field(ge=0)] = 0.0
    stop: Annotated[float, Field(gt=0)] = math.inf

    @model_validator(mode="after")
    def _check(self):
        if math.sqrt(sum(c * c for c in self.direction)) < 1e-9:
            raise ValueError("direction must be a non-zero vector")
        if self.stop <= self.start:
            raise ValueError(f"stop ({self.stop}) must be after start ({self.start})")
        return self

    @property
    def rate(self) -> float:
        """Volume flow rate in m^3/s."""
        return math.pi * self.radius**2 * self.speed


class Sink(Box):
    """Particles whose centre enters this box are removed (a drain)."""


class Camera(StrictModel):
    eye: Vec3
    look_at: Vec3
    up: Vec3 = (0.0, 1.0, 0.0)
    fov_y_deg: Annotated[float, Field(gt=1, lt=179)] = 50.0


class Fluid(StrictModel):
    rest_density: Positive = 1000.0
    blocks: list[Box] = Field(default_factory=list)
    reference_volume: Positive | None = None
    """Volume that defines n*; defaults to the summed block volume."""


class Defaults(StrictModel):
    n_star: Annotated[int, Field(ge=8)] = 16000
    frames: Annotated[int, Field(ge=1)] = 200


class Scene(StrictModel):
    name: str
    description: str
    domain: Box
    fluid: Fluid
    colliders: list[Collider] = Field(default_factory=list)
    emitters: list[Emitter] = Field(default_factory=list)
    sinks: list[Sink] = Field(default_factory=list)
    camera: Camera
    defaults: Defaults = Defaults()
    solver: dict = Field(default_factory=dict)
    """Overrides of :class:`vipfluid.config.SolverConfig` fields for this scene."""
    temporal: dict = Field(default_factory=dict)
    """Overrides of :class:`vipfluid.temporal.TemporalConfig` fields (vip-tsp, the frame clock)."""
    saliency: dict = Field(default_factory=dict)
    """Overrides of :class:`vipfluid.saliency.SaliencyConfig` fields (the vip method's Eq. 1-9)."""

    @model_validator(mode="after")
    def _consistent(self):
        if not self.fluid.blocks and not self.emitters:
            raise ValueError("fluid.blocks: a scene needs at least one fluid block or one emitter")
        if not self.fluid.blocks and self.fluid.reference_volume is None:
            raise ValueError("fluid.reference_volume: required when the scene has no fluid blocks")
        for i, b in enumerate(self.fluid.blocks):
            if not self.domain.contains_box(b):
                raise ValueError(f"fluid.blocks.{i}: block {b.min}..{b.max} is not inside the domain {self.domain.min}..{self.domain.max}")
        for i, e in enumerate(self.emitters):
            if not self.domain.contains_point(e.center):
                raise ValueError(f"emitters.{i}.center: {e.center} is not inside the domain")
        # the solver overrides are validated here too, so a typo fails at load time
        validate(SolverConfig, dict(self.solver), f"scene {self.name!r} [solver]")
        from ..saliency.config import SaliencyConfig
        validate(SaliencyConfig, dict(self.saliency), f"scene {self.name!r} [saliency]")
        return self

    @property
    def reference_volume(self) -> float:
        return self.fluid.reference_volume or sum(b.volume for b in self.fluid.blocks)

    def solver_config(self, **overrides) -> SolverConfig:
        return validate(SolverConfig, {**self.solver, **overrides}, f"scene {self.name!r} [solver]")


def _shipped() -> dict[str, resources.abc.Traversable]:
    root = resources.files(__package__)
    return {p.name[:-5]: p for p in root.iterdir() if p.name.endswith(".toml")}


def list_scenes() -> list[Scene]:
    return [load_scene(n) for n in sorted(_shipped())]


def scene_from_dict(data: dict, source: str = "scene") -> Scene:
    try:
        return validate(Scene, data, source)
    except ConfigError:
        raise
    except ValueError as err:  # raised inside our own validators
        raise ConfigError(f"{source}: {err}") from None


def load_scene(name_or_path: str | Path) -> Scene:
    """Load a shipped scene by name (``single-dam``) or a user's scene file by path."""
    shipped = _shipped()
    key = str(name_or_path)
    if key in shipped:
        text, source = shipped[key].read_text(), f"scene {key!r}"
    else:
        p = Path(key)
        if not p.suffix and not p.exists():
            raise ConfigError(f"scene: unknown scene {key!r}; expected one of {', '.join(sorted(shipped))} or a path to a .toml file")
        if not p.is_file():
            raise ConfigError(f"scene: file {key!r} does not exist")
        text, source = p.read_text(), str(p)
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as err:
        raise ConfigError(f"{source}: not valid TOML: {err}") from None
    return scene_from_dict(data, source)
