"""Loop closing: relative-change thresholds, stage 1 (anchors take their keyframe's pose), keyframe
moves and their anchor-relative changes, the fine-tuning schedule (oldest first, pieces of
FT_CHUNK, per-call budget) and the stage bookkeeping of LoopClosing (hooks, log, stage-2 time)."""
from types import SimpleNamespace

import numpy as np

from ngel.config import SubmapConfig, VariantConfig
from ngel.geometry import se3
from ngel.mapping.loop_closing import (FT_CHUNK, FinetuneSchedule, LoopClosing, adjust_submaps, move_keyframes,
                                       needs_finetune, relative_change)
from ngel.mapping.reports import LoopStage
from ngel.types import PoseUpdate, PoseUpdateKind


def _T(x=0.0, yaw_deg=0.0):
    return se3.make(se3.exp_so3(np.array([0.0, np.radians(yaw_deg), 0.0])), np.array([x, 0.0, 0.0]))


class _Kf:
    def __init__(self, rel):
        self.rel = rel


class _Store(dict):
    def points(self, kf_id, max_points):
        return np.full((1, 3), float(kf_id))  # one point per keyframe, tagged with its id


class _FakeSubmap:
    """Pose + anchor-relative keyframe poses, like the sub-map state; records octree growths."""

    octree_cfg = SimpleNamespace(max_points_per_frame=0)

    def __init__(self, pose, kfs):
        self.pose = pose
        self.keyframes = _Store({k: _Kf(se3.inv(pose) @ T) for k, T in kfs.items()})
        self.grown = []
        self.growths = []

    def set_keyframe_pose(self, kf_id, pose_world, grow=True):
        self.keyframes[kf_id].rel = se3.inv(self.pose) @ pose_world
        self.grown.append((kf_id, grow))
        return 0

    def grow(self, points_sub):
        self.growths.append(points_sub[:, 0].tolist())
        return 0


def test_relative_change_and_threshold():
    c = relative_change(_T(0.0), _T(0.02, 1.0))
    assert abs(c.trans_m - 0.02) < 1e-12 and abs(c.rot_deg - 1.0) < 1e-9
    assert needs_finetune([c], 0.01, 5.0) and needs_finetune([c], 0.05, 0.5) and not needs_finetune([c], 0.05, 5.0)


def test_stage1_moves_anchors_and_keyframes_report_relative_change():
    a, b = _FakeSubmap(_T(0.0), {0: _T(0.0), 1: _T(0.1)}), _FakeSubmap(_T(1.0), {2: _T(1.0), 3: _T(1.1)})
    subs, anchors, kf_submap = [a, b], [0, 2], {0: 0, 1: 0, 2: 1, 3: 1}
    poses = {0: _T(0.05), 1: _T(0.15), 2: _T(1.0), 3: _T(1.13)}  # a moves rigidly, b's keyframe 3 moves inside it
    adjust_submaps(subs, anchors, poses)
    np.testing.assert_allclose(a.pose, _T(0.05))
    ch = move_keyframes(subs, kf_submap, {**poses, 7: _T()}, grow=True)  # keyframe 7 is in no sub-map
    assert sorted(ch) == [0, 1] and max(c.trans_m for c in ch[0]) < 1e-12
    assert abs(max(c.trans_m for c in ch[1]) - 0.03) < 1e-12 and b.grown == [(2, False), (3, False)]
    assert a.growths == [[0.0, 1.0]] and b.growths == [[2.0, 3.0]]  # one growth per sub-map, all its moved keyframes


def test_schedule_serves_oldest_first_in_chunks_within_budget():
    s = FinetuneSchedule()
    s.request(3, 25)
    s.request(1, 5)
    s.request(3, 5)  # supersedes the pending request (its remainder is larger), keeps its place
    assert s.pending == {3: 25, 1: 5} and s.plan(4) == 8 and s.step(2) == 8 and s.step(9) == 9 and s.step(0) == 0
    calls = []
    assert s.run(22, lambda sid, n: calls.append((sid, n))) == 22
    assert calls == [(3, FT_CHUNK), (3, FT_CHUNK), (3, 2)] and s.n_pending == 8
    s.request(3, 7)  # a new correction: the larger of the remainder (3) and the new request
    assert s.pending == {3: 7, 1: 5} and s.plan(0) == 0 and s.step(2) == 2
    calls.clear()
    assert s.run(10**9, lambda sid, n: calls.append((sid, n))) == 12
    assert calls == [(3, 7), (1, 5)] and not s.pending and s.iters_done == 34


def test_loop_closing_stages_hooks_and_log():
    seen = []
    lc = LoopClosing(SubmapConfig(ft_iters_per_keyframe=4), VariantConfig(), lambda st, up, owner: seen.append((st, owner)),
                     owner="mapper")
    a = _FakeSubmap(_T(0.0), {0: _T(0.0), 1: _T(0.1)})
    rec = lc.loop([a], [0], {0: 0, 1: 0}, PoseUpdate(PoseUpdateKind.LOOP, 30, {0: _T(0.0), 1: _T(0.2)}))
    assert rec.ft_submaps == 1 and rec.ft_iters_scheduled == 8 and abs(rec.max_rel_change_m - 0.1) < 1e-12
    assert seen == [(LoopStage.BEFORE, "mapper"), (LoopStage.ADJUSTED, "mapper")] and lc.log == [rec]
    assert lc.finetune(5, lambda sid, n: None, n_keyframes=7) == 5 and lc.log[-1].stage2_s is None
    assert lc.finetune(5, lambda sid, n: None, n_keyframes=9) == 3
    assert lc.log[-1].stage2_done_at_keyframe == 9 and lc.log[-1].stage2_s >= 0 and seen[-1] == (LoopStage.FINETUNED, "mapper")
    assert lc.log[-1].stage2_at_end is False  # finished by a step during the run, not the end-of-run drain
    ba = lc.local_ba([a], [0], {0: 0, 1: 0}, PoseUpdate(PoseUpdateKind.LOCAL_BA, 31, {1: _T(0.21), 5: _T()}))
    assert ba.applied == 1 and a.grown[-1] == (1, False) and len(lc.log) == 1  # local BA: no log entry, no growth
    off = LoopClosing(SubmapConfig(), VariantConfig(adjust=False), None, owner=None)
    rec = off.loop([a], [0], {0: 0}, PoseUpdate(PoseUpdateKind.LOOP, 40, {0: _T(9.0)}))
    assert rec.stage1_ms == 0.0 and rec.ft_submaps == 0 and not np.allclose(a.pose, _T(9.0))
