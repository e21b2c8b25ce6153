"""Time-budgeted mapping schedule for real-time replay: which training iteration runs next.

Pure bookkeeping over an injected clock (seconds, monotonic; the harness gives the replay's simulated
clock, tests a fake one): it hands out work units of ONE iteration and is told what each cost, so a
keyframe that arrives while a unit runs waits at most one iteration. It runs nothing itself
(:mod:`ngel.mapping.budgeted` executes the units on the sub-maps).

Work, highest tier first (a lower tier runs only while every higher one is empty):

0. ``integrate``: keyframes not yet *integrated*, newest first. A keyframe is integrated once it was
   inserted into its sub-map (octree growth) and has received ``schedule.integrate_iters`` iterations
   of its own. Those first own iterations are *integration* units (``WorkUnit.integrate``): the
   executor draws their rays from that keyframe alone (``schedule.integrate_from: keyframe``); every
   later own iteration trains a window of that keyframe plus earlier ones of its sub-map.
1. ``first block``: the rest of the newest keyframe's first block. Its size adapts, at arrival, to
   the measured costs: ``floor((busy_fraction * interval - insert) / iteration)`` clamped to
   ``[integrate_iters, min(first_block_max, iters_per_keyframe)]``, where ``interval`` is the median
   time between the last keyframe arrivals, ``insert`` and ``iteration`` the medians of the last
   measured insertion / iteration costs (before any measurement the block is ``integrate_iters``).
2. idle work, newest first: the rest of every keyframe's schedule (``iters_per_keyframe`` own
   iterations in all; a keyframe that is no longer the newest is *backfilled*) and fine-tuning
   after loop closure (one job, dated by the latest request).
3. ``backfill == "continuous"`` only: extra iterations on the keyframe with the fewest own
   iterations (ties: the newest), whenever nothing is owed.

No starvation: within tiers 0 and 2 every ``age_every``-th unit, when the tier holds two jobs or more,
goes to the job that has waited longest since it was last served (or created), so each job of a
tier with J jobs is served at least once every J * age_every units of that tier.
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass, field
from statistics import median
from typing import Protocol

from ngel.config import ScheduleConfig


class Clock(Protocol):
    """Monotonic time in seconds."""

    def now(self) -> float: ...


class WorkKind(enum.StrEnum):
    """What one unit served: ``first`` (the newest keyframe's first block, integration included),
    ``rest`` (the newest keyframe's schedule after its first block), ``backfill`` (a keyframe that is
    no longer the newest: its remaining schedule, or extra iterations), ``finetune`` (loop closure)."""

    FIRST = "first"
    REST = "rest"
    BACKFILL = "backfill"
    FINETUNE = "finetune"


@dataclass(frozen=True)
class WorkUnit:
    """One iteration to run: for keyframe ``kf_id`` of sub-map ``submap`` (both None for fine-tuning);
    ``integrate``: one of the keyframe's first ``integrate_iters`` own iterations (module docstring)."""

    kind: WorkKind
    kf_id: int | None
    submap: int | None
    iters: int = 1
    integrate: bool = False


@dataclass(frozen=True)
class KeyframeRecord:
    """One keyframe's schedule. Times [s] on the scheduler's clock (NaN = not happened):
    ``arrival_s`` it reached the mapper, ``inserted_s`` octree growth done, ``integrated_s`` its
    ``integrate_iters``-th own iteration ended, ``next_arrival_s`` the next keyframe reached the mapper.
    Counts of own iterations: ``first_block`` planned at arrival, ``iters_before_next`` done before the
    next keyframe arrived, ``iters`` in all, ``backfill_iters`` of those after a newer keyframe arrived."""

    kf_id: int
    submap: int
    arrival_s: float
    inserted_s: float
    integrated_s: float
    next_arrival_s: float
    first_block: int
    iters_before_next: int
    iters: int
    backfill_iters: int


@dataclass
class _Job:
    created: float
    last_served: float
    kf_id: int | None = None  # None: the fine-tuning job
    submap: int | None = None
    first_block: int = 0
    owed: int = 0  # own iterations owed in all (keyframe) / pending (fine-tuning)
    done: int = 0
    backfill: int = 0
    before_next: int | None = None
    inserted: float = math.nan
    integrated: float = math.nan
    next_arrival: float = math.nan


@dataclass
class _Costs:
    """Medians of the last ``n`` measurements [s]."""

    n: int
    iteration: list[float] = field(default_factory=list)
    insert: list[float] = field(default_factory=list)
    interval: list[float] = field(default_factory=list)

    def add(self, name: str, value: float) -> None:
        xs = getattr(self, name)
        xs.append(float(value))
        del xs[:-self.n]

    def get(self, name: str) -> float | None:
        xs = getattr(self, name)
        return median(xs) if xs else None


class Scheduler:
    """See the module docstring. ``iters_per_keyframe``: own iterations each keyframe is owed."""

    def __init__(self, cfg: ScheduleConfig, iters_per_keyframe: int, clock: Clock) -> None:
        if cfg.integrate_iters > iters_per_keyframe:
            from ngel.config import ConfigError

            raise ConfigError(f"config key 'mapper.schedule.integrate_iters' ({cfg.integrate_iters}) must be <= "
                              f"'mapper.train.iters_per_keyframe' ({iters_per_keyframe})")
        self.cfg, self.owed, self.clock = cfg, iters_per_keyframe, clock
        self.costs = _Costs(cfg.cost_window)
        self.kf_jobs: dict[int, _Job] = {}  # in arrival order
        self.removed: dict[int, _Job] = {}
        self.ft = _Job(created=-math.inf, last_served=-math.inf)
        self.newest: int | None = None
        self.served = {0: 0, 2: 0}  # units served per aging tier
        self.iters = {k: 0 for k in WorkKind}

    # ------------------------------------------------------------------ events
    def first_block(self) -> int:
        """Size of the next keyframe's first block from the current estimates (module docstring)."""
        c, lo = self.cfg, self.cfg.integrate_iters
        hi = max(lo, min(c.first_block_max, self.owed))
        it, gap = self.costs.get("iteration"), self.costs.get("interval")
        if it is None or gap is None or it <= 0:
            return lo
        budget = c.busy_fraction * gap - (self.costs.get("insert") or 0.0)
        return int(min(hi, max(lo, math.floor(budget / it))))

    def keyframe_arrived(self, kf_id: int, submap: int, arrival_s: float, extra: int = 0) -> None:
        """Keyframe ``kf_id`` reached the mapper at ``arrival_s`` and has just been inserted into
        ``submap`` (now = insertion done); it is owed ``extra`` iterations on top of the schedule (a
        new sub-map's warm-up). Its first block is planned here."""
        now = self.clock.now()
        self.costs.add("insert", now - arrival_s)
        prev = self.kf_jobs.get(self.newest) if self.newest is not None else None
        if prev is not None:
            self.costs.add("interval", arrival_s - prev.created)
        for job in self.kf_jobs.values():
            if job.before_next is None:
                job.before_next, job.next_arrival = job.done, arrival_s
        self.kf_jobs[kf_id] = _Job(created=arrival_s, last_served=arrival_s, kf_id=kf_id, submap=submap,
                                   first_block=self.first_block(), owed=self.owed + extra, inserted=now)
        self.newest = kf_id

    def keyframe_removed(self, kf_id: int) -> None:
        """The tracker removed the keyframe: nothing more is scheduled for it (its record is kept)."""
        job = self.kf_jobs.pop(kf_id, None)
        if job is not None:
            self.removed[kf_id] = job
        if kf_id == self.newest:
            self.newest = next(reversed(self.kf_jobs), None)

    def finetune_pending(self, iters: int) -> None:
        """Fine-tuning iterations now pending in all (after a loop-closure request, or as counted by
        the mapper); a request that adds work dates the job now."""
        if iters > self.ft.owed:
            self.ft.created = self.ft.last_served = self.clock.now()
        self.ft.owed = iters

    # ------------------------------------------------------------------ choice
    def _tier(self, job: _Job) -> int | None:
        if job.kf_id is None:
            return 2 if job.owed > 0 else None
        if job.done < self.cfg.integrate_iters:
            return 0
        if job.kf_id == self.newest and job.done < job.first_block:
            return 1
        if job.done < job.owed and self.cfg.backfill != "off":
            return 2
        return None

    def _pick(self, tier: int, jobs: list[_Job]) -> _Job:
        if tier in self.served:
            self.served[tier] += 1
            if len(jobs) >= 2 and self.served[tier] % self.cfg.age_every == 0:
                return min(jobs, key=lambda j: (j.last_served, -j.created))
        return max(jobs, key=lambda j: (j.created, -1 if j.kf_id is None else j.kf_id))

    def _choose(self, extra: bool) -> _Job | None:
        tiers: dict[int, list[_Job]] = {}
        for job in [*self.kf_jobs.values(), self.ft]:
            t = self._tier(job)
            if t is not None:
                tiers.setdefault(t, []).append(job)
        if tiers:
            t = min(tiers)
            return self._pick(t, tiers[t])
        if extra and self.cfg.backfill == "continuous" and self.kf_jobs:
            return min(self.kf_jobs.values(), key=lambda j: (j.done, -j.created))
        return None

    def has_work(self) -> bool:
        """Whether :meth:`next_unit` would hand out a unit."""
        if self.cfg.backfill == "continuous" and self.kf_jobs:
            return True
        return any(self._tier(j) is not None for j in [*self.kf_jobs.values(), self.ft])

    def next_unit(self, extra: bool = True) -> WorkUnit | None:
        """The unit to run now (None: nothing to do; ``extra=False``: no continuous-backfill unit).
        Report it with :meth:`unit_done`."""
        job = self._choose(extra)
        if job is None:
            return None
        if job.kf_id is None:
            return WorkUnit(WorkKind.FINETUNE, None, None)
        if job.kf_id != self.newest:
            kind = WorkKind.BACKFILL
        else:
            kind = WorkKind.FIRST if job.done < max(job.first_block, self.cfg.integrate_iters) else WorkKind.REST
        return WorkUnit(kind, job.kf_id, job.submap, integrate=job.done < self.cfg.integrate_iters)

    def newest_integration(self) -> WorkUnit | None:
        """An integration unit of the newest keyframe while it is not integrated, else None (the end
        of the sequence: it has no successor to give way to)."""
        job = self.kf_jobs.get(self.newest) if self.newest is not None else None
        if job is None or job.done >= self.cfg.integrate_iters:
            return None
        return WorkUnit(WorkKind.FIRST, job.kf_id, job.submap, integrate=True)

    def unit_done(self, unit: WorkUnit, cost_s: float, iters: int | None = None) -> None:
        """``unit`` ran ``iters`` iterations (default ``unit.iters``; fine-tuning may run fewer) in
        ``cost_s`` seconds; now = its end."""
        n = unit.iters if iters is None else iters
        now = self.clock.now()
        if n > 0:
            self.costs.add("iteration", cost_s / n)
        self.iters[unit.kind] += n
        if unit.kf_id is None:
            self.ft.owed = max(0, self.ft.owed - n)
            self.ft.last_served = now
            return
        job = self.kf_jobs.get(unit.kf_id)
        if job is None:  # removed while the unit ran
            return
        job.done += n
        job.last_served = now
        if unit.kind is WorkKind.BACKFILL:
            job.backfill += n
        if math.isnan(job.integrated) and job.done >= self.cfg.integrate_iters:
            job.integrated = now

    # ------------------------------------------------------------------ records
    def records(self) -> tuple[KeyframeRecord, ...]:
        """Per-keyframe records in arrival order (removed keyframes included)."""
        jobs = sorted([*self.kf_jobs.values(), *self.removed.values()], key=lambda j: j.created)
        return tuple(KeyframeRecord(
            int(j.kf_id if j.kf_id is not None else -1), int(j.submap if j.submap is not None else -1), j.created,
            j.inserted, j.integrated, j.next_arrival, j.first_block,
            j.done if j.before_next is None else j.before_next, j.done, j.backfill) for j in jobs)
