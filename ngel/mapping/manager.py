"""Sub-map manager: NGEL-SLAM's dynamic local mapping over several sub-maps (paper Sec. III).

A thin coordinator. For each new keyframe, local map selection (:mod:`ngel.mapping.local_map_selection`)
picks the sub-map it joins (or starts a new one anchored at it); that sub-map is trained on its
keyframe window (:mod:`ngel.mapping.training`). A loop-closure / global-BA pose update runs the two
loop-closing stages (:mod:`ngel.mapping.loop_closing`): (1) every sub-map takes its anchor keyframe's
corrected camera-to-world pose (instant), (2) sub-maps whose keyframes moved relative to their
anchor are fine-tuned on all their keyframes with the corrected poses. Fine-tuning has lower
priority than new keyframes: after a new keyframe's iterations, a step of fine-tuning iterations runs
(``submaps.ft_iters_per_step``, raised at each loop event so that the loop's fine-tuning ends within
``submaps.ft_within_keyframes`` keyframes); the rest waits for later keyframes or ``finish``. Rendering fuses the
sub-maps whose occupied region is in the view (:mod:`ngel.mapping.views`); the mesh merges the
sub-maps' meshes (:func:`ngel.mesh.merge_submap_meshes`).

With ``train.final_from: frames`` the manager asks for every tracked frame (``MapperInput.FRAMES``) and keeps a
pixel subset of each non-keyframe frame (:mod:`ngel.mapping.frame_store`) for the final refinement; a frame is
committed when the next one arrives (or at ``finish``), after its own step's keyframes, so a frame that became a
keyframe is not stored twice.

Behaviour switches (``MapperConfig.variant``; the harness's ablations set them before building):
``selection`` covis | every_n | single, ``adjust``, ``finetune``, ``fusion`` uncertainty | nearest_anchor | observation_weight.
"""
from __future__ import annotations

import time

import numpy as np

from ngel.config import ConfigError, MapperConfig
from ngel.mapping import local_map_selection as lms
from ngel.mapping.base import MapperContext, MapperInput
from ngel.mapping.frame_store import FrameStore
from ngel.mapping.keyframes import frame_points
from ngel.mapping.loop_closing import LoopClosing
from ngel.mapping.reports import FrameReport, KeyframeReport, MapperStats, PoseUpdateReport
from ngel.mapping.submap import SubMap
from ngel.mapping.views import BoxCache, render_fused, submap_window
from ngel.mesh import merge_submap_meshes
from ngel.octree.octree import view_center
from ngel.geometry import se3
from ngel.types import Frame, Intrinsics, Keyframe, Mesh, PoseUpdate, PoseUpdateKind, RenderOutput


class MapMemoryError(MemoryError):
    """The map would grow past its memory cap; the message says by how much and what to change."""


SELECTIONS = ("covis", "every_n", "single")
FUSIONS = ("uncertainty", "nearest_anchor", "observation_weight")


class SubmapManager:
    def __init__(self, cfg: MapperConfig, ctx: MapperContext | None = None) -> None:
        ctx = ctx or MapperContext()
        v = cfg.variant
        if v.selection not in SELECTIONS:
            raise ConfigError(f"config key 'mapper.variant.selection': {v.selection!r} is not one of {', '.join(SELECTIONS)}")
        if v.fusion not in FUSIONS:
            raise ConfigError(f"config key 'mapper.variant.fusion': {v.fusion!r} is not one of {', '.join(FUSIONS)}")
        self.cfg = cfg
        self.variant = v
        self.device = ctx.device
        self.seed = ctx.seed
        self.submaps: list[SubMap] = []
        self.anchors: list[int] = []  # anchor kf_id per sub-map
        self.generations: list[int] = []  # tracker map generation of each sub-map's anchor
        self.kf_submap: dict[int, int] = {}
        self.n_keyframes = 0
        self.iter_ms: list[float] = []
        self.selection_log: list[tuple[int, int, lms.SelectionMethod, tuple[float, ...]]] = []
        self.loop_closing = LoopClosing(cfg.submaps, v, ctx.loop_hook, owner=self)
        self.boxes = BoxCache()
        self.memory_cap_bytes = ctx.memory_cap_bytes  # 0 = no cap
        tc = cfg.train
        self.frames: FrameStore | None = None  # tracked non-keyframe frames (train.final_from = frames)
        self.inputs = MapperInput.KEYFRAMES
        if tc.final_from == "frames":
            self.frames = FrameStore(tc.frame_pixels, tc.frame_max, ctx.seed, ctx.device)
            self.inputs = MapperInput.FRAMES

    @property
    def loop_log(self) -> list[PoseUpdateReport]:
        """One record per loop event (:class:`~ngel.mapping.loop_closing.LoopClosing`'s log)."""
        return self.loop_closing.log

    def _check_memory(self, kf_id: int) -> None:
        used = self.memory_bytes()
        if self.memory_cap_bytes and used > self.memory_cap_bytes:
            oc = self.cfg.octree
            raise MapMemoryError(
                f"keyframe {kf_id}: map would use {used / 1e6:.1f} MB, over the cap of "
                f"{self.memory_cap_bytes / 1e6:.1f} MB (octree voxel_size {oc.voxel_size} m, feature_dim "
                f"{oc.feature_dim}); use a coarser mapper.octree.voxel_size or raise memory_cap_mb")

    # ------------------------------------------------------------------ selection
    def _choose(self, kf: Keyframe) -> int | None:
        if not self.submaps:
            return None
        if self.variant.selection == "single":
            same = [i for i, g in enumerate(self.generations) if g == kf.map_generation]
            return same[0] if same else None
        if self.variant.selection == "every_n":
            every = self.cfg.submaps.new_every or 10
            return None if self.n_keyframes % every == 0 else len(self.submaps) - 1
        # only sub-maps in the keyframe's tracker map (world frame) are candidates
        cand = [i for i, g in enumerate(self.generations) if g == kf.map_generation]
        if not cand:
            return None
        sc = self.cfg.submaps
        recent = set(list(self.kf_submap)[-sc.covis_recent:]) if sc.covis_recent else set()
        sel = lms.select(kf, [self.submaps[i] for i in cand], sc.covis_threshold, recent, sc.covis_source)
        chosen = None if sel.submap is None else cand[sel.submap]
        self.selection_log.append((kf.kf_id, -1 if chosen is None else chosen, sel.method, sel.scores))
        return chosen

    def _new_submap(self, kf: Keyframe) -> int:
        sm = SubMap(kf.pose, self.cfg.octree, self.cfg.decoder, self.cfg.train, device=self.device,
                    seed=self.seed + len(self.submaps), precision=self.cfg.precision)
        pts = frame_points(kf.frame, np.eye(4), self.cfg.octree.max_points_per_frame)
        sm.octree.recenter(view_center(pts, sm.octree.side, sm.octree.voxel_size))
        self.submaps.append(sm)
        self.anchors.append(kf.kf_id)
        self.generations.append(kf.map_generation)
        return len(self.submaps) - 1

    # ------------------------------------------------------------------ Mapper protocol
    def insert_keyframe(self, kf: Keyframe) -> KeyframeReport:
        """Local map selection and octree growth, no training: the report names the sub-map (or says
        why the keyframe was ``skipped``). The time-budgeted schedule (``ngel/mapping/budgeted.py``)
        trains later."""
        if not bool((kf.frame.depth > 0).any()):  # nothing to integrate (e.g. camera blackout)
            return KeyframeReport(skipped="no valid depth")
        sid = self._choose(kf)
        created = sid is None
        if sid is None:
            sid = self._new_submap(kf)
        self.submaps[sid].add_keyframe(kf.kf_id, kf.frame, kf.pose)
        self._check_memory(kf.kf_id)
        self.kf_submap[kf.kf_id] = sid
        self.n_keyframes += 1
        if self.frames is not None:
            self.frames.keyframe_added(kf.frame.index)
        return KeyframeReport(submap=sid, new_submap=created)

    def add_keyframe(self, kf: Keyframe) -> KeyframeReport:
        t0 = time.perf_counter()
        ins = self.insert_keyframe(kf)
        if ins.submap is None:
            return ins
        insert_ms = (time.perf_counter() - t0) * 1e3
        st = self.submaps[ins.submap].train(self.cfg.train.iters_per_keyframe
                                            + (self.cfg.train.first_iters if ins.new_submap else 0))
        self.iter_ms += st.iter_ms
        ft = self._finetune(self.loop_closing.schedule.step(self.cfg.submaps.ft_iters_per_step))
        return KeyframeReport(st.losses, st.iter_ms, submap=ins.submap, new_submap=ins.new_submap, ft_iters=ft,
                              insert_ms=insert_ms)

    def add_frame(self, frame: Frame, pose: np.ndarray) -> FrameReport:
        """A tracked frame at camera-to-world ``pose`` (world frame, metres; ``train.final_from: frames``
        only): the previous frame is committed to the frame store and this one waits for its step's
        keyframes (see the module docstring). ``integrated``: whether the previous frame was stored."""
        if self.frames is None:
            return FrameReport(skipped="train.final_from is not frames")
        stored = self._commit_frame()
        self.frames.pending = (frame, np.asarray(pose, dtype=np.float64).copy())
        return FrameReport(integrated=stored)

    def _commit_frame(self) -> bool:
        """Store the frame store's pending frame relative to the newest keyframe (its reference), unless it
        became a keyframe or no keyframe exists yet. Returns whether it was stored."""
        pending = self.frames.take_pending() if self.frames is not None else None
        if pending is None or not self.kf_submap:
            return False
        ref = next(reversed(self.kf_submap))
        sid = self.kf_submap[ref]
        assert self.frames is not None
        return self.frames.add(pending[0], sid, ref, se3.inv(self.submaps[sid].keyframe_pose(ref)) @ pending[1])

    def update_poses(self, update: PoseUpdate) -> PoseUpdateReport:
        for kid in update.removed:
            sid = self.kf_submap.pop(kid, None)
            if sid is not None and kid != self.anchors[sid]:
                self.submaps[sid].remove_keyframe(kid)
                if self.frames is not None:
                    self.frames.forget_keyframe(kid)
        if update.kind is PoseUpdateKind.LOCAL_BA:
            return self.loop_closing.local_ba(self.submaps, self.anchors, self.kf_submap, update)
        return self.loop_closing.loop(self.submaps, self.anchors, self.kf_submap, update)

    def _train_all(self, sid: int, iters: int, lr_end: float = 1.0, exposure: str = "train",
                   frames: bool = False) -> None:
        """``iters`` iterations of sub-map ``sid`` on all its keyframes (fine-tuning, final iterations;
        learning rates decayed to ``lr_end`` x over them, :func:`ngel.mapping.training.lr_factor`;
        ``exposure``: the exposure table's part, :func:`ngel.mapping.training.train`); with ``frames``
        and a frame store, also on the sub-map's stored frames (:meth:`FrameStore.sample`)."""
        sm = self.submaps[sid]
        ids, fs = sm.keyframe_ids, self.frames if frames else None
        rays = None if fs is None else (lambda n: fs.sample(sid, sm.keyframes, ids, n, sm.gen))
        st = sm.train(iters, window_ids=ids, lr_end=lr_end, rays=rays, exposure=exposure)
        self.iter_ms += st.iter_ms

    def _finetune(self, budget: int, at_end: bool = False) -> int:
        """Up to ``budget`` scheduled fine-tuning iterations (loop-closing stage 2; ``at_end``: the end-of-run
        drain). Returns iterations run."""
        return self.loop_closing.finetune(budget, self._train_all, self.n_keyframes, at_end=at_end)

    def finish(self, finetune: bool = True) -> None:
        """Pending fine-tuning (unless ``finetune`` is False), then ``train.final_iters`` (the final
        refinement, learning rates decayed to ``train.final_lr_end`` x; with ``train.final_from: frames``
        on the sub-map's keyframes and stored frames, :meth:`FrameStore.sample`)."""
        while finetune and self.loop_closing.schedule.pending:
            self._finetune(10**9, at_end=True)
        self._commit_frame()
        extra = self.cfg.train.final_iters
        if extra <= 0:
            return
        for sid in range(len(self.submaps)):
            self._train_all(sid, extra, self.cfg.train.final_lr_end, self.cfg.train.final_exposure, frames=True)

    # ------------------------------------------------------------------ rendering / mesh
    def _view_window(self, sid: int, c2w: np.ndarray, K: Intrinsics) -> tuple[int, int, int, int] | None:
        """Pixel window (u0, u1, v0, v1) of sub-map ``sid`` in the view (:func:`ngel.mapping.views.submap_window`)."""
        return submap_window(self.boxes, sid, self.submaps[sid], c2w, K)

    def render(self, c2w: np.ndarray, K: Intrinsics, exposure_frame: int | None = None) -> RenderOutput:
        """Fused view of the sub-maps (:func:`ngel.mapping.views.render_fused`); ``exposure_frame``: the
        replay frame whose exposure the colour is seen through (``eval.exposure: keyframes``; None: canonical)."""
        return render_fused(self.submaps, self.boxes, c2w, K, self.variant.fusion, exposure_frame)

    def extract_mesh(self) -> Mesh | None:
        """The sub-maps' meshes placed by their poses and merged (:func:`ngel.mesh.merge_submap_meshes`)."""
        return merge_submap_meshes(self.submaps)

    # ------------------------------------------------------------------ accounting
    def memory_bytes(self) -> int:
        return int(sum(sm.memory_bytes() for sm in self.submaps))

    def stats(self) -> MapperStats:
        ms = np.asarray(self.iter_ms)
        return MapperStats(
            n_submaps=len(self.submaps),
            n_voxels=int(sum(sm.octree.n_voxels for sm in self.submaps)),
            mapping_iters=int(len(ms)),
            mapping_ms_per_iter=float(np.median(ms)) if len(ms) else 0.0,
            ft_iters=int(self.loop_closing.schedule.iters_done),
            ft_pending_iters=self.loop_closing.schedule.n_pending,
            loop_events=tuple(self.loop_log),
        )
