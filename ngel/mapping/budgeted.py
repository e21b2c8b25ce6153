"""Time-budgeted sub-map mapping for real-time replay (``mapper.schedule.kind``: budgeted / auto).

:class:`BudgetedMapper` wraps a :class:`~ngel.mapping.manager.SubmapManager`: ``add_keyframe`` only
inserts the keyframe (local map selection, octree growth) and hands it to the
:class:`~ngel.mapping.scheduler.Scheduler`; the mapping thread (``ngel.slam``) calls :meth:`work`
between messages, one iteration per call, so a new keyframe waits at most one iteration. Every
iteration here has ``schedule.rays_per_iter`` rays (0 = ``train.rays_per_iter``). An integration
iteration of keyframe ``k`` (its first ``schedule.integrate_iters``) draws them from ``k`` alone
(``schedule.integrate_from: keyframe``); every other own iteration of ``k`` trains its sub-map on ``k``
plus ``train.window - 1`` other keyframes of that sub-map drawn at random; fine-tuning runs the
manager's pending fine-tuning (all keyframes of a moved sub-map) one iteration at a time. The thread
that calls the mapper (the mapping thread) runs torch with ``schedule.threads`` threads (torch's
thread count is per thread: the caller's own, e.g. evaluation renders, is left as it is) at
``schedule.nice`` above its own niceness (every unit, or with ``nice_for: background`` all but insertion
and integration), so ORB-SLAM3's threads get the CPU first. ``finish``: ``schedule.finish == "stop"`` leaves the owed work (and pending fine-tuning) undone,
``drain`` runs it; either way the last keyframe gets its integration iterations if it has not had them
(it has no successor to give way to, as a live mapper would go on after the last frame). Times are on the injected clock (the replay's simulated seconds in the harness).
"""
from __future__ import annotations

import dataclasses
import math
import os
import threading
from dataclasses import dataclass

import numpy as np

from ngel.config import ConfigError, MapperConfig
from ngel.mapping.base import MapperContext, MapperInput
from ngel.mapping.manager import SubmapManager
from ngel.mapping.reports import FrameReport, KeyframeReport, MapperStats, PoseUpdateReport, WorkReport
from ngel.mapping.scheduler import Clock, KeyframeRecord, Scheduler, WorkKind, WorkUnit
from ngel.types import Frame, Intrinsics, Keyframe, Mesh, PoseUpdate, RenderOutput


@dataclass(frozen=True)
class ScheduledMapperStats(MapperStats):
    """:class:`MapperStats` plus the schedule: iterations run per :class:`WorkKind` (``sched_<kind>_iters``),
    the mean own iterations per keyframe, the share of keyframes integrated before the next keyframe
    *reached the mapper* (``sched_integrated_before_next_arrival``: the mapper's own pace, without the
    tracker's keyframe-detection delay that ``kf_integrated_before_next``, measured against the next
    keyframe's frame release, includes; the last keyframe counts if integrated at all), and the
    per-keyframe records (``schedule``, not a scalar)."""

    sched_first_iters: int = 0
    sched_rest_iters: int = 0
    sched_backfill_iters: int = 0
    sched_finetune_iters: int = 0
    sched_iters_per_kf: float = math.nan
    sched_integrated_before_next_arrival: float = math.nan
    schedule: tuple[KeyframeRecord, ...] = ()


def _warm_up() -> None:
    """Pay one-time costs before the clock runs: one step of the mapping's Adam
    (:class:`ngel.mapping.adam.Adam`; it no longer imports ``torch._dynamo`` as ``torch.optim``'s first
    optimizer did, measured 9-15 s on the shared 2-core machine), so that its first use by a
    keyframe's first iteration finds its kernels resolved."""
    import torch

    from ngel.mapping.adam import Adam

    p = torch.zeros(1, requires_grad=True)
    p.grad = torch.ones(1)
    Adam([{"params": [p], "lr": 0.0}]).step()


class BudgetedMapper:
    """See the module docstring; the Mapper protocol plus ``has_work`` / ``work`` (``BackgroundWork``)."""

    def __init__(self, manager: SubmapManager, cfg: MapperConfig, clock: Clock, seed: int = 0) -> None:
        self.manager, self.cfg, self.clock = manager, cfg, clock
        self._draining = False  # set by finish: the end-of-run drain
        self.inputs: MapperInput = manager.inputs  # FRAMES with train.final_from = frames (the manager's frame store)
        self.sched = Scheduler(cfg.schedule, cfg.train.iters_per_keyframe, clock)
        self._rng = np.random.default_rng(seed)
        self.rays = cfg.schedule.rays_per_iter or cfg.train.rays_per_iter  # per iteration of every unit
        self.own_losses: dict[int, list[float]] = {}  # per keyframe: losses of its own iterations, in order
        self._pinned: set[int] = set()  # threads whose torch thread count was set
        self._owner = threading.get_ident()  # the building thread: never reniced
        self._base_nice: dict[int, int] = {}  # per thread: its niceness when first seen
        self._nice_now: dict[int, int] = {}  # per thread: the niceness it was last set to
        self.can_lower_nice = True  # False once the OS refused to lower a thread's niceness (_renice)
        _warm_up()

    def _pin_threads(self, background: bool) -> None:
        """Set the calling thread's torch threads to ``schedule.threads`` (0 = as is; once per thread)
        and, unless it built the mapper, its niceness for the work it is about to do (:meth:`_renice`)."""
        n, me = self.cfg.schedule.threads, threading.get_ident()
        if me not in self._pinned:
            if n:
                import torch

                torch.set_num_threads(n)
            self._pinned.add(me)
        if self.cfg.schedule.nice and me != self._owner and hasattr(os, "setpriority"):
            self._renice(me, background)

    def _renice(self, me: int, background: bool) -> None:
        """Niceness of thread ``me`` (the caller) for its next work: its niceness when first seen (base)
        plus ``schedule.nice`` for background work (every unit with ``nice_for: all``), the base for
        insertion and integration. Raising the niceness is always allowed; lowering it back needs the
        privilege (``PermissionError`` otherwise): without it the thread stays at ``+nice``."""
        tid = threading.get_native_id()
        base = self._base_nice.setdefault(me, os.getpriority(os.PRIO_PROCESS, tid))
        raised = min(19, base + self.cfg.schedule.nice)
        want = raised if background or self.cfg.schedule.nice_for == "all" or not self.can_lower_nice else base
        if self._nice_now.get(me, base) == want:
            return
        try:
            os.setpriority(os.PRIO_PROCESS, tid, want)
        except PermissionError:  # lowering refused (no CAP_SYS_NICE / RLIMIT_NICE): stay raised from now on
            self.can_lower_nice = False
            return
        self._nice_now[me] = want

    # ------------------------------------------------------------------ messages
    def add_keyframe(self, kf: Keyframe) -> KeyframeReport:
        self._pin_threads(background=False)
        t0 = self.clock.now()
        rep = self.manager.insert_keyframe(kf)
        if rep.submap is not None:
            self.sched.keyframe_arrived(kf.kf_id, rep.submap, t0, self.cfg.train.first_iters if rep.new_submap else 0)
            self.own_losses[kf.kf_id] = []
        return dataclasses.replace(rep, scheduled=rep.submap is not None)

    def add_frame(self, frame: Frame, pose: np.ndarray) -> FrameReport:
        """The manager's frame store (a copy of a pixel subset; no training)."""
        return self.manager.add_frame(frame, pose)

    def update_poses(self, update: PoseUpdate) -> PoseUpdateReport:
        self._pin_threads(background=False)
        rep = self.manager.update_poses(update)
        for kid in update.removed:
            self.sched.keyframe_removed(kid)
        self.sched.finetune_pending(self.manager.loop_closing.schedule.n_pending)
        return rep

    # ------------------------------------------------------------------ background work
    def has_work(self) -> bool:
        return self.sched.has_work()

    def _window(self, sid: int, kf_id: int) -> list[int]:
        others = [i for i in self.manager.submaps[sid].keyframe_ids if i != kf_id]
        k = min(len(others), max(0, self.cfg.train.window - 1))
        pick = sorted(self._rng.choice(len(others), size=k, replace=False)) if k else []
        return [others[i] for i in pick] + [kf_id]

    def _train_all(self, sid: int, iters: int) -> None:
        """Fine-tuning: ``iters`` iterations of sub-map ``sid`` on all its keyframes."""
        sm = self.manager.submaps[sid]
        self.manager.iter_ms += sm.train(iters, window_ids=sm.keyframe_ids, n_rays=self.rays).iter_ms

    def work(self, extra: bool = True) -> WorkReport | None:
        """Run the scheduler's next unit (one iteration); None when there is nothing to do.
        ``extra=False``: no continuous-backfill iterations (only owed work)."""
        unit = self.sched.next_unit(extra=extra)
        return None if unit is None else self._run(unit)

    def _run(self, unit: WorkUnit) -> WorkReport:
        """Execute one unit and report it to the scheduler."""
        self._pin_threads(background=not unit.integrate)
        t0 = self.clock.now()
        loss = math.nan
        if unit.kind is WorkKind.FINETUNE:
            n = self.manager.loop_closing.finetune(unit.iters, self._train_all, self.manager.n_keyframes,
                                                   at_end=self._draining)
        else:
            assert unit.submap is not None and unit.kf_id is not None
            alone = unit.integrate and self.cfg.schedule.integrate_from == "keyframe"
            window = [unit.kf_id] if alone else self._window(unit.submap, unit.kf_id)
            st = self.manager.submaps[unit.submap].train(unit.iters, window_ids=window, n_rays=self.rays)
            self.manager.iter_ms += st.iter_ms
            n = len(st.losses)
            self.own_losses.setdefault(unit.kf_id, []).extend(st.losses)
            loss = st.losses[-1] if st.losses else math.nan
        self.sched.unit_done(unit, self.clock.now() - t0, n)
        if unit.kind is WorkKind.FINETUNE:
            self.sched.finetune_pending(self.manager.loop_closing.schedule.n_pending)
        return WorkReport(unit.kind.value, unit.kf_id, n, loss)

    def finish(self) -> None:
        """Drain (``schedule.finish: drain``) or leave the owed work; the caller's torch threads are
        kept (the drain may pin them; they are restored)."""
        import torch

        n, me = torch.get_num_threads(), threading.get_ident()
        drain = self.cfg.schedule.finish == "drain"
        self._draining = drain  # fine-tuning finished from here on is reported as done at the end
        while drain and self.work(extra=False) is not None:
            pass
        while (unit := self.sched.newest_integration()) is not None:  # stop: the last keyframe is still integrated
            self._run(unit)
        self.manager.finish(finetune=drain)
        if me in self._pinned:
            torch.set_num_threads(n)
            self._pinned.discard(me)

    # ------------------------------------------------------------------ queries (the manager's)
    def render(self, c2w: np.ndarray, K: Intrinsics, exposure_frame: int | None = None) -> RenderOutput:
        return self.manager.render(c2w, K, exposure_frame)

    def extract_mesh(self) -> Mesh | None:
        return self.manager.extract_mesh()

    def memory_bytes(self) -> int:
        return self.manager.memory_bytes()

    def stats(self) -> ScheduledMapperStats:
        recs = self.sched.records()
        it = self.sched.iters
        per_kf = float(np.mean([r.iters for r in recs])) if recs else math.nan
        nxt = [math.inf if math.isnan(r.next_arrival_s) else r.next_arrival_s for r in recs]
        before = float(np.mean([r.integrated_s <= n for r, n in zip(recs, nxt)])) if recs else math.nan
        base = {f.name: getattr(self.manager.stats(), f.name) for f in dataclasses.fields(MapperStats)}
        return ScheduledMapperStats(**base, sched_first_iters=it[WorkKind.FIRST], sched_rest_iters=it[WorkKind.REST],
                                    sched_backfill_iters=it[WorkKind.BACKFILL],
                                    sched_finetune_iters=it[WorkKind.FINETUNE], sched_iters_per_kf=per_kf,
                                    sched_integrated_before_next_arrival=before, schedule=recs)


def with_schedule(manager: SubmapManager, cfg: MapperConfig, ctx: MapperContext) -> SubmapManager | BudgetedMapper:
    """``manager`` as ``mapper.schedule.kind`` asks: budgeted (a :class:`BudgetedMapper` on ``ctx.clock``)
    or fixed (the manager itself); ``auto`` is budgeted when the caller gives a clock (real-time replay)."""
    kind = cfg.schedule.kind
    if kind == "auto":
        kind = "budgeted" if ctx.clock is not None else "fixed"
    if kind == "fixed":
        return manager
    if ctx.clock is None:
        raise ConfigError("config key 'mapper.schedule.kind': budgeted needs the real-time clock (--mode realtime); "
                          "lock-step replay uses the fixed schedule")
    return BudgetedMapper(manager, cfg, ctx.clock, ctx.seed)
