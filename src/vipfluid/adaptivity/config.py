"""Typed, validated settings of the split/merge stage (§3.3, Alg. 1-2).

Kept beside the stage (like the other stages' models in :mod:`vipfluid.config`, which may
absorb it later); validated once with :func:`vipfluid.config.validate`.
"""
from __future__ import annotations

from typing import Annotated, Literal

from pydantic import BaseModel, ConfigDict, Field


class AdaptivityConfig(BaseModel):
    """Split/merge settings. Distances are in support radii or particle radii, not metres."""

    model_config = ConfigDict(extra="forbid", frozen=True)

    split: bool = True
    """Off switch of Alg. 1 (STYLE 8)."""
    merge: bool = True
    """Off switch of Alg. 2."""
    seed: Annotated[int, Field(ge=0, le=2**31 - 1)] = 0
    """Seeds the per-particle hash that picks the split diagonals (same seed, same bits)."""
    max_split_levels: Annotated[int, Field(ge=1, le=3)] = 3
    """Most levels one particle descends in one frame; more continue next frame. Above 3 the
    per-depth diagonals must repeat and children overlap (docs/decisions/adaptivity-split-geometry.md)."""
    merge_guard_frames: Annotated[int, Field(ge=0, le=1000)] = 3
    """Alg. 2 l. 7-8: a particle split within this many frames does not merge (oscillation)."""
    merge_rounds: Annotated[int, Field(ge=1, le=16)] = 4
    """Rounds of mutual-nearest-neighbour matching per frame (more rounds, fuller matching)."""
    overlap: Literal["support", "radius"] = "radius"
    """Merge rollback test against coarser particles q: ``support`` rejects when
    |x* - x_q| < (h* + h_q)/2, ``radius`` when |x* - x_q| < r* + r_q
    (docs/decisions/adaptivity-merge-rollback.md)."""


__all__ = ["AdaptivityConfig"]
