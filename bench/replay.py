"""Replay engine: feeds a sequence's frames at a fixed rate of simulated time.

Time model (all times in seconds of *simulated* time, 0 = release of the first frame):
- Each replayed frame has a scheduled release time. With ``resample=True`` the sequence is put on
  the grid k / rate (default 10 Hz) and each grid point takes the frame whose timestamp is nearest
  (each frame at most once); with ``resample=False`` every frame is released, frame j at j / rate.
- ``lockstep``: every frame is processed, in order, with no waiting; a frame starts at
  max(its release, end of the previous frame) and ends after the consumer's measured compute time.
  Deterministic apart from the measured times.
- ``realtime``: frames are released on the wall clock (scaled by ``speed``: simulated seconds per
  wall second); a frame released while the consumer is still busy is dropped, as a live camera
  without a buffer would drop it. Compute time is measured on the same clock, so work done by
  background threads (the mapper) competes for the same CPU as it would live. With ``prefetch`` > 0
  a camera thread loads (decodes) the frames in order, up to ``prefetch`` frames ahead, and the
  clock starts once that many are ready: a frame is handed over at its release as a camera delivers
  a decoded frame (decoding, e.g. 7-Scenes colour registration, is then off the consumer's path;
  a frame the camera thread has not finished by its release starts when it is ready). With
  ``preload_mb`` the camera thread loads ahead as many frames as fit in that many MB when that is
  more than ``prefetch`` (all of them when the replay fits): a live camera's decoding costs the
  SLAM system no CPU, while a camera thread decoding during the replay competes with it (7-Scenes:
  53 ms of CPU per frame, half a core at 10 Hz).

The engine knows nothing about tracking or mapping: the consumer returns a ``FrameOutcome``.
"""
from __future__ import annotations

import dataclasses
import queue
import threading
import time
from dataclasses import dataclass
from typing import Callable, Iterable, Protocol

import numpy as np

from bench.runfolder import LATENCY_HEADER  # noqa: F401 - the latency.csv header (run-folder contract)


class Clock(Protocol):
    """Wall clock in seconds (monotonic)."""

    def now(self) -> float: ...

    def sleep_until(self, t: float) -> None: ...


class WallClock:
    def now(self) -> float:
        return time.perf_counter()

    def sleep_until(self, t: float) -> None:
        dt = t - time.perf_counter()
        if dt > 0:
            time.sleep(dt)


class FakeClock:
    """Deterministic clock for tests: time moves only by ``advance`` or ``sleep_until``."""

    def __init__(self) -> None:
        self.t = 0.0

    def now(self) -> float:
        return self.t

    def sleep_until(self, t: float) -> None:
        self.t = max(self.t, t)

    def advance(self, dt: float) -> None:
        self.t += dt


@dataclass(frozen=True)
class FrameOutcome:
    state: str = "ok"  # ok | lost | initializing | skipped
    keyframe: bool = False


@dataclass(frozen=True)
class FrameTiming:
    position: int  # index into the sequence
    scheduled_s: float
    start_s: float
    end_s: float
    dropped: bool
    outcome: FrameOutcome | None

    def csv(self, frame_index: int) -> str:
        st = "dropped" if self.outcome is None else self.outcome.state
        kf = int(bool(self.outcome and self.outcome.keyframe))
        if self.dropped:
            return f"{frame_index},{self.scheduled_s:.6f},,,{st},0,1"
        return f"{frame_index},{self.scheduled_s:.6f},{self.start_s:.6f},{self.end_s:.6f},{st},{kf},0"


def schedule(timestamps: np.ndarray, rate_hz: float, resample: bool) -> list[tuple[int, float]]:
    """(sequence position, scheduled release time [s]) pairs in release order.

    timestamps: (N,) seconds, non-decreasing. With resampling, grid point k / rate takes the frame
    nearest in time (ties: the earlier frame); a frame is used at most once, grid points whose
    nearest frame was already used are skipped.
    """
    n = len(timestamps)
    if n == 0:
        return []
    if not resample:
        return [(j, j / rate_hz) for j in range(n)]
    ts = np.asarray(timestamps, dtype=np.float64) - float(timestamps[0])
    n_grid = int(np.floor(ts[-1] * rate_hz + 1e-9)) + 1
    grid = np.arange(n_grid) / rate_hz
    idx = np.searchsorted(ts, grid)
    lo = np.clip(idx - 1, 0, n - 1)
    hi = np.clip(idx, 0, n - 1)
    nearest = np.where(np.abs(ts[lo] - grid) <= np.abs(ts[hi] - grid), lo, hi)
    out: list[tuple[int, float]] = []
    last = -1
    for g, j in zip(grid, nearest):
        if j != last:
            out.append((int(j), float(g)))
            last = int(j)
    return out


class SimTime:
    """Maps the wall clock to simulated time for the consumer (e.g. to stamp mapper events)."""

    def __init__(self, clock: Clock, speed: float) -> None:
        self.clock = clock
        self.speed = speed
        self.wall0 = clock.now()
        self.offset = 0.0  # lockstep: simulated time = offset + speed * (wall - wall_anchor)
        self.wall_anchor = self.wall0

    def now(self) -> float:
        return self.offset + (self.clock.now() - self.wall_anchor) * self.speed

    def anchor(self, sim_t: float) -> None:
        """Lockstep: declare that simulated time is ``sim_t`` right now."""
        self.offset = sim_t
        self.wall_anchor = self.clock.now()


def item_bytes(item: object) -> int:
    """Bytes of the numpy arrays an item (a dataclass such as a Frame) holds; 0 for anything else."""
    if not dataclasses.is_dataclass(item) or isinstance(item, type):
        return 0
    return sum(v.nbytes for f in dataclasses.fields(item) if isinstance(v := getattr(item, f.name, None), np.ndarray))


class Prefetcher:
    """Camera thread: ``load(pos)`` for ``positions`` in order, ahead of :meth:`get` by at most
    ``depth`` items, or by as many as fit in ``max_bytes`` (:func:`item_bytes` of the first item)
    when that is more. An exception raised by ``load`` is re-raised by the :meth:`get` of that position."""

    def __init__(self, load: Callable[[int], object], positions: list[int], depth: int, max_bytes: int = 0) -> None:
        self._load, self._positions = load, positions
        self._depth, self._max_bytes = max(1, depth), max_bytes
        self._q: queue.Queue[tuple[int, object, BaseException | None]] = queue.Queue()
        self._room = threading.Semaphore(0)  # items the thread may load ahead beyond the first
        self._sized = threading.Event()
        self.ahead = self._depth  # the depth in force (set after the first item)
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="replay-camera", daemon=True)
        self._thread.start()

    def _size(self, item: object) -> None:
        """The first item fixes how far ahead the thread may load."""
        nb = item_bytes(item)
        self.ahead = max(self._depth, self._max_bytes // nb if nb and self._max_bytes else 0)
        for _ in range(self.ahead - 1):
            self._room.release()
        self._sized.set()

    def _run(self) -> None:
        for k, pos in enumerate(self._positions):
            if k:
                while not self._room.acquire(timeout=0.1):
                    if self._stop.is_set():
                        return
            try:
                item, err = self._load(pos), None
            except BaseException as e:  # handed to the consumer at this position
                item, err = None, e
            self._q.put((pos, item, err))
            if not k:
                self._size(item)
            if self._stop.is_set() or err is not None:
                self._sized.set()
                return
        self._sized.set()

    def wait_ready(self) -> None:
        """Until ``ahead`` items (or every position) are loaded."""
        while self._thread.is_alive() and (not self._sized.is_set() or self._q.qsize() < self.ahead):
            time.sleep(0.01)

    def get(self, pos: int) -> object:
        """The item of ``pos``; items of earlier positions (dropped frames) are discarded."""
        while True:
            p, item, err = self._q.get()
            self._room.release()
            if err is not None:
                raise err
            if p == pos:
                return item

    def close(self) -> None:
        self._stop.set()
        self._thread.join(5.0)


class Replay:
    """Drive ``consume(load(position)) -> FrameOutcome`` over a schedule and record timings.

    ``load`` plays the camera: its time (image decoding) is not counted as the consumer's compute
    (the frame's start is taken after it is loaded).
    """

    def __init__(self, timestamps: np.ndarray, rate_hz: float = 10.0, mode: str = "lockstep",
                 speed: float = 1.0, resample: bool = True, clock: Clock | None = None, prefetch: int = 0,
                 preload_mb: float = 0.0) -> None:
        if mode not in ("lockstep", "realtime"):
            raise ValueError(f"replay.mode must be lockstep or realtime, got '{mode}'")
        if rate_hz <= 0 or speed <= 0:
            raise ValueError("replay.rate_hz and replay.speed must be > 0")
        self.mode = mode
        self.speed = speed
        self.prefetch = prefetch if mode == "realtime" else 0  # frames a camera thread loads ahead
        self.preload_bytes = int(preload_mb * 1e6) if self.prefetch > 0 else 0  # or as many as fit in this
        self.plan = schedule(timestamps, rate_hz, resample)
        self.clock = clock or WallClock()
        self.sim = SimTime(self.clock, speed if mode == "realtime" else 1.0)

    def run(self, consume: Callable[[object], FrameOutcome],
            on_timing: Callable[[FrameTiming], None] | None = None,
            plan: Iterable[tuple[int, float]] | None = None,
            load: Callable[[int], object] = lambda pos: pos, t_sim0: float = 0.0) -> list[FrameTiming]:
        """``t_sim0``: lock-step simulated time already elapsed (when resuming mid-sequence)."""
        timings: list[FrameTiming] = []
        busy_until = -np.inf
        t_sim = t_sim0
        plan = list(self.plan if plan is None else plan)
        camera = Prefetcher(load, [p for p, _ in plan], self.prefetch, self.preload_bytes) if self.prefetch > 0 else None
        if camera is not None:
            camera.wait_ready()
        self.sim = SimTime(self.clock, self.sim.speed)
        try:
            for pos, sched in plan:
                tm = self._frame(pos, sched, busy_until, t_sim, consume,
                                 load if camera is None else camera.get)
                if not tm.dropped:
                    busy_until = t_sim = tm.end_s
                timings.append(tm)
                if on_timing is not None:
                    on_timing(tm)
        finally:
            if camera is not None:
                camera.close()
        return timings

    def _frame(self, pos: int, sched: float, busy_until: float, t_sim: float,
               consume: Callable[[object], FrameOutcome], load: Callable[[int], object]) -> FrameTiming:
        """One plan entry: dropped (realtime, consumer busy at its release) or loaded and consumed."""
        if self.mode == "realtime":
            if sched < busy_until - 1e-9:  # tolerance: float round-off of summed costs
                return FrameTiming(pos, sched, float("nan"), float("nan"), True, None)
            self.clock.sleep_until(self.sim.wall0 + sched / self.speed)
            item = load(pos)
            start = self.sim.now()
            outcome = consume(item)
            return FrameTiming(pos, sched, start, self.sim.now(), False, outcome)
        start = max(t_sim, sched)
        item = load(pos)
        self.sim.anchor(start)
        outcome = consume(item)
        return FrameTiming(pos, sched, start, self.sim.now(), False, outcome)
