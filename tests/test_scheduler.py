"""Time-budgeted schedule (ngel/mapping/scheduler.py) on a fake clock: the adaptive first block,
pre-emption within one iteration, integration before the next keyframe, newest-first idle work
without starvation, fine-tuning and removal, continuous backfill, records."""
import math

import pytest

from ngel.config import ConfigError, ScheduleConfig
from ngel.mapping.scheduler import Scheduler, WorkKind


class FakeClock:
    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t


def _sched(owed=30, **kw) -> tuple[Scheduler, FakeClock]:
    clock = FakeClock()
    return Scheduler(ScheduleConfig(**kw), owed, clock), clock


def simulate(s: Scheduler, clock: FakeClock, arrivals: list[tuple[float, int]], cost: float, insert: float = 0.02,
             stop_at: float = math.inf):
    """One mapping thread: at every unit boundary every keyframe that has arrived is inserted (taking
    ``insert`` s) before the next unit (one iteration, ``cost`` s) runs; idle until the next arrival when
    there is nothing to do. Returns (waits: arrival -> insertion start per keyframe, units run in order,
    log of ("insert", kf_id) / ("unit", unit) in order)."""
    pending, waits, units, log = list(arrivals), {}, [], []
    while pending or (s.has_work() and clock.t < stop_at):
        if pending and pending[0][0] <= clock.t + 1e-12:
            t_arr, kid = pending.pop(0)
            waits[kid] = clock.t - t_arr
            t0 = clock.t
            clock.t += insert
            s.keyframe_arrived(kid, kid % 2, t0)
            log.append(("insert", kid))
            continue
        unit = s.next_unit()
        if unit is None:
            clock.t = pending[0][0]
            continue
        clock.t += cost
        s.unit_done(unit, cost)
        units.append(unit)
        log.append(("unit", unit))
    return waits, units, log


def test_first_block_adapts_to_measured_cost_and_interval():
    s, clock = _sched(integrate_iters=2, first_block_max=10, busy_fraction=0.8)
    assert s.first_block() == 2  # nothing measured yet: the integration iterations only
    simulate(s, clock, [(0.5 * i, i) for i in range(4)], cost=0.1, insert=0.02)
    assert s.first_block() == math.floor((0.8 * 0.5 - 0.02) / 0.1)  # 3
    s2, c2 = _sched(integrate_iters=2, first_block_max=10)
    simulate(s2, c2, [(0.5 * i, i) for i in range(4)], cost=0.01, insert=0.02)
    assert s2.first_block() == 10  # capped
    s3, c3 = _sched(integrate_iters=2, first_block_max=10)
    simulate(s3, c3, [(0.5 * i, i) for i in range(4)], cost=0.4, insert=0.02)
    assert s3.first_block() == 2  # never below the integration iterations
    assert [r.first_block for r in s.records()][:1] == [2] and s.records()[-1].first_block == 3


@pytest.mark.parametrize("cost", [0.03, 0.07, 0.16])
def test_a_new_keyframe_waits_at_most_one_iteration_and_is_served_first(cost):
    s, clock = _sched(integrate_iters=2)
    arrivals = [(0.4137 * i + 0.013, i) for i in range(25)]  # off the unit grid: arrivals land inside units
    waits, units, log = simulate(s, clock, arrivals, cost=cost, stop_at=0.4137 * 25)
    assert max(waits.values()) <= cost + 1e-9  # inserted at the end of the unit it arrived in
    assert max(waits.values()) > 0.5 * cost  # (the arrivals did land inside units)
    for (what, kid), nxt in zip(log, log[1:]):  # the unit after each insertion serves the new keyframe
        if what == "insert":
            assert nxt[1].kf_id == kid and nxt[1].kind is WorkKind.FIRST
    assert any(u.kind is WorkKind.BACKFILL for u in units)  # (old work was running when they arrived)


def test_every_keyframe_is_integrated_before_the_next_when_its_first_block_fits():
    s, clock = _sched(integrate_iters=3)
    simulate(s, clock, [(0.5 * i, i) for i in range(20)], cost=0.12, stop_at=10.0)
    recs = s.records()
    assert len(recs) == 20
    for r in recs[:-1]:
        assert r.integrated_s <= r.next_arrival_s and r.iters_before_next >= 3
        assert r.inserted_s - r.arrival_s == pytest.approx(0.02)
    # the iterations a keyframe receives before the next follow its (adaptive) first block and the idle time
    assert all(r.iters_before_next >= r.first_block for r in recs[:-1])


def test_integration_units_are_each_keyframes_first_own_iterations_and_only_those():
    # overload (0.2 s units, 3 integration iterations, 0.5 s apart in pairs): some keyframes are
    # integrated late, as backfill units; still exactly their first integrate_iters units are integration
    arrivals = sorted([(0.5 * i, 2 * i) for i in range(12)] + [(0.5 * i + 0.01, 2 * i + 1) for i in range(12)])
    s, clock = _sched(owed=6, integrate_iters=3, age_every=2)
    _, units, _ = simulate(s, clock, arrivals, cost=0.2)
    per_kf: dict[int, list] = {}
    for u in units:
        per_kf.setdefault(u.kf_id, []).append(u)
    assert len(per_kf) == 24 and all(len(us) == 6 for us in per_kf.values())  # (run drained)
    for us in per_kf.values():
        assert [u.integrate for u in us] == [True] * 3 + [False] * 3
    assert any(u.integrate and u.kind is WorkKind.BACKFILL for u in units)  # late integration stays integration
    assert any(u.integrate and u.kind is WorkKind.FIRST for u in units)


def test_integration_misses_are_recorded_when_the_budget_cannot_fit():
    s, clock = _sched(integrate_iters=3)
    simulate(s, clock, [(0.5 * i, i) for i in range(10)], cost=0.3, stop_at=5.0)
    recs = s.records()
    assert sum(r.integrated_s <= r.next_arrival_s for r in recs[:-1]) == 0  # 3 x 0.3 s > 0.5 s
    assert all(r.iters_before_next <= 2 for r in recs[:-1])


def test_idle_work_is_newest_first_and_ageing_prevents_starvation():
    arrivals = [(0.5 * i, i) for i in range(30)]
    s, clock = _sched(integrate_iters=2, first_block_max=3, age_every=4)
    _, units, _ = simulate(s, clock, arrivals, cost=0.1, stop_at=15.0)
    recs = {r.kf_id: r for r in s.records()}
    assert all(recs[k].backfill_iters >= 1 for k in range(8))  # the oldest keyframes were backfilled
    idle = [u for u in units if u.kind in (WorkKind.REST, WorkKind.BACKFILL)]
    assert sum(u.kind is WorkKind.REST for u in idle) > len(idle) / 2  # mostly the newest keyframe's schedule
    # without ageing (newest first only) the oldest keyframes starve: the same test fails
    s2, c2 = _sched(integrate_iters=2, first_block_max=3, age_every=10**9)
    simulate(s2, c2, arrivals, cost=0.1, stop_at=15.0)
    assert all(r.backfill_iters == 0 for r in s2.records()[:8])


def test_integration_tier_does_not_starve_under_overload():
    # integration needs 3 x 0.2 s per 0.5 s interval plus bursts of two keyframes: more than fits
    arrivals = sorted([(0.5 * i, 2 * i) for i in range(30)] + [(0.5 * i + 0.01, 2 * i + 1) for i in range(30)])
    s, clock = _sched(integrate_iters=3, age_every=2)
    simulate(s, clock, arrivals, cost=0.2, stop_at=15.0)
    recs = {r.kf_id: r for r in s.records()}
    assert all(recs[k].iters >= 1 for k in range(10))  # the oldest got iterations while arrivals went on
    s2, c2 = _sched(integrate_iters=3, age_every=10**9)
    simulate(s2, c2, arrivals, cost=0.2, stop_at=15.0)
    assert sum(r.iters == 0 for r in s2.records()[:30]) > 0  # pure newest-first starves some


def test_drain_completes_every_owed_schedule():
    s, clock = _sched(owed=12, integrate_iters=2)
    simulate(s, clock, [(0.5 * i, i) for i in range(6)], cost=0.1)
    assert not s.has_work() and s.next_unit() is None
    assert [r.iters for r in s.records()] == [12] * 6
    assert s.iters[WorkKind.FIRST] + s.iters[WorkKind.REST] + s.iters[WorkKind.BACKFILL] == 72
    assert s.iters[WorkKind.BACKFILL] == sum(r.backfill_iters for r in s.records()) > 0


def test_finetuning_is_idle_work_dated_by_its_request():
    s, clock = _sched(owed=10, integrate_iters=2, first_block_max=2)
    simulate(s, clock, [(0.0, 0), (0.3, 1)], cost=0.1, stop_at=0.6)
    s.finetune_pending(3)
    u = s.next_unit()
    assert u.kind is WorkKind.FINETUNE and u.kf_id is None  # newer than every keyframe's remaining schedule
    s.unit_done(u, 0.1)
    clock.t += 1.0
    s.keyframe_arrived(2, 0, clock.t)
    assert s.next_unit().kf_id == 2  # a new keyframe goes first
    s.finetune_pending(0)
    assert all(s.next_unit().kind is not WorkKind.FINETUNE for _ in range(3))


def test_removed_keyframes_get_no_more_work_but_keep_their_record():
    s, clock = _sched(owed=5, integrate_iters=1)
    s.keyframe_arrived(0, 0, 0.0)
    s.keyframe_arrived(1, 0, 0.0)
    s.keyframe_removed(1)
    units = []
    while (u := s.next_unit()) is not None:
        units.append(u)
        s.unit_done(u, 0.1)
    assert {u.kf_id for u in units} == {0} and len(units) == 5
    assert [r.kf_id for r in s.records()] == [0, 1] and s.records()[1].iters == 0


def test_continuous_backfill_trains_the_least_trained_keyframe_when_nothing_is_owed():
    s, clock = _sched(owed=2, integrate_iters=1, backfill="continuous")
    for k in range(3):
        clock.t = float(k)
        s.keyframe_arrived(k, 0, clock.t)
    for _ in range(6):
        s.unit_done(s.next_unit(), 0.1)
    assert s.next_unit(extra=False) is None and s.has_work()
    extra = []
    for _ in range(4):
        u = s.next_unit()
        extra.append((u.kind, u.kf_id))
        s.unit_done(u, 0.1)
    assert extra == [(WorkKind.REST, 2), (WorkKind.BACKFILL, 1), (WorkKind.BACKFILL, 0), (WorkKind.REST, 2)]
    s2, _ = _sched(owed=2, integrate_iters=1, backfill="off")
    s2.keyframe_arrived(0, 0, 0.0)
    s2.unit_done(s2.next_unit(), 0.1)
    assert s2.next_unit() is None  # off: the integration iterations only


def test_integrate_iters_above_the_schedule_is_a_config_error():
    with pytest.raises(ConfigError, match="integrate_iters"):
        _sched(owed=2, integrate_iters=3)
