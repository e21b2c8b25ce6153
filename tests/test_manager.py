"""Sub-map manager: local map selection re-uses a revisited sub-map; loop closing stages."""
from pathlib import Path

import numpy as np
import pytest
import torch

from ngel.config import MapperConfig
from ngel.geometry import se3
from ngel.mapping.base import MapperContext
from ngel.mapping.manager import SubmapManager
from ngel.mapping.reports import KeyframeReport, LoopStage, PoseUpdateReport, SelectionMethod
from ngel.types import Frame, Intrinsics, Keyframe, PoseUpdate, PoseUpdateKind

K = Intrinsics(40.0, 40.0, 15.5, 11.5, 32, 24)


def _frame(i, pose):
    rng = np.random.default_rng(i)
    rgb = rng.integers(0, 255, (24, 32, 3), dtype=np.uint8)
    depth = np.full((24, 32), 1.5, np.float32)
    return Frame(i, i * 0.1, rgb, depth, K, pose)


def _cfg(**variant):
    cfg = MapperConfig(kind="ngel")
    cfg.octree.voxel_size = 0.1
    cfg.octree.bound = 12.8
    cfg.train.iters_per_keyframe = 2
    cfg.train.rays_per_iter = 64
    cfg.submaps.covis_threshold = 0.3
    for k, v in variant.items():  # typed behaviour switches (the harness's ablations set these)
        setattr(cfg.variant, k, v)
    return cfg


def _pose(x, yaw=0.0):
    return se3.make(se3.exp_so3(np.array([0.0, yaw, 0.0])), np.array([x, 0.0, 0.0]))


@pytest.fixture(autouse=True)
def _threads():
    torch.set_num_threads(1)


def test_lms_reuses_submap_on_revisit():
    m = SubmapManager(_cfg())
    poses = [_pose(0.0), _pose(0.05), _pose(4.0), _pose(4.05), _pose(0.02)]
    reps = [m.add_keyframe(Keyframe(i, _frame(i, p), p)) for i, p in enumerate(poses)]
    assert [r.submap for r in reps] == [0, 0, 1, 1, 0]
    assert [r.new_submap for r in reps] == [True, False, True, False, False]
    assert m.stats().n_submaps == 2
    assert [s[2] for s in m.selection_log] == [SelectionMethod.DEPTH_COVISIBILITY] * 4


def test_no_lms_starts_new_submap_every_n():
    cfg = _cfg(selection="every_n")
    cfg.submaps.new_every = 2
    m = SubmapManager(cfg)
    sids = [m.add_keyframe(Keyframe(i, _frame(i, _pose(0.01 * i)), _pose(0.01 * i))).submap for i in range(5)]
    assert sids == [0, 0, 1, 1, 2]


def test_loop_stage1_moves_submap_with_anchor_and_schedules_finetune():
    stages = []
    m = SubmapManager(_cfg(), MapperContext(loop_hook=lambda stage, upd, mapper: stages.append(stage)))
    p0, p1 = _pose(0.0), _pose(0.05)
    m.add_keyframe(Keyframe(0, _frame(0, p0), p0))
    m.add_keyframe(Keyframe(1, _frame(1, p1), p1))
    before = m.submaps[0].pose
    shift = se3.make(se3.exp_so3(np.array([0, 0.1, 0])), np.array([0.3, 0.0, 0.1]))
    # anchor moves rigidly; keyframe 1 additionally moves by 5 cm relative to the anchor
    upd = PoseUpdate(PoseUpdateKind.LOOP, 10, {0: shift @ p0, 1: shift @ p1 @ se3.make(np.eye(3), np.array([0.05, 0, 0]))})
    rec = m.update_poses(upd)
    np.testing.assert_allclose(m.submaps[0].pose, shift @ before)
    assert isinstance(rec, PoseUpdateReport) and rec.kind is PoseUpdateKind.LOOP and rec.frame == 10
    assert rec.stage1_ms < 50 and rec.ft_submaps == 1 and rec.ft_iters_scheduled > 0
    assert rec.max_rel_change_m == pytest.approx(0.05, abs=1e-6)
    assert m.stats().ft_pending_iters > 0
    m.finish()
    st = m.stats()
    assert st.ft_pending_iters == 0 and st.ft_iters == rec.ft_iters_scheduled
    assert stages == [LoopStage.BEFORE, LoopStage.ADJUSTED, LoopStage.FINETUNED]
    (ev,) = st.loop_events  # the loop log gains the stage-2 fields once fine-tuning ran
    assert ev.stage2_done_at_keyframe == 2 and ev.stage2_s >= 0 and ev.stage2_at_end is True  # finish drained it
    assert list(ev.as_record()) == ["kind", "frame", "stage1_ms", "ft_submaps", "ft_iters_scheduled", "ft_step_iters",
                                    "max_rel_change_m", "submap_moves_m", "ft_submap_ids", "stage2_s",
                                    "stage2_done_at_keyframe", "stage2_at_end"]
    assert ev.ft_submap_ids == (0,) and ev.submap_moves_m == (pytest.approx(0.05, abs=1e-6),)
    assert ev.as_record()["kind"] == "loop"


def test_loop_finetuning_ends_within_the_planned_keyframes():
    """Fine-tuning after a loop runs a step after each new keyframe sized to end it within
    ``submaps.ft_within_keyframes`` keyframes (never less than ``ft_iters_per_step``); with no bound
    it runs ``ft_iters_per_step`` a step and the rest is left to the end-of-run drain."""
    done = {}
    for within in (0, 3):
        cfg = _cfg()
        cfg.train.iters_per_keyframe = 1
        cfg.submaps.ft_iters_per_keyframe = 6
        cfg.submaps.ft_iters_per_step = 2
        cfg.submaps.ft_within_keyframes = within
        m = SubmapManager(cfg)
        poses = [_pose(0.01 * i) for i in range(4)]
        for i, p in enumerate(poses):
            m.add_keyframe(Keyframe(i, _frame(i, p), p))
        bend = se3.make(np.eye(3), np.array([0.0, 0.05, 0.0]))
        rec = m.update_poses(PoseUpdate(PoseUpdateKind.LOOP, 40, {0: poses[0], 3: bend @ poses[3]}))
        assert rec.ft_submaps == 1 and rec.ft_iters_scheduled == 24  # 6 per keyframe of the bent sub-map
        assert rec.ft_step_iters == (2 if within == 0 else 8)  # ceil(24 / 3) keyframes
        fts = []
        for i in range(4, 8):
            p = _pose(0.01 * i)
            fts.append(m.add_keyframe(Keyframe(i, _frame(i, p), p)).ft_iters)
        done[within] = fts, m.stats().ft_pending_iters
        m.finish()
        (ev,) = m.stats().loop_events
        assert ev.stage2_at_end is (within == 0)
    assert done == {0: ([2, 2, 2, 2], 16), 3: ([8, 8, 8, 0], 0)}


def test_a_second_correction_supersedes_the_pending_finetuning():
    """ORB-SLAM3's global BA soon after its loop correction re-requests the same sub-map: it is owed
    one full schedule on its newest poses, not two."""
    cfg = _cfg()
    cfg.submaps.ft_iters_per_keyframe = 5
    m = SubmapManager(cfg)
    poses = [_pose(0.01 * i) for i in range(2)]
    for i, p in enumerate(poses):
        m.add_keyframe(Keyframe(i, _frame(i, p), p))
    bend = se3.make(np.eye(3), np.array([0.0, 0.05, 0.0]))
    assert m.update_poses(PoseUpdate(PoseUpdateKind.LOOP, 20, {0: poses[0], 1: bend @ poses[1]})).ft_iters_scheduled == 10
    assert m.update_poses(PoseUpdate(PoseUpdateKind.LOOP, 22, {0: poses[0], 1: bend @ bend @ poses[1]})).ft_iters_scheduled == 10


def test_no_adjust_keeps_old_poses_and_no_ft_schedules_nothing():
    for variant, moves in (({"adjust": False}, False), ({"finetune": False}, True)):
        m = SubmapManager(_cfg(**variant))
        p0 = _pose(0.0)
        m.add_keyframe(Keyframe(0, _frame(0, p0), p0))
        shift = se3.make(np.eye(3), np.array([0.5, 0.0, 0.0]))
        rec = m.update_poses(PoseUpdate(PoseUpdateKind.LOOP, 5, {0: shift @ p0}))
        assert np.allclose(m.submaps[0].pose, shift @ p0) is moves
        if not moves:  # no-adjust: the run summary's record of a skipped stage 1
            assert rec.as_record() == {"kind": "loop", "frame": 5, "stage1_ms": 0.0, "ft_submaps": 0}
        else:
            assert rec.ft_submaps == 0 and rec.max_rel_change_m == 0.0
        assert m.stats().ft_pending_iters == 0


def test_keyframe_without_depth_is_skipped_and_local_ba_reports_applied():
    m = SubmapManager(_cfg())
    p0 = _pose(0.0)
    blank = Frame(0, 0.0, np.zeros((24, 32, 3), np.uint8), np.zeros((24, 32), np.float32), K, p0)
    r = m.add_keyframe(Keyframe(0, blank, p0))
    assert r == KeyframeReport(skipped="no valid depth") and r.iters == 0 and np.isnan(r.loss_first)
    r = m.add_keyframe(Keyframe(1, _frame(1, p0), p0))
    assert r.skipped is None and r.iters == 2 and r.loss_first == r.losses[0] and r.loss_last == r.losses[-1]
    u = m.update_poses(PoseUpdate(PoseUpdateKind.LOCAL_BA, 3, {1: _pose(0.01), 9: _pose(0.0)}))
    assert u == PoseUpdateReport(PoseUpdateKind.LOCAL_BA, applied=1)
    assert u.as_record() == {"kind": "local_ba", "applied": 1}
    assert m.stats().loop_events == ()  # local BA is not a loop


def test_render_fuses_submaps_and_reports_index():
    m = SubmapManager(_cfg())
    for i, p in enumerate([_pose(0.0), _pose(4.0)]):
        m.add_keyframe(Keyframe(i, _frame(i, p), p))
    r = m.render(_pose(0.0), K)
    assert r.submap_index is not None and r.submap_index.shape == (24, 32)
    assert set(np.unique(r.submap_index)) <= {-1, 0}  # the far sub-map is out of view


@pytest.mark.parametrize("view", [_pose(0.0), _pose(0.6, 0.4), _pose(-0.3, -0.5)])
def test_windowed_render_equals_full_image_render(view):
    """Tracing only the window around a sub-map's projected box gives the same fused view as
    tracing every pixel through every sub-map."""
    m = SubmapManager(_cfg())
    for i, p in enumerate([_pose(0.0), _pose(0.4, 0.3), _pose(4.0)]):
        m.add_keyframe(Keyframe(i, _frame(i, p), p))
    fast = m.render(view, K)
    ids = list(range(len(m.submaps)))
    full = [m.submaps[i].render(view, K) for i in ids]
    from ngel.mapping.views import fuse_renders
    ref = fuse_renders(m.submaps, ids, full, view, K)
    for k in ("depth", "rgb", "acc", "uncertainty"):
        np.testing.assert_allclose(getattr(fast, k), getattr(ref, k), atol=1e-6, err_msg=k)
    np.testing.assert_array_equal(fast.submap_index, ref.submap_index)
    assert m._view_window(2, view, K) is None  # the far sub-map is not traced at all


def test_submap_render_window_and_stride():
    m = SubmapManager(_cfg())
    m.add_keyframe(Keyframe(0, _frame(0, _pose(0.0)), _pose(0.0)))
    sm = m.submaps[0]
    full = sm.render(_pose(0.1), K, stride=2)
    part = sm.render(_pose(0.1), K, stride=2, window=(5, 21, 3, 17))
    rows, cols = slice(2, 9), slice(3, 11)  # pixels 4..16 step 2 (rows), 6..20 step 2 (cols)
    np.testing.assert_allclose(part.depth[rows, cols], full.depth[rows, cols], atol=1e-6)
    outside = np.ones_like(part.depth, bool)
    outside[rows, cols] = False
    assert np.all(part.depth[outside] == 0) and np.all(part.uncertainty[outside] == 0.25)


ORB_LOOP = Path(__file__).parent / "data" / "orbslam3_apartment_loop.npz"


def test_recorded_orbslam3_loop_replayed_through_manager():
    """A loop closure ORB-SLAM3 made on synthetic/apartment (``<log>_events/frame<N>.npz`` of a run:
    keyframe poses as last reported before the loop and as corrected by it) replayed through the
    manager: every 3rd keyframe enters at its pre-loop pose (sub-maps of 10 consecutive ones), then
    the recorded LOOP update. Stage 1 must put every sub-map at its anchor's corrected pose at once,
    and stage 2 must be scheduled for exactly the sub-maps whose keyframes moved relative to their
    anchor by more than the thresholds, and finish."""
    from ngel.mapping.loop_closing import relative_change

    ev = np.load(ORB_LOOP)
    assert str(ev["kind"]) == "loop"
    ids, before, after = ev["ids"].tolist(), ev["before"], ev["after"]
    keep = [k for k in range(len(ids)) if np.isfinite(before[k]).all()][::3]  # every 3rd: a fast test
    ids, before, after = [ids[k] for k in keep], before[keep], after[keep]
    assert len(ids) >= 30
    cfg = _cfg()
    cfg.train.iters_per_keyframe = 1
    cfg.submaps.ft_iters_per_keyframe = 1
    cfg.submaps.covis_source = "tracker"  # the scripted scores below make sub-maps of 10 keyframes
    stages = []
    m = SubmapManager(cfg, MapperContext(loop_hook=lambda stage, upd, mapper: stages.append(stage)))
    chunk = 10
    for k, (i, T) in enumerate(zip(ids, before)):
        cov = {ids[k - 1]: 0.0 if k % chunk == 0 else 0.9} if k else {}
        m.add_keyframe(Keyframe(i, _frame(i, T), T, cov))
    groups = [ids[a:a + chunk] for a in range(0, len(ids), chunk)]
    assert m.stats().n_submaps == len(groups)
    poses_after = dict(zip(ids, after))
    rec = m.update_poses(PoseUpdate(PoseUpdateKind.LOOP, int(ev["frame"]), poses_after))
    assert rec.stage1_ms < 50
    expect_ft, expect_moves = [], []
    for sid, g in enumerate(groups):
        np.testing.assert_allclose(m.submaps[sid].pose, poses_after[g[0]], atol=1e-9)
        A0, A1 = before[ids.index(g[0])], poses_after[g[0]]
        moved = [relative_change(se3.inv(A0) @ before[ids.index(i)], se3.inv(A1) @ poses_after[i]) for i in g]
        expect_moves.append(max(c.trans_m for c in moved))
        if any(c.trans_m > cfg.submaps.ft_threshold_m or c.rot_deg > cfg.submaps.ft_threshold_deg for c in moved):
            expect_ft.append(sid)
    assert rec.ft_submaps == len(expect_ft) > 0  # the recorded loop bends the trajectory inside sub-maps
    assert rec.ft_submap_ids == tuple(expect_ft)
    np.testing.assert_allclose(rec.submap_moves_m, expect_moves, atol=1e-9)
    m.finish()
    assert m.stats().ft_pending_iters == 0 and stages == [LoopStage.BEFORE, LoopStage.ADJUSTED, LoopStage.FINETUNED]


def test_submap_cube_holds_what_its_anchor_sees_beyond_half_the_bound():
    """A wall 9 m ahead with ``bound`` 12.8 m (cube +-6.4 m around the camera before): the
    sub-map's cube is centred on the anchor's view, so the wall is mapped and rendered (the
    apartment's corridor seen through a door rendered black: its points fell outside every cube)."""
    m = SubmapManager(_cfg())
    fr = _frame(0, _pose(0.0))
    fr = Frame(0, 0.0, fr.rgb, np.full((24, 32), 9.0, np.float32), K, fr.gt_pose)
    m.insert_keyframe(Keyframe(0, fr, _pose(0.0)))
    sm = m.submaps[0]
    assert sm.octree.n_voxels > 0
    c = sm.octree.center.numpy()
    assert c[2] > 0 and abs(c[2]) <= 0.25 * sm.octree.side + 1e-6  # the cube still reaches 3.2 m behind the camera
    out = m.render(_pose(0.0), K)
    assert (out.submap_index == 0).mean() > 0.9


def test_finish_runs_the_final_refinement_on_all_keyframes_with_its_lr_decay(monkeypatch):
    cfg = _cfg()
    cfg.train.final_iters, cfg.train.final_lr_end = 3, 0.25
    m = SubmapManager(cfg)
    for i in range(3):
        m.add_keyframe(Keyframe(i, _frame(i, _pose(0.01 * i)), _pose(0.01 * i)))
    calls = []
    train = type(m.submaps[0]).train
    monkeypatch.setattr(type(m.submaps[0]), "train", lambda sm, iters, window_ids=None, n_rays=None, lr_end=1.0, rays=None,
                        exposure="train": calls.append((iters, tuple(window_ids), lr_end, exposure))
                        or train(sm, iters, window_ids, n_rays, lr_end, rays, exposure=exposure))
    n = m.stats().mapping_iters
    m.finish()
    assert calls == [(3, (0, 1, 2), 0.25, "train")] and m.stats().mapping_iters == n + 3


def _feed(m, n=6, kf_every=3, frames=True):
    """Steps as the facade makes them: each frame (``add_frame`` when ``frames``), then, every
    ``kf_every``-th, the same frame as a keyframe. Non-keyframe frames have depth 1.6 m."""
    for i in range(n):
        p = _pose(0.01 * i)
        f = _frame(i, p)
        if i % kf_every:
            f = Frame(i, f.timestamp, f.rgb, np.full((24, 32), 1.6, np.float32), K, p)
        if frames:
            m.add_frame(f, p)
        if i % kf_every == 0:
            m.add_keyframe(Keyframe(i, f, p))


def _frames_cfg(**train):
    cfg = _cfg()
    cfg.train.final_iters = 4
    cfg.train.final_from = "frames"
    cfg.train.frame_pixels = 100
    for k, v in train.items():
        setattr(cfg.train, k, v)
    return cfg


def test_frame_store_is_off_by_default_and_keeps_only_non_keyframes_when_on():
    from ngel.mapping.base import MapperInput
    off = SubmapManager(_cfg())
    assert off.inputs is MapperInput.KEYFRAMES and off.frames is None
    m = SubmapManager(_frames_cfg())
    assert m.inputs is MapperInput.FRAMES
    _feed(m, n=7)
    m.finish()  # commits the last frame (6: a keyframe, not stored)
    assert m.frames is not None
    assert sorted(f.index for f in m.frames.frames) == [1, 2, 4, 5]
    assert [f.ref for f in m.frames.frames] == [0, 0, 3, 3]  # the newest keyframe before each
    assert all(f.depth.numel() == 100 for f in m.frames.frames)
    assert m.memory_bytes() == sum(sm.memory_bytes() for sm in m.submaps)  # the store is not map memory


def test_frame_store_on_leaves_the_online_training_identical_and_without_frames_the_refinement():
    a, b = SubmapManager(_frames_cfg(final_from="keyframes")), SubmapManager(_frames_cfg())
    _feed(a, frames=False)
    _feed(b)
    sa, sb = a.submaps[0], b.submaps[0]
    assert sa.loss_log == sb.loss_log  # the store draws from its own random streams
    c = SubmapManager(_frames_cfg())
    _feed(c, frames=False)  # on, but no frame arrived: the refinement is the keyframes-only one
    a.finish()
    c.finish()
    assert a.submaps[0].loss_log == c.submaps[0].loss_log
    b.finish()
    assert sb.loss_log[:-4] == sa.loss_log[:-4] and sb.loss_log[-4:] != sa.loss_log[-4:]


def test_final_refinement_draws_from_the_stored_frames(monkeypatch):
    m = SubmapManager(_frames_cfg())
    _feed(m)
    assert m.frames is not None
    batches = []
    sample = type(m.frames).sample
    monkeypatch.setattr(type(m.frames), "sample", lambda fs, *a: batches.append(sample(fs, *a)) or batches[-1])
    n = m.stats().mapping_iters
    m.finish()
    assert len(batches) == 4 and m.stats().mapping_iters == n + 4
    depth = torch.cat([bt.depth for bt in batches])
    share = float((depth == np.float32(1.6)).float().mean())  # 4 stored frames of 6 views, equal valid pixels
    assert 0.55 < share < 0.8


def test_stored_frame_moves_with_its_reference_keyframe():
    m = SubmapManager(_frames_cfg())
    _feed(m, n=5)  # keyframes 0, 3; frames 1, 2 refer to 0; frame 4 is pending
    m.finish(finetune=False)
    assert m.frames is not None
    f4 = next(f for f in m.frames.frames if f.index == 4)
    sm = m.submaps[0]
    world = lambda f: sm.pose @ m.frames.pose_in_submap(sm.keyframes, f)  # noqa: E731
    np.testing.assert_allclose(world(f4), _pose(0.04), atol=1e-12)  # GT-like: exact at the tracked pose
    moved = _pose(0.2, 0.1)
    m.update_poses(PoseUpdate(PoseUpdateKind.LOCAL_BA, 5, {3: moved}))
    np.testing.assert_allclose(world(f4), moved @ se3.inv(_pose(0.03)) @ _pose(0.04), atol=1e-12)
    f1 = next(f for f in m.frames.frames if f.index == 1)
    np.testing.assert_allclose(world(f1), _pose(0.01), atol=1e-12)  # keyframe 0 did not move
    m.update_poses(PoseUpdate(PoseUpdateKind.LOCAL_BA, 6, {}, removed=(3,)))
    assert sorted(f.index for f in m.frames.frames) == [1, 2]  # its reference keyframe is gone
