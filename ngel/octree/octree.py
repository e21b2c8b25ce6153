"""Sparse octree as per-level sorted Morton tables (NGLOD/SPC-style), grown incrementally.

Frame: all points are in the octree's (sub-map) frame, metres. The octree covers the cube
``[origin, origin + side)^3`` with ``origin = center - side / 2`` and ``side = voxel_size * 2**depth``
(``depth = ceil(log2(bound / voxel_size))``); ``center`` is the frame's origin unless given (a sub-map
centres its cube on what its anchor sees: :func:`view_center`). Points outside the cube are dropped. Level ``l`` (0 = root ... ``depth`` = finest) has
voxels of edge ``voxel_size * 2**(depth - l)`` and integer coordinates in ``[0, 2**l)^3``.

Each level stores the sorted int64 Morton codes of its occupied voxels; level ``l < depth`` also
stores a child table ``(N_l, 8)`` int32 of indices into level ``l + 1`` (-1 where the child is absent),
child slot ``k`` having offset ``(k & 1, k >> 1 & 1, k >> 2 & 1)``. A voxel's index at a level is
its rank in that level's sorted table, so indices change when the octree grows; everything keyed
by index is a cache rebuilt on growth (``version`` increments), while data that must survive
growth (corner features) is keyed by Morton code.
"""
from __future__ import annotations

import math
from typing import Sequence

import numpy as np
import torch

from ngel.octree.morton import morton_decode, morton_encode

# child slot k -> integer offset (x, y, z)
CHILD_OFFSETS = torch.tensor([[k & 1, (k >> 1) & 1, (k >> 2) & 1] for k in range(8)], dtype=torch.long)


# ----------------------------------------------------------------------------- pure ops

def quantize_points(points: torch.Tensor, origin: torch.Tensor, voxel_size: float, res: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Points (N, 3) float [m] -> (integer voxel coords (M, 3) int64, inside mask (N,) bool).

    Coordinates are ``floor((p - origin) / voxel_size)``; points outside ``[0, res)^3`` are dropped.
    """
    q = torch.floor((points.to(origin.dtype) - origin) / voxel_size).long()
    inside = ((q >= 0) & (q < res)).all(dim=-1)
    return q[inside], inside


def lookup_sorted(sorted_codes: torch.Tensor, query: torch.Tensor) -> torch.Tensor:
    """Index of each query code in the sorted int64 table, -1 where absent (same shape as query)."""
    if sorted_codes.numel() == 0:
        return torch.full_like(query, -1)
    idx = torch.searchsorted(sorted_codes, query).clamp_(max=sorted_codes.numel() - 1)
    return torch.where(sorted_codes[idx] == query, idx, torch.full_like(idx, -1))


def build_levels(fine_codes: torch.Tensor, depth: int) -> list[torch.Tensor]:
    """Sorted unique finest codes -> per-level sorted unique codes, levels 0..depth."""
    levels = [fine_codes]
    c = fine_codes
    for _ in range(depth):
        c = torch.unique_consecutive(c >> 3)  # parent codes of a sorted table stay sorted
        levels.append(c)
    return levels[::-1]


def build_children(codes: list[torch.Tensor]) -> list[torch.Tensor]:
    """Per level ``l < depth``: (N_l, 8) int32 child indices into level ``l + 1`` (-1 absent).

    No search: level ``l`` is the run-length-unique parents (``code >> 3``) of the sorted level
    ``l + 1``, so a child's parent index is the number of parent changes before it, and child ``i``
    of level ``l + 1`` goes to slot ``code & 7`` of that parent."""
    out = []
    for l in range(len(codes) - 1):
        child = codes[l + 1]
        n = child.numel()
        table = torch.full((codes[l].numel() * 8,), -1, dtype=torch.int32, device=child.device)
        if n:
            par = child >> 3
            start = torch.ones(n, dtype=torch.long, device=child.device)
            start[1:] = (par[1:] != par[:-1]).long()
            parent_idx = torch.cumsum(start, 0) - 1
            table[parent_idx * 8 + (child & 7)] = torch.arange(n, dtype=torch.int32, device=child.device)
        out.append(table.view(-1, 8))
    return out


def start_level(octree: "Octree", max_nodes: int = 64) -> int:
    """Deepest level with at most ``max_nodes`` nodes: where ray traversal starts (every node of
    that level a candidate), in the torch and the native implementation alike."""
    level = 0
    while level < octree.depth and octree.codes[level + 1].numel() <= max_nodes:
        level += 1
    return level


def view_center(points: np.ndarray, side: float, voxel_size: float, keep_behind: float = 0.25) -> np.ndarray:
    """(3,) cube centre [m, camera frame] for an octree of edge ``side`` anchored at a camera whose
    valid depth gave ``points`` (N, 3), camera frame: zeros (the cube centred at the camera) when
    the points' 2nd-98th percentile box fits in it; otherwise moved, per axis, just far enough
    for the box to fit two voxels inside (its middle where it is wider than ``side``), clamped to
    ``+-(0.5 - keep_behind) * side`` so the cube still reaches ``keep_behind * side`` beyond the
    camera in every direction, and snapped to ``voxel_size``. A cube centred at the camera
    drops what the camera sees farther than ``side / 2`` ahead (a room seen through a door 6 m
    away with ``side`` 10.24 m). No points: zeros."""
    c = np.zeros(3)
    if len(points) == 0:
        return c
    lo, hi = np.percentile(np.asarray(points, dtype=np.float64), [2.0, 98.0], axis=0)
    half = side / 2 - 2 * voxel_size  # a margin of two voxels inside the cube
    c = np.where(hi > half, hi - half, c)
    c = np.where(lo < -half, lo + half, c)
    c = np.where(hi - lo > 2 * half, (lo + hi) / 2, c)
    lim = (0.5 - keep_behind) * side
    return np.round(np.clip(c, -lim, lim) / voxel_size) * voxel_size


# ----------------------------------------------------------------------------- container

class Octree:
    """Incremental sparse octree (state container; see module docstring for conventions)."""

    def __init__(self, bound: float, voxel_size: float, device: torch.device | str = "cpu",
                 center: Sequence[float] | None = None) -> None:
        if voxel_size <= 0 or bound <= 0:
            raise ValueError("octree bound and voxel_size must be > 0")
        self.device = torch.device(device)
        self.voxel_size = float(voxel_size)
        self.depth = max(1, int(math.ceil(math.log2(bound / voxel_size) - 1e-9)))
        self.res = 1 << self.depth
        self.side = self.voxel_size * self.res
        self.origin = torch.full((3,), -self.side / 2, dtype=torch.float32, device=self.device)
        if center is not None:
            self.recenter(center)
        empty = torch.zeros(0, dtype=torch.long, device=self.device)
        self.codes: list[torch.Tensor] = [empty.clone() for _ in range(self.depth + 1)]
        self.children: list[torch.Tensor] = [torch.zeros(0, 8, dtype=torch.int32, device=self.device) for _ in range(self.depth)]
        self._coords_cache: dict = {}
        self.version = 0

    # -- geometry
    def level_size(self, level: int) -> float:
        """Voxel edge [m] at ``level``."""
        return self.voxel_size * (1 << (self.depth - level))

    @property
    def n_voxels(self) -> int:
        """Number of occupied finest voxels."""
        return int(self.codes[self.depth].numel())

    def coords(self, level: int) -> torch.Tensor:
        """(N_level, 3) int64 integer coordinates of the occupied voxels at ``level`` (cached)."""
        c = self._coords_cache.get(level)
        if c is None:
            c = morton_decode(self.codes[level])
            self._coords_cache[level] = c
        return c

    @property
    def center(self) -> torch.Tensor:
        """(3,) centre of the cube [m, octree frame]."""
        return self.origin + self.side / 2

    def recenter(self, center: Sequence[float]) -> None:
        """Move the (still empty) cube to be centred at ``center`` (3,) [m, octree frame]."""
        if self.n_voxels:
            raise ValueError("octree.recenter: the octree already holds voxels")
        c = torch.as_tensor(np.asarray(center, dtype=np.float32).reshape(3), device=self.device)
        self.origin = (c - self.side / 2).contiguous()
        self._coords_cache.clear()

    # -- growth
    def insert(self, points: torch.Tensor) -> int:
        """Mark the finest voxels containing ``points`` (N, 3) [m, octree frame] and all their
        ancestors as occupied. Returns the number of new finest voxels."""
        q, _ = quantize_points(points.to(self.device), self.origin, self.voxel_size, self.res)
        if q.numel() == 0:
            return 0
        new = torch.unique(morton_encode(q))
        old = self.codes[self.depth]
        if old.numel():
            new = new[lookup_sorted(old, new) < 0]
        if new.numel() == 0:
            return 0
        fine = torch.sort(torch.cat([old, new])).values
        self.codes = build_levels(fine, self.depth)
        self.children = build_children(self.codes)
        self._coords_cache.clear()
        self.version += 1
        return int(new.numel())

    # -- queries
    def lookup(self, codes: torch.Tensor, level: int | None = None) -> torch.Tensor:
        """Index of voxels with Morton ``codes`` at ``level`` (default finest), -1 where absent."""
        level = self.depth if level is None else level
        return lookup_sorted(self.codes[level], codes.to(self.device))

    def lookup_points(self, points: torch.Tensor) -> torch.Tensor:
        """Finest voxel index containing each point (N,), -1 outside the octree or unoccupied."""
        points = points.to(self.device)
        q = torch.floor((points.to(self.origin.dtype) - self.origin) / self.voxel_size).long()
        inside = ((q >= 0) & (q < self.res)).all(dim=-1)
        idx = self.lookup(morton_encode(q.clamp(0, self.res - 1)))
        return torch.where(inside, idx, torch.full_like(idx, -1))

    def voxel_min(self, level: int | None = None) -> torch.Tensor:
        """(N_level, 3) float32 minimum corners [m] of the occupied voxels at ``level``."""
        return self.box_min(self.depth if level is None else level)

    def box_min(self, level: int) -> torch.Tensor:
        """(N_level, 3) float32 minimum corners [m] at ``level`` (cached until growth)."""
        key = ("min", level)
        c = self._coords_cache.get(key)
        if c is None:
            c = (self.origin + self.coords(level).to(torch.float32) * self.level_size(level)).contiguous()
            self._coords_cache[key] = c
        return c

    def children_flat(self, level: int) -> torch.Tensor:
        """(N_level * 8,) int32 flattened child table of ``level`` (child of node i, slot k at i*8+k)."""
        return self.children[level].view(-1)

    def memory_bytes(self) -> int:
        """Bytes of the persistent tables (codes and child tables of every level)."""
        n = sum(c.numel() * c.element_size() for c in self.codes)
        n += sum(c.numel() * c.element_size() for c in self.children)
        return int(n)
