import math
import time

import numpy as np
import pytest

from bench.replay import FakeClock, FrameOutcome, Replay, schedule


def _consumer(clock: FakeClock, cost: float):
    seen = []

    def consume(pos: int) -> FrameOutcome:
        seen.append(pos)
        clock.advance(cost)
        return FrameOutcome("ok", pos % 4 == 0)

    return consume, seen


@pytest.mark.parametrize("cost", [0.05, 0.1, 0.25, 0.31])
def test_realtime_drops_and_latency_match_analytic(cost):
    n, period = 50, 0.1
    clock = FakeClock()
    rp = Replay(np.arange(n) * period, rate_hz=10.0, mode="realtime", clock=clock)
    consume, seen = _consumer(clock, cost)
    tms = rp.run(consume)
    # a frame is processed iff it arrives when the consumer is idle: every ceil(cost/period)-th frame
    # (a frame arriving exactly when the previous one ends is not dropped)
    step = max(1, math.ceil(round(cost / period, 9)))
    expected = list(range(0, n, step))
    assert seen == expected
    assert sum(t.dropped for t in tms) == n - len(expected)
    for t in tms:
        if not t.dropped:
            assert t.start_s == pytest.approx(t.scheduled_s)
            assert t.end_s - t.scheduled_s == pytest.approx(cost)


def test_realtime_speed_scales_simulated_cost():
    clock = FakeClock()
    # half speed: 0.15 s of wall compute is 0.075 s of simulated time -> no drops at 10 Hz
    rp = Replay(np.arange(20) * 0.1, mode="realtime", speed=0.5, clock=clock)
    consume, seen = _consumer(clock, 0.15)
    tms = rp.run(consume)
    assert not any(t.dropped for t in tms)
    assert all(t.end_s - t.start_s == pytest.approx(0.075) for t in tms)


def test_lockstep_processes_every_frame_and_queues():
    clock = FakeClock()
    rp = Replay(np.arange(10) * 0.1, mode="lockstep", clock=clock)
    consume, seen = _consumer(clock, 0.25)
    tms = rp.run(consume)
    assert seen == list(range(10))
    # start = max(release, previous end): the backlog grows by 0.15 s per frame
    for k, t in enumerate(tms):
        assert t.start_s == pytest.approx(max(0.1 * k, 0.25 * k))
        assert t.end_s == pytest.approx(t.start_s + 0.25)


def test_schedule_resamples_30hz_to_10hz_grid():
    ts = np.arange(31) / 30.0
    plan = schedule(ts, 10.0, resample=True)
    assert [p for p, _ in plan] == list(range(0, 31, 3))
    assert [s for _, s in plan] == pytest.approx([k / 10 for k in range(11)])
    plan = schedule(ts, 10.0, resample=False)
    assert len(plan) == 31 and plan[5][1] == pytest.approx(0.5)


def test_schedule_never_repeats_a_frame_for_slow_sequences():
    ts = np.arange(5) * 0.25  # 4 Hz source
    plan = schedule(ts, 10.0, resample=True)
    pos = [p for p, _ in plan]
    assert pos == sorted(set(pos)) == list(range(5))


def test_latency_csv_rows():
    clock = FakeClock()
    rp = Replay(np.arange(4) * 0.1, mode="realtime", clock=clock)
    consume, _ = _consumer(clock, 0.15)
    rows = [t.csv(t.position) for t in rp.run(consume)]
    assert rows[0] == "0,0.000000,0.000000,0.150000,ok,1,0"
    assert rows[1] == "1,0.100000,,,dropped,0,1"


def test_realtime_prefetch_takes_decoding_off_the_consumers_path():
    # decoding a frame costs 0.08 s of the (fake) clock and consuming it 0.05 s: loading at release the
    # consumer is busy 0.13 s per frame and drops every other frame; with a camera thread loading ahead
    # (before the clock starts) every frame is handed over at its release and none is dropped
    import threading

    lock = threading.Lock()

    def run(prefetch: int):
        clock = FakeClock()
        rp = Replay(np.arange(12) * 0.1, mode="realtime", clock=clock, prefetch=prefetch)
        consume, seen = _consumer(clock, 0.05)

        def load(pos: int) -> int:
            with lock:
                if prefetch == 0:
                    clock.advance(0.08)  # on the consumer's path: counted by the clock
            return pos

        return rp.run(consume, load=load), seen

    tms, seen = run(0)
    assert sum(t.dropped for t in tms) == 6 and seen == list(range(0, 12, 2))
    tms, seen = run(20)
    assert not any(t.dropped for t in tms) and seen == list(range(12))
    assert all(t.start_s == pytest.approx(t.scheduled_s) for t in tms)


def test_prefetch_loads_as_many_frames_ahead_as_fit_in_max_bytes():
    """replay.preload_mb: with room for all frames the camera thread loads the whole replay before the
    clock starts (no decoding during it); with room for 3 it stays at most 3 ahead; never below depth."""
    import threading
    from dataclasses import dataclass

    from bench.replay import Prefetcher, item_bytes

    @dataclass
    class Item:
        pos: int
        rgb: np.ndarray

    loaded, lock = [], threading.Lock()

    def load(p):
        with lock:
            loaded.append(p)
        return Item(p, np.zeros(1000, np.uint8))

    assert item_bytes(Item(0, np.zeros(1000, np.uint8))) == 1000 and item_bytes(3) == 0
    cam = Prefetcher(load, list(range(10)), depth=2, max_bytes=100_000)
    cam.wait_ready()
    assert cam.ahead == 100 and sorted(loaded) == list(range(10))
    cam.close()
    loaded.clear()
    cam = Prefetcher(load, list(range(10)), depth=2, max_bytes=3000)
    cam.wait_ready()
    time.sleep(0.05)
    assert cam.ahead == 3 and sorted(loaded) == [0, 1, 2]
    assert cam.get(0).pos == 0
    time.sleep(0.05)
    assert sorted(loaded) == [0, 1, 2, 3]  # one consumed, one more loaded
    assert [cam.get(p).pos for p in range(1, 10)] == list(range(1, 10))
    cam.close()
    cam = Prefetcher(load, [0, 1], depth=5, max_bytes=10)
    cam.wait_ready()
    assert cam.ahead == 5  # fewer bytes than one frame: depth frames
    cam.close()


def test_prefetch_hands_over_items_in_order_skips_dropped_and_reraises():
    from bench.replay import Prefetcher

    cam = Prefetcher(lambda p: p * 10, [0, 1, 2, 3], depth=2)
    cam.wait_ready()
    assert cam.get(0) == 0 and cam.get(2) == 20 and cam.get(3) == 30  # 1 was dropped: discarded
    cam.close()

    def bad(p):
        if p == 1:
            raise ValueError("broken frame 1")
        return p

    cam = Prefetcher(bad, [0, 1, 2], depth=4)
    assert cam.get(0) == 0
    with pytest.raises(ValueError, match="broken frame 1"):
        cam.get(1)
    cam.close()
