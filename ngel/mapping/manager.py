"""Sub-map manager: NGEL-SLAM's dynamic local mapping over several sub-maps (paper Sec. III).

For each new keyframe, local map selection picks the sub-map it joins (or starts a new one
anchored at it); that sub-map is trained on its keyframe window. A loop-closure / global-BA pose
update runs the two loop-closing stages: (1) every sub-map takes its anchor keyframe's corrected
camera-to-world pose (instant), (2) sub-maps whose keyframes moved relative to their anchor are
fine-tuned on all their keyframes with the corrected poses. Fine-tuning has lower priority than new
keyframes: after a new keyframe's iterations, at most ``submaps.ft_iters_per_step`` fine-tuning
iterations run; the rest waits for later keyframes or ``finish``. Rendering fuses the sub-maps
whose occupied region is in the view, per pixel by lowest uncertainty (sigma^2).

Behaviour switches (``MapperConfig.variant``; the harness's ablations set them before building):
``selection`` covis | every_n | single, ``adjust``, ``finetune``, ``fusion`` uncertainty | nearest_anchor.
"""
from __future__ import annotations

import dataclasses
import time
import numpy as np
import torch

from ngel.config import ConfigError, MapperConfig
from ngel.mapping.base import MapperContext, MapperInput
from ngel.geometry import se3
from ngel.mapping import local_map_selection as lms
from ngel.mapping.loop_closing import needs_finetune, relative_change
from ngel.mapping.reports import KeyframeReport, LoopStage, MapperStats, PoseUpdateReport
from ngel.mapping.submap import SubMap
from ngel.render.fusion import fuse_by_anchor_distance, fuse_min_uncertainty
from ngel.types import Intrinsics, Keyframe, Mesh, PoseUpdate, PoseUpdateKind, RenderOutput

class MapMemoryError(MemoryError):
    """The map would grow past its memory cap; the message says by how much and what to change."""


SELECTIONS = ("covis", "every_n", "single")
FUSIONS = ("uncertainty", "nearest_anchor")


class SubmapManager:
    inputs = MapperInput.KEYFRAMES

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
        self.ft_pending: dict[int, int] = {}  # sub-map index -> remaining fine-tuning iterations
        self.n_keyframes = 0
        self.iter_ms: list[float] = []
        self.ft_iters_done = 0
        self.loop_log: list[PoseUpdateReport] = []
        self._t_stage1_end: list[float | None] = []  # perf_counter at the end of each loop log entry's stage 1
        self.selection_log: list[tuple[int, int, lms.SelectionMethod, tuple[float, ...]]] = []
        self.loop_hook = ctx.loop_hook
        self._pending_loop: PoseUpdate | None = None
        self._aabb_cache: dict[int, tuple[int, np.ndarray]] = {}
        self.memory_cap_bytes = ctx.memory_cap_bytes  # 0 = no cap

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
        sel = lms.select(kf, [self.submaps[i] for i in cand], self.cfg.submaps.covis_threshold)
        chosen = None if sel.submap is None else cand[sel.submap]
        self.selection_log.append((kf.kf_id, -1 if chosen is None else chosen, sel.method, sel.scores))
        return chosen

    def _new_submap(self, kf: Keyframe) -> int:
        sm = SubMap(kf.pose, self.cfg.octree, self.cfg.decoder, self.cfg.train, device=self.device,
                    seed=self.seed + len(self.submaps), precision=self.cfg.precision)
        self.submaps.append(sm)
        self.anchors.append(kf.kf_id)
        self.generations.append(kf.map_generation)
        return len(self.submaps) - 1

    # ------------------------------------------------------------------ Mapper protocol
    def add_keyframe(self, kf: Keyframe) -> KeyframeReport:
        if not bool((kf.frame.depth > 0).any()):  # nothing to integrate (e.g. camera blackout)
            return KeyframeReport(skipped="no valid depth")
        sid = self._choose(kf)
        created = sid is None
        if sid is None:
            sid = self._new_submap(kf)
        sm = self.submaps[sid]
        sm.add_keyframe(kf.kf_id, kf.frame, kf.pose)
        self._check_memory(kf.kf_id)
        self.kf_submap[kf.kf_id] = sid
        self.n_keyframes += 1
        st = sm.train(self.cfg.train.iters_per_keyframe)
        self.iter_ms += st.iter_ms
        ft = self._finetune(self.cfg.submaps.ft_iters_per_step)
        return KeyframeReport(st.losses, st.iter_ms, submap=sid, new_submap=created, ft_iters=ft)

    def update_poses(self, update: PoseUpdate) -> PoseUpdateReport:
        for kid in update.removed:
            sid = self.kf_submap.pop(kid, None)
            if sid is not None and kid != self.anchors[sid]:
                self.submaps[sid].remove_keyframe(kid)
        if update.kind is PoseUpdateKind.LOCAL_BA:
            return self._local_ba(update)
        return self._loop(update)

    def _local_ba(self, update: PoseUpdate) -> PoseUpdateReport:
        """Small refinements: anchors follow their keyframe, keyframe poses are refreshed; no
        fine-tuning is scheduled (the ongoing training uses the refined poses)."""
        if not self.variant.adjust:
            return PoseUpdateReport(PoseUpdateKind.LOCAL_BA, applied=0)
        n = 0
        for sid, sm in enumerate(self.submaps):
            if self.anchors[sid] in update.poses:
                sm.pose = update.poses[self.anchors[sid]]
        for kid, T in update.poses.items():
            sid = self.kf_submap.get(kid)
            if sid is not None:
                self.submaps[sid].set_keyframe_pose(kid, T, grow=False)
                n += 1
        return PoseUpdateReport(PoseUpdateKind.LOCAL_BA, applied=n)

    def _loop(self, update: PoseUpdate) -> PoseUpdateReport:
        frame = update.frame_index
        if self.loop_hook is not None:
            self.loop_hook(LoopStage.BEFORE, update, self)
        if not self.variant.adjust:
            rec = PoseUpdateReport(update.kind, frame, stage1_ms=0.0, ft_submaps=0)
            self.loop_log.append(rec)
            self._t_stage1_end.append(None)
            return rec
        t0 = time.perf_counter()
        for sid, sm in enumerate(self.submaps):  # stage 1: sub-map adjustment
            T = update.poses.get(self.anchors[sid])
            if T is not None:
                sm.pose = T
        stage1_ms = (time.perf_counter() - t0) * 1e3
        if self.loop_hook is not None:
            self.loop_hook(LoopStage.ADJUSTED, update, self)
        changed: dict[int, list] = {}
        for kid, T in update.poses.items():
            sid = self.kf_submap.get(kid)
            if sid is None:
                continue
            sm = self.submaps[sid]
            old = sm.keyframes[kid].rel.copy()
            sm.set_keyframe_pose(kid, T, grow=True)
            changed.setdefault(sid, []).append(relative_change(old, sm.keyframes[kid].rel))
        sc = self.cfg.submaps
        ft = []
        if self.variant.finetune:
            for sid, ch in changed.items():
                if needs_finetune(ch, sc.ft_threshold_m, sc.ft_threshold_deg):
                    n_kf = len(self.submaps[sid].keyframe_ids)
                    self.ft_pending[sid] = self.ft_pending.get(sid, 0) + sc.ft_iters_per_keyframe * n_kf
                    ft.append(sid)
        rec = PoseUpdateReport(update.kind, frame, stage1_ms=stage1_ms, ft_submaps=len(ft),
                               ft_iters_scheduled=int(sum(self.ft_pending.values())),
                               max_rel_change_m=max((c.trans_m for ch in changed.values() for c in ch), default=0.0))
        self.loop_log.append(rec)
        self._t_stage1_end.append(time.perf_counter())
        self._pending_loop = update if ft else None
        if not ft and self.loop_hook is not None and self.variant.finetune:
            self.loop_hook(LoopStage.FINETUNED, update, self)
        return rec

    def _finetune(self, budget: int) -> int:
        """Up to ``budget`` fine-tuning iterations over pending sub-maps (oldest request first),
        each on all of the sub-map's keyframes. Returns iterations run."""
        done = 0
        while self.ft_pending and done < budget:
            sid = next(iter(self.ft_pending))
            n = min(self.ft_pending[sid], budget - done, 10)
            st = self.submaps[sid].train(n, window_ids=self.submaps[sid].keyframe_ids)
            self.iter_ms += st.iter_ms
            done += n
            self.ft_pending[sid] -= n
            if self.ft_pending[sid] <= 0:
                del self.ft_pending[sid]
        self.ft_iters_done += done
        if done and not self.ft_pending and self.loop_log:
            rec = self.loop_log[-1]
            if rec.stage2_s is None:
                t1 = self._t_stage1_end[-1]
                now = time.perf_counter()
                self.loop_log[-1] = dataclasses.replace(rec, stage2_s=now - (now if t1 is None else t1),
                                                        stage2_done_at_keyframe=self.n_keyframes)
            if self.loop_hook is not None and self._pending_loop is not None:
                self.loop_hook(LoopStage.FINETUNED, self._pending_loop, self)
                self._pending_loop = None
        return done

    def finish(self) -> None:
        while self.ft_pending:
            self._finetune(10**9)
        extra = self.cfg.train.final_iters
        if extra > 0:
            for sm in self.submaps:
                st = sm.train(extra, window_ids=sm.keyframe_ids)
                self.iter_ms += st.iter_ms

    # ------------------------------------------------------------------ rendering / mesh
    def _aabb_world(self, sid: int) -> np.ndarray:
        """(8, 3) world corners of the sub-map's occupied bounding box (cached per octree size)."""
        sm = self.submaps[sid]
        n = sm.octree.n_voxels
        cached = self._aabb_cache.get(sid)
        if cached is None or cached[0] != n:
            vmin = sm.octree.voxel_min()
            lo = vmin.min(0).values.cpu().numpy()
            hi = vmin.max(0).values.cpu().numpy() + sm.octree.voxel_size
            corners = np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])
            self._aabb_cache[sid] = (n, corners)
        corners = self._aabb_cache[sid][1]
        return corners @ sm.pose[:3, :3].T + sm.pose[:3, 3]

    def _view_window(self, sid: int, c2w: np.ndarray, K: Intrinsics) -> tuple[int, int, int, int] | None:
        """Pixel window (u0, u1, v0, v1) (u1, v1 exclusive) that contains the projection of the
        sub-map's occupied box, the full image when the box straddles the camera plane, or None
        when the box is behind the camera or outside the image (nothing to render)."""
        if self.submaps[sid].octree.n_voxels == 0:
            return None
        pts = self._aabb_world(sid)
        w2c = se3.inv(c2w)
        pc = pts @ w2c[:3, :3].T + w2c[:3, 3]
        lo, hi = pc.min(0), pc.max(0)
        if hi[2] <= 0:
            return None
        if lo[2] <= 1e-6:  # box straddles the camera plane: cannot bound the projection
            return (0, K.width, 0, K.height)
        u = K.fx * pc[:, 0] / pc[:, 2] + K.cx
        v = K.fy * pc[:, 1] / pc[:, 2] + K.cy
        u0, u1 = max(0, int(np.floor(u.min())) - 1), min(K.width, int(np.ceil(u.max())) + 2)
        v0, v1 = max(0, int(np.floor(v.min())) - 1), min(K.height, int(np.ceil(v.max())) + 2)
        if u0 >= u1 or v0 >= v1:
            return None
        return (u0, u1, v0, v1)

    def render(self, c2w: np.ndarray, K: Intrinsics) -> RenderOutput:
        """Fused view: each sub-map whose occupied box projects into the image renders the pixels
        of that projection's bounding window; per pixel the lowest sigma^2 wins."""
        wins = {i: self._view_window(i, c2w, K) for i in range(len(self.submaps))}
        ids = [i for i, wdw in wins.items() if wdw is not None]
        if not ids:
            h, w = K.height, K.width
            z = np.zeros((h, w), np.float32)
            return RenderOutput(z, np.zeros((h, w, 3), np.float32), z, np.full((h, w), 0.25, np.float32),
                                np.full((h, w), -1, np.int16))
        renders = [self.submaps[i].render(c2w, K, window=wins[i]) for i in ids]
        if self.variant.fusion == "nearest_anchor":
            dist = [float(np.linalg.norm(self.submaps[i].pose[:3, 3] - c2w[:3, 3])) for i in ids]
            return fuse_by_anchor_distance(renders, ids, dist)
        return fuse_min_uncertainty(renders, ids)

    def extract_mesh(self) -> Mesh | None:
        """Per-sub-map meshes placed by their poses and merged. Overlap rule: a triangle of sub-map i
        whose centroid lies in an occupied voxel of another sub-map j with an anchor nearer to the
        centroid is dropped (each region is kept from the sub-map anchored closest to it)."""
        meshes = [sm.extract_mesh(world=True) for sm in self.submaps]
        V, F, C = [], [], []
        off = 0
        anchors = np.array([sm.pose[:3, 3] for sm in self.submaps]) if self.submaps else np.zeros((0, 3))
        for i, m in enumerate(meshes):
            if m is None or len(m.faces) == 0:
                continue
            faces = np.asarray(m.faces)
            cen = np.asarray(m.vertices)[faces].mean(1)
            keep = np.ones(len(faces), bool)
            di = np.linalg.norm(cen - anchors[i], axis=1)
            for j, sm in enumerate(self.submaps):
                if j == i:
                    continue
                dj = np.linalg.norm(cen - anchors[j], axis=1)
                cand = keep & (dj < di)
                if not cand.any():
                    continue
                Tinv = se3.inv(sm.pose)
                ps = torch.from_numpy((cen[cand] @ Tinv[:3, :3].T + Tinv[:3, 3]).astype(np.float32))
                inside = (sm.octree.lookup_points(ps) >= 0).cpu().numpy()
                idx = np.nonzero(cand)[0]
                keep[idx[inside]] = False
            faces = faces[keep]
            used = np.unique(faces)
            remap = -np.ones(len(m.vertices), np.int64)
            remap[used] = np.arange(len(used))
            V.append(np.asarray(m.vertices)[used])
            C.append(np.asarray(m.colors)[used] if m.colors is not None else np.full((len(used), 3), 0.5))
            F.append(remap[faces] + off)
            off += len(used)
        if not V:
            return None
        return Mesh(np.concatenate(V), np.concatenate(F), np.concatenate(C))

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
            ft_iters=int(self.ft_iters_done),
            ft_pending_iters=int(sum(self.ft_pending.values())),
            loop_events=tuple(self.loop_log),
        )
