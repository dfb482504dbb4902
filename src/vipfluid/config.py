"""Typed, validated configuration (pydantic). Units are SI: metres, seconds, kg/m^3.

One model per pipeline stage; a bad value is refused with the field's name and what was
expected (``ConfigError``, one line). Derived values (radii, masses per level) live in
:mod:`vipfluid.solver.particles`, computed once from these.
"""
from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

Vec3 = tuple[float, float, float]
Pos = Annotated[float, Field(gt=0)]


class ConfigError(ValueError):
    """A configuration value is missing, malformed or out of range (one-line message)."""


class StrictModel(BaseModel):
    """Base of every settings model: unknown keys are refused, instances are frozen."""

    model_config = ConfigDict(extra="forbid", frozen=True)




class SolverConfig(StrictModel):
    """PBF solver settings (Macklin & Müller 2013 [18]); defaults tuned in docs/decisions/."""

    gravity: Vec3 = (0.0, -9.81, 0.0)
    frame_dt: Annotated[float, Field(gt=0, le=1.0)] = 1.0 / 60.0
    cfl: Annotated[float, Field(gt=0, le=1.0)] = 0.6
    """Largest distance a particle may move in one substep, as a fraction of its radius."""
    max_dt: Annotated[float, Field(gt=0, le=1.0)] = 0.005
    """Upper bound of the substep (s); PBF's Jacobi iterations converge poorly at 1/60 s."""
    max_substeps: Annotated[int, Field(ge=1, le=10000)] = 200
    min_iterations: Annotated[int, Field(ge=1, le=1000)] = 2
    max_iterations: Annotated[int, Field(ge=1, le=1000)] = 50
    density_tolerance: Annotated[float, Field(gt=0, lt=1)] = 0.005
    """Stop iterating once the mean compression mean(max(ρ/ρ0 - 1, 0)) is below this."""
    support_factor: Annotated[float, Field(ge=2.0, le=8.0)] = 4.2
    """Support radius over particle radius, h = support_factor * r (why 4.2: docs/pitfalls.md and
    docs/decisions/solver-parameters.md)."""
    relaxation: Annotated[float, Field(ge=0, le=10)] = 0.5
    """Constraint-force mixing ε of λ, relative to the rest-lattice denominator."""
    scorr_k: Annotated[float, Field(ge=0, le=1)] = 0.05
    """Strength of s_corr, the artificial pressure of PBF [18], relative to the λ of a unit
    compression (docs/decisions/solver-parameters.md)."""
    scorr_n: Annotated[int, Field(ge=1, le=8)] = 4
    scorr_dq: Annotated[float, Field(gt=0, lt=1)] = 0.2
    scorr_mode: Literal["iteration", "substep", "force"] = "force"
    """How s_corr (the artificial pressure) acts: "force", a pair force in the velocity pass after
    the projection, the acceleration whose displacement over dt_ref is the printed s_corr;
    "substep", that displacement once per substep scaled by (dt/dt_ref)^2, inside the projection;
    "iteration", the paper's displacement in every Jacobi iteration, whose velocity Δx/dt grows as
    dt shrinks (docs/decisions/solver-timestep.md)."""
    xsph_c: Annotated[float, Field(ge=0, le=1)] = 0.01
    """XSPH viscosity: the blend of a particle's velocity into its neighbours' per ``dt_ref`` of
    simulated time (xsph_mode "rate"), or per substep ("substep")."""
    xsph_mode: Literal["substep", "rate"] = "rate"
    dt_ref: Annotated[float, Field(gt=0, le=1.0)] = 1.0 / 240.0
    """Reference step (s) of the per-time forms of s_corr and XSPH: at dt = dt_ref (four substeps
    of a 1/60 s frame) they act as the per-substep forms do."""
    vorticity_epsilon: Annotated[float, Field(ge=0, le=10)] = 0.01
    """Vorticity confinement strength (m/s): acceleration = ε (N × ω)."""
    wall_friction: Annotated[float, Field(ge=0, le=1000)] = 150.0
    """Bed-friction rate k (1/s) over floors; walls stay free-slip; 0 = free slip everywhere
    (docs/decisions/wall-friction.md)."""
    wall_friction_layer: Literal["level", "support"] = "level"
    """Over what depth the bed friction acts: "level", k h_0/h_i on a particle of support h_i, so
    that the drag per unit of floor is the same at every granularity level of one simulation
    (level 0 as before); "support", k on every particle within its own support, so a coarse
    layer drags a deeper one (docs/decisions/wall-friction-level.md)."""
    max_neighbors: Annotated[int, Field(ge=8, le=1024)] = 96
    lists: Literal["shared", "per-level"] = "per-level"
    """Neighbour-list build where several levels are present: "per-level" scans one grid per
    level, each to its pair reach (solver/level_lists.py); "shared" the solver's grid of the
    coarsest support. The same lists (as sets); one level always uses the shared grid."""
    relax_iterations: Annotated[int, Field(ge=0, le=100)] = 10
    """Position-only projections after split/merge (adaptive methods; 0 = off)."""
    convert_relax_iterations: Annotated[int, Field(ge=0, le=1000)] = 300
    """Most position-only projections after a checkpoint conversion (Simulation.load_state)."""
    convert_settle: Annotated[float, Field(ge=0, le=1)] = 0.002
    """A conversion's relaxation runs until its mean move per iteration is at most this many
    particle radii, s_corr's repulsion included (0: compression only, as after split/merge);
    docs/decisions/conversion-settle.md."""
    n_levels: Annotated[int, Field(ge=1, le=8)] = 4
    jitter: Annotated[float, Field(ge=0, le=0.1)] = 0.001
    """Seeded initial lattice jitter, as a fraction of the spacing."""
    capacity_factor: Annotated[float, Field(ge=1.0, le=100.0)] = 1.25
    """Capacity = capacity_factor * (finest-level particles of the reference volume)."""
    deterministic: bool = True
    """Stable (serial) counting sort so the same seed gives the same bits on CPU."""

    @model_validator(mode="after")
    def _iters(self):
        if self.min_iterations > self.max_iterations:
            raise ValueError(f"min_iterations ({self.min_iterations}) must be <= max_iterations ({self.max_iterations})")
        return self


def format_validation_error(err: ValidationError, source: str) -> str:
    """One line naming the first bad field and what was expected."""
    e = err.errors()[0]
    loc = ".".join(str(p) for p in e.get("loc", ())) or "(top level)"
    msg = e.get("msg", "invalid value")
    if e.get("type") == "extra_forbidden":
        msg = "unknown field"
    elif e.get("type") == "missing":
        msg = "required field is missing"
    got = e.get("input")
    tail = "" if e.get("type") in ("missing",) or isinstance(got, dict) else f" (got {got!r})"
    more = len(err.errors()) - 1
    extra = f" [+{more} more]" if more > 0 else ""
    return f"{source}: field '{loc}': {msg}{tail}{extra}"


def validate(model: type[BaseModel], data: dict, source: str):
    try:
        return model.model_validate(data)
    except ValidationError as err:
        raise ConfigError(format_validation_error(err, source)) from None


__all__ = ["SolverConfig", "ConfigError", "validate", "format_validation_error", "Vec3", "Pos", "Literal"]
