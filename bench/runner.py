"""(config, scene, ablations) -> run folder.

Writes the files of the run-folder contract (:mod:`bench.runfolder`: names, headers, encodings,
the summary record ``metrics.json`` written last with its ``status``). Evaluators read only the folder.
A run is a sequence of named stages (:func:`run`): prepare the folder, seed, plan the replay,
build (or restore) the components, replay, write the trajectories, summarise, evaluate.
"""
from __future__ import annotations

import dataclasses
import hashlib
import logging
import os
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from bench import progress
from bench import runfolder as rf
from bench.errors import BenchError
from bench.loaders.base import BadFrameError
from bench.render_eval import select_eval_frames  # noqa: F401 - re-exported (was defined here)
from bench.replay import FrameOutcome, FrameTiming, Replay
from ngel.config import RunConfig, dump_yaml
from ngel.geometry import se3
from ngel.mapping.base import MapperInput
from ngel.types import Frame

REPO = Path(__file__).resolve().parent.parent
KF_HEADER = rf.KF_HEADER
DEPTH_PNG_SCALE = rf.DEPTH_PNG_SCALE


@dataclass
class RunResult:
    run_dir: Path
    metrics: dict[str, Any] = field(default_factory=dict)


def _logger(run_dir: Path, quiet: bool) -> logging.Logger:
    log = logging.getLogger(f"bench.run.{run_dir}")
    log.handlers.clear()
    log.setLevel(logging.INFO)
    log.propagate = False
    fh = logging.FileHandler(run_dir / rf.RUN_LOG)
    fh.setFormatter(logging.Formatter("%(asctime)s %(levelname)s %(message)s"))
    log.addHandler(fh)
    if not quiet:
        sh = logging.StreamHandler()
        sh.setFormatter(logging.Formatter("%(message)s"))
        sh.setLevel(logging.WARNING)
        log.addHandler(sh)
    return log


def build_tracker(cfg: RunConfig, intrinsics, run_dir: Path, fps: float = 10.0):
    """The tracker ``cfg.tracker.kind`` names, built through the registry (``ngel.registry``)."""
    from bench.vocab_asset import resolve_vocab
    from ngel.registry import TRACKERS, TrackerContext

    return TRACKERS.build(cfg.tracker, TrackerContext(intrinsics, run_dir, fps, cfg.seed, resolve_vocab,
                                                      realtime=cfg.replay.mode == "realtime"))


def build_mapper(cfg: RunConfig, loop_hook=None, clock=None):
    """The mapper ``cfg.mapper.kind`` names (None for ``none``), built through the registry with its
    dependencies (memory cap, loop-closure snapshot hook, the real-time replay's clock: see
    ``mapper.schedule``)."""
    from ngel.registry import MAPPERS, MapperContext

    return MAPPERS.build(cfg.mapper, MapperContext(cfg.device, cfg.seed, memory_cap_bytes(cfg), loop_hook, clock))


def takes_loop_snapshots(cfg: RunConfig) -> bool:
    """Whether the run renders the loop-closure figure's snapshots (``eval.loop_figure``; ``auto``: in
    lock-step replay only, since in real-time replay they run in the mapping thread on the mapper's time)."""
    if cfg.eval.loop_figure == "auto":
        return cfg.replay.mode != "realtime"
    return cfg.eval.loop_figure == "on"


class _ReplayClock:
    """The replay's simulated clock [s] (``Replay.sim``, re-created when the replay starts)."""

    def __init__(self, replay: Replay) -> None:
        self.replay = replay

    def now(self) -> float:
        return self.replay.sim.now()


def _settled_iter(losses: list[float]) -> int:
    """First iteration whose loss (3-iteration running mean) is within 10 % of the settled loss
    (mean of the last 20 % of iterations). Returns the 1-based iteration count."""
    if not losses:
        return 0
    l = np.asarray(losses, dtype=np.float64)
    k = max(1, len(l) // 5)
    settled = float(l[-k:].mean())
    sm = np.convolve(l, np.ones(3) / 3, mode="same") if len(l) >= 3 else l
    hit = np.nonzero(sm <= 1.1 * settled)[0]
    return int(hit[0]) + 1 if len(hit) else len(l)


@dataclass(frozen=True)
class _Dropped:
    """A frame the perturbed camera did not deliver (``frame_drop``)."""

    index: int
    timestamp: float


@dataclass(frozen=True)
class _FrameMeta:
    timestamp: float
    gt_pose: np.ndarray | None


class _RunState:
    """Mutable bookkeeping of one run (kept out of the replay loop's closure)."""

    def __init__(self, run_dir: Path) -> None:
        self.frames: dict[int, _FrameMeta] = {}  # replayed frames: position -> (timestamp, GT pose)
        self.sched: dict[int, float] = {}
        self.tracked_at: dict[int, float] = {}
        self.kf_ids: list[int] = []
        self.kf_log = rf.AppendLog(run_dir / rf.LATENCY_KF, rf.KF_HEADER)
        self.lat_log = rf.AppendLog(run_dir / rf.LATENCY, rf.LATENCY_HEADER)
        self.online = rf.AppendLog(run_dir / rf.TRAJ_ONLINE)
        self.mem_log = rf.AppendLog(run_dir / rf.MEMORY, rf.MEMORY_HEADER)
        self.frames_log = rf.AppendLog(run_dir / rf.FRAMES, rf.FRAMES_HEADER)
        self.n_perturb_dropped = 0
        self.n_lost = 0
        self.n_skipped = 0
        self.n_mapped = 0
        self.mapping_s = 0.0  # seconds spent inside mapper calls (keyframes, frames, pose updates, finish)
        self.n_frames_mapped = 0  # frames handed to a per-frame mapper (MapperInput.FRAMES)
        self.loop_events: list[dict] = []

    _FIELDS = ("frames", "sched", "tracked_at", "kf_ids", "n_lost", "n_skipped", "n_mapped", "mapping_s", "n_frames_mapped",
               "loop_events", "n_perturb_dropped")

    def snapshot(self) -> dict:
        return {k: getattr(self, k) for k in self._FIELDS}

    def restore(self, snap: dict) -> None:
        for k in self._FIELDS:
            setattr(self, k, snap[k])

    def close(self) -> None:
        for f in (self.kf_log, self.lat_log, self.online, self.mem_log, self.frames_log):
            f.close()


CKPT = rf.CHECKPOINT
APPEND_LOGS = rf.APPEND_LOGS


def _save_checkpoint(out: Path, k: int, t_sim: float, tracker, mapper, st: "_RunState", resample: bool) -> None:
    """Everything needed to continue after plan entry ``k`` (lock-step only). The tracker is saved
    when it pickles (GT, drift); ORB-SLAM3's native state cannot be saved."""
    import pickle

    import torch

    try:
        tracker_blob = pickle.dumps(tracker)
    except Exception:
        tracker_blob = None
    state = {
        "k": k, "t_sim": t_sim, "resample": resample, "tracker": tracker_blob, "mapper": mapper,
        "run_state": st.snapshot(), "logs": {n: (out / n).stat().st_size for n in APPEND_LOGS if (out / n).exists()},
        "rng": (torch.get_rng_state(), np.random.get_state()),
    }
    buf = __import__("io").BytesIO()
    torch.save(state, buf)
    rf.write_bytes(out / CKPT, buf.getvalue())


def _load_checkpoint(out: Path) -> dict:
    import torch

    path = out / CKPT
    if not path.is_file():
        raise BenchError(f"{path}: no checkpoint to resume from (runs checkpoint every "
                         f"'checkpoint_every' keyframes in lockstep mode)")
    try:
        # our own pickle (run folders are trusted input: only resume your own runs)
        return torch.load(path, map_location="cpu", weights_only=False)
    except Exception as e:
        raise BenchError(f"{path}: unreadable checkpoint ({type(e).__name__}: {e})") from None


def _check_resumable(out: Path, ckpt: dict) -> None:
    """The folder still holds what the checkpoint recorded: every append-only log at least as long
    as it was at the checkpoint (logs are flushed, not synced: a power loss can cut them)."""
    for name, size in ckpt["logs"].items():
        p = out / name
        have = p.stat().st_size if p.is_file() else None
        if have is None or have < size:
            what = "missing" if have is None else f"{have} bytes"
            raise BenchError(f"{p}: {what}, but the checkpoint recorded {size} bytes (rows were lost, e.g. at a "
                             f"power loss); this run cannot be resumed: rerun it with --overwrite")


def _remove_stray_temps(out: Path, log: logging.Logger) -> None:
    """Temp files of atomic writes cut short by a kill (``.<name>.<random>.tmp``), removed and logged."""
    for p in sorted(out.rglob(".*.tmp")):
        if p.is_file() and rf.REPLACED not in p.relative_to(out).parts:
            p.unlink()
            log.warning(f"removed stray temp file {p.relative_to(out)} (a write interrupted by the kill)")


def resume(run_dir: Path, quiet: bool = False) -> RunResult:
    """Continue a run from its last checkpoint (``bench run --resume RUN_DIR``), after checking that
    the folder is an unfinished run nobody else is writing and that its logs match the checkpoint."""
    from bench.ablations import apply_ablations
    from bench.outdir import guard_run_folder
    from ngel.config import load_config

    run_dir = Path(run_dir)
    with guard_run_folder(run_dir, resume=True):
        if rf.is_finished_run(run_dir):
            raise BenchError(f"{run_dir}: run already finished ({rf.SUMMARY} says {rf.FINISHED})")
        cfg = apply_ablations(load_config(run_dir / rf.CONFIG))  # idempotent: the saved config has them applied
        ck = _load_checkpoint(run_dir)
        _check_resumable(run_dir, ck)
        rp = _plan_replay(cfg, ck["resample"])
        return _run_in(cfg, run_dir, rp, quiet, ck["resample"], ck)


def _prepare_folder(cfg: RunConfig, out: Path, ckpt: dict | None, quiet: bool) -> logging.Logger:
    """Stage 1: a fresh folder (stale logs and records removed, ``config.yaml`` written) or, when
    resuming, the append-only logs cut back to the checkpoint."""
    out.mkdir(parents=True, exist_ok=True)
    if ckpt is None:
        for stale in APPEND_LOGS + (rf.SCHEDULE, rf.SUMMARY, rf.EVALUATION, CKPT):
            (out / stale).unlink(missing_ok=True)
        (out / rf.RUN_LOG).write_text("")
    else:
        (out / rf.SUMMARY).unlink(missing_ok=True)  # a failed attempt's record: the folder runs again
        for name, size in ckpt["logs"].items():  # drop rows written after the checkpoint
            with open(out / name, "r+b") as f:
                f.truncate(size)
    log = _logger(out, quiet)
    if ckpt is None:
        rf.write_config(out, dump_yaml(cfg))
    else:
        _remove_stray_temps(out, log)
    return log


def _seed_everything(cfg: RunConfig) -> None:
    """Stage 2: seeds, thread count and denormal handling of the mapping process."""
    import torch

    torch.manual_seed(cfg.seed)
    np.random.seed(cfg.seed)
    if cfg.threads > 0:
        torch.set_num_threads(cfg.threads)
    torch.set_flush_denormal(True)


@dataclass
class _ReplayPlan:
    seq: Any
    replay: Replay
    plan: list[tuple[int, float]]  # (sequence position, scheduled simulated time [s])
    fps: float
    summary: str  # one log line describing the replay


def _plan_replay(cfg: RunConfig, resample: bool) -> _ReplayPlan:
    """Stage 0 (before any folder is made, so a bad request leaves nothing behind): open the
    sequence, choose the replayed positions and their release times."""
    from bench.loaders import open_sequence

    dcfg = cfg.dataset
    if dcfg.kind == "synthetic":
        from bench.synth_presets import ensure_synthetic

        ensure_synthetic(dcfg)
    seq = open_sequence(dcfg)
    n_total = len(seq)
    start = dcfg.start
    if start >= n_total:
        raise BenchError(f"{seq.path}: --start {start} but the sequence has {n_total} frames")
    positions_all = list(range(start, n_total, max(1, dcfg.stride)))
    if dcfg.frames > 0:
        if dcfg.frames > len(positions_all):
            raise BenchError(f"{seq.path}: --frames {dcfg.frames} requested but only {len(positions_all)} "
                             f"frames are available from --start {start} with --stride {dcfg.stride}")
        positions_all = positions_all[: dcfg.frames]
    ts = np.array([seq.timestamp(p) for p in positions_all])
    replay = Replay(ts, cfg.replay.rate_hz, cfg.replay.mode, cfg.replay.speed, resample=resample,
                    prefetch=cfg.replay.prefetch, preload_mb=cfg.replay.preload_mb)
    plan = [(positions_all[i], s) for i, s in replay.plan]
    summary = (f"sequence {seq.kind} {seq.path}: {n_total} frames, replaying {len(plan)} "
               f"({cfg.replay.mode}, {cfg.replay.rate_hz} Hz, resample={resample})")
    dts = np.diff([seq.timestamp(p) for p, _ in plan])
    fps = float(1.0 / np.median(dts)) if len(dts) and np.median(dts) > 0 else cfg.replay.rate_hz
    return _ReplayPlan(seq, replay, plan, fps, summary)


MAX_WARNED = 20  # per-frame GT warnings shown on the console; all of them go to run.log


def _log_data_warnings(rp: _ReplayPlan, log: logging.Logger) -> None:
    """The loader's notes and every replayed frame without a valid GT pose, in ``run.log`` (the same
    warnings ``bench data check`` reports), then one count line."""
    per_frame = getattr(rp.seq, "pose_warnings", {})
    for w in getattr(rp.seq, "warnings", []):
        if w not in per_frame.values():
            log.warning(f"data: {w}")
    bad = sorted({p for p, _ in rp.plan if p in per_frame})
    for i, p in enumerate(bad):
        (log.warning if i < MAX_WARNED else log.info)(f"no GT pose for frame {p}: {per_frame[p]}")
    if bad:
        log.warning(f"{len(bad)} of {len({p for p, _ in rp.plan})} replayed frames have no valid GT pose "
                    f"(tracked, but left out of ATE)")


def _build_components(cfg: RunConfig, rp: _ReplayPlan, out: Path, st: _RunState, ckpt: dict | None,
                      log: logging.Logger) -> tuple[Any, Any, int, float]:
    """Stage 4: tracker and mapper, new or restored from a checkpoint -> (tracker, mapper, k0, t_sim0)
    where ``k0`` is the number of plan entries already done."""
    seq, plan = rp.seq, rp.plan
    if ckpt is None:
        from bench.render_eval import LoopSnapshots

        clock = _ReplayClock(rp.replay) if cfg.replay.mode == "realtime" else None
        hook = LoopSnapshots(out, seq) if takes_loop_snapshots(cfg) else None
        if hook is None and cfg.mapper.kind != "none":
            log.info(f"no loop-closure figure snapshots (eval.loop_figure: {cfg.eval.loop_figure}, "
                     f"{cfg.replay.mode} replay; 'on' takes them in real-time replay too)")
        mapper = build_mapper(cfg, hook, clock)
        return build_tracker(cfg, seq.intrinsics, out, rp.fps), mapper, 0, 0.0
    import pickle

    import torch

    k0, t_sim0 = ckpt["k"], ckpt["t_sim"]
    mapper = ckpt["mapper"]
    st.restore(ckpt["run_state"])
    torch.set_rng_state(ckpt["rng"][0])
    np.random.set_state(ckpt["rng"][1])
    if ckpt["tracker"] is not None:
        tracker = pickle.loads(ckpt["tracker"])
        log.warning(f"resuming after replayed frame {k0} of {len(plan)} from {out / CKPT}")
    else:
        tracker = build_tracker(cfg, seq.intrinsics, out, rp.fps)
        log.warning(f"resuming after replayed frame {k0} of {len(plan)}: the tracker's state cannot be "
                    f"saved, re-tracking {k0} frames first (their keyframes are not re-mapped)")
        for pos, _ in plan[:k0]:
            try:
                tracker.track(seq.load(pos))
            except BadFrameError:
                pass
    return tracker, mapper, k0, t_sim0


def _blackout(cfg: RunConfig, log: logging.Logger) -> tuple[int, int]:
    """``replay.blackout`` as [first, end) frame positions ((0, 0) = none)."""
    bo = cfg.replay.blackout
    if bo and (len(bo) != 2 or bo[0] >= bo[1]):
        raise BenchError(f"replay.blackout must be [first, end) with first < end, got {bo}")
    if bo:
        log.warning(f"scripted blackout: frames {bo[0]}..{bo[1] - 1} are delivered black with zero depth")
    return (bo[0], bo[1]) if bo else (0, 0)


class _Replayer:
    """Stage 5: the replay loop's callbacks (frame loading, tracking, map events, timings, checkpoints)."""

    def __init__(self, cfg: RunConfig, rp: _ReplayPlan, out: Path, st: _RunState, tracker, mapper,
                 log: logging.Logger, resample: bool, k0: int, quiet: bool, viewer: str | None = None) -> None:
        from ngel.slam import Slam

        self.cfg, self.rp, self.out, self.st, self.log = cfg, rp, out, st, log
        self.tracker, self.mapper, self.resample = tracker, mapper, resample
        self.slam = Slam(tracker, mapper, threaded=cfg.replay.mode == "realtime", now=lambda: rp.replay.sim.now(),
                         on_map_event=self.on_map_event)
        self.sched_of = {p: s for p, s in rp.plan}
        self.blackout = _blackout(cfg, log)
        self.perturbs = list(cfg.replay.perturb)
        self.in_digest = hashlib.sha256()  # over every delivered frame's images: equal digests = identical input
        if self.perturbs:
            log.warning("input perturbations: " + ", ".join(f"{p.kind} {p.level:g} (seed {p.seed})"
                                                            for p in self.perturbs))
        self.bar = progress.bar(len(rp.plan), "replay", "frame", quiet, initial=k0)
        self.live = None
        if viewer == "rerun":
            from bench.viewer import LiveViewer

            self.live = LiveViewer(out, rp.seq.intrinsics)
        self.ck_every = cfg.checkpoint_every if cfg.replay.mode == "lockstep" else 0
        self.sim_per_wall = cfg.replay.speed if cfg.replay.mode == "realtime" else 1.0
        self.n_done, self.kf_at_ckpt = k0, len(st.kf_ids)

    def _kf_row(self, kf_id: int, integrated_s: float, losses: list[float]) -> None:
        """One ``latency_kf.csv`` row: arrival = the keyframe's frame release, ``integrated_s`` (NaN =
        never) on the simulated clock, own iterations and their first / last loss."""
        st = self.st
        first, last = (losses[0], losses[-1]) if losses else (float("nan"), float("nan"))
        st.kf_log.write(f"{kf_id},{st.sched.get(kf_id, float('nan')):.6f},{st.tracked_at.get(kf_id, float('nan')):.6f},"
                        f"{integrated_s:.6f},{len(losses)},{first},{last},{_settled_iter(losses)}")

    def on_map_event(self, ev) -> None:
        st = self.st
        st.mapping_s += ev.end - ev.start
        if self.live is not None:
            self.live.map_event(ev, self.mapper)
        if ev.kind == "work":  # a unit of the time-budgeted schedule (rows: _write_schedule)
            return
        if ev.kind == "frame":
            st.n_frames_mapped += 1
        elif ev.kind == "keyframe":
            s = ev.stats
            if not s.scheduled:  # trained in this call: integrated after insertion + integrate_iters iterations
                n = min(self.cfg.mapper.schedule.integrate_iters, len(s.iter_ms))
                wall_s = (s.insert_ms + sum(s.iter_ms[:n])) / 1000.0
                self._kf_row(ev.kf_id, ev.start + wall_s * self.sim_per_wall if s.iter_ms else ev.end, list(s.losses))
            if self.mapper is not None:
                st.n_mapped += 1
                n_submaps = self.mapper.stats().n_submaps
                st.mem_log.write(f"{st.n_mapped},{self.mapper.memory_bytes()},"
                                 f"{1 if n_submaps is None else n_submaps}")
        else:
            rec = ev.stats.as_record()
            st.loop_events.append({"frame": ev.kf_id, "start_s": ev.start, "end_s": ev.end, **rec})
            self.log.info(f"pose update at frame {ev.kf_id}: {rec}")

    def load(self, pos: int) -> Frame | BadFrameError | _Dropped:
        """The camera: a frame as delivered (perturbed when ``replay.perturb`` says so)."""
        try:
            frame = self.rp.seq.load(pos)
        except BadFrameError as e:
            return e
        if not self.perturbs:
            return frame
        from bench import perturb

        out = perturb.apply(frame, self.perturbs)
        self.in_digest.update(perturb.digest(out))
        return _Dropped(frame.index, frame.timestamp) if out is None else out

    def consume(self, frame: Frame | BadFrameError | _Dropped) -> FrameOutcome:
        st = self.st
        if isinstance(frame, _Dropped):
            st.n_perturb_dropped += 1
            st.frames_log.write(f"{frame.index},{frame.timestamp:.6f},dropped,,")
            return FrameOutcome("dropped", False)
        if isinstance(frame, BadFrameError):
            if self.cfg.dataset.on_bad_frame == "error":
                raise BenchError(str(frame)) from None
            self.log.warning(f"skipping frame {frame.index}: {frame}")
            st.n_skipped += 1
            st.frames_log.write(f"{frame.index},,skipped,,")
            return FrameOutcome("skipped", False)
        pos = frame.index
        if self.blackout[0] <= pos < self.blackout[1]:  # scripted camera failure: black image, no depth
            frame = dataclasses.replace(frame, rgb=np.zeros_like(frame.rgb), depth=np.zeros_like(frame.depth))
        st.frames[pos] = _FrameMeta(frame.timestamp, frame.gt_pose)
        st.sched[frame.index] = self.sched_of[pos]
        res = self.slam.step(frame).track
        if self.live is not None:
            self.live.frame(frame, res)
        now = self.rp.replay.sim.now()
        for kf in res.new_keyframes:
            st.tracked_at[kf.kf_id] = now
            st.kf_ids.append(kf.kf_id)
        if res.ok:
            st.online.write(se3.pose_to_tum(frame.timestamp, res.pose))
        else:
            st.n_lost += 1
        upd = res.pose_update.kind.value if res.pose_update is not None else ""
        st.frames_log.write(f"{pos},{frame.timestamp:.6f},{res.state.value},{res.map_generation},{upd}")
        return FrameOutcome(res.state.value, bool(res.new_keyframes))

    def on_timing(self, tm: FrameTiming) -> None:
        self.st.lat_log.write(tm.csv(tm.position))
        self.bar.update(1)
        self.n_done += 1
        if self.ck_every > 0 and len(self.st.kf_ids) - self.kf_at_ckpt >= self.ck_every and not tm.dropped:
            _save_checkpoint(self.out, self.n_done, tm.end_s, self.tracker, self.mapper, self.st, self.resample)
            self.kf_at_ckpt = len(self.st.kf_ids)

    def _write_schedule(self) -> None:
        """Time-budgeted mapper: ``schedule.csv`` and the ``latency_kf.csv`` rows of its keyframes."""
        from ngel.mapping.budgeted import BudgetedMapper

        if not isinstance(self.mapper, BudgetedMapper):
            return
        recs = self.mapper.stats().schedule
        for r in recs:
            self._kf_row(r.kf_id, r.integrated_s, self.mapper.own_losses.get(r.kf_id, []))
        fmt = lambda x: "" if np.isnan(x) else f"{x:.6f}"  # noqa: E731
        rows = [f"{r.kf_id},{r.submap},{fmt(r.arrival_s)},{fmt(r.inserted_s)},{fmt(r.integrated_s)},"
                f"{fmt(r.next_arrival_s)},{r.first_block},{r.iters_before_next},{r.iters},{r.backfill_iters}"
                for r in recs]
        rf.write_text(self.out / rf.SCHEDULE, "\n".join([rf.SCHEDULE_HEADER, *rows]) + "\n")

    def run(self, k0: int, t_sim0: float) -> list[tuple[float, np.ndarray]]:
        """Replay plan entries ``k0..``, drain the mapper, close the tracker -> its final trajectory."""
        try:
            self.rp.replay.run(self.consume, self.on_timing, plan=self.rp.plan[k0:], load=self.load, t_sim0=t_sim0)
            t_finish = time.perf_counter()
            self.slam.finish()
            self.st.mapping_s += time.perf_counter() - t_finish
            self._write_schedule()
        except BaseException:  # Ctrl-C, a bad frame, a crash: stop mapping and the tracker before leaving
            self.slam.abort()
            self.tracker.close()
            raise
        finally:
            self.bar.close()
            self.st.close()
            if self.live is not None:
                self.log.info(f"live recording: {self.live.close()}")
        final = self.tracker.final_trajectory()
        self.tracker.close()
        return final


def _write_trajectories(out: Path, final: list[tuple[float, np.ndarray]], st: _RunState) -> None:
    """Stage 6: ``traj_est.tum``, ``traj_gt.tum`` and ``traj_kf_est.tum``."""
    rf.write_tum(out / rf.TRAJ_EST, final)
    gt_traj = [(f.timestamp, f.gt_pose) for _, f in sorted(st.frames.items()) if f.gt_pose is not None]
    rf.write_tum(out / rf.TRAJ_GT, gt_traj)
    est_by_t = {round(t, 6): T for t, T in final}
    kf_traj = []
    for kid in st.kf_ids:
        f = st.frames.get(kid)
        if f is not None and round(f.timestamp, 6) in est_by_t:
            kf_traj.append((f.timestamp, est_by_t[round(f.timestamp, 6)]))
    rf.write_tum(out / rf.TRAJ_KF_EST, kf_traj)


def _run_stats(cfg: RunConfig, rp: _ReplayPlan, out: Path, st: _RunState, mapper, final, k0: int,
               resumed: bool, log: logging.Logger, quiet: bool) -> dict[str, Any]:
    """Stage 7: the runner's own measurements; with a mapper, also renders the evaluation views and mesh."""
    n_dropped = _count_dropped(out / rf.LATENCY)
    plan = rp.plan
    metrics: dict[str, Any] = {
        "n_frames": len(plan),
        "n_processed": len(plan) - n_dropped,
        "n_dropped": n_dropped,
        "n_tracked": len(final),
        "n_lost": st.n_lost,
        "n_skipped": st.n_skipped,
        "n_keyframes": len(st.kf_ids),
        "loop_events": st.loop_events,
        "resumed_from_frame": k0 if resumed else None,
    }
    if mapper is not None:
        from bench.render_eval import render_and_save

        mstats = mapper.stats()
        metrics.update(mstats.scalars())
        if mstats.loop_events:
            metrics["loop_closing"] = [e.as_record() for e in mstats.loop_events]
        metrics["map_mb"] = mapper.memory_bytes() / 1e6
        metrics["mapping_s"] = st.mapping_s
        metrics["n_frames_mapped"] = st.n_frames_mapped if mapper.inputs is MapperInput.FRAMES else st.n_mapped
        progress.stage("render", quiet)
        render_and_save(cfg, rp.seq, mapper, out, [p for p, _ in plan], final, log, quiet)
    return metrics


def _evaluate(out: Path, metrics: dict[str, Any], log: logging.Logger, t_wall0: float) -> dict[str, Any]:
    """Stage 8: evaluate the folder (``eval.json``) and compose the summary record
    (:func:`bench.runfolder.summary_of`)."""
    metrics["wall_s"] = time.perf_counter() - t_wall0
    try:
        from bench.eval.evaluate import evaluate_run
    except ImportError:
        log.warning("evaluators not available; metrics.json has run statistics only")
        return metrics
    import torch

    # flush-to-zero speeds up mapping but makes scipy's cKDTree (mesh metrics) segfault on some
    # inputs: evaluate with IEEE denormals, as `bench eval` in a fresh process does
    torch.set_flush_denormal(False)
    metrics = rf.summary_of(evaluate_run(out), metrics)
    metrics["wall_s"] = time.perf_counter() - t_wall0
    return metrics


def run(cfg: RunConfig, out: Path, quiet: bool = False, resample: bool = True, overwrite: bool = False,
        viewer: str | None = None) -> RunResult:
    """One run of ``cfg`` into the run folder ``out`` (stages above, in order). Named ablations become
    typed ``mapper.variant`` fields and the registry checks the components before anything else; the
    sequence and the requested frames are checked before the folder is touched; the folder is guarded
    by :func:`bench.outdir.guard_run_folder` (refused when it holds a run unless ``overwrite``; locked;
    an old run is replaced only when this one has finished). On an error the summary record is
    written with status ``failed`` (no metrics) and the exception propagates; an interrupt (Ctrl-C,
    a signal) leaves the folder unfinished, to resume from its checkpoint. ``viewer="rerun"`` also logs
    the run live to ``out/live.rrd`` (:class:`bench.viewer.LiveViewer`)."""
    from bench.ablations import apply_ablations
    from bench.outdir import guard_run_folder
    from ngel import registry

    cfg = apply_ablations(cfg)  # named ablations -> typed mapper.variant fields, before anything is built
    registry.check(cfg)  # unknown component / invalid options: fail before the run folder is touched
    out = Path(out)
    rp = _plan_replay(cfg, resample)
    with guard_run_folder(out, overwrite=overwrite):
        return _run_in(cfg, out, rp, quiet, resample, None, viewer)


def _run_in(cfg: RunConfig, out: Path, rp: _ReplayPlan, quiet: bool, resample: bool, _ckpt: dict | None,
            viewer: str | None = None) -> RunResult:
    log = _prepare_folder(cfg, out, _ckpt, quiet)
    try:
        return _run_stages(cfg, out, log, quiet, resample, _ckpt, rp, viewer)
    except Exception as e:
        if not rf.is_finished_run(out):
            try:
                rf.write_summary(out, {}, status=rf.FAILED, error=" ".join(str(e).split()) or type(e).__name__)
            except OSError:
                pass
        raise


def _run_stages(cfg: RunConfig, out: Path, log: logging.Logger, quiet: bool, resample: bool,
                ckpt: dict | None, rp: _ReplayPlan, viewer: str | None = None) -> RunResult:
    t_wall0 = time.perf_counter()
    _seed_everything(cfg)
    log.info(rp.summary)
    _log_data_warnings(rp, log)
    st = _RunState(out)
    tracker, mapper, k0, t_sim0 = _build_components(cfg, rp, out, st, ckpt, log)
    replayer = _Replayer(cfg, rp, out, st, tracker, mapper, log, resample, k0, quiet, viewer)
    final = replayer.run(k0, t_sim0)
    if not final:  # a run that measured nothing is a failed run, never a finished one
        raise BenchError(f"no frame was tracked: {st.n_skipped} skipped, {st.n_lost} lost of the {len(rp.plan)} "
                         f"replayed frames; nothing to evaluate")
    _write_trajectories(out, final, st)
    metrics = _run_stats(cfg, rp, out, st, mapper, final, k0, ckpt is not None, log, quiet)
    if replayer.perturbs:
        metrics["n_perturb_dropped"] = st.n_perturb_dropped
        if ckpt is None:  # a resumed run did not see (nor hash) the frames before its checkpoint
            metrics["perturb_digest"] = replayer.in_digest.hexdigest()
    progress.stage("evaluate", quiet)
    metrics = _evaluate(out, metrics, log, t_wall0)
    rf.write_summary(out, metrics)  # written last: a finished run's mark
    (out / CKPT).unlink(missing_ok=True)
    log.info(f"done in {metrics['wall_s']:.1f} s")
    return RunResult(out, metrics)


def _count_dropped(path: Path) -> int:
    with open(path) as f:
        next(f, None)
        return sum(1 for line in f if line.rstrip().endswith(",1"))


def memory_cap_bytes(cfg: RunConfig) -> int:
    """Map memory cap: ``memory_cap_mb`` or, when 0, half of the RAM available at start."""
    if cfg.memory_cap_mb > 0:
        return int(cfg.memory_cap_mb * 1e6)
    try:
        avail = os.sysconf("SC_AVPHYS_PAGES") * os.sysconf("SC_PAGE_SIZE")
    except (ValueError, OSError):
        avail = 8 * 2**30
    return int(avail // 2)
