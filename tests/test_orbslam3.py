"""ORB-SLAM3 tracker: keyframe-export bookkeeping, lost/new-map handling (fake binding), the
crash-isolating worker, and one real run on 7-Scenes (marked orb + shared_data)."""
from __future__ import annotations

import enum
import os
import signal
import time
import types
from pathlib import Path

import numpy as np
import pytest

from ngel.config import OrbConfig
from ngel.geometry import se3
from ngel.tracking import orbslam3 as O
from ngel.tracking import vocab as V
from ngel.tracking.worker import TrackerCrashed, TrackerProcess
from ngel.types import Frame, Intrinsics, PoseUpdateKind, TrackingState

K = Intrinsics(585.0, 585.0, 320.0, 240.0, 64, 48)
SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"  # ../shared/data beside the repo


def _pose(x=0.0, yaw_deg=0.0):
    return se3.make(se3.exp_so3(np.array([0.0, np.radians(yaw_deg), 0.0])), np.array([x, 0.0, 0.0]))


def _tum_line(t, T):
    q = se3.rot_to_quat(T[:3, :3])
    return f"{t:.6f} " + " ".join(f"{v:.7f}" for v in (*T[:3, 3], *q))


def _frame(i, t=None, h=48, w=64):
    return Frame(i, i / 30.0 if t is None else t, np.zeros((h, w, 3), np.uint8), np.ones((h, w), np.float32), K)


# ----------------------------------------------------------------------------- export parsing

def test_parse_tum_and_errors():
    T = _pose(0.5, 30.0)
    (t, P), = O.parse_tum(_tum_line(1305031102.175304, T) + "\n")
    assert t == pytest.approx(1305031102.175304, abs=1e-6)
    assert np.allclose(P, T, atol=1e-6)
    with pytest.raises(ValueError, match=r"kf\.txt:1: expected 8 fields"):
        O.parse_tum("1 2 3", "kf.txt")


def test_book_ids_by_timestamp_lag_updates_and_removal():
    book = O.KeyframeBook(pose_eps_m=1e-3, pose_eps_deg=0.05)
    ts = [1305031102.175304 + i / 30.0 for i in range(10)]  # TUM-like timestamps
    for i, t in enumerate(ts):
        book.register_frame(t, i)
    parse = lambda rows: O.parse_tum("\n".join(_tum_line(ts[i], T) for i, T in rows))  # noqa: E731
    # frame 1: keyframe 0 shows up one frame late
    bu = book.update(parse([(0, _pose())]), frame_index=1)
    assert [i for i, _ in bu.new] == [0] and bu.update is None
    book.accept(0, bu.new[0][1])
    # frame 6: keyframe 5 appears; keyframe 0 moved 0.2 mm (below threshold): nothing for it
    bu = book.update(parse([(0, _pose(0.0002)), (5, _pose(0.1))]), frame_index=6)
    assert [i for i, _ in bu.new] == [5] and bu.update is None
    book.accept(5, bu.new[0][1])
    # local BA moves keyframe 0 by 5 mm -> LOCAL_BA update with just that keyframe
    bu = book.update(parse([(0, _pose(0.005)), (5, _pose(0.1))]), frame_index=7)
    assert bu.update.kind is PoseUpdateKind.LOCAL_BA and list(bu.update.poses) == [0]
    assert bu.update.poses[0][0, 3] == pytest.approx(0.005, abs=1e-6) and bu.update.frame_index == 7
    # keyframe 5 culled -> removed
    bu = book.update(parse([(0, _pose(0.005))]), frame_index=8)
    assert bu.update.removed == (5,) and bu.update.poses == {}
    # loop closure: every current pose, kind LOOP, even when unchanged
    bu = book.update(parse([(0, _pose(0.005))]), frame_index=9, map_changed=True)
    assert bu.update.kind is PoseUpdateKind.LOOP and list(bu.update.poses) == [0]
    # unknown timestamps are counted, not crashed on
    bu = book.update(O.parse_tum(_tum_line(42.0, _pose())), frame_index=9)
    assert bu.unknown == 1


def test_book_holds_loop_like_change_until_map_changed():
    book = O.KeyframeBook(loop_like_min=3, hold_polls=2)
    ts = [float(i) for i in range(10)]
    for i, t in enumerate(ts):
        book.register_frame(t, i)
    parse = lambda rows: O.parse_tum("\n".join(_tum_line(ts[i], T) for i, T in rows))  # noqa: E731
    bu = book.update(parse([(i, _pose(0.1 * i)) for i in range(5)]), frame_index=5)
    for i, T in bu.new:
        book.accept(i, T)
    moved = parse([(i, _pose(0.1 * i + 0.03)) for i in range(5)])  # all 5 keyframes moved 3 cm
    bu = book.update(moved, frame_index=6)
    assert bu.update is None and bu.held == 5
    bu = book.update(moved, frame_index=7, map_changed=True)  # the flag arrives: one LOOP with all moves
    assert bu.update.kind is PoseUpdateKind.LOOP and bu.held == 0
    assert bu.update.poses[0][0, 3] == pytest.approx(0.03, abs=1e-6)
    # without the flag the change is released as LOCAL_BA after hold_polls polls
    again = parse([(i, _pose(0.1 * i + 0.06)) for i in range(5)])
    assert book.update(again, frame_index=8).held == 5 and book.update(again, frame_index=9).held == 5
    bu = book.update(again, frame_index=10)
    assert bu.update.kind is PoseUpdateKind.LOCAL_BA and len(bu.update.poses) == 5
    # a local change (2 of 5 keyframes) is never held
    bu = book.update(parse([(0, _pose(0.07)), (1, _pose(0.17))] + [(i, _pose(0.1 * i + 0.06)) for i in range(2, 5)]), 11)
    assert bu.update.kind is PoseUpdateKind.LOCAL_BA and sorted(bu.update.poses) == [0, 1]


def test_book_new_map_and_merge():
    book = O.KeyframeBook()
    for i in range(30):
        book.register_frame(i / 30.0, i)
    parse = lambda rows: O.parse_tum("\n".join(_tum_line(i / 30.0, T) for i, T in rows))  # noqa: E731
    for i in (0, 5):
        book.accept(i, _pose(i * 0.01))
    book.new_map()  # lost -> new map: old keyframes are parked, not removed
    bu = book.update(parse([(20, _pose())]), frame_index=21)
    assert [i for i, _ in bu.new] == [20] and bu.update is None
    book.accept(20, _pose())
    # merge: the old map's keyframes reappear (in the merged frame); all poses re-sent
    bu = book.update(parse([(0, _pose(1.0)), (5, _pose(1.05)), (20, _pose(1.2))]), frame_index=25)
    assert bu.update.kind is PoseUpdateKind.MAP_MERGE
    assert sorted(bu.update.poses) == [0, 5, 20] and bu.new == []


def test_covisibility_fraction():
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(0)
    pts = rng.uniform(-1, 1, (400, 3))
    earlier = {0: cKDTree(pts[:200] + 0.005), 1: cKDTree(pts[300:])}
    cov = O.covisibility(pts[:300], earlier, radius=0.02)
    assert cov[0] == pytest.approx(200 / 300, abs=0.02) and 1 not in cov


def test_settings_written_and_validated(tmp_path):
    intr = Intrinsics(517.3, 516.5, 318.6, 255.3, 640, 480, (0.2624, -0.9531, -0.0054, 0.0026, 1.1633))
    p = O.write_settings(tmp_path / "s.yaml", intr, OrbConfig(), fps=30)
    text = p.read_text()
    for key in O.VIEWER_KEYS:
        assert key in text
    assert "Camera1.k3: 1.1633" in text and "RGBD.DepthMapFactor: 1.0" in text and 'File.version: "1.0"' in text
    bad = tmp_path / "bad.yaml"
    bad.write_text(text.replace("Camera1.fx: 517.3", "Camera1.fx: 517"))
    with pytest.raises(O.OrbSlam3Error, match=r"bad\.yaml: Camera1\.fx missing or not a real"):
        O.validate_settings(bad)
    bad.write_text(text.replace("Viewer.PointSize: 2.0\n", ""))
    with pytest.raises(O.OrbSlam3Error, match="Viewer.PointSize"):
        O.validate_settings(bad)


# ----------------------------------------------------------------------------- fake binding

class FakeState(enum.Enum):
    SYSTEM_NOT_READY = -1
    NO_IMAGES_YET = 0
    NOT_INITIALIZED = 1
    OK = 2
    RECENTLY_LOST = 3
    LOST = 4


class FakeResult:
    def __init__(self, state, pose):
        self.state = state
        self.ok = state is FakeState.OK
        self.pose_valid = pose is not None
        self.pose_wc = pose
        self.pose_cw = None if pose is None else se3.inv(pose)
        self.num_tracked_points = 100 if self.ok else 0


def _exact_points(depth, pose, K=K, step=2):
    """World points (float32) unprojected from every ``step``-th pixel of ``depth`` at ``pose``, as
    ORB-SLAM3 creates a new keyframe's map points."""
    v, u = np.mgrid[0:depth.shape[0]:step, 0:depth.shape[1]:step]
    u, v = u.ravel() + 0.3, v.ravel() + 0.6  # keypoints sit at sub-pixel positions
    z = depth[v.astype(int), u.astype(int)].astype(np.float64)
    pc = np.stack([(u - K.cx) / K.fx * z, (v - K.cy) / K.fy * z, z], axis=1)
    return (pc @ pose[:3, :3].T + pose[:3, 3]).astype(np.float32)


def make_fake_binding(script):
    """script[i] = (state, kf_action): kf_action 'kf' = the previous frame becomes a keyframe
    (ORB-SLAM3 reports keyframes about a frame late), 'newmap' = the map is replaced."""

    class FakeSlam:
        def __init__(self, vocab, settings, sensor, use_viewer=False):
            assert Path(vocab).is_file() and Path(settings).is_file()
            self.i = -1
            self.ts = []
            self.kfs = []  # (t, pose)
            self.shut = False

        def track_rgbd(self, rgb, depth, t):
            assert depth.dtype == np.float32
            self.i += 1
            self.ts.append(t)
            state, action = script[self.i]
            if action == "kf" and self.i > 0:
                self.kfs.append((self.ts[-2], _pose(0.01 * (self.i - 1))))
            if getattr(self, "late", None) is not None:  # an "early" keyframe of the previous frame, local-BA moved
                self.kfs.append(self.late)
                self.late = None
            self.created = np.zeros((0, 3), np.float32)
            if action in ("early", "early_culled"):  # this frame becomes a keyframe: points at its exact depth
                self.created = _exact_points(depth, _pose(0.01 * self.i))
                if action == "early":
                    self.late = (t, se3.make(np.eye(3), np.array([0.0, 0.002, 0.0])) @ _pose(0.01 * self.i))
            if action == "newmap":
                self.kfs = []
            if action == "loop":  # loop correction: every keyframe moves 5 cm along x
                self.kfs = [(t, se3.make(np.eye(3), np.array([0.05, 0, 0])) @ T) for t, T in self.kfs]
                self.changed = True
            pose = _pose(0.01 * self.i) if state is FakeState.OK else (np.eye(4) if state is FakeState.RECENTLY_LOST else None)
            os.write(1, f"native: frame {self.i} {state.name}\n".encode())  # like C++ std::cout: fd 1
            return FakeResult(state, pose)

        def tracked_map_points(self):
            return np.concatenate([np.arange(60, dtype=np.float32).reshape(20, 3) * 0.1, self.created])

        def map_changed(self):
            c, self.changed = getattr(self, "changed", False), False
            return c

        def save_keyframe_trajectory_tum(self, path):
            Path(path).write_text("\n".join(_tum_line(t, T) for t, T in self.kfs))

        def save_trajectory_tum(self, path):
            assert self.kfs, "the real binding segfaults here"
            Path(path).write_text("\n".join(_tum_line(t, _pose(0.02)) for t in self.ts))

        def shutdown(self):
            self.shut = True

    return types.SimpleNamespace(Slam=FakeSlam, Sensor=types.SimpleNamespace(RGBD=2), TrackingState=FakeState)


@pytest.fixture(scope="module")
def vocab5(tmp_path_factory):
    """A tiny but ORB-SLAM3-acceptable (L=5) vocabulary file."""
    rng = np.random.default_rng(0)
    d = rng.integers(0, 256, (400, 32), dtype=np.uint8)
    voc = V.train_vocabulary(d, k=2, levels=5, seed=0, image_ids=np.arange(400) // 20)
    return V.write_text(voc, tmp_path_factory.mktemp("voc") / "voc5.txt")


def test_lost_and_new_map_with_fake_binding(vocab5, tmp_path):
    S = FakeState
    script = [(S.NOT_INITIALIZED, None), (S.OK, None), (S.OK, "kf"), (S.OK, None), (S.RECENTLY_LOST, None),
              (S.LOST, None), (S.NO_IMAGES_YET, "newmap"), (S.OK, None), (S.OK, "kf"), (S.OK, None)]
    log = tmp_path / "orb.log"
    tr = O.OrbSlam3Tracker(K, OrbConfig(), vocab_path=vocab5, log_path=log, work_dir=tmp_path / "w",
                           binding=make_fake_binding(script))
    frames = [_frame(i) for i in range(len(script))]
    res = [tr.track(f) for f in frames]
    states = [r.state for r in res]
    assert states[0] is TrackingState.INITIALIZING
    assert states[1:4] == [TrackingState.OK] * 3
    assert states[4:7] == [TrackingState.LOST] * 3 and all(r.pose is None for r in res[4:7])
    assert states[7:] == [TrackingState.OK] * 3
    kfs = [kf for r in res for kf in r.new_keyframes]
    assert [kf.kf_id for kf in kfs] == [1, 7]
    assert kfs[0].frame is frames[1] and res[2].new_keyframes == (kfs[0],)  # one frame late
    assert kfs[1].covisible == {}  # new map: keyframes of the old map are not compared
    assert all(r.pose_update is None or not r.pose_update.removed for r in res)  # parked, not removed
    assert tr.map_generation == 1
    traj = tr.final_trajectory()
    # only frames tracked OK in the current map (the old map has its own world frame)
    assert [round(t * 30) for t, _ in traj] == [7, 8, 9]
    tr.close()
    text = log.read_text()
    assert "new map 1 started" in text and "native: frame 4 RECENTLY_LOST" in text


def test_loop_logged_and_recorded_with_fake_binding(vocab5, tmp_path):
    S = FakeState
    script = [(S.OK, None), (S.OK, "kf"), (S.OK, None), (S.OK, "kf"), (S.OK, "loop"), (S.OK, None)]
    log = tmp_path / "orb.log"
    tr = O.OrbSlam3Tracker(K, OrbConfig(), vocab_path=vocab5, log_path=log, binding=make_fake_binding(script),
                           capture_stdout=False)
    res = [tr.track(_frame(i)) for i in range(len(script))]
    ups = [r.pose_update for r in res if r.pose_update is not None and r.pose_update.kind is PoseUpdateKind.LOOP]
    assert len(ups) == 1 and ups[0].frame_index == 4 and sorted(ups[0].poses) == [0, 2]
    tr.close()
    text = log.read_text()
    assert "frame 4: loop: 2 keyframe poses, 0 removed; keyframes 0..2 moved: translation median 5.00 cm, max 5.00 cm" in text
    ev = np.load(tmp_path / "orb_events" / "frame000004.npz")
    assert str(ev["kind"]) == "loop" and ev["ids"].tolist() == [0, 2]
    np.testing.assert_allclose(ev["after"][:, 0, 3] - ev["before"][:, 0, 3], 0.05, atol=1e-6)


def test_covisibility_and_poll_every_with_fake_binding(vocab5, tmp_path):
    S = FakeState
    script = [(S.OK, None), (S.OK, "kf"), (S.OK, None), (S.OK, None), (S.OK, "kf"), (S.OK, None), (S.OK, None)]
    tr = O.OrbSlam3Tracker(K, OrbConfig(poll_every=3), vocab_path=vocab5, log_path=tmp_path / "l.log",
                           binding=make_fake_binding(script), capture_stdout=False)
    frames = [_frame(i) for i in range(len(script))]
    res = [tr.track(f) for f in frames]
    got = {r.frame_index: [kf.kf_id for kf in r.new_keyframes] for r in res if r.new_keyframes}
    assert got == {2: [0], 5: [3]}  # polled on frames 2 and 5 only
    kf3 = res[5].new_keyframes[0]
    assert kf3.frame is frames[3] and kf3.covisible == {0: 1.0}
    tr.close()


def test_early_keyframes_with_fake_binding(vocab5, tmp_path):
    """tracker.orb.keyframe_signal track: the frame that became a keyframe is handed out by its own
    track() at its tracking pose; the export's later pose arrives as a LOCAL_BA update (no second
    keyframe); a keyframe the export never lists is reported removed once a later one is exported."""
    S = FakeState
    script = [(S.OK, None), (S.OK, "early"), (S.OK, None), (S.OK, "early_culled"), (S.OK, None), (S.OK, "early"),
              (S.OK, None), (S.OK, None)]
    log = tmp_path / "orb.log"
    tr = O.OrbSlam3Tracker(K, OrbConfig(keyframe_signal="track"), vocab_path=vocab5, log_path=log,
                           binding=make_fake_binding(script), capture_stdout=False)
    frames = [_frame(i) for i in range(len(script))]
    res = [tr.track(f) for f in frames]
    got = {r.frame_index: [kf.kf_id for kf in r.new_keyframes] for r in res if r.new_keyframes}
    assert got == {1: [1], 3: [3], 5: [5]}  # each at its own frame
    kf1 = res[1].new_keyframes[0]
    assert kf1.frame is frames[1]
    np.testing.assert_allclose(kf1.pose, _pose(0.01))  # the tracking pose
    ba = [r.pose_update for r in res if r.pose_update is not None]
    assert ba[0].frame_index == 2 and ba[0].kind is PoseUpdateKind.LOCAL_BA and sorted(ba[0].poses) == [1]
    np.testing.assert_allclose(ba[0].poses[1][1, 3], 0.002, atol=1e-6)
    assert not any(3 in u.removed for u in ba if u.frame_index < 6)  # pending while nothing later is exported
    assert [u.removed for u in ba if u.removed] == [(3,)] and next(u for u in ba if u.removed).frame_index == 6
    st = tr.stats()
    assert st["early_kf"] == 3 and st["early_kf_refuted"] == 1
    np.testing.assert_allclose(st["early_export_cm_p50"], 0.2, atol=1e-3)
    tr.close()
    assert "early keyframes: 3 handed out at track() return, 1 never exported" in log.read_text()


def test_keyframe_signal_export_keeps_export_path(vocab5, tmp_path):
    S = FakeState
    script = [(S.OK, None), (S.OK, "early"), (S.OK, None), (S.OK, None)]
    tr = O.OrbSlam3Tracker(K, OrbConfig(keyframe_signal="export"), vocab_path=vocab5, log_path=tmp_path / "l.log",
                           binding=make_fake_binding(script), capture_stdout=False)
    res = [tr.track(_frame(i)) for i in range(len(script))]
    got = {r.frame_index: [kf.kf_id for kf in r.new_keyframes] for r in res if r.new_keyframes}
    assert got == {2: [1]}  # when the export lists it
    np.testing.assert_allclose(res[2].new_keyframes[0].pose[1, 3], 0.002, atol=1e-6)  # at the exported pose
    tr.close()


def test_keyframe_signal_counts_points_at_exact_depth():
    rng = np.random.default_rng(0)
    depth = rng.uniform(0.5, 3.0, (48, 64)).astype(np.float32)
    pose = se3.make(se3.exp_so3(np.array([0.1, -0.2, 0.05])), np.array([0.3, -0.1, 0.2]))
    new = _exact_points(depth, pose)
    old = new[::3].astype(np.float64) + rng.normal(0, 0.003, (len(new[::3]), 3))  # tracked from earlier keyframes
    sig = O.KeyframeSignal(K, min_points=50)
    assert sig.created(old, pose, depth) == 0
    assert sig.created(np.concatenate([old, new]), pose, depth) == len(new)
    assert sig.is_keyframe(np.concatenate([old, new]), pose, depth) is False  # the same points again: not new
    assert sig.created(new, None, depth) == 0  # lost frame
    # distortion: ORB-SLAM3 reads the depth at the distorted keypoint, unprojects the undistorted one
    Kd = Intrinsics(585.0, 585.0, 32.0, 24.0, 64, 48, (0.1, -0.05, 0.001, 0.002))
    v, u = np.mgrid[4:44:2, 4:60:2]
    x, y = (u.ravel() + 0.3 - Kd.cx) / Kd.fx, (v.ravel() + 0.6 - Kd.cy) / Kd.fy  # undistorted normalised
    xd, yd = O.distort(Kd, x, y)
    ud, vd = Kd.fx * xd + Kd.cx, Kd.fy * yd + Kd.cy
    z = depth[vd.astype(int), ud.astype(int)].astype(np.float64)
    pts = (np.stack([x * z, y * z, z], axis=1) @ pose[:3, :3].T + pose[:3, 3]).astype(np.float32)
    n = O.KeyframeSignal(Kd).created(pts, pose, depth)
    assert n >= 0.95 * len(pts)  # a few may cross a pixel boundary in float32 round-off
    assert O.KeyframeSignal(K).created(pts, pose, depth) < 0.2 * len(pts)  # wrong model: mostly misses


def test_book_pending_early_keyframes():
    book = O.KeyframeBook(pending_polls=2)
    for i in range(6):
        book.register_frame(i / 30.0, i)
    book.accept_early(1, _pose(0.01))
    u = book.update([], 1)
    assert u.update is None and book.pending == {1: 1}  # not removed while pending
    u = book.update([(1 / 30.0, _pose(0.01))], 2)
    assert [c[0] for c in u.confirmed] == [1] and u.update is None and not book.pending  # same pose: no update
    book.accept_early(3, _pose(0.03))
    u = book.update([(1 / 30.0, _pose(0.01))], 3)
    u = book.update([(1 / 30.0, _pose(0.01))], 4)
    assert u.update is None and book.pending == {3: 2}
    u = book.update([(1 / 30.0, _pose(0.01))], 5)  # pending_polls reached
    assert u.refuted == [3] and u.update is not None and u.update.removed == (3,)


def test_rejects_bad_vocab_before_native_code(tmp_path):
    p = tmp_path / "v.txt"
    p.write_text("10 6 0 0\n")

    def boom(*a, **k):
        raise AssertionError("native constructor must not be reached")

    binding = types.SimpleNamespace(Slam=boom, Sensor=types.SimpleNamespace(RGBD=2), TrackingState=FakeState)
    with pytest.raises(ValueError, match="ends with a newline"):
        O.OrbSlam3Tracker(K, OrbConfig(), vocab_path=p, binding=binding, work_dir=tmp_path / "w")


# ----------------------------------------------------------------------------- worker

class CrashOnTrack:
    """Tracker stand-in whose track() prints a native-looking line and segfaults at frame 2."""

    def __init__(self, how="segv"):
        self.how = how

    def track(self, frame):
        from ngel.types import TrackResult

        if frame.index == 2:
            print("ORB-SLAM3: about to crash", flush=True)
            if self.how == "segv":
                os.kill(os.getpid(), signal.SIGSEGV)
            os._exit(255)  # what C++ exit(-1) looks like
        return TrackResult(frame.index, frame.timestamp, TrackingState.OK, np.eye(4))

    def final_trajectory(self):
        return []

    def close(self):
        pass


def test_worker_serves_tracker_protocol(tmp_path):
    frames = [Frame(i, i / 30.0, np.zeros((4, 4, 3), np.uint8), np.ones((4, 4), np.float32), K, _pose(0.1 * i))
              for i in range(5)]
    with TrackerProcess("ngel.tracking.gt:GTTracker", keyframe_every=2, log_path=tmp_path / "w.log") as tp:
        res = [tp.track(f) for f in frames]
        assert [len(r.new_keyframes) for r in res] == [1, 0, 1, 0, 1]
        assert res[2].new_keyframes[0].frame is frames[2]
        assert len(tp.final_trajectory()) == 5
        assert tp.call("keyframe_every") == 2


@pytest.mark.parametrize("factory,args,needle", [
    ("os:_exit", (3,), "exit code 3"),
    ("ctypes:string_at", (0,), "signal SIGSEGV"),
])
def test_worker_crash_at_startup(tmp_path, factory, args, needle):
    with pytest.raises(TrackerCrashed) as ei:
        TrackerProcess(factory, *args, log_path=tmp_path / "w.log", name="orbslam3")
    msg = str(ei.value)
    assert needle in msg and "start-up" in msg and "\n" not in msg


@pytest.mark.parametrize("how,needle", [("segv", "signal SIGSEGV"), ("exit", "exit code 255")])
def test_worker_crash_during_track(tmp_path, how, needle):
    tp = TrackerProcess(CrashOnTrack, how, log_path=tmp_path / "w.log", name="orbslam3")
    tp.track(_frame(0))
    tp.track(_frame(1))
    t0 = time.time()
    with pytest.raises(TrackerCrashed) as ei:
        tp.track(_frame(2))
    msg = str(ei.value)
    assert needle in msg and "track(frame 2)" in msg and "about to crash" in msg and "\n" not in msg
    assert time.time() - t0 < 30
    with pytest.raises(TrackerCrashed, match="not running"):
        tp.track(_frame(3))
    tp.close()


def test_worker_reraises_python_errors(tmp_path):
    with pytest.raises(ValueError, match="invalid literal"):
        TrackerProcess("builtins:int", "x", log_path=tmp_path / "w.log")


# ----------------------------------------------------------------------------- real ORB-SLAM3

def _read_7scenes(root: Path, n: int):
    import cv2

    intr = Intrinsics(585.0, 585.0, 320.0, 240.0, 640, 480)
    for i in range(n):
        rgb = cv2.imread(str(root / f"frame-{i:06d}.color.jpg"))
        d = cv2.imread(str(root / f"frame-{i:06d}.depth.png"), cv2.IMREAD_UNCHANGED)
        depth = d.astype(np.float32) / 1000.0
        depth[(d == 0) | (d == 65535)] = 0.0
        yield Frame(i, i / 30.0, cv2.cvtColor(rgb, cv2.COLOR_BGR2RGB), depth, intr,
                    np.loadtxt(root / f"frame-{i:06d}.pose.txt"), str(root / f"frame-{i:06d}"))


@pytest.mark.orb
@pytest.mark.shared_data
def test_orbslam3_tracks_7scenes(tmp_path):
    pytest.importorskip("pyorbslam3")
    root = SHARED / "7scenes-redkitchen"
    if not (root / "frame-000059.color.jpg").is_file():
        pytest.skip(f"{root}: 7-Scenes frames not present")
    from bench.vocab_asset import procedural_image

    # small vocabulary from procedural images only (never from the evaluated frames)
    rng = np.random.default_rng(1)
    desc = V.extract_orb([procedural_image(rng) for _ in range(25)])
    vocab = V.write_text(V.train_vocabulary(desc, k=10, levels=5, seed=0), tmp_path / "voc.txt")
    frames = list(_read_7scenes(root, 60))
    log = tmp_path / "orb.log"
    tp = O.make_tracker(vocab, frames[0].intrinsics, OrbConfig(), log_path=log)  # worker process
    assert isinstance(tp, TrackerProcess)
    try:
        res = [tp.track(f) for f in frames]
        traj = tp.final_trajectory()
    finally:
        tp.close()
    n_ok = sum(r.ok for r in res)
    kfs = [kf for r in res for kf in r.new_keyframes]
    assert res[0].ok, "RGB-D initialises on the first frame"
    assert n_ok >= 54, f"only {n_ok}/60 frames tracked; see {log}"
    assert len(kfs) >= 2 and kfs[0].kf_id == 0 and kfs[0].frame is frames[0]
    assert any(kf.covisible for kf in kfs[1:])
    assert len(traj) >= n_ok - 1
    # relative motion agrees with the reference over 60 frames (ORB world = first camera)
    est = {round(t * 30): p for t, p in traj}
    gt_rel = se3.inv(frames[0].gt_pose) @ frames[59].gt_pose
    assert np.linalg.norm(est[59][:3, 3] - gt_rel[:3, 3]) < 0.05
    assert "ORB-SLAM3 ready" in log.read_text()
