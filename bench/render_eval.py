"""Render the evaluation frames of a finished run into the run folder.

For each protocol (``random100``: 100 frames drawn with a fixed seed, the paper's protocol;
``every5``: every 5th replayed frame, the common one) and each pose source (``gt``: the reference
pose mapped into the map's world frame by the rigid transform that makes the first frame's
reference pose equal its estimate; ``est``: the tracker's final estimate), writes ``renders/<protocol>/<pose>/``
``%06d.rgb.png`` (8-bit), ``%06d.depth.png`` (16-bit, metres x ``runfolder.DEPTH_PNG_SCALE``), ``%06d.unc.npy`` (sigma^2),
``%06d.submap.png`` (chosen sub-map + 1, 0 = none, when fused) and the reference images once in
``renders/gt_frames/`` (``eval.gt_pose: false``: the ``est`` pose only). Also writes the mesh (``mesh.ply``). With a GT tracker the two pose
sources coincide and the ``est`` folder is not rendered twice (it is written as a copy). ``eval.exposure: keyframes``
renders each view through the exposure interpolated from the keyframes nearest in time (``exposure_frame``, the
view's sequence position; :meth:`ngel.mapping.exposure.KeyframeExposure.at_frame`). A drawn frame that cannot be
read (:class:`~bench.loaders.base.BadFrameError`, a frame the replay skipped too) is left out with a logged warning:
the draw is not repeated, so the other views are those of a clean copy of the dataset, and ``frames.txt`` lists the
frames rendered.
"""
from __future__ import annotations

import dataclasses
import logging
import shutil
from pathlib import Path

import numpy as np

from bench import runfolder as rf
from bench.loaders.base import BadFrameError
from ngel.config import RunConfig
from ngel.geometry import se3
from ngel.mapping.reports import LoopStage


def select_eval_frames(positions: list[int], n_random: int, every: int, seed: int, first: int = 0,
                       random_from_start: bool = False) -> dict[str, list[int]]:
    """Evaluation frames (sequence positions): ``random100`` = n_random drawn without replacement
    with a fixed seed (paper protocol), ``every5`` = every ``every``-th replayed frame. A protocol
    set to 0 (``n_random: 0`` or ``every: 0``) is left out. Only positions >= ``first`` are used
    (``eval.first_frame``, e.g. the views after a loop closure); with ``random_from_start`` that
    holds for the every-k views only and the random ones are drawn from every replayed position
    (``eval.random_from_start``: views over the whole map beside the views after the loop)."""
    after = [p for p in positions if p >= first]
    pool = list(positions) if random_from_start else after
    rng = np.random.default_rng(seed)
    k = min(n_random, len(pool))
    sets: dict[str, list[int]] = {}
    if k > 0:
        sets[f"random{n_random}"] = sorted(int(x) for x in rng.choice(np.asarray(pool), size=k, replace=False))
    if every > 0:
        sets[f"every{every}"] = sorted(after[::every])
    return sets


def render_and_save(cfg: RunConfig, seq, mapper, out: Path, positions: list[int],
                    final_traj: list[tuple[float, np.ndarray]], log: logging.Logger, quiet: bool) -> None:
    from bench import progress

    e = cfg.eval
    sets = select_eval_frames(positions, e.n_random, e.every, e.seed, first=e.first_frame,
                              random_from_start=e.random_from_start)
    est_by_t = {round(t, 6): T for t, T in final_traj}
    # GT (reference frame) -> the estimate's world frame, anchored at the first frame with both poses
    # (the tracker's world is its first frame): T = T_est(f0) T_gt(f0)^-1. Unlike a least-squares fit
    # over the whole trajectory (used for ATE), this does not spread late drift over the early frames.
    gt_to_est = np.eye(4)
    if cfg.tracker.kind != "gt":
        for p in positions:
            T_est = est_by_t.get(round(seq.timestamp(p), 6))
            if T_est is None:
                continue
            try:
                f = seq.load(p)
            except BadFrameError:
                continue
            if f.gt_pose is not None:
                gt_to_est = T_est @ se3.inv(f.gt_pose)
                break
    same = cfg.tracker.kind == "gt"

    def exposure_at(p: int) -> dict[str, int]:  # eval.exposure keyframes: the view's frame (canonical: nothing)
        return {"exposure_frame": p} if e.exposure == "keyframes" else {}

    gt_dir = out / rf.RENDERS / rf.GT_FRAMES
    done_gt: set[int] = set()
    rendered: dict[tuple[str, int], Path] = {}
    n_total = sum(len(v) for v in sets.values()) * (1 if same else 2)
    bar = progress.bar(n_total, "render", "view", quiet)
    for proto, frames in sets.items():
        pdir = out / rf.RENDERS / proto
        kept = []
        for p in frames:
            try:
                f = seq.load(p)
            except BadFrameError as err:
                log.warning(f"evaluation view {proto} left out: {err}")
                bar.update(1 if same else 2)
                continue
            kept.append(p)
            if p not in done_gt:
                rf.write_image(gt_dir / rf.render_name(p, ".rgb.png"), f.rgb)
                rf.write_image(gt_dir / rf.render_name(p, ".depth.png"), rf.depth_png(f.depth))
                done_gt.add(p)
            poses = {}
            if f.gt_pose is not None and (same or e.gt_pose):
                poses["gt"] = gt_to_est @ f.gt_pose
            est = est_by_t.get(round(f.timestamp, 6))
            if est is not None:
                poses["est"] = est
            for src_name, T in poses.items():
                odir = pdir / src_name
                key = (src_name if not same else "gt", p)
                if key in rendered and rendered[key] != odir:
                    for suf in rf.RENDER_SUFFIXES:
                        s = rendered[key] / rf.render_name(p, suf)
                        if s.exists():
                            odir.mkdir(parents=True, exist_ok=True)
                            shutil.copyfile(s, odir / s.name)
                    continue
                r = mapper.render(T, f.intrinsics, **exposure_at(p))
                rf.write_image(odir / rf.render_name(p, ".rgb.png"), rf.rgb8(r.rgb))
                rf.write_image(odir / rf.render_name(p, ".depth.png"), rf.depth_png(r.depth))
                rf.write_npy(odir / rf.render_name(p, ".unc.npy"), r.uncertainty.astype(np.float32))
                if r.submap_index is not None:
                    rf.write_image(odir / rf.render_name(p, ".submap.png"), (r.submap_index.astype(np.int32) + 1).astype(np.uint16))
                rendered[key] = odir
                bar.update(1)
        rf.write_text(pdir / rf.FRAMES_TXT, "".join(f"{p}\n" for p in kept))
    bar.close()
    mesh = mapper.extract_mesh()
    if mesh is not None and len(mesh.faces):
        rf.write_mesh_ply(out / rf.MESH, mesh.vertices, mesh.faces, mesh.colors)
    gt_mesh = seq.gt_mesh()
    if gt_mesh is not None:
        rf.write_text(out / rf.GT_MESH_REF, str(Path(gt_mesh).resolve()) + "\n")
        rf.write_json(out / rf.GT_TO_EST, {"T": gt_to_est.tolist()})
    log.info(f"rendered {len(rendered)} views for {list(sets)}")


LOOP_VIEW_SCALE = 0.25  # loop-closure figure views are rendered at this fraction of the frame size
LOOP_MAX_VIEWS = 3


def loop_views(kf_ids, max_views: int = LOOP_MAX_VIEWS) -> list[int]:
    """Keyframes whose views the loop-closure figure shows: the oldest (the revisited start), the
    newest (the place where the loop closed) and, between them, evenly spaced ones (parts of the
    loop the correction moved), at most ``max_views``."""
    ids = sorted(kf_ids)
    if len(ids) <= max_views:
        return ids
    return sorted({ids[int(round(i))] for i in np.linspace(0, len(ids) - 1, max_views)})


def downsample_image(img: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """Area-average an (H, W[, C]) image to ``shape`` (h, w) = (H // s, W // s) for an integer s
    (float64 for colour). A 2-D image is depth: its 0 (no measurement) pixels are left out of the
    mean (0 where none is valid), as float32 metres."""
    h, w = shape
    s = img.shape[0] // h
    if s <= 1:
        return img
    a = img[: h * s, : w * s].astype(np.float64).reshape(h, s, w, s, *img.shape[2:])
    if img.ndim == 2:  # depth: mean over valid pixels
        valid = a > 0
        n = valid.sum(axis=(1, 3))
        return np.where(n > 0, a.sum(axis=(1, 3)) / np.maximum(n, 1), 0.0).astype(np.float32)
    return a.mean(axis=(1, 3))


class LoopSnapshots:
    """Loop-closure figure input: at each loop event, render a few views of keyframes of the loop
    (:func:`loop_views`, each at its corrected pose) before closing, after sub-map adjustment and
    after fine-tuning, into ``renders/loop/<frame>/<stage>/<kf>.{rgb,depth}.png`` plus the reference
    ``gt/`` images at the same size. Views are rendered at ``scale`` of the frame size (intrinsics
    scaled, pixel-centre convention; the reference images area-averaged to match): the figure needs
    a few small views, and every sub-map in view renders them, so the snapshot costs
    ``3 stages x views x scale^2`` full-frame renders of the fused map."""

    def __init__(self, out: Path, seq, scale: float = LOOP_VIEW_SCALE, max_views: int = LOOP_MAX_VIEWS) -> None:
        self.out, self.seq = out / rf.RENDERS / rf.LOOP_RENDERS, seq
        self.scale, self.max_views = scale, max_views
        self._views: dict[int, list[int]] = {}  # loop frame -> keyframes rendered (fixed at BEFORE)

    def __call__(self, stage: LoopStage, update, mapper) -> None:
        if not update.poses:
            return
        views = self._views.setdefault(update.frame_index, loop_views(update.poses, self.max_views))
        d = self.out / f"{update.frame_index:06d}"
        for kf in views:
            if kf not in update.poses:
                continue
            f = self.seq.load(kf)
            s = max(1, int(round(1.0 / self.scale)))
            K = f.intrinsics.scaled(1.0 / s)
            K = dataclasses.replace(K, width=f.intrinsics.width // s, height=f.intrinsics.height // s)
            if stage is LoopStage.BEFORE:
                shape = (K.height, K.width)
                rgb = downsample_image(f.rgb, shape)
                rf.write_image(d / "gt" / rf.render_name(kf, ".rgb.png"), rgb.round().astype(np.uint8))
                rf.write_image(d / "gt" / rf.render_name(kf, ".depth.png"), rf.depth_png(downsample_image(f.depth, shape)))
            r = mapper.render(update.poses[kf], K)
            rf.write_image(d / stage.value / rf.render_name(kf, ".rgb.png"), rf.rgb8(r.rgb))
            rf.write_image(d / stage.value / rf.render_name(kf, ".depth.png"), rf.depth_png(r.depth))
