"""``OctreeMapper``: ONE sub-map for the whole sequence, anchored at the first keyframe
(``bench run --mapper octree``; the paper's mapping core without multi-sub-map logic).

It is the sub-map manager with ``variant.selection = single``: every keyframe joins the one sub-map, and a
loop-closure pose update re-trains it (the NICE-SLAM/ESLAM behaviour). Lock-step: each keyframe
trains ``train.iters_per_keyframe`` iterations synchronously.
"""
from __future__ import annotations

import dataclasses

from ngel.config import MapperConfig
from ngel.mapping.base import MapperContext
from ngel.mapping.manager import SubmapManager


class OctreeMapper(SubmapManager):
    def __init__(self, cfg: MapperConfig | None = None, ctx: MapperContext | None = None) -> None:
        cfg = cfg or MapperConfig(kind="octree")
        super().__init__(dataclasses.replace(cfg, variant=dataclasses.replace(cfg.variant, selection="single")), ctx)

    @property
    def submap(self):
        """The single sub-map (None before the first keyframe)."""
        return self.submaps[0] if self.submaps else None
