"""Recording a tracker's output and replaying it (ngel/tracking/recorded.py)."""
import json

import numpy as np
import pytest

from ngel.config import ConfigError, ReplayTrackerConfig, TrackerConfig
from ngel.geometry import se3
from ngel.registry import TRACKERS
from ngel.textfile import TextFileError
from ngel.tracking.base import TrackerContext
from ngel.tracking.drift import DriftTracker
from ngel.tracking.recorded import RECORD, RecordedTracker, RecordingTracker
from ngel.types import Frame, Intrinsics, Keyframe, PoseUpdate, PoseUpdateKind, TrackingState, TrackResult

K = Intrinsics(50, 50, 16, 12, 32, 24)


def _frames(n=30):
    out = []
    for i in range(n):
        R = se3.exp_so3(np.array([0.0, 0.02 * i, 0.0]))
        rgb = np.full((24, 32, 3), i, np.uint8)
        out.append(Frame(i, i * 0.1 + 1e-7 * i * i, rgb, np.ones((24, 32), np.float32), K,
                         se3.make(R, np.array([0.05 * i, 0.0, 0.01 * i]))))
    return out


class _LateKeyframes:
    """A tracker that reports keyframes two frames late with co-visibility, loses frame 4 and
    sends a local-BA update (as ORB-SLAM3's poller does)."""

    def __init__(self, frames):
        self.frames = frames

    def track(self, frame):
        i = frame.index
        if i == 4:
            return TrackResult(i, frame.timestamp, TrackingState.LOST, None)
        kfs = (Keyframe(i - 2, self.frames[i - 2], self.frames[i - 2].gt_pose + 1e-3 / 3, {i - 5: 0.25}, 1),) \
            if i >= 5 and i % 3 == 0 else ()
        upd = PoseUpdate(PoseUpdateKind.LOCAL_BA, i, {1: np.eye(4) * 1.1}, removed=(2,)) if i == 7 else None
        return TrackResult(i, frame.timestamp, TrackingState.OK, frame.gt_pose, kfs, upd, track_ms=1.5,
                           n_tracked_points=i, map_generation=1)

    def final_trajectory(self):
        return [(f.timestamp, f.gt_pose * 2) for f in self.frames if f.index != 4]

    def close(self):
        pass


def _same(a: TrackResult, b: TrackResult):
    assert (a.frame_index, a.timestamp, a.state, a.track_ms, a.n_tracked_points, a.map_generation) == \
           (b.frame_index, b.timestamp, b.state, b.track_ms, b.n_tracked_points, b.map_generation)
    assert (a.pose is None) == (b.pose is None)
    if a.pose is not None:
        assert np.array_equal(a.pose, b.pose)  # exact: JSON floats round-trip
    assert [k.kf_id for k in a.new_keyframes] == [k.kf_id for k in b.new_keyframes]
    for ka, kb in zip(a.new_keyframes, b.new_keyframes):
        assert np.array_equal(ka.pose, kb.pose) and ka.covisible == kb.covisible
        assert ka.map_generation == kb.map_generation and np.array_equal(ka.frame.rgb, kb.frame.rgb)
    assert (a.pose_update is None) == (b.pose_update is None)
    if a.pose_update is not None:
        ua, ub = a.pose_update, b.pose_update
        assert (ua.kind, ua.frame_index, ua.removed) == (ub.kind, ub.frame_index, ub.removed)
        assert sorted(ua.poses) == sorted(ub.poses)
        assert all(np.array_equal(ua.poses[k], ub.poses[k]) for k in ua.poses)


@pytest.mark.parametrize("make", [lambda fr: DriftTracker(5, 0.05, 2.0, correct_at=20, seed=3), _LateKeyframes])
def test_replay_gives_back_the_recorded_results(tmp_path, make):
    frames = _frames()
    rec = RecordingTracker(make(frames), tmp_path / RECORD, "test")
    live = [rec.track(f) for f in frames]
    final = rec.final_trajectory()
    rec.close()
    assert any(r.pose_update is not None for r in live) and any(r.new_keyframes for r in live)
    rp = RecordedTracker(tmp_path)  # a run folder or the file itself
    assert rp.kind == "test"
    for f, r in zip(frames, live):
        _same(r, rp.track(f))
    got = rp.final_trajectory()
    assert [t for t, _ in got] == [t for t, _ in final]
    assert all(np.array_equal(p, q) for (_, p), (_, q) in zip(got, final))


def test_replay_of_part_restricts_the_final_trajectory_and_keyframe_frames_come_from_the_feed(tmp_path):
    frames = _frames(12)
    rec = RecordingTracker(_LateKeyframes(frames), tmp_path / RECORD, "late")
    for f in frames:
        rec.track(f)
    rec.final_trajectory()
    rec.close()
    rp = RecordedTracker(tmp_path / RECORD)
    out = [rp.track(f) for f in frames[:7]]
    kf = out[6].new_keyframes[0]
    assert kf.kf_id == 4 and kf.frame is frames[4]
    assert len(rp.final_trajectory()) == 6  # frames 0..6 without the lost frame 4


def test_replay_refuses_another_sequence_and_bad_records(tmp_path):
    frames = _frames(6)
    rec = RecordingTracker(DriftTracker(5, 0.0, 0.0), tmp_path / RECORD, "drift")
    for f in frames:
        rec.track(f)
    rec.close()
    rp = RecordedTracker(tmp_path)
    moved = Frame(0, 5.0, frames[0].rgb, frames[0].depth, K, None)
    with pytest.raises(TextFileError, match="frame 0: timestamp 5.0 but the record has"):
        rp.track(moved)
    with pytest.raises(TextFileError, match="frame 9 is not in the record"):
        rp.track(Frame(9, 0.9, frames[0].rgb, frames[0].depth, K, None))
    lines = (tmp_path / RECORD).read_text().splitlines()
    bad = json.loads(lines[2])
    bad["pose"] = bad["pose"][:15]
    (tmp_path / "b.jsonl").write_text("\n".join([lines[0], lines[1], json.dumps(bad)]) + "\n")
    with pytest.raises(TextFileError, match=r"b.jsonl:3: a pose must be 16 finite numbers"):
        RecordedTracker(tmp_path / "b.jsonl")
    (tmp_path / "c.jsonl").write_text("{\"frame\": 0}\n")
    with pytest.raises(TextFileError, match=r"c.jsonl:1: not a tracker record"):
        RecordedTracker(tmp_path / "c.jsonl")
    with pytest.raises(TextFileError, match="not found"):
        RecordedTracker(tmp_path / "nothing")


def test_registry_records_and_replays(tmp_path):
    frames = _frames(12)
    ctx = TrackerContext(K, tmp_path)
    tr = TRACKERS.build(TrackerConfig(kind="gt", keyframe_every=3, record=True), ctx)
    live = [tr.track(f) for f in frames]
    tr.final_trajectory()
    tr.close()
    rp = TRACKERS.build(TrackerConfig(kind="replay", replay=ReplayTrackerConfig(path=str(tmp_path))), ctx)
    for f, r in zip(frames, live):
        _same(r, rp.track(f))
    with pytest.raises(ConfigError, match="tracker.replay.path"):
        TRACKERS.build(TrackerConfig(kind="replay"), ctx)
