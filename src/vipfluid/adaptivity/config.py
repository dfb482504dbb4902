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
    """Off switch of Alg. 1 (docs/conventions.md 8)."""
    merge: bool = True
    """Off switch of Alg. 2."""
    seed: Annotated[int, Field(ge=0, le=2**31 - 1)] = 0
    """Seeds the per-particle hash that picks the split diagonals (same seed, same bits)."""
    max_split_levels: Annotated[int, Field(ge=1, le=3)] = 1
    """Most levels one particle descends in one event; more continue at later events. Alg. 1
    allows up to 3 at once (``paper()``); one level per event keeps neighbours within one level
    (docs/decisions/adaptivity-churn.md). Above 3 the per-depth diagonals must repeat and
    children overlap (docs/decisions/adaptivity-split-geometry.md)."""
    merge_guard_frames: Annotated[int, Field(ge=0, le=1000)] = 3
    """Alg. 2 l. 7-8: a particle split within this many frames does not merge (oscillation)."""
    persist_refine: Annotated[int, Field(ge=0, le=1000)] = 2
    """A particle splits only once its target has been finer than its level for this many
    consecutive frames (0 = at once, as in Alg. 1)."""
    persist_coarsen: Annotated[int, Field(ge=0, le=1000)] = 30
    """A particle merges only once its target has been coarser for this many consecutive frames."""
    change_guard_frames: Annotated[int, Field(ge=0, le=1000)] = 30
    """No merge within this many frames of a split (a coarsening reversal; 0 = off)."""
    split_guard_frames: Annotated[int, Field(ge=0, le=1000)] = 0
    """No split within this many frames of a merge (a refining reversal). 0: refinement never
    waits for an earlier merge, so a particle coarsened in the periphery refines as soon as the
    gaze or the flow asks (issue 35; before it, 30 like ``change_guard_frames``)."""
    cascade_guard_frames: Annotated[int, Field(ge=0, le=1000)] = 1
    """Frames between two changes the same way (a particle refining 3 -> 2 -> 1 -> 0 towards its
    target takes one level per event, at most one every this many frames)."""
    level_gap: Annotated[int, Field(ge=0, le=8)] = 1
    """Largest level difference allowed between neighbours: a split or merge that would make it
    larger waits (0 = off). Uses the solver's neighbour lists."""
    balance: bool = False
    """2:1 balance by splitting: a particle whose neighbour is more than ``level_gap`` levels
    finer (the flow brought them together; events do not) splits one level at the next split
    frame, without waiting for its target. Off by default: it halves the share of such pairs but
    doubles the events and the churn (docs/decisions/adaptivity-balance.md)."""
    alternate: bool = True
    """Split on even frames, merge on odd ones (so a split and a merge side by side cannot open
    a gap of two levels in one frame)."""
    fit_split: bool = True
    """A one-level split takes, of the 4 body diagonals, the one whose children read the
    density closest to the parent's (needs the solver's neighbour lists; ties: the random one)."""
    blend_time: Annotated[float, Field(ge=0, le=10)] = 0.1
    """Seconds over which the density offset of an event decays (exp(-t/blend_time)); right
    after the event every particle reads the constraint it read before (0 = no blending)."""

    blend_xsph: Annotated[float, Field(ge=0, le=1)] = 0.0
    """Extra XSPH coefficient of a particle made by an event, decaying over ``blend_time``:
    its velocity blends into its neighbours' while the offset relaxes (momentum exact). 0 since
    issue 35: 0.6 (60x the flow's XSPH) damped the flow wherever the levels changed
    (docs/decisions/adaptivity-xsph-boost.md)."""

    gaze_lead: Annotated[float, Field(ge=0, le=1)] = 0.1
    """Seconds ahead at which the targets also read the gaze: FovFluid's fovea test and vip's
    eccentricity (f_a, Eq. 3) take the nearer of x and x + v gaze_lead, so a particle the flow
    carries into the fovea is refined before it arrives (docs/decisions/adaptivity-gaze-lead.md;
    0 = the present position only, as before issue 35)."""
    fovea_band: Literal["graded", "keep"] = "graded"
    """fovfluid's transition band (docs/decisions/fovfluid.md): ``graded``, levels 1 .. N-2 from the
    fovea's edge out (a finer particle keeps its level), so the one-level gap to the coarse
    periphery lies outside the fovea; ``keep``: a particle keeps level 0 or N-1 there."""
    saliency_every: Annotated[int, Field(ge=1, le=60)] = 2
    """vip: frames between two evaluations of the saliency model (G-buffer, Eq. 1-8); in
    between, each particle keeps the saliency it was last given (it follows the sort, split and
    merge) and its target level comes from that (Eq. 9). 1 = every frame, as the paper
    (docs/decisions/saliency-cadence.md)."""

    @classmethod
    def paper(cls, **kw) -> AdaptivityConfig:
        """Alg. 1-2 as printed: immediate, up to 3 levels a split, no churn limits, no blending."""
        base = dict(max_split_levels=3, persist_refine=0, persist_coarsen=0, change_guard_frames=0, split_guard_frames=0,
                    gaze_lead=0.0,
                    cascade_guard_frames=0, level_gap=0, balance=False, fit_split=False,
                    alternate=False, blend_time=0.0, blend_xsph=0.0, saliency_every=1)
        base.update(kw)
        return cls(**base)
    merge_rounds: Annotated[int, Field(ge=1, le=16)] = 4
    """Rounds of mutual-nearest-neighbour matching per frame (more rounds, fuller matching)."""
    overlap: Literal["support", "radius"] = "radius"
    """Merge rollback test against coarser particles q: ``support`` rejects when
    |x* - x_q| < (h* + h_q)/2, ``radius`` when |x* - x_q| < r* + r_q
    (docs/decisions/adaptivity-merge-rollback.md)."""


__all__ = ["AdaptivityConfig"]
