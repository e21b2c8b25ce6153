"""Frame store (``TrainConfig.final_from: frames``): a random pixel subset of every tracked frame that
did not become a keyframe, for the final refinement to draw rays from besides the keyframes.

A stored frame keeps ``TrainConfig.frame_pixels`` of its valid-depth pixels, drawn uniformly at random
(rgb uint8, depth float32 metres, camera-frame directions with unit z: 19 bytes a pixel), and belongs
to the sub-map of its **reference keyframe**: the newest keyframe when the frame is committed. Frames:
a tracked pose is camera-to-world (world frame, metres, OpenCV axes); the store keeps
``rel = T_ref^-1 T_frame`` (float64, the frame's camera in the reference keyframe's camera frame), so the
frame's sub-map-frame pose is ``T_anchor^-1 T_ref`` (the keyframe's stored ``rel``, :mod:`keyframes`)
``@ rel``: when local BA or a loop closure moves the reference keyframe (or the sub-map's anchor), the
frame moves with it. A frame whose reference keyframe is removed is dropped, and so is a stored frame that
later becomes a keyframe itself (a tracker may report a keyframe some frames late): no view is kept twice.

Memory is bounded: at most ``TrainConfig.frame_max`` frames over all sub-maps, kept as a uniform
sample of every frame committed so far (reservoir sampling, its own random stream seeded from the run
seed, so the training streams are the same with the store on or off), i.e. at most
``frame_max * frame_pixels * 19`` bytes (256 x 20000 x 19 B = 97 MB at the defaults) plus the packed
copy the sampler caches (as much again). This is not map memory (``memory_bytes`` of the map stays the
octree's): the frames are discarded with the mapper.

Drawing (:meth:`FrameStore.sample`): every tracked frame of the sub-map (keyframes and stored frames)
is a view weighted by its number of valid-depth pixels, i.e. each valid pixel of every tracked frame
is equally likely, as in the keyframes-only drawing; a stored frame's pixels stand for all of its
valid pixels. Each ray carries its keyframe's id (a stored frame: its reference keyframe's) for the
exposure correction, and no tile index (no error-weighted drawing).
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from ngel.mapping.keyframes import KeyframeStore, RayBatch, image_dirs
from ngel.types import Frame

BYTES_PER_PIXEL = 3 + 4 + 12  # rgb uint8, depth float32, direction 3 x float32


@dataclass
class StoredFrame:
    index: int  # the frame's replay index
    submap: int  # sub-map id (of the reference keyframe)
    ref: int  # reference keyframe id
    rel: np.ndarray  # (4, 4) float64, T_ref^-1 T_frame
    rgb: torch.Tensor  # (n, 3) uint8
    depth: torch.Tensor  # (n,) float32 metres
    dirs_cam: torch.Tensor  # (n, 3) float32 camera-frame directions (unit z)
    weight: int  # valid-depth pixels of the whole frame (its share of the rays)

    def nbytes(self) -> int:
        return sum(t.numel() * t.element_size() for t in (self.rgb, self.depth, self.dirs_cam))


class FrameStore:
    """Stored frames of all sub-maps, at most ``max_frames`` (see the module docstring)."""

    def __init__(self, n_pixels: int, max_frames: int, seed: int = 0, device: torch.device | str = "cpu") -> None:
        self.n_pixels, self.max_frames = n_pixels, max_frames
        self.device = torch.device(device)
        self.frames: list[StoredFrame] = []
        self.n_seen = 0  # frames offered to the reservoir
        self._rng = np.random.default_rng([seed, 0xF5])  # reservoir replacement
        self._gen = torch.Generator().manual_seed(seed + 0xF5)  # pixel subsets
        self._packed: dict[int, tuple[torch.Tensor, ...]] = {}  # per sub-map, until the store changes
        self.pending: tuple[Frame, np.ndarray] | None = None  # the latest tracked frame and pose, not yet offered
        self._kf_frames: set[int] = set()  # frame indices that became keyframes

    def __len__(self) -> int:
        return len(self.frames)

    def nbytes(self) -> int:
        """Bytes of the stored pixels (the packed copies not counted)."""
        return sum(f.nbytes() for f in self.frames)

    def take_pending(self) -> tuple[Frame, np.ndarray] | None:
        """The pending (frame, camera-to-world pose), cleared."""
        p, self.pending = self.pending, None
        return p

    def keyframe_added(self, index: int) -> None:
        """Frame ``index`` became a keyframe: never store it, drop it if stored."""
        self._kf_frames.add(index)
        n = len(self.frames)
        self.frames = [f for f in self.frames if f.index != index]
        if len(self.frames) != n:
            self._packed.clear()

    def add(self, frame: Frame, submap: int, ref: int, rel: np.ndarray) -> bool:
        """Offer a frame (``rel`` = T_ref^-1 T_frame). Returns whether it is stored now (the
        reservoir may later replace it); never a frame that became a keyframe."""
        d = np.ascontiguousarray(frame.depth, dtype=np.float32).reshape(-1)
        valid = np.flatnonzero(d > 0)
        if valid.size == 0 or frame.index in self._kf_frames:
            return False
        self.n_seen += 1
        slot = len(self.frames)
        if slot >= self.max_frames:
            slot = int(self._rng.integers(0, self.n_seen))
            if slot >= self.max_frames:
                return False
        keep = torch.from_numpy(valid)
        if keep.numel() > self.n_pixels:
            keep = keep[torch.randperm(keep.numel(), generator=self._gen)[: self.n_pixels]].sort().values
        h, w = frame.depth.shape
        rgb = torch.from_numpy(np.ascontiguousarray(frame.rgb, dtype=np.uint8)).reshape(-1, 3)
        sf = StoredFrame(frame.index, submap, ref, np.asarray(rel, dtype=np.float64).copy(),
                         rgb.index_select(0, keep).to(self.device), torch.from_numpy(d).index_select(0, keep).to(self.device),
                         image_dirs(frame.intrinsics, h, w).index_select(0, keep).to(self.device), int(valid.size))
        if slot == len(self.frames):
            self.frames.append(sf)
        else:
            self.frames[slot] = sf
        self._packed.clear()
        return True

    def forget_keyframe(self, kf_id: int) -> None:
        """Drop the frames whose reference keyframe ``kf_id`` was removed."""
        n = len(self.frames)
        self.frames = [f for f in self.frames if f.ref != kf_id]
        if len(self.frames) != n:
            self._packed.clear()

    @staticmethod
    def pose_in_submap(keyframes: KeyframeStore, f: StoredFrame) -> np.ndarray:
        """(4, 4) float64 camera-to-sub-map pose of a stored frame: its reference keyframe's current
        ``rel`` @ the frame's ``rel``."""
        return keyframes[f.ref].rel @ f.rel

    def of_submap(self, submap: int) -> list[StoredFrame]:
        return [f for f in self.frames if f.submap == submap]

    def _pack(self, submap: int) -> tuple[torch.Tensor, ...]:
        """The sub-map's frames' pixels concatenated: rgb, depth, dirs, offsets, counts."""
        if submap not in self._packed:
            fs = self.of_submap(submap)
            counts = torch.tensor([f.depth.numel() for f in fs], dtype=torch.long)
            self._packed[submap] = (torch.cat([f.rgb for f in fs]), torch.cat([f.depth for f in fs]),
                                    torch.cat([f.dirs_cam for f in fs]), torch.cumsum(counts, 0) - counts, counts)
        return self._packed[submap]

    def sample(self, submap: int, keyframes: KeyframeStore, kf_ids: list[int], n_rays: int,
               gen: torch.Generator) -> RayBatch:
        """``n_rays`` rays of sub-map ``submap`` (sub-map frame) from keyframes ``kf_ids`` of
        ``keyframes`` and the sub-map's stored frames, every view weighted by its valid pixels."""
        frames = self.of_submap(submap)
        if any(f.ref not in keyframes for f in frames):
            raise ValueError(f"sub-map {submap}: stored frames refer to keyframes it does not hold")
        if not frames:
            return keyframes.sample_rays(kf_ids, n_rays, gen)
        kfs = [keyframes[i] for i in kf_ids]
        n_k = len(kfs)
        kcounts = torch.tensor([k.valid.numel() for k in kfs], dtype=torch.long)
        weights = torch.cat([kcounts, torch.tensor([f.weight for f in frames], dtype=torch.long)]).double()
        cum = torch.cumsum(weights, 0)
        which = torch.searchsorted(cum, torch.rand(n_rays, generator=gen, dtype=torch.float64) * cum[-1], right=True)
        which = which.clamp_(max=len(weights) - 1)
        u = torch.rand(n_rays, generator=gen, dtype=torch.float64)
        is_k = which < n_k
        ik, jf = torch.nonzero(is_k).squeeze(1), torch.nonzero(~is_k).squeeze(1)
        wk = which[ik]
        lk = torch.minimum((u[ik] * kcounts[wk]).long(), kcounts[wk] - 1)
        kb = keyframes.rays_at(kf_ids, kfs, wk, lk)
        rgb, depth, dirs, offs, counts = self._pack(submap)
        wf = which[jf] - n_k
        lf = torch.minimum((u[jf] * counts[wf]).long(), counts[wf] - 1)
        pix = (offs[wf] + lf).to(self.device)
        poses = np.stack([self.pose_in_submap(keyframes, f) for f in frames])
        R = torch.from_numpy(poses[:, :3, :3]).float().to(self.device)
        t = torch.from_numpy(poses[:, :3, 3]).float().to(self.device)
        wf_d = wf.to(self.device)
        fdirs = torch.bmm(R[wf_d], dirs.index_select(0, pix)[:, :, None]).squeeze(-1)
        fkf = torch.tensor([f.ref for f in frames], dtype=torch.long, device=self.device)[wf_d]
        assert kb.kf is not None
        return RayBatch(torch.cat([kb.origins, t[wf_d]]), torch.cat([kb.dirs, fdirs]),
                        torch.cat([kb.rgb, rgb.index_select(0, pix).float() / 255.0]),
                        torch.cat([kb.depth, depth.index_select(0, pix)]), torch.cat([kb.kf, fkf]), None)
