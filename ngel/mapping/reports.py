"""What a mapper answers: small frozen records (no dicts) for the keyframe, pose-update and
training return paths, and the enums of loop-closing stages and local-map-selection methods.

Times are milliseconds measured with ``time.perf_counter`` unless a name says ``_s`` (seconds);
distances are metres. ``as_record()`` gives the JSON form written into the run folder
(``metrics.json``: ``loop_events``, ``loop_closing``); fields that do not apply (None) are left out.
"""
from __future__ import annotations

import dataclasses
import enum
import math
from dataclasses import dataclass
from typing import Any

from ngel.types import PoseUpdateKind


class LoopStage(enum.StrEnum):
    """Loop-closing stage a loop hook is called at (paper Sec. III-C): before any change, after
    stage 1 (sub-map adjustment), after stage 2 (fine-tuning done, or nothing to fine-tune)."""

    BEFORE = "before"
    ADJUSTED = "adjusted"
    FINETUNED = "finetuned"


class SelectionMethod(enum.StrEnum):
    """How local map selection scored the candidate sub-maps (``ngel.mapping.local_map_selection``):
    NONE = no candidate; COVISIBILITY = the tracker's co-visibility; DEPTH_COVISIBILITY = geometric
    co-visibility of the keyframe's depth points with each sub-map's anchor and earlier keyframes."""

    NONE = "none"
    COVISIBILITY = "covisibility"
    DEPTH_COVISIBILITY = "depth-covisibility"


@dataclass(frozen=True)
class TrainStepStats:
    """One training iteration: total loss, its parts (colour MSE, depth L1 [m]), the mean number of
    samples traced per ray and of those decoded with gradient (fewer with ``TrainConfig.skip_weight``)."""

    loss: float
    color: float
    depth: float
    samples_per_ray: float
    grad_samples_per_ray: float


@dataclass(frozen=True)
class TrainStats:
    """``SubMap.train``: per-iteration losses, wall times [ms], samples per ray (traced, and decoded
    with gradient), and the keyframe ids of the training window (empty tuples when nothing was trained)."""

    losses: tuple[float, ...] = ()
    iter_ms: tuple[float, ...] = ()
    samples_per_ray: tuple[float, ...] = ()
    grad_samples_per_ray: tuple[float, ...] = ()
    window: tuple[int, ...] = ()


@dataclass(frozen=True)
class KeyframeReport:
    """``Mapper.add_keyframe``: iterations trained for this keyframe with their losses and wall times
    [ms], the sub-map it joined (None: not integrated) and whether that sub-map was started by it,
    fine-tuning iterations run after it, ``skipped`` = why nothing was integrated (None = it was),
    ``scheduled`` = inserted only (the time-budgeted schedule trains it later), the insertion time [ms]."""

    losses: tuple[float, ...] = ()
    iter_ms: tuple[float, ...] = ()
    submap: int | None = None
    new_submap: bool = False
    ft_iters: int = 0
    skipped: str | None = None
    scheduled: bool = False  # inserted only: training runs later (time-budgeted schedule, WorkReport)
    insert_ms: float = 0.0  # local map selection + octree growth

    @property
    def iters(self) -> int:
        return len(self.losses)

    @property
    def loss_first(self) -> float:
        return self.losses[0] if self.losses else math.nan

    @property
    def loss_last(self) -> float:
        return self.losses[-1] if self.losses else math.nan


@dataclass(frozen=True)
class WorkReport:
    """One unit of time-budgeted mapping (``ngel/mapping/scheduler.py``): what it served (``kind``: a
    ``WorkKind`` value), for which keyframe (None: fine-tuning), iterations run and the last loss."""

    kind: str
    kf_id: int | None
    iters: int
    loss: float = math.nan


@dataclass(frozen=True)
class FrameReport:
    """``Mapper.add_frame`` (per-frame mappers): whether the frame was integrated, and ``skipped`` =
    why not (None = it was)."""

    integrated: bool = False
    skipped: str | None = None


@dataclass(frozen=True)
class PoseUpdateReport:
    """``Mapper.update_poses``. Local BA: ``applied`` keyframe poses refreshed. Loop / map merge:
    ``frame`` of the update, stage-1 time [ms], sub-maps scheduled for fine-tuning, fine-tuning
    iterations then pending in total, the fine-tuning iterations the fixed (lock-step) schedule then runs
    after each new keyframe (``ft_step_iters``), the largest anchor-relative keyframe move [m], that move per
    sub-map (``submap_moves_m``, in sub-map index order, 0 where none of its keyframes moved) and the indices of the
    sub-maps scheduled for fine-tuning (``ft_submap_ids``). In the mapper's
    loop log (``MapperStats.loop_events``) ``stage2_s`` [s] and ``stage2_done_at_keyframe`` are set once
    the fine-tuning that was pending after this loop has run, and ``stage2_at_end`` says whether it was
    finished by the end-of-run drain (after the last frame, ``Mapper.finish``) rather than during the sequence."""

    kind: PoseUpdateKind
    frame: int | None = None
    applied: int | None = None
    stage1_ms: float | None = None
    ft_submaps: int | None = None
    ft_iters_scheduled: int | None = None
    ft_step_iters: int | None = None
    max_rel_change_m: float | None = None
    submap_moves_m: tuple[float, ...] | None = None
    ft_submap_ids: tuple[int, ...] | None = None
    stage2_s: float | None = None
    stage2_done_at_keyframe: int | None = None
    stage2_at_end: bool | None = None

    def as_record(self) -> dict[str, Any]:
        """JSON form: ``kind`` as its string, fields that are None left out."""
        rec: dict[str, Any] = {"kind": self.kind.value}
        for f in dataclasses.fields(self)[1:]:
            v = getattr(self, f.name)
            if v is not None:
                rec[f.name] = v
        return rec


@dataclass(frozen=True)
class MapperStats:
    """``Mapper.stats``: sub-maps, occupied voxels, training iterations and their median wall time
    [ms], fine-tuning iterations run / pending, and the loop-closing log. A field a mapper does not
    have is None; a mapper with its own counters subclasses this record (``scalars`` includes them)."""

    n_submaps: int | None = None
    n_voxels: int | None = None
    mapping_iters: int | None = None
    mapping_ms_per_iter: float | None = None
    ft_iters: int | None = None
    ft_pending_iters: int | None = None
    loop_events: tuple[PoseUpdateReport, ...] = ()

    def scalars(self) -> dict[str, int | float | str]:
        """The number and string fields that are set, in field order (the run summary's columns)."""
        out: dict[str, int | float | str] = {}
        for f in dataclasses.fields(self):
            v = getattr(self, f.name)
            if isinstance(v, (int, float, str)):
                out[f.name] = v
        return out
