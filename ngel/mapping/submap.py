"""A self-contained neural sparse-octree sub-map: :class:`SubMap` is the sub-map state
(:class:`~ngel.mapping.state.SubMapState`: octree, features, decoders, keyframe store, anchor pose)
with its operations as methods, each a call of the function that implements it:

- training: :mod:`ngel.mapping.training` (ray sampling from the keyframe window, the step, the loop);
- rendering: :mod:`ngel.mapping.renderer` (rays, images, the early-stop path);
- point queries: :mod:`ngel.mapping.field`.

Frames as in :mod:`ngel.mapping.state`: world-frame inputs (``render``, ``render_rays(frame='world')``,
``occupied_fraction``) are converted with ``pose``. Meshing a sub-map and merging sub-map meshes is
:mod:`ngel.mesh`'s; local map selection's co-visibility test is :mod:`ngel.mapping.local_map_selection`'s.
"""
from __future__ import annotations

from typing import Callable

import numpy as np
import torch

from ngel.mapping import field, renderer, training
from ngel.mapping.keyframes import RayBatch
from ngel.mapping.reports import TrainStats, TrainStepStats
from ngel.mapping.state import SubMapState
from ngel.render.volume import RayRender
from ngel.types import Intrinsics, RenderOutput

__all__ = ["RayBatch", "SubMap"]


class SubMap(SubMapState):
    """Sub-map state + its operations (see module docstring)."""

    def default_window(self) -> list[int]:
        """Newest keyframe + (window - 1) earlier keyframes drawn at random."""
        return training.default_window(self)

    def sample_rays(self, window_ids: list[int], n_rays: int) -> RayBatch:
        """``n_rays`` pixels uniformly among valid-depth pixels of the window, in the sub-map frame."""
        return training.sample_rays(self, window_ids, n_rays)

    def train_step(self, batch: RayBatch) -> TrainStepStats:
        """One iteration on ``batch``: :func:`ngel.mapping.training.train_step`."""
        return training.train_step(self, batch)

    def train(self, iters: int, window_ids: list[int] | None = None, n_rays: int | None = None,
              lr_end: float = 1.0, rays: Callable[[int], RayBatch] | None = None,
              exposure: str = "train") -> TrainStats:
        """:func:`ngel.mapping.training.train`: ``iters`` iterations on the window (default: newest +
        random) or on the rays ``rays(n)`` draws; ``exposure``: the exposure table's part."""
        return training.train(self, iters, window_ids, n_rays, lr_end, rays, exposure)

    def render_rays(self, origins: torch.Tensor, dirs: torch.Tensor, frame: str = "world", near: float = 0.01,
                    far: float | None = None, chunk: int = 4096) -> RayRender:
        """:func:`ngel.mapping.renderer.render_rays`."""
        return renderer.render_rays(self, origins, dirs, frame, near, far, chunk)

    def render(self, c2w_world: np.ndarray, K: Intrinsics, stride: int = 1, chunk: int = 4096,
               window: tuple[int, int, int, int] | None = None) -> RenderOutput:
        """:func:`ngel.mapping.renderer.render_image` from camera-to-world ``c2w_world``."""
        return renderer.render_image(self, c2w_world, K, stride, chunk, window)

    def query_voxel_occupancy(self, voxel: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """:func:`ngel.mapping.field.query_voxel_occupancy`."""
        return field.query_voxel_occupancy(self, voxel, u)

    def query_points(self, points_sub: torch.Tensor, eps: float = 1e-5) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """:func:`ngel.mapping.field.query_points` (sub-map-frame points)."""
        return field.query_points(self, points_sub, eps)

    def occupied_fraction(self, points_world: np.ndarray | torch.Tensor) -> float:
        """:func:`ngel.mapping.field.occupied_fraction` (world points)."""
        return field.occupied_fraction(self, points_world)
