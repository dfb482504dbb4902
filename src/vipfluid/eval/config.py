"""Settings of ``vipfluid eval`` (§5.2): which runs, how long, and the quality protocol."""
from __future__ import annotations

from typing import Annotated, Literal

from pydantic import Field, field_validator, model_validator

from ..config import ConfigError, StrictModel, validate
from ..methods import METHODS

MethodName = Literal["lores", "fovfluid", "vip", "vip-tsp", "hires"]


class EvalConfig(StrictModel):
    scenes: list[str] = ["single-dam", "jet-impact", "faucet"]
    n_stars: list[Annotated[int, Field(ge=8, le=50_000_000)]] = [16000, 32000]
    methods: list[MethodName] = ["lores", "fovfluid", "vip", "vip-tsp", "hires"]
    frames: Annotated[int, Field(ge=2, le=100_000)] = 200
    """Frames of every run from the initial state (Table 2, SSIM-cumul: the first 200 frames)."""
    checkpoint: Annotated[int, Field(ge=1)] | None = None
    """HiRes frame converted into each method's particles (Table 1, SSIM-static); default frames // 2."""
    compare_after: Annotated[int, Field(ge=1, le=1000)] = 5
    """Frames each method runs on from the checkpoint before its frame is compared (§5.2.1: 5)."""
    width: Annotated[int, Field(ge=16, le=4096)] = 960
    height: Annotated[int, Field(ge=16, le=4096)] = 540
    """Compared frames (px): the paper preset renders at 960x540 (issue 15: 480x270 was far below a
    headset's 1440x1600 per eye); every table states it."""
    figure_every: Annotated[int, Field(ge=1)] = 50
    """Frame interval of the Figure 7-like image grids (the paper: 50)."""
    fovea_deg: Annotated[float, Field(gt=0, lt=90)] = 7.5
    """Radius of the foveal region of PSNR-fovea (§5.1: a 15° field)."""
    seed: Annotated[int, Field(ge=0)] = 0
    """The first seed (Simulation seed: the initial jitter and every later random choice)."""
    seeds: Annotated[int, Field(ge=1, le=1000)] | list[Annotated[int, Field(ge=0)]] = 1
    """How many seeds (seed, seed + 1, ...) or which ones (a list; its first is ``seed``). Every seed
    is a full set of runs with its own HiRes reference; the tables give the mean over seeds with a
    95 % Student-t interval (docs/decisions/eval-seeds.md)."""
    seeds_at: dict[int, Annotated[int, Field(ge=1)]] = Field(default_factory=dict)
    """n* -> how many of the seeds run at that n* (the first K of the seed list; the others: all):
    the paper preset's rerun is 3 seeds at 16k (Table 2's n*) and 1 at 32k (Table 1's n*),
    ``--seeds 3 --seeds-at 32000:1``. Only which runs exist depends on it, never a run's result."""
    gaze: str = "center"
    arch: Literal["cpu", "cuda", "vulkan", "auto"] = "cpu"
    temporal: dict = Field(default_factory=dict)
    """TemporalConfig overrides for every run (the default model clock models the paper's GPU)."""

    @model_validator(mode="before")
    @classmethod
    def _first_seed(cls, data):
        # a list of seeds names the first one: ``seed`` follows it (or must agree with it)
        if isinstance(data, dict) and isinstance(data.get("seeds"), (list, tuple)) and data["seeds"]:
            first = data["seeds"][0]
            if data.get("seed") is not None and data["seed"] != first and isinstance(first, int):
                raise ValueError(f"seed ({data['seed']}) must be the first of seeds ({first}) when seeds is a list")
            data = {**data, "seed": first}
        return data

    @field_validator("seeds")
    @classmethod
    def _distinct(cls, v):
        if isinstance(v, list):
            if not v:
                raise ValueError("expected at least one seed")
            if len(set(v)) != len(v):
                raise ValueError("each seed at most once")
        return v

    @model_validator(mode="after")
    def _consistent(self):
        ck = self.checkpoint_frame
        if ck + self.compare_after > self.frames:
            raise ValueError(f"checkpoint + compare_after ({ck} + {self.compare_after}) must not exceed frames ({self.frames})")
        if self.figure_every > self.frames:
            raise ValueError(f"figure_every ({self.figure_every}) must not exceed frames ({self.frames})")
        for n, k in self.seeds_at.items():
            if n not in self.n_stars:
                raise ValueError(f"seeds_at: n* {n} is not one of n_stars ({', '.join(map(str, self.n_stars))})")
            if k > len(self.seed_list):
                raise ValueError(f"seeds_at: {k} seeds at n* {n}, but the evaluation has {len(self.seed_list)}")
        if "hires" not in self.methods:
            raise ValueError("methods: hires is the reference and must be included")
        return self

    @property
    def checkpoint_frame(self) -> int:
        return self.checkpoint if self.checkpoint is not None else max(self.frames // 2, 1)

    @property
    def compare_frame(self) -> int:
        return self.checkpoint_frame + self.compare_after

    @property
    def seed_list(self) -> list[int]:
        """The seeds of the evaluation, the first being ``seed``."""
        return list(self.seeds) if isinstance(self.seeds, list) else [self.seed + k for k in range(self.seeds)]

    def seeds_for(self, n_star: int) -> list[int]:
        """The seeds run at ``n_star``: the first ``seeds_at[n_star]`` of the seed list, or all."""
        k = self.seeds_at.get(int(n_star))
        return self.seed_list if k is None else self.seed_list[:k]

    def identity(self) -> dict:
        """What a resumed evaluation must match: the configuration with the seeds spelled out
        (``seeds=3`` from seed 0 and ``seeds=[0, 1, 2]`` are the same evaluation)."""
        d = self.model_dump(mode="json")
        d["seeds"] = self.seed_list
        return d


PRESETS = {
    "paper": {},
    "quick": {"scenes": ["single-dam"], "n_stars": [500], "frames": 40, "checkpoint": 30, "width": 192,
              "height": 108, "figure_every": 10},
}


def eval_config(preset: str = "paper", **overrides) -> EvalConfig:
    """A preset with overrides (None values ignored); bad values raise a one-line ConfigError."""
    if preset not in PRESETS:
        raise ConfigError(f"preset: unknown preset {preset!r}; expected one of {', '.join(PRESETS)}")
    data = {**PRESETS[preset], **{k: v for k, v in overrides.items() if v is not None}}
    # methods in the paper's order, whatever order was asked
    if "methods" in data:
        bad = [m for m in data["methods"] if m not in METHODS]
        if bad:
            raise ConfigError(f"methods: unknown method {bad[0]!r}; expected some of {', '.join(METHODS)}")
        data["methods"] = [m for m in METHODS if m in data["methods"]]
    return validate(EvalConfig, data, "eval")
