"""Example plugins for the NGEL harness (docs/plugins.md); nothing here is imported by ``ngel`` or
``bench``. Each class takes ``(config, ctx)``: ``config`` is its nested ``Config`` dataclass filled
from ``tracker.options`` / ``mapper.options`` (validated like every config key), ``ctx`` the
dependencies the harness hands it (``ngel.registry.TrackerContext`` / ``MapperContext``).

- ``JitterTracker`` (``--tracker example-jitter``): ground-truth poses with a deterministic,
  seeded translation jitter of ``jitter_cm`` (std, per axis) on every frame; every
  ``keyframe_every``-th tracked frame is a keyframe. It wraps ``ngel.tracking.gt.GTTracker``.
- ``KeyframeTsdf`` (``--mapper example-tsdf``): the built-in TSDF fusion mapper, integrating
  keyframes only, at ``voxel_size`` metres.
"""
from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from ngel.config import TsdfConfig
from ngel.mapping.tsdf import TsdfMapper
from ngel.registry import MapperContext, TrackerContext
from ngel.tracking.gt import GTTracker
from ngel.types import Frame, TrackResult


class JitterTracker:
    @dataclass
    class Config:
        jitter_cm: float = 0.5
        keyframe_every: int = 5
        seed: int = 0

    def __init__(self, config: "JitterTracker.Config", ctx: TrackerContext) -> None:
        self.cfg = config
        self._gt = GTTracker(config.keyframe_every)
        self._rng = np.random.default_rng(config.seed)
        self._traj: list[tuple[float, np.ndarray]] = []

    def _jitter(self, T: np.ndarray) -> np.ndarray:
        out = T.copy()
        out[:3, 3] += self._rng.normal(0.0, self.cfg.jitter_cm / 100.0, 3)
        return out

    def track(self, frame: Frame) -> TrackResult:
        res = self._gt.track(frame)
        if not res.ok:
            return res
        pose = self._jitter(res.pose)
        kfs = tuple(dataclasses.replace(kf, pose=pose.copy()) for kf in res.new_keyframes)
        self._traj.append((frame.timestamp, pose))
        return dataclasses.replace(res, pose=pose, new_keyframes=kfs)

    def final_trajectory(self) -> list[tuple[float, np.ndarray]]:
        return list(self._traj)

    def close(self) -> None:
        self._gt.close()


class KeyframeTsdf(TsdfMapper):
    @dataclass
    class Config:
        voxel_size: float = 0.04

    def __init__(self, config: "KeyframeTsdf.Config", ctx: MapperContext) -> None:
        super().__init__(TsdfConfig(voxel_size=config.voxel_size, integrate="keyframes"), ctx)
