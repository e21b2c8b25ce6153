"""ngel/tracking/worker.py: records cross the process boundary whole (every field, checked by name)."""
import dataclasses

import numpy as np

from ngel.types import Frame, Intrinsics, Keyframe, PoseUpdate, PoseUpdateKind, TrackingState, TrackResult
from ngel.tracking.worker import TrackerProcess

K = Intrinsics(50.0, 50.0, 2.0, 2.0, 4, 4)


def _frame(i: int) -> Frame:
    return Frame(i, i / 30.0, np.full((4, 4, 3), i, np.uint8), np.full((4, 4), 1.0 + i, np.float32), K,
                 np.eye(4), source=f"frame{i}")


def _result(frame: Frame) -> TrackResult:
    """A TrackResult with every field (and every field of its Keyframe / PoseUpdate) off its default."""
    T = np.eye(4)
    T[:3, 3] = (0.1, 0.2, 0.3)
    kf = Keyframe(kf_id=frame.index, frame=frame, pose=T, covisible={0: 0.5}, map_generation=3)
    pu = PoseUpdate(PoseUpdateKind.LOOP, frame.index, {0: T}, removed=(7,))
    return TrackResult(frame.index, frame.timestamp + 1.0, TrackingState.LOST, T, (kf,), pu,
                       track_ms=12.5, n_tracked_points=321, map_generation=3)


class EchoTracker:
    """Answers every frame with ``_result(frame)`` (module level: picklable for the spawn child)."""

    def track(self, frame):
        return _result(frame)

    def final_trajectory(self):
        return []

    def close(self):
        pass


def _defaults(cls) -> dict:
    out = {}
    for f in dataclasses.fields(cls):
        if f.default is not dataclasses.MISSING:
            out[f.name] = f.default
        elif f.default_factory is not dataclasses.MISSING:
            out[f.name] = f.default_factory()
    return out


def _same(a, b) -> bool:
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b)
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    if isinstance(a, (tuple, list)):
        return type(a) is type(b) and len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b))
    if dataclasses.is_dataclass(a):
        return type(a) is type(b) and all(_same(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a))
    return a == b


def test_fixture_sets_every_field_off_default():
    """Guards the round-trip test: a field added later must be set here, or this fails."""
    res = _result(_frame(1))
    for obj in (res, res.new_keyframes[0], res.pose_update):
        for name, default in _defaults(type(obj)).items():
            assert not _same(getattr(obj, name), default), f"{type(obj).__name__}.{name} left at its default"


def test_records_round_trip_whole(tmp_path):
    frames = [_frame(i) for i in range(2)]
    with TrackerProcess(f"{__name__}:EchoTracker", log_path=tmp_path / "w.log") as tp:
        for f in frames:
            got, want = tp.track(f), _result(f)
            for field in dataclasses.fields(TrackResult):
                assert _same(getattr(got, field.name), getattr(want, field.name)), f"TrackResult.{field.name}"
            for field in dataclasses.fields(Keyframe):
                assert _same(getattr(got.new_keyframes[0], field.name), getattr(want.new_keyframes[0], field.name)), \
                    f"Keyframe.{field.name}"
            assert got.new_keyframes[0].frame is f  # the caller's own Frame object, not a copy
            assert got.new_keyframes[0].map_generation == 3


def test_worker_ignores_ctrl_c(tmp_path):
    """Ctrl-C reaches the whole process group; the worker must leave shutdown to the parent (a
    KeyboardInterrupt in the child aborted ORB-SLAM3 with 'terminate called without an active exception')."""
    import os
    import signal
    import time

    with TrackerProcess(f"{__name__}:EchoTracker", log_path=tmp_path / "w.log") as tp:
        os.kill(tp._proc.pid, signal.SIGINT)
        time.sleep(0.3)
        assert tp.alive
        assert tp.track(_frame(0)).n_tracked_points == 321
