"""Uncertainty-based fusion of per-sub-map renders (paper Sec. III-D).

Per pixel keep the sub-map with the lowest sigma^2 (unobserved = 0.25, so a sub-map that did not
see the pixel never wins over one that did). ``by_anchor_distance`` is the ``no-uncertainty``
ablation: per pixel the observing sub-map whose anchor is nearest the camera wins.

sigma^2 is a ray's mean o (1 - o) over the samples a sub-map has on it, and a sub-map has samples
only in its occupied voxels: the space a ray crosses before reaching them counts for nothing,
whether the sub-map's keyframes saw it (free) or never saw it. So a sub-map that never observed
a wall renders what it saw behind it, confidently, and can beat the sub-map that saw the wall.
With ``seen_free`` the fusion asks: where another sub-map renders a surface in front of this
one's (by more than ``margin``), did this sub-map's keyframes see that point as free space? If
not, nothing it knows contradicts the nearer surface, and its render there counts as unobserved
(:func:`occluded_unseen`).

``fuse_observation_weight`` (``mapper.variant.fusion = observation_weight``, not the paper's
criterion; an option, the default stays the lowest sigma^2): sigma^2 says how decisive a sub-map's
occupancy is, not how well it observed the surface. A sub-map that saw a wall from 4 m in five
keyframes (depth noise growing with z^2, few pixels on it) can end sharper than the one that saw
it from 2 m in thirty keyframes whose small pose residuals soften it. Here, after the same
occlusion test, the render whose own keyframes observed its surface point most wins: the sum of
1 / z^2 over the keyframes that measured it as surface, ~ the training rays the sub-map drew on
it; sigma^2 decides where no render has such an observation.
"""
from __future__ import annotations

from typing import Callable

import numpy as np

from ngel.types import RenderOutput

UNOBSERVED = 0.25
SURFACE_ACC = 0.5  # a render with at least this accumulated weight has a surface at its depth

# obs_weight(j, u, v, depth): per pixel, the observation weight (>= 0; 0: never observed as surface)
# of the camera-ray point at ``depth`` [m] in the keyframes of the j-th rendered sub-map
ObsWeight = Callable[[int, np.ndarray, np.ndarray, np.ndarray], np.ndarray]
# seen_free(j, u, v, depth): per pixel (u, v) (int arrays), whether the keyframes of the j-th
# rendered sub-map saw the camera-ray point at ``depth`` [m] as free space (bool array)
SeenFree = Callable[[int, np.ndarray, np.ndarray, np.ndarray], np.ndarray]


def fuse_min_uncertainty(renders: list[RenderOutput], ids: list[int], seen_free: SeenFree | None = None,
                         margin: float = 0.0) -> RenderOutput:
    """Per pixel the lowest sigma^2; with ``seen_free``, renders occluded by another sub-map's
    surface at a point they never observed count as unobserved first (:func:`occluded_unseen`)."""
    if not renders:
        raise ValueError("fuse: no renders")
    unc = np.stack([r.uncertainty for r in renders])  # (S, H, W)
    if seen_free is not None and len(renders) > 1:
        unc = np.where(occluded_unseen(renders, seen_free, margin), np.float32(UNOBSERVED), unc)
    best = np.argmin(unc, axis=0)
    return _gather(renders, ids, best, unc)


def fuse_observation_weight(renders: list[RenderOutput], ids: list[int], obs_weight: ObsWeight,
                            seen_free: SeenFree | None = None, margin: float = 0.0) -> RenderOutput:
    """Per pixel the observing render (sigma^2 < 0.25 after :func:`occluded_unseen`) with the largest
    ``obs_weight`` of its surface point (asked only where two or more renders observe the pixel);
    the lowest sigma^2 where no observing render has a weight above 0, and on ties."""
    if not renders:
        raise ValueError("fuse: no renders")
    unc = np.stack([r.uncertainty for r in renders])
    if len(renders) == 1:
        return _gather(renders, ids, np.zeros(unc.shape[1:], np.int64), unc)
    if seen_free is not None:
        unc = np.where(occluded_unseen(renders, seen_free, margin), np.float32(UNOBSERVED), unc)
    observed = unc < UNOBSERVED
    contested = observed.sum(0) >= 2
    weight = np.zeros(unc.shape)
    for j, r in enumerate(renders):
        v, u = np.nonzero(observed[j] & contested)
        if v.size:
            weight[j][v, u] = np.asarray(obs_weight(j, u, v, r.depth[v, u]), dtype=np.float64)
    top = weight == weight.max(0, keepdims=True)  # all True where no render has a weight
    best = np.argmin(np.where(top & (observed | ~observed.any(0)), unc, np.inf), axis=0)
    return _gather(renders, ids, best, unc)


def occluded_unseen(renders: list[RenderOutput], seen_free: SeenFree, margin: float) -> np.ndarray:
    """(S, H, W) bool: render j observed the pixel, render k has a surface there (acc >=
    ``SURFACE_ACC``) more than ``margin`` [m] in front of j's depth, and j's keyframes did not see
    k's surface point as free space (``seen_free``)."""
    depth = np.stack([r.depth for r in renders])
    observed = np.stack([r.uncertainty < UNOBSERVED for r in renders]) & (depth > 0)
    surface = observed & np.stack([r.acc >= SURFACE_ACC for r in renders])
    out = np.zeros_like(observed)
    for j in range(len(renders)):
        for k in range(len(renders)):
            if k == j:
                continue
            v, u = np.nonzero(observed[j] & surface[k] & (depth[k] < depth[j] - margin) & ~out[j])
            if v.size:
                unseen = ~np.asarray(seen_free(j, u, v, depth[k][v, u]), dtype=bool)
                out[j][v[unseen], u[unseen]] = True
    return out


def fuse_by_anchor_distance(renders: list[RenderOutput], ids: list[int], distances: list[float]) -> RenderOutput:
    unc = np.stack([r.uncertainty for r in renders])
    order = np.argsort(np.asarray(distances))
    rank = np.empty_like(order)
    rank[order] = np.arange(len(order))
    observed = unc < UNOBSERVED
    key = np.where(observed, rank[:, None, None], len(renders) + rank[:, None, None])
    best = np.argmin(key, axis=0)
    return _gather(renders, ids, best, unc)


def _gather(renders: list[RenderOutput], ids: list[int], best: np.ndarray, unc: np.ndarray) -> RenderOutput:
    sel = best[None]
    depth = np.take_along_axis(np.stack([r.depth for r in renders]), sel, 0)[0]
    acc = np.take_along_axis(np.stack([r.acc for r in renders]), sel, 0)[0]
    u = np.take_along_axis(unc, sel, 0)[0]
    rgb = np.take_along_axis(np.stack([r.rgb for r in renders]), sel[..., None], 0)[0]
    idx = np.asarray(ids, dtype=np.int16)[best]
    idx = np.where(u >= UNOBSERVED, -1, idx).astype(np.int16)
    return RenderOutput(depth.astype(np.float32), rgb.astype(np.float32), acc.astype(np.float32), u.astype(np.float32), idx)
