"""State of one neural sparse-octree sub-map (paper Sec. III-A): octree, corner features,
decoders, keyframe store and the anchor pose; the operations on it are functions elsewhere
(:mod:`ngel.mapping.training`, :mod:`ngel.mapping.renderer`, :mod:`ngel.mapping.field`;
:class:`ngel.mapping.submap.SubMap` bundles them as methods).

Frames: the sub-map frame is the camera frame of its anchor keyframe; ``pose`` is the anchor's
camera-to-world 4x4 (float64, metres). Keyframe poses are stored relative to the anchor
(``T_anchor^-1 T_kf``), the octree and every parameter live in the sub-map frame, so changing
``pose`` moves the whole sub-map rigidly without touching parameters.
"""
from __future__ import annotations

import numpy as np
import torch

from ngel.config import PRECISIONS, ConfigError, DecoderConfig, OctreeConfig, TrainConfig
from ngel.geometry import se3
from ngel.mapping.adam import Adam
from ngel.mapping.decoders import Decoders
from ngel.mapping.exposure import KeyframeExposure
from ngel.mapping.keyframes import KeyframeStore, frame_points
from ngel.octree.features import CornerFeatures
from ngel.octree.octree import Octree
from ngel.types import Frame


class SubMapState:
    """Octree + corner features + decoders + keyframes + anchor pose, with the random streams and
    counters the training and rendering functions advance (see module docstring)."""

    def __init__(self, pose: np.ndarray, octree: OctreeConfig | None = None, decoder: DecoderConfig | None = None,
                 train: TrainConfig | None = None, device: torch.device | str = "cpu", seed: int = 0,
                 precision: str = "fp32") -> None:
        if precision not in PRECISIONS:
            raise ConfigError(f"mapper.precision must be one of {'|'.join(PRECISIONS)}, got {precision!r}")
        self.precision = precision  # decoders' matmuls (features, parameters and Adam state stay fp32)
        self.octree_cfg = octree or OctreeConfig()
        self.decoder_cfg = decoder or DecoderConfig()
        self.train_cfg = train or TrainConfig()
        self.device = torch.device(device)
        self._pose = np.asarray(pose, dtype=np.float64).copy()
        oc = self.octree_cfg
        self.octree = Octree(oc.bound, oc.voxel_size, self.device)
        self.features = CornerFeatures(oc.feature_levels, oc.feature_dim, init_std=oc.feature_init_std,
                                       device=self.device, seed=seed)
        torch.manual_seed(seed)
        dc = self.decoder_cfg
        self.decoders = Decoders(oc.feature_dim, dc.hidden, dc.blocks, dc.occ_channels, dc.color_blocks,
                                 dc.color_hidden).to(self.device)
        # per-keyframe colour correction (TrainConfig.exposure = affine), trained with the map
        self.exposure = KeyframeExposure(self.device, self.train_cfg.exposure_gauge) if self.train_cfg.exposure == "affine" else None
        self.keyframes = KeyframeStore(self.device)
        self.gen = torch.Generator().manual_seed(seed)  # ray picks and sample jitter
        self.rng = np.random.default_rng(seed)  # keyframe windows
        self.opt: Adam | None = None  # built by the first training step (ngel.mapping.training.optimizer)
        self.decoders_fn = None  # torch.compile'd decoders (see compile())
        self.n_iters = 0
        self.loss_log: list[float] = []
        self.samples_per_ray_log: list[float] = []
        self.render_work = (0, 0)  # evaluation renders so far: (samples traced, samples decoded)
        self.kept_fraction = 0.0  # samples kept by the last skipping pre-pass / samples traced

    # ------------------------------------------------------------------ pose / frames
    @property
    def pose(self) -> np.ndarray:
        """Anchor camera-to-world (4, 4) float64 (a copy)."""
        return self._pose.copy()

    @pose.setter
    def pose(self, T: np.ndarray) -> None:
        self._pose = np.asarray(T, dtype=np.float64).copy()

    def to_submap(self, T_world: np.ndarray) -> np.ndarray:
        """World-frame pose -> sub-map-frame pose."""
        return se3.inv(self._pose) @ np.asarray(T_world, dtype=np.float64)

    def keyframe_pose(self, kf_id: int) -> np.ndarray:
        """World camera-to-world pose of a stored keyframe (through the current anchor)."""
        return self._pose @ self.keyframes[kf_id].rel

    @property
    def keyframe_ids(self) -> list[int]:
        return self.keyframes.ids

    # ------------------------------------------------------------------ keyframes / growth
    def grow(self, points_sub: np.ndarray) -> int:
        """Insert sub-map-frame points (N, 3) into the octree (features and Adam state follow).
        Returns the number of new finest voxels."""
        n = self.octree.insert(torch.from_numpy(np.ascontiguousarray(points_sub, dtype=np.float32)))
        self.features.grow(self.octree, self.opt)
        return n

    def add_keyframe(self, kf_id: int, frame: Frame, pose_world: np.ndarray) -> int:
        """Store a keyframe (pose relative to the anchor) and grow the octree from its depth.
        Returns the number of new finest voxels."""
        rel = self.to_submap(pose_world)
        self.keyframes.add(kf_id, frame, rel)
        if self.exposure is not None:
            self.exposure.add(kf_id, self.opt)
        return self.grow(frame_points(frame, rel, self.octree_cfg.max_points_per_frame))

    def set_keyframe_pose(self, kf_id: int, pose_world: np.ndarray, grow: bool = True) -> int:
        """Update a keyframe's world pose (stored relative to the anchor). With ``grow`` its depth
        is re-inserted at the new pose (new voxels only; nothing is removed). Returns new voxels."""
        self.keyframes[kf_id].rel = self.to_submap(pose_world)
        if not grow:
            return 0
        return self.grow(self.keyframes.points(kf_id, self.octree_cfg.max_points_per_frame))

    def remove_keyframe(self, kf_id: int) -> None:
        self.keyframes.remove(kf_id)
        if self.exposure is not None:
            self.exposure.remove(kf_id)

    def compile(self, **kwargs) -> None:
        """``torch.compile`` the per-sample decoders (dynamic shapes; first call compiles)."""
        self.decoders_fn = torch.compile(self.decoders, dynamic=True, **kwargs)

    # ------------------------------------------------------------------ accounting
    def memory_breakdown(self) -> dict[str, int]:
        """Bytes: features (table), feature_index (corner codes/rows), decoders (+ exposure table), octree (codes +
        child tables), caches (per-voxel corner rows/offsets, decoded coords)."""
        dec = sum(p.numel() * p.element_size() for p in self.decoders.parameters())
        feat = self.features.weight.numel() * self.features.weight.element_size()
        coords = sum(c.numel() * c.element_size() for c in self.octree._coords_cache.values())
        if self.exposure is not None:
            dec += self.exposure.memory_bytes()
        return {"features": int(feat), "feature_index": int(self.features.memory_bytes() - feat), "decoders": int(dec),
                "octree": self.octree.memory_bytes(), "caches": self.features.cache_bytes() + int(coords)}

    def memory_bytes(self) -> int:
        """Exact bytes of the map state: features + decoders + octree/feature index tables (no
        rebuildable caches, no keyframe images)."""
        b = self.memory_breakdown()
        return b["features"] + b["feature_index"] + b["decoders"] + b["octree"]
