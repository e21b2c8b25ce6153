"""Keyframe store of one sub-map (paper Sec. III-A): the keyframes a sub-map is trained on, their
poses in the sub-map frame and the training rays drawn from a window of them.

Frames: a stored pose ``rel`` is ``T_anchor^-1 T_kf`` (camera-to-sub-map, float64, metres), so
moving the sub-map's anchor moves every keyframe with it. Images are kept flat on the map's
device: rgb uint8, depth float32 metres, the flat indices of the valid-depth pixels and a
reference to the per-intrinsics grid of camera-frame directions (unit z, shared by every keyframe
of the same camera, :func:`image_dirs`), which is all ray sampling needs.
"""
from __future__ import annotations

import functools
from dataclasses import dataclass
from typing import Iterator

import numpy as np
import torch

from ngel.geometry.camera import backproject, pixel_dirs
from ngel.mapping.error_tiles import TileErrors
from ngel.types import Frame, Intrinsics


@dataclass
class StoredKeyframe:
    rgb: torch.Tensor  # (H*W, 3) uint8
    depth: torch.Tensor  # (H*W,) float32 metres
    valid: torch.Tensor  # (Nv,) int64 flat indices of valid-depth pixels
    grid: torch.Tensor  # (H*W, 3) float32 camera-frame directions (unit z) of every pixel, shared (read-only)
    rel: np.ndarray  # (4, 4) float64, T_anchor^-1 T_kf
    K: Intrinsics

    @property
    def dirs_cam(self) -> torch.Tensor:
        """(Nv, 3) float32 camera-frame directions (unit z) of the valid pixels (a new tensor)."""
        return self.grid.index_select(0, self.valid)


@dataclass(frozen=True)
class RayBatch:
    """Training rays in the sub-map frame: origins, dirs (M, 3); rgb (M, 3) in [0, 1]; depth (M,);
    kf (M,) int64 id of the keyframe each ray comes from (None: unknown, no exposure correction);
    pix (M,) int64 valid-local pixel of each ray in its keyframe (None: unknown, no tile errors)."""

    origins: torch.Tensor
    dirs: torch.Tensor
    rgb: torch.Tensor
    depth: torch.Tensor
    kf: torch.Tensor | None = None
    pix: torch.Tensor | None = None


def frame_points(frame: Frame, rel: np.ndarray, max_points: int) -> np.ndarray:
    """(N, 3) float32 sub-map-frame points of a frame's valid depth at pose ``rel``, on a pixel grid
    coarse enough for at most ``max_points`` points (0 = every pixel)."""
    n_valid = int((frame.depth > 0).sum())
    stride = 1
    while max_points > 0 and n_valid / (stride * stride) > max_points:
        stride += 1
    pts = backproject(frame.depth, frame.intrinsics, stride=stride)
    return (pts @ rel[:3, :3].T.astype(np.float32)) + rel[:3, 3].astype(np.float32)


@functools.lru_cache(maxsize=4)
def image_dirs(K: Intrinsics, h: int, w: int) -> torch.Tensor:
    """(h * w, 3) float32 camera-frame directions (unit z, :func:`ngel.geometry.camera.pixel_dirs`) of
    every pixel of an ``h`` x ``w`` image, row-major (flat index ``v * w + u``); cached per intrinsics.
    Read-only: gather from it (``index_select``), never write to it."""
    v, u = torch.meshgrid(torch.arange(h, dtype=torch.float32), torch.arange(w, dtype=torch.float32), indexing="ij")
    return pixel_dirs(K, u.reshape(-1), v.reshape(-1))


class KeyframeStore:
    """Keyframes by id in insertion order (the first is the sub-map's anchor)."""

    def __init__(self, device: torch.device) -> None:
        self.device = device
        self._kfs: dict[int, StoredKeyframe] = {}
        self._grids: dict[tuple[Intrinsics, int, int], torch.Tensor] = {}  # image_dirs on the device
        self.errors = TileErrors()  # per-tile training errors (error-weighted drawing)

    def __getitem__(self, kf_id: int) -> StoredKeyframe:
        return self._kfs[kf_id]

    def __contains__(self, kf_id: object) -> bool:
        return kf_id in self._kfs

    def __iter__(self) -> Iterator[int]:
        return iter(self._kfs)

    def __len__(self) -> int:
        return len(self._kfs)

    @property
    def ids(self) -> list[int]:
        return list(self._kfs)

    def anchor(self) -> StoredKeyframe | None:
        """The first keyframe stored (the anchor), None when empty."""
        return self._kfs[next(iter(self._kfs))] if self._kfs else None

    def add(self, kf_id: int, frame: Frame, rel: np.ndarray) -> StoredKeyframe:
        """Store a frame at sub-map-frame pose ``rel``. The rays' directions are gathered at sampling
        time from a per-intrinsics grid (:func:`image_dirs`: the same float32 values as computing them
        per pixel), which the keyframe references instead of holding a copy."""
        K = frame.intrinsics
        h, w = frame.depth.shape
        d_np = np.ascontiguousarray(frame.depth, dtype=np.float32).reshape(-1)
        depth = torch.from_numpy(d_np)
        rgb = torch.from_numpy(np.ascontiguousarray(frame.rgb, dtype=np.uint8)).reshape(-1, 3)
        valid = torch.from_numpy(np.flatnonzero(d_np > 0).astype(np.int64, copy=False))
        grid = self._grids.get((K, h, w))
        if grid is None:
            grid = self._grids[(K, h, w)] = image_dirs(K, h, w).to(self.device)
        kf = StoredKeyframe(rgb.to(self.device), depth.to(self.device), valid.to(self.device), grid, rel, K)
        self._kfs[kf_id] = kf
        return kf

    def remove(self, kf_id: int) -> None:
        self._kfs.pop(kf_id, None)
        self.errors.forget(kf_id)

    def points(self, kf_id: int, max_points: int) -> np.ndarray:
        """(N, 3) float32 sub-map-frame points of a stored keyframe's valid depth at its current
        pose, every ceil(Nv / max_points)-th valid pixel (0 = all)."""
        kf = self._kfs[kf_id]
        pts_cam = (kf.dirs_cam * kf.depth[kf.valid][:, None]).cpu().numpy()
        if max_points > 0 and pts_cam.shape[0] > max_points:
            pts_cam = pts_cam[:: int(np.ceil(pts_cam.shape[0] / max_points))]
        return pts_cam @ kf.rel[:3, :3].T.astype(np.float32) + kf.rel[:3, 3].astype(np.float32)

    def window(self, size: int, rng: np.random.Generator) -> list[int]:
        """Newest keyframe + (size - 1) earlier keyframes drawn at random (in id order)."""
        ids = list(self._kfs)
        if not ids:
            return []
        newest, rest = ids[-1], ids[:-1]
        k = min(len(rest), max(0, size - 1))
        pick = list(rng.choice(len(rest), size=k, replace=False)) if k else []
        return [rest[i] for i in sorted(pick)] + [newest]

    def sample_rays(self, window_ids: list[int], n_rays: int, gen: torch.Generator, error_frac: float = 0.0) -> RayBatch:
        """``n_rays`` pixels of the window's keyframes, in the sub-map frame: uniformly among their
        valid-depth pixels, except a share ``error_frac`` drawn by tile error (:mod:`error_tiles`;
        the errors come from :meth:`record_errors`)."""
        kfs = [self._kfs[i] for i in window_ids]
        counts = torch.tensor([k.valid.numel() for k in kfs])
        if int(counts.sum()) == 0:
            raise ValueError(f"keyframes {window_ids} have no valid-depth pixels")
        n_err = int(round(n_rays * error_frac))
        ew = el = torch.zeros(0, dtype=torch.long)
        if n_err > 0:
            tiles = [self.errors.tiles(i, k.valid, k.K.width, k.K.height) for i, k in zip(window_ids, kfs)]
            ew, el = self.errors.draw(tiles, n_err, gen)
        offs = torch.cumsum(counts, 0) - counts
        pick = torch.randint(0, int(counts.sum()), (n_rays - ew.numel(),), generator=gen)
        which = torch.searchsorted(torch.cumsum(counts, 0), pick, right=True)
        local = pick - offs[which]
        if ew.numel():
            which, local = torch.cat([which, ew]), torch.cat([local, el])
        return self.rays_at(window_ids, kfs, which, local)

    def record_errors(self, batch: RayBatch, err: torch.Tensor) -> None:
        """Per-ray training errors ``err`` (M,) of ``batch`` into its keyframes' tile errors."""
        if batch.kf is not None and batch.pix is not None:
            self.errors.record(batch.kf.cpu(), batch.pix.cpu(), err.cpu())

    def rays_at(self, window_ids: list[int], kfs: list[StoredKeyframe], which: torch.Tensor, local: torch.Tensor) -> RayBatch:
        """The rays of valid-local pixels ``local`` of keyframes ``kfs[which]`` (sub-map frame)."""
        dev = self.device
        R = torch.stack([torch.from_numpy(k.rel[:3, :3]).float() for k in kfs]).to(dev)
        t = torch.stack([torch.from_numpy(k.rel[:3, 3]).float() for k in kfs]).to(dev)
        # one stable sort by keyframe, then per keyframe one gather of each kind over its run of rays
        order = torch.argsort(which, stable=True)
        runs = torch.bincount(which, minlength=len(kfs)).tolist()
        parts = [(k, k.valid[li]) for k, li in zip(kfs, torch.split(local[order], runs)) if li.numel()]
        if not parts:
            dirs, rgb, depth = (torch.empty(0, 3, device=dev), torch.empty(0, 3, dtype=torch.uint8, device=dev),
                                torch.empty(0, device=dev))
        else:
            if all(k.grid is parts[0][0].grid for k, _ in parts):  # one camera: one gather of the directions
                dirs_s = parts[0][0].grid[torch.cat([p for _, p in parts])]
            else:
                dirs_s = torch.cat([k.grid[p] for k, p in parts])
            rgb_s = torch.cat([k.rgb[p] for k, p in parts])
            depth_s = torch.cat([k.depth[p] for k, p in parts])
            at = order.to(dev)
            dirs = dirs_s.new_empty(dirs_s.shape).index_copy_(0, at, dirs_s)
            rgb = rgb_s.new_empty(rgb_s.shape).index_copy_(0, at, rgb_s)
            depth = depth_s.new_empty(depth_s.shape).index_copy_(0, at, depth_s)
        which = which.to(dev)
        dirs_s = torch.bmm(R[which], dirs[:, :, None]).squeeze(-1)
        kf_ids = torch.tensor(window_ids, dtype=torch.long, device=dev)[which]
        return RayBatch(t[which].contiguous(), dirs_s, rgb.float() / 255.0, depth, kf_ids, local.to(dev))
