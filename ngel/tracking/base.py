"""Tracker protocol shared by the GT, drift and ORB-SLAM3 trackers and third-party trackers
(the whole plugin contract, threads and message order included: docs/plugins.md)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Callable, Protocol

import numpy as np

from ngel.types import Frame, Intrinsics, TrackResult


@dataclass(frozen=True)
class TrackerContext:
    """Dependencies a tracker is built with. ``intrinsics``: of the frames as delivered (after
    crop/resize); ``work_dir``: the run folder (the tracker may write logs and scratch files there);
    ``fps``: the sequence's frame rate [Hz]; ``resolve_vocab``: the harness's lookup from a configured
    ORB vocabulary path (``''`` = the default) to a file; ``realtime``: frames come on the wall clock
    (real-time replay), where a tracker may trade determinism for latency (``tracker.orb.keyframe_signal``)."""

    intrinsics: Intrinsics
    work_dir: Path
    fps: float = 10.0
    seed: int = 0
    resolve_vocab: Callable[[str], Path] | None = None
    realtime: bool = False


class Tracker(Protocol):
    """State in, state out: ``track`` is called once per replayed frame, in order, on the replay
    (main) thread. Keyframes and pose updates leave through the returned ``TrackResult``."""

    def track(self, frame: Frame) -> TrackResult: ...

    def final_trajectory(self) -> list[tuple[float, np.ndarray]]:
        """Best estimate of every tracked frame's camera-to-world pose after all corrections."""
        ...

    def close(self) -> None: ...
