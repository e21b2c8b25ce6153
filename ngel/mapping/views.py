"""Views of several sub-maps (paper Sec. III-D): which sub-maps a camera sees, the pixel window
each has to trace, and the fused render (per pixel the lowest sigma^2, or the nearest anchor for
the ``no-uncertainty`` ablation; where one sub-map's surface lies in front of another's at a point
the other's keyframes never saw, the other's render counts as unobserved: :func:`seen_free`; with
``fusion`` observation_weight, not the paper's, the render whose keyframes observed its surface most
wins: :func:`observation_weight`). Camera poses are camera-to-world (metres, OpenCV axes)."""
from __future__ import annotations

import dataclasses
from typing import Callable, Iterator, Sequence

import numpy as np
import torch

from ngel.geometry import se3
from ngel.geometry.camera import box_window, pixel_dirs, project
from ngel.mapping.renderer import render_image
from ngel.mapping.state import SubMapState
from ngel.render.fusion import UNOBSERVED, fuse_by_anchor_distance, fuse_min_uncertainty, fuse_observation_weight
from ngel.types import Intrinsics, RenderOutput

FREE_MARGIN_VOXELS = 2  # surfaces closer than this many finest voxels are one surface; free = this far in front of a keyframe's depth


def occupied_box(sm: SubMapState) -> np.ndarray:
    """(8, 3) sub-map-frame corners of the bounding box of the sub-map's occupied finest voxels."""
    vmin = sm.octree.voxel_min()
    lo = vmin.min(0).values.cpu().numpy()
    hi = vmin.max(0).values.cpu().numpy() + sm.octree.voxel_size
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


class BoxCache:
    """:func:`occupied_box` per sub-map index, recomputed when the sub-map's voxel count changes."""

    def __init__(self) -> None:
        self._boxes: dict[int, tuple[int, np.ndarray]] = {}

    def corners_world(self, sid: int, sm: SubMapState) -> np.ndarray:
        """(8, 3) world corners of sub-map ``sid``'s occupied box (through its current pose)."""
        n = sm.octree.n_voxels
        cached = self._boxes.get(sid)
        if cached is None or cached[0] != n:
            self._boxes[sid] = (n, occupied_box(sm))
        corners = self._boxes[sid][1]
        pose = sm.pose
        return corners @ pose[:3, :3].T + pose[:3, 3]


def view_window(corners_world: np.ndarray, c2w: np.ndarray, K: Intrinsics) -> tuple[int, int, int, int] | None:
    """:func:`ngel.geometry.camera.box_window` of a world-frame box seen from camera-to-world ``c2w``."""
    w2c = se3.inv(c2w)
    return box_window(corners_world @ w2c[:3, :3].T + w2c[:3, 3], K)


def submap_window(boxes: BoxCache, sid: int, sm: SubMapState, c2w: np.ndarray,
                  K: Intrinsics) -> tuple[int, int, int, int] | None:
    """Pixel window (u0, u1, v0, v1) of sub-map ``sid`` in the view (None: nothing to render)."""
    if sm.octree.n_voxels == 0:
        return None
    return view_window(boxes.corners_world(sid, sm), c2w, K)


def with_exposure(r: RenderOutput, sm: SubMapState, frame: int) -> RenderOutput:
    """``r`` (a render of ``sm``) seen through the exposure of replay frame ``frame``
    (:meth:`ngel.mapping.exposure.KeyframeExposure.at_frame`: gain x colour + bias, as in training,
    clipped to [0, 1]); ``r`` itself when ``sm`` has no exposure model."""
    if sm.exposure is None:
        return r
    gain, bias = sm.exposure.at_frame(frame)
    rgb = np.clip(r.rgb * gain.astype(np.float32) + bias.astype(np.float32), 0.0, 1.0).astype(np.float32)
    return dataclasses.replace(r, rgb=rgb)


def render_fused(submaps: Sequence[SubMapState], boxes: BoxCache, c2w: np.ndarray, K: Intrinsics,
                 fusion: str = "uncertainty", exposure_frame: int | None = None) -> RenderOutput:
    """Fused view: each sub-map whose occupied box projects into the image renders the pixels
    of that projection's bounding window, fused by :func:`fuse_renders`; with ``exposure_frame``, each
    sub-map's render is first seen through that frame's exposure (:func:`with_exposure`)."""
    wins = {i: submap_window(boxes, i, sm, c2w, K) for i, sm in enumerate(submaps)}
    ids = [i for i, wdw in wins.items() if wdw is not None]
    if not ids:
        h, w = K.height, K.width
        z = np.zeros((h, w), np.float32)
        return RenderOutput(z, np.zeros((h, w, 3), np.float32), z, np.full((h, w), UNOBSERVED, np.float32),
                            np.full((h, w), -1, np.int16))
    renders = [render_image(submaps[i], c2w, K, window=wins[i]) for i in ids]
    if exposure_frame is not None:
        renders = [with_exposure(r, submaps[i], exposure_frame) for i, r in zip(ids, renders)]
    return fuse_renders(submaps, ids, renders, c2w, K, fusion)


def fuse_renders(submaps: Sequence[SubMapState], ids: list[int], renders: list[RenderOutput], c2w: np.ndarray,
                 K: Intrinsics, fusion: str = "uncertainty") -> RenderOutput:
    """Fuse the renders of sub-maps ``ids`` seen from ``c2w``: lowest sigma^2 per pixel, a render
    occluded by another sub-map's surface at a point its keyframes never saw as free counting as
    unobserved (:func:`ngel.render.fusion.occluded_unseen` with :func:`seen_free`; margin
    ``FREE_MARGIN_VOXELS`` finest voxels), or the nearest anchor (``fusion`` nearest_anchor), or,
    after the same occlusion test, the render whose keyframes observed its surface most
    (``fusion`` observation_weight: :func:`observation_weight`)."""
    if fusion == "nearest_anchor":
        dist = [float(np.linalg.norm(submaps[i].pose[:3, 3] - c2w[:3, 3])) for i in ids]
        return fuse_by_anchor_distance(renders, ids, dist)
    margin = FREE_MARGIN_VOXELS * min(submaps[i].octree.voxel_size for i in ids)

    def world(u: np.ndarray, v: np.ndarray, depth: np.ndarray) -> np.ndarray:
        pts = pixel_dirs(K, u.astype(np.float64), v.astype(np.float64)) * depth[:, None]
        return pts @ c2w[:3, :3].T + c2w[:3, 3]

    def free(j: int, u: np.ndarray, v: np.ndarray, depth: np.ndarray) -> np.ndarray:
        return seen_free(submaps[ids[j]], world(u, v, depth), margin)

    if fusion == "observation_weight":
        def obs(j: int, u: np.ndarray, v: np.ndarray, depth: np.ndarray) -> np.ndarray:
            return observation_weight(submaps[ids[j]], world(u, v, depth), margin)

        return fuse_observation_weight(renders, ids, obs, seen_free=free, margin=margin)
    return fuse_min_uncertainty(renders, ids, seen_free=free, margin=margin)


def seen_free(sm: SubMapState, points_world: np.ndarray, margin: float) -> np.ndarray:
    """(N,) bool: world points (N, 3) [m] that some keyframe of ``sm`` saw as free space, i.e.
    that project into its image in front of its measured depth by more than ``margin`` [m]."""
    out = np.zeros(len(points_world), dtype=bool)
    for todo, z, d in _keyframe_depths(sm, points_world, lambda: np.nonzero(~out)[0]):
        out[todo[d > z + margin]] = True
    return out


def observation_weight(sm: SubMapState, points_world: np.ndarray, margin: float) -> np.ndarray:
    """(N,) float64: per world point (N, 3) [m], the sum of 1 / z^2 over the keyframes of ``sm``
    that measured it as surface (their depth at its projection within ``margin`` [m] of its camera
    depth z [m]); 0 where none did. Uniform ray drawing puts a keyframe's training rays on a surface
    patch in proportion to the pixels it covers, ~1 / z^2: the sum is the training signal the
    sub-map had there (:func:`ngel.render.fusion.fuse_observation_weight`)."""
    out = np.zeros(len(points_world))
    every = np.arange(len(points_world))
    for todo, z, d in _keyframe_depths(sm, points_world, lambda: every):
        hit = (d > 0) & (np.abs(d - z) < margin)
        out[todo[hit]] += 1.0 / np.square(z[hit].astype(np.float64))  # indices unique per keyframe
    return out


def _keyframe_depths(sm: SubMapState, points_world: np.ndarray,
                     todo_fn: Callable[[], np.ndarray]) -> Iterator[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per keyframe of ``sm``: (indices, their camera depths z, the keyframe's measured depth d at
    their projection) for the points ``todo_fn()`` names that project inside its image in front of it."""
    w2s = se3.inv(sm.pose)
    p = points_world @ w2s[:3, :3].T + w2s[:3, 3]  # sub-map frame
    for kid in sm.keyframe_ids:
        kf = sm.keyframes[kid]
        todo = todo_fn()
        if not todo.size:
            return
        R, t = kf.rel[:3, :3], kf.rel[:3, 3]
        cam = (p[todo] - t) @ R  # sub-map frame -> keyframe camera frame
        z = cam[:, 2]
        front = z > 0
        u, v = project(kf.K, cam, np.where(front, z, 1.0))
        u, v = np.rint(u).astype(np.int64), np.rint(v).astype(np.int64)
        inside = front & (u >= 0) & (u < kf.K.width) & (v >= 0) & (v < kf.K.height)
        d = kf.depth[torch.from_numpy(v[inside] * kf.K.width + u[inside])].cpu().numpy()
        yield todo[inside], z[inside], d
