"""Time-budgeted mapper (ngel/mapping/budgeted.py): insertion without training, one iteration per
unit on a window holding the unit's keyframe, fine-tuning as idle work, finish stop / drain, the
schedule choice (auto / fixed / budgeted), stats and records; lock-step stays the fixed manager."""
import numpy as np
import pytest
import torch

from ngel.config import ConfigError, MapperConfig
from ngel.geometry import se3
from ngel.mapping.base import BackgroundWork, MapperContext
from ngel.mapping.budgeted import BudgetedMapper, with_schedule
from ngel.mapping.manager import SubmapManager
from ngel.mapping.scheduler import WorkKind
from ngel.registry import MAPPERS
from ngel.types import Frame, Intrinsics, Keyframe, PoseUpdate, PoseUpdateKind

K = Intrinsics(40.0, 40.0, 15.5, 11.5, 32, 24)


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t


def _kf(i: int, x: float = 0.0) -> Keyframe:
    rng = np.random.default_rng(i)
    pose = se3.make(np.eye(3), np.array([x, 0.0, 0.0]))
    frame = Frame(i, i * 0.1, rng.integers(0, 255, (24, 32, 3), dtype=np.uint8), np.full((24, 32), 1.5, np.float32), K,
                  pose)
    return Keyframe(i, frame, pose)


def _cfg(**schedule) -> MapperConfig:
    cfg = MapperConfig(kind="ngel")
    cfg.octree.voxel_size, cfg.octree.bound = 0.1, 12.8
    cfg.train.iters_per_keyframe, cfg.train.rays_per_iter, cfg.train.window = 4, 64, 2
    for k, v in {"integrate_iters": 2, "rays_per_iter": 32, **schedule}.items():
        setattr(cfg.schedule, k, v)
    return cfg


@pytest.fixture(autouse=True)
def _threads():
    torch.set_num_threads(1)


def _mapper(**schedule) -> tuple[BudgetedMapper, FakeClock]:
    clock = FakeClock()
    cfg = _cfg(**schedule)
    m = with_schedule(SubmapManager(cfg), cfg, MapperContext(clock=clock))
    assert isinstance(m, BudgetedMapper) and isinstance(m, BackgroundWork)
    return m, clock


def test_add_keyframe_inserts_without_training_and_units_train_one_iteration_on_its_window():
    m, clock = _mapper()
    rep = m.add_keyframe(_kf(0))
    assert rep.scheduled and rep.submap == 0 and rep.iters == 0 and m.manager.submaps[0].n_iters == 0
    assert m.manager.submaps[0].octree.n_voxels > 0  # inserted (octree growth) at arrival
    clock.t = 0.5
    m.add_keyframe(_kf(1, 0.02))
    seen = []
    orig = m.manager.submaps[0].train

    def spy(iters, window_ids=None, n_rays=None):
        seen.append((iters, tuple(window_ids), n_rays))
        return orig(iters, window_ids=window_ids, n_rays=n_rays)

    m.manager.submaps[0].train = spy
    rep = m.work()
    assert rep.kind == WorkKind.FIRST and rep.kf_id == 1 and rep.iters == 1 and np.isfinite(rep.loss)
    m.work()
    assert seen == [(1, (1,), 32)] * 2  # integration iterations: schedule.rays_per_iter rays of the keyframe alone
    seen.clear()
    while m.work() is not None:
        pass
    assert seen[:2] == [(1, (0,), 32)] * 2  # then kf 0's integration (tier 0 before the rest of kf 1's schedule)
    assert set(seen[2:]) == {(1, (1, 0), 32), (1, (0, 1), 32)}  # the rest: the unit's keyframe last + window - 1 others
    recs = {r.kf_id: r for r in m.stats().schedule}
    assert recs[0].iters == recs[1].iters == 4 and len(m.own_losses[1]) == 4
    st = m.stats()
    assert st.mapping_iters == 8 and st.sched_first_iters + st.sched_rest_iters + st.sched_backfill_iters == 8
    assert st.sched_iters_per_kf == 4.0 and "sched_backfill_iters" in st.scalars() and "schedule" not in st.scalars()


def test_integrated_before_the_next_keyframe_reached_the_mapper():
    """kf 0 is integrated only after kf 1 reached the mapper (no unit ran in between): 1 of 2."""
    m, clock = _mapper(backfill="off")
    m.add_keyframe(_kf(0))
    clock.t = 0.5
    m.add_keyframe(_kf(1, 0.02))
    clock.t = 0.6
    while m.work() is not None:
        pass
    recs = {r.kf_id: r for r in m.stats().schedule}
    assert recs[0].integrated_s == 0.6 > recs[0].next_arrival_s == 0.5
    assert m.stats().sched_integrated_before_next_arrival == 0.5
    assert m.stats().scalars()["sched_integrated_before_next_arrival"] == 0.5


def test_keyframe_without_depth_is_skipped_and_not_scheduled():
    m, _ = _mapper()
    kf = _kf(0)
    kf = Keyframe(0, Frame(0, 0.0, kf.frame.rgb, np.zeros((24, 32), np.float32), K, kf.pose), kf.pose)
    rep = m.add_keyframe(kf)
    assert rep.skipped and not rep.scheduled and not m.has_work()


def _loop_after_three_keyframes(m: BudgetedMapper, clock: FakeClock) -> None:
    """Three keyframes mapped to the end of their schedule, then a loop that moves keyframe 2 by 20 cm."""
    for i in range(3):
        clock.t = 0.5 * i
        m.add_keyframe(_kf(i, 0.01 * i))
    while m.work() is not None:
        pass
    moved = {i: se3.make(np.eye(3), np.array([0.01 * i + (0.2 if i == 2 else 0.0), 0.0, 0.0])) for i in range(3)}
    m.update_poses(PoseUpdate(PoseUpdateKind.LOOP, 30, moved))


def test_loop_finetuning_runs_as_idle_units_and_finish_stop_leaves_it_pending():
    m, clock = _mapper(finish="stop", backfill="off")
    _loop_after_three_keyframes(m, clock)
    pending = m.manager.loop_closing.schedule.pending[0]
    assert pending > 0 and m.has_work()
    seen, orig = [], m.manager.submaps[0].train
    m.manager.submaps[0].train = lambda iters, window_ids=None, n_rays=None: (
        seen.append((iters, tuple(window_ids), n_rays)) or orig(iters, window_ids=window_ids, n_rays=n_rays))
    rep = m.work()
    assert rep.kind == WorkKind.FINETUNE and rep.kf_id is None and rep.iters == 1
    assert seen == [(1, (0, 1, 2), 32)]  # all keyframes of the moved sub-map, schedule.rays_per_iter rays
    assert m.manager.loop_closing.schedule.pending[0] == pending - 1
    m.finish()
    assert m.manager.loop_closing.schedule.pending == {0: pending - 1}  # stop: left undone


@pytest.mark.parametrize("in_run", [True, False])
def test_loop_log_says_whether_finetuning_finished_during_the_run_or_in_the_drain(in_run):
    m, clock = _mapper(finish="drain", backfill="off")
    _loop_after_three_keyframes(m, clock)
    while in_run and m.manager.loop_closing.schedule.pending:
        m.work()
    m.finish()
    (ev,) = m.manager.loop_closing.log
    assert ev.stage2_done_at_keyframe == 3 and ev.stage2_at_end is (not in_run)


def test_finish_stop_still_integrates_the_last_keyframe_only():
    m, clock = _mapper(finish="stop", backfill="off", first_block_max=2)
    for i in range(3):
        clock.t = 0.5 * i
        m.add_keyframe(_kf(i, 0.01 * i))
    m.work()  # one integration iteration of the newest (2): not integrated yet
    m.finish()
    recs = {r.kf_id: r for r in m.stats().schedule}
    assert recs[2].iters == 2 and np.isfinite(recs[2].integrated_s)  # integrate_iters = 2: completed
    assert recs[0].iters == 0 and recs[1].iters == 0 and np.isnan(recs[0].integrated_s)  # the rest left undone


def test_finish_drain_runs_the_owed_schedule():
    m, clock = _mapper(finish="drain")
    for i in range(3):
        clock.t = 0.5 * i
        m.add_keyframe(_kf(i, 0.01 * i))
    m.finish()
    assert [r.iters for r in m.stats().schedule] == [4, 4, 4] and not m.has_work()


def test_removed_keyframe_leaves_the_schedule():
    m, _ = _mapper()
    m.add_keyframe(_kf(0))
    m.add_keyframe(_kf(1, 0.01))
    m.update_poses(PoseUpdate(PoseUpdateKind.LOCAL_BA, 3, {}, removed=(1,)))
    ids = set()
    while (rep := m.work()) is not None:
        ids.add(rep.kf_id)
    assert ids == {0}


def test_schedule_choice():
    cfg = _cfg()
    assert isinstance(with_schedule(SubmapManager(cfg), cfg, MapperContext()), SubmapManager)  # lock-step: fixed
    cfg.schedule.kind = "fixed"
    assert not isinstance(with_schedule(SubmapManager(cfg), cfg, MapperContext(clock=FakeClock())), BudgetedMapper)
    cfg.schedule.kind = "budgeted"
    with pytest.raises(ConfigError, match="needs the real-time clock"):
        with_schedule(SubmapManager(cfg), cfg, MapperContext())
    cfg.schedule.kind = "auto"
    assert isinstance(MAPPERS.build(cfg, MapperContext(clock=FakeClock())), BudgetedMapper)
    cfg.kind = "octree"
    assert isinstance(MAPPERS.build(cfg, MapperContext(clock=FakeClock())), BudgetedMapper)
    assert not isinstance(MAPPERS.build(cfg, MapperContext()), BudgetedMapper)


def test_the_mapping_thread_runs_torch_with_schedule_threads_and_the_caller_keeps_its_own():
    import threading

    m, clock = _mapper(threads=1)
    seen = {}

    def mapping_thread():
        m.add_keyframe(_kf(0))
        m.work()
        seen["mapping"] = torch.get_num_threads()

    torch.set_num_threads(2)
    t = threading.Thread(target=mapping_thread)
    t.start()
    t.join()
    assert seen["mapping"] == 1 and torch.get_num_threads() == 2  # torch's thread count is per thread
    m.cfg.schedule.finish = "drain"
    m.finish()  # drains on the caller's thread, which gets its threads back
    assert torch.get_num_threads() == 2
    m2, _ = _mapper(threads=0)
    m2.add_keyframe(_kf(0))
    assert torch.get_num_threads() == 2  # 0: as is


def test_the_mapping_thread_gets_schedule_nice_above_the_process_and_the_builder_keeps_its_priority():
    import os
    import threading

    m, _ = _mapper(nice=5, nice_for="all")
    base = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())
    seen = {}

    def mapping_thread():
        m.add_keyframe(_kf(0))
        seen["nice"] = os.getpriority(os.PRIO_PROCESS, threading.get_native_id())

    t = threading.Thread(target=mapping_thread)
    t.start()
    t.join()
    assert seen["nice"] == min(19, base + 5)
    m.add_keyframe(_kf(1, 0.01))  # the thread that built the mapper (the caller's) is never reniced
    assert os.getpriority(os.PRIO_PROCESS, threading.get_native_id()) == base


@pytest.mark.parametrize("nice_for,privileged", [("background", True), ("background", False), ("all", True)])
def test_insertion_and_integration_run_at_the_base_niceness_other_units_at_plus_nice(nice_for, privileged, monkeypatch):
    """nice_for=background: insertion and integration units at the thread's own niceness, every other
    unit at +nice (where the OS refuses to lower it again, the thread stays at +nice); all: +nice always."""
    import os
    import threading

    set_prio = os.setpriority

    def unprivileged(which, who, value):  # as the kernel answers a thread without CAP_SYS_NICE
        if value < os.getpriority(which, who):
            raise PermissionError(1, "Operation not permitted")
        set_prio(which, who, value)

    if not privileged:
        monkeypatch.setattr(os, "setpriority", unprivileged)
    m, _ = _mapper(nice=7, nice_for=nice_for, backfill="owed")
    seen: list[tuple[str, bool, int]] = []
    prio = lambda: os.getpriority(os.PRIO_PROCESS, threading.get_native_id())  # noqa: E731

    def mapping_thread():
        seen.append(("base", False, prio()))
        m.add_keyframe(_kf(0))
        seen.append(("insert", False, prio()))
        while (unit := m.sched.next_unit()) is not None:
            m.work()
            seen.append((unit.kind.value, unit.integrate, prio()))
        m.add_keyframe(_kf(1, 0.01))
        seen.append(("insert", False, prio()))

    t = threading.Thread(target=mapping_thread)
    t.start()
    t.join()
    base, raised = seen[0][2], min(19, seen[0][2] + 7)
    kinds = [(k, integ) for k, integ, _ in seen[1:]]
    assert ("first", True) in kinds and any(not integ for k, integ in kinds if k != "insert")
    background_seen = False
    for kind, integrate, nice in seen[1:]:
        background = kind != "insert" and not integrate
        background_seen |= background
        if nice_for == "all" or background:
            assert nice == raised, (kind, integrate)
        elif privileged or not background_seen:
            assert nice == base, (kind, integrate)
        else:  # unprivileged: left raised after the first background unit (no refusal if already at 19)
            assert nice == raised and (raised == base or not m.can_lower_nice)
    assert seen[-1][0] == "insert" and seen[-1][2] == (raised if nice_for == "all" or not privileged else base)


def test_frames_reach_the_managers_frame_store_in_real_time_replay():
    from ngel.mapping.base import MapperInput
    m, _ = _mapper()
    assert m.inputs is MapperInput.KEYFRAMES and m.manager.frames is None
    clock = FakeClock()
    cfg = _cfg()
    cfg.train.final_from, cfg.train.final_iters, cfg.train.frame_pixels = "frames", 2, 50
    b = with_schedule(SubmapManager(cfg), cfg, MapperContext(clock=clock))
    assert isinstance(b, BudgetedMapper) and b.inputs is MapperInput.FRAMES
    for i in range(3):
        kf = _kf(i, 0.01 * i)
        b.add_frame(kf.frame, kf.pose)
        if i == 0:
            b.add_keyframe(kf)
    b.finish()
    assert b.manager.frames is not None and [f.index for f in b.manager.frames.frames] == [1, 2]
