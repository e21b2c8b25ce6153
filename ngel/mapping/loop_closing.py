"""Loop closing for sub-maps (paper Sec. III-C).

Stage 1, sub-map adjustment: every sub-map takes its anchor keyframe's corrected
camera-to-world pose; since keyframes and parameters are stored relative to the anchor, the whole
sub-map moves rigidly and instantly (no training).
Stage 2, fine-tuning: a sub-map whose keyframes moved *relative to its anchor* by more than a
threshold is re-trained on its keyframes with the corrected poses, scheduled at lower priority than
new keyframes (:class:`FinetuneSchedule`: a budget of iterations after each new keyframe, oldest request
first, sized so that a loop's fine-tuning ends within ``submaps.ft_within_keyframes`` keyframes).
A local-BA pose update only refreshes poses (anchors follow their keyframes; no fine-tuning).

:class:`LoopClosing` runs both stages on the manager's sub-map lists, calls the loop hook at each
stage and keeps one :class:`~ngel.mapping.reports.PoseUpdateReport` per loop event.
"""
from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from typing import Any, Callable, Protocol, Sequence

import numpy as np

from ngel.config import OctreeConfig, SubmapConfig, VariantConfig
from ngel.geometry import se3
from ngel.mapping.base import LoopHook
from ngel.mapping.keyframes import KeyframeStore
from ngel.mapping.reports import LoopStage, PoseUpdateReport
from ngel.types import PoseUpdate, PoseUpdateKind

FT_CHUNK = 10  # fine-tuning iterations per training call (the schedule interleaves sub-maps at this grain)


@dataclass(frozen=True)
class RelativeChange:
    trans_m: float
    rot_deg: float


def relative_change(rel_old: np.ndarray, rel_new: np.ndarray) -> RelativeChange:
    """Difference between two anchor-relative keyframe poses (translation [m], rotation [deg])."""
    D = se3.inv(rel_old) @ rel_new
    return RelativeChange(float(np.linalg.norm(D[:3, 3])), se3.rotation_angle_deg(D[:3, :3]))


def needs_finetune(changes: list[RelativeChange], trans_thr_m: float, rot_thr_deg: float) -> bool:
    return any(c.trans_m > trans_thr_m or c.rot_deg > rot_thr_deg for c in changes)


class _Movable(Protocol):
    """What loop closing needs of a sub-map (:class:`ngel.mapping.state.SubMapState` is one)."""

    keyframes: KeyframeStore
    pose: np.ndarray

    octree_cfg: OctreeConfig

    def set_keyframe_pose(self, kf_id: int, pose_world: np.ndarray, grow: bool = True) -> int: ...

    def grow(self, points_sub: np.ndarray) -> int: ...


def adjust_submaps(submaps: Sequence[_Movable], anchors: Sequence[int], poses: dict[int, np.ndarray]) -> None:
    """Stage 1: each sub-map whose anchor keyframe (``anchors[i]``) has a new camera-to-world pose takes it."""
    for sid, sm in enumerate(submaps):
        T = poses.get(anchors[sid])
        if T is not None:
            sm.pose = T


def move_keyframes(submaps: Sequence[_Movable], kf_submap: dict[int, int], poses: dict[int, np.ndarray],
                   grow: bool) -> dict[int, list[RelativeChange]]:
    """Give each keyframe its new world pose in its sub-map (``grow``: re-insert its depth there,
    all moved keyframes of a sub-map in one octree growth: one feature-table rebuild per sub-map
    instead of one per keyframe). Returns per sub-map the changes of its keyframes'
    anchor-relative poses (keyframes of no sub-map are skipped)."""
    changed: dict[int, list[RelativeChange]] = {}
    moved: dict[int, list[int]] = {}
    for kid, T in poses.items():
        sid = kf_submap.get(kid)
        if sid is None:
            continue
        sm = submaps[sid]
        old = sm.keyframes[kid].rel.copy()
        sm.set_keyframe_pose(kid, T, grow=False)
        changed.setdefault(sid, []).append(relative_change(old, sm.keyframes[kid].rel))
        moved.setdefault(sid, []).append(kid)
    if grow:
        for sid, kids in moved.items():
            sm = submaps[sid]
            cap = sm.octree_cfg.max_points_per_frame
            sm.grow(np.concatenate([sm.keyframes.points(k, cap) for k in kids]))
    return changed


class FinetuneSchedule:
    """Stage 2's queue: remaining fine-tuning iterations per sub-map, served oldest request first, and
    the per-keyframe step that :meth:`plan` sized at the latest loop event."""

    def __init__(self) -> None:
        self.pending: dict[int, int] = {}  # sub-map index -> remaining iterations
        self.iters_done = 0
        self.rate = 0  # iterations per keyframe step that end the pending work within the planned horizon

    def request(self, sid: int, iters: int) -> None:
        """Sub-map ``sid`` is owed ``iters`` iterations on its current poses. A request for a sub-map
        still pending supersedes the earlier one (it keeps the larger of its remainder and ``iters``, and
        its place in the queue): the remaining iterations already train on the newest poses, so a second
        correction soon after the first (ORB-SLAM3's global BA after its loop correction) does not
        stack a second full schedule."""
        self.pending[sid] = max(self.pending.get(sid, 0), iters)

    def plan(self, within: int) -> int:
        """Size the step so that the pending work ends within ``within`` keyframe steps (0: no bound);
        returns the step (:meth:`step`)."""
        self.rate = -(-self.n_pending // within) if within > 0 else 0
        return self.rate

    def step(self, per_step: int) -> int:
        """Iterations to run after a new keyframe: at least ``per_step``, at least the planned rate, and
        none when ``per_step`` is 0 (fine-tuning deferred to the end of the run)."""
        return 0 if per_step <= 0 else max(per_step, self.rate)

    @property
    def n_pending(self) -> int:
        return int(sum(self.pending.values()))

    def run(self, budget: int, train: Callable[[int, int], Any]) -> int:
        """Up to ``budget`` iterations, ``train(sid, n)`` for pieces of at most ``FT_CHUNK``.
        Returns the iterations run."""
        done = 0
        while self.pending and done < budget:
            sid = next(iter(self.pending))
            n = min(self.pending[sid], budget - done, FT_CHUNK)
            train(sid, n)
            done += n
            self.pending[sid] -= n
            if self.pending[sid] <= 0:
                del self.pending[sid]
        self.iters_done += done
        return done


class LoopClosing:
    """Both stages over the manager's sub-maps (``variant.adjust``: stage 1, ``variant.finetune``:
    stage 2), the loop hook (called with ``owner``, the mapper) and the loop event log."""

    def __init__(self, cfg: SubmapConfig, variant: VariantConfig, hook: LoopHook | None, owner: object) -> None:
        self.cfg, self.variant, self.hook, self.owner = cfg, variant, hook, owner
        self.schedule = FinetuneSchedule()
        self.log: list[PoseUpdateReport] = []
        self._t_stage1_end: list[float | None] = []  # perf_counter at the end of each log entry's stage 1
        self._pending_loop: PoseUpdate | None = None

    def _call_hook(self, stage: LoopStage, update: PoseUpdate) -> None:
        if self.hook is not None:
            self.hook(stage, update, self.owner)

    def local_ba(self, submaps: Sequence[_Movable], anchors: Sequence[int], kf_submap: dict[int, int],
                 update: PoseUpdate) -> PoseUpdateReport:
        """Small refinements: anchors follow their keyframe, keyframe poses are refreshed; no
        fine-tuning is scheduled (the ongoing training uses the refined poses)."""
        if not self.variant.adjust:
            return PoseUpdateReport(PoseUpdateKind.LOCAL_BA, applied=0)
        adjust_submaps(submaps, anchors, update.poses)
        changed = move_keyframes(submaps, kf_submap, update.poses, grow=False)
        return PoseUpdateReport(PoseUpdateKind.LOCAL_BA, applied=sum(len(c) for c in changed.values()))

    def loop(self, submaps: Sequence[_Movable], anchors: Sequence[int], kf_submap: dict[int, int],
             update: PoseUpdate) -> PoseUpdateReport:
        """Stage 1 now, stage 2 scheduled (``cfg.ft_iters_per_keyframe`` per keyframe of each sub-map
        whose keyframes moved past ``cfg.ft_threshold_m`` / ``ft_threshold_deg`` relative to its anchor;
        the step after each new keyframe re-planned to end it within ``cfg.ft_within_keyframes`` keyframes)."""
        self._call_hook(LoopStage.BEFORE, update)
        if not self.variant.adjust:
            rec = PoseUpdateReport(update.kind, update.frame_index, stage1_ms=0.0, ft_submaps=0)
            self.log.append(rec)
            self._t_stage1_end.append(None)
            return rec
        t0 = time.perf_counter()
        adjust_submaps(submaps, anchors, update.poses)
        stage1_ms = (time.perf_counter() - t0) * 1e3
        self._call_hook(LoopStage.ADJUSTED, update)
        changed = move_keyframes(submaps, kf_submap, update.poses, grow=True)
        sc = self.cfg
        ft = []
        if self.variant.finetune:
            for sid, ch in changed.items():
                if needs_finetune(ch, sc.ft_threshold_m, sc.ft_threshold_deg):
                    self.schedule.request(sid, sc.ft_iters_per_keyframe * len(submaps[sid].keyframes))
                    ft.append(sid)
        self.schedule.plan(sc.ft_within_keyframes)
        rec = PoseUpdateReport(update.kind, update.frame_index, stage1_ms=stage1_ms, ft_submaps=len(ft),
                               ft_iters_scheduled=self.schedule.n_pending,
                               ft_step_iters=self.schedule.step(sc.ft_iters_per_step) if ft else None,
                               max_rel_change_m=max((c.trans_m for ch in changed.values() for c in ch), default=0.0),
                               submap_moves_m=tuple(max((c.trans_m for c in changed.get(sid, ())), default=0.0)
                                                    for sid in range(len(submaps))),
                               ft_submap_ids=tuple(ft))
        self.log.append(rec)
        self._t_stage1_end.append(time.perf_counter())
        self._pending_loop = update if ft else None
        if not ft and self.variant.finetune:
            self._call_hook(LoopStage.FINETUNED, update)
        return rec

    def finetune(self, budget: int, train: Callable[[int, int], Any], n_keyframes: int, at_end: bool = False) -> int:
        """Stage 2 step: up to ``budget`` scheduled iterations (:meth:`FinetuneSchedule.run`). When
        the schedule empties, the last loop event gets its stage-2 time, keyframe count (``n_keyframes``:
        keyframes mapped so far) and ``at_end`` (this step is the end-of-run drain, after the last frame),
        and the hook its FINETUNED call."""
        done = self.schedule.run(budget, train)
        if done and not self.schedule.pending and self.log:
            rec = self.log[-1]
            if rec.stage2_s is None:
                t1 = self._t_stage1_end[-1]
                now = time.perf_counter()
                self.log[-1] = dataclasses.replace(rec, stage2_s=now - (now if t1 is None else t1),
                                                   stage2_done_at_keyframe=n_keyframes, stage2_at_end=at_end)
            if self._pending_loop is not None:
                self._call_hook(LoopStage.FINETUNED, self._pending_loop)
                self._pending_loop = None
        return done
