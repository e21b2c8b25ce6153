"""Loader interface: a dataset folder -> an indexable sequence of Frames.

A loader parses its layout's metadata eagerly (lists, trajectories, intrinsics) and raises
``DataError`` with a one-line message naming the file and the problem for malformed metadata.
Images are read lazily per frame by ``load(i)``; a bad frame raises ``BadFrameError`` (the caller
decides, by the run's ``on_bad_frame`` policy, whether to skip it with a logged line or stop).
"""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Protocol

from ngel.types import Frame, Intrinsics


class DataError(ValueError):
    """Malformed dataset metadata or folder. The message is one line naming the file."""


class BadFrameError(DataError):
    """One frame cannot be used (missing/unreadable image, bad depth, bad pose)."""

    def __init__(self, index: int, message: str) -> None:
        super().__init__(message)
        self.index = index


class Sequence(Protocol):
    kind: str
    path: Path
    intrinsics: Intrinsics  # of the frames as yielded (after crop/resize/undistortion)

    def __len__(self) -> int: ...

    def timestamp(self, i: int) -> float: ...

    def load(self, i: int) -> Frame:
        """Frame ``i`` (0-based position in the sequence). Raises BadFrameError."""
        ...

    def gt_mesh(self) -> Path | None:
        """Path to a ground-truth mesh (PLY, world frame) when the dataset has one."""
        ...


@dataclass(frozen=True)
class SkippedFrame:
    index: int
    reason: str
