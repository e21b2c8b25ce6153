"""Per-frame diagnostics and failure detection, from the run folder only.

Reads ``frames.csv`` (or ``latency.csv`` for older runs: no timestamps then), ``traj_est.tum``,
``traj_gt.tum``, ``traj_kf_est.tum`` and ``renders/``; writes two tables into the run folder:

``per_frame.csv`` (:data:`PER_FRAME_HEADER`), one row per replayed frame (sequence position):
  ``timestamp`` [s]; ``state`` (ok | lost | initializing | skipped | dropped); ``is_keyframe`` (0/1,
  in the final keyframe trajectory); ``event`` (``;``-joined: ``lost`` at the first frame of a lost
  stretch, ``recovered`` at the next tracked frame, ``reinit`` (initialising again after having
  tracked), ``new_map`` (tracker map generation grew), ``loop`` / ``map_merge`` (tracker pose update),
  ``rpe_spike``); ``ate_cm``: absolute translational error after the same association and SE(3)
  alignment as the ATE (evo); ``rpe_trans_cm`` / ``rpe_rot_deg``: evo RPE to the tracked frame
  ``rpe_delta`` tracked frames earlier (same association and alignment); ``depth_l1_cm`` /
  ``psnr_db``: of the frame's render (at the estimated pose when the run has such renders, else at
  the reference pose), for evaluated frames. Empty cell where a value does not apply.

``failures.csv`` (:data:`FAILURES_HEADER`): one row per failure, with its first frame:
  ``lost`` (a stretch of lost frames: ``end_frame`` its last, ``value`` its length), ``rpe_spike``
  (``value`` the RPE, ``threshold`` k x the run's median; ``detail`` trans or rot), ``reinit``,
  ``new_map`` (``value`` the new generation).

A spike is an RPE above ``spike_k`` x the run's median of that RPE and above an absolute floor
(``spike_min_cm`` / ``spike_min_deg``), so noise-level RPEs of exact (GT) runs are not flagged.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from bench import runfolder as rf
from bench.errors import BenchError
from ngel.config import ConfigError, DiagnosticsConfig

PER_FRAME, FAILURES = rf.PER_FRAME, rf.FAILURES
PER_FRAME_HEADER, FAILURES_HEADER = rf.PER_FRAME_HEADER, rf.FAILURES_HEADER


@dataclass
class FrameRow:
    frame: int
    timestamp: float | None
    state: str
    map_generation: int | None = None
    pose_update: str = ""
    is_keyframe: bool = False
    events: list[str] | None = None
    ate_cm: float | None = None
    rpe_trans_cm: float | None = None
    rpe_rot_deg: float | None = None
    depth_l1_cm: float | None = None
    psnr_db: float | None = None


@dataclass(frozen=True)
class Failure:
    kind: str
    frame: int
    end_frame: int | None = None
    value: float | None = None
    threshold: float | None = None
    detail: str = ""


def _key(t: float) -> int:
    return int(round(t * 1e6))


def _cell(v) -> str:
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return ""
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def read_frames(run_dir: Path) -> list[FrameRow]:
    """Frame rows from ``frames.csv`` (``latency.csv`` when absent: no timestamps, dropped frames kept)."""
    p = run_dir / rf.FRAMES
    rows: list[FrameRow] = []
    if p.is_file():
        t = rf.read_table(p, ("frame", "timestamp", "state"))
        cols = zip(t.text("frame"), t.num("timestamp"), t.text("state"), t.num("map_generation"), t.text("pose_update"))
        for n, (frame, ts, state, gen, upd) in enumerate(cols, 2):
            try:
                rows.append(FrameRow(int(frame), float(ts) if ts == ts else None,  # NaN: skipped frame
                                     state, int(gen) if gen == gen else None, upd))
            except (TypeError, ValueError) as e:
                raise BenchError(f"{p}:{n}: {e}") from None
        return rows
    lat = run_dir / rf.LATENCY
    if not lat.is_file():
        raise FileNotFoundError(f"{run_dir}: neither frames.csv nor latency.csv")
    t = rf.read_table(lat, ("frame", "state"))
    try:
        return [FrameRow(int(f), None, s) for f, s in zip(t.text("frame"), t.text("state"))]
    except ValueError as e:
        raise BenchError(f"{lat}: {e}") from None


def _renders(run_dir: Path) -> dict[int, tuple[float | None, float | None]]:
    """frame -> (depth L1 [cm], PSNR [dB]) of its render; estimated pose preferred over reference."""
    from bench.eval import image

    root = run_dir / rf.RENDERS
    gt_dir = root / rf.GT_FRAMES
    if not gt_dir.is_dir():
        return {}
    protos = sorted(p.parent.name for p in root.glob(f"*/{rf.FRAMES_TXT}"))
    pose = "est" if any((root / pr / "est").is_dir() for pr in protos) else "gt"
    out: dict[int, tuple[float | None, float | None]] = {}
    for pr in protos:
        d = root / pr / pose
        if not d.is_dir():
            continue
        for f in sorted(d.glob("*.rgb.png")) + sorted(d.glob("*.depth.png")):
            i = int(f.name.split(".")[0])
            if i in out:
                continue
            l1 = ps = None
            rd, gd = d / rf.render_name(i, ".depth.png"), gt_dir / rf.render_name(i, ".depth.png")
            if rd.is_file() and gd.is_file():
                l1 = image.depth_l1_cm(image.read_depth(rd), image.read_depth(gd))
            rc, gc = d / rf.render_name(i, ".rgb.png"), gt_dir / rf.render_name(i, ".rgb.png")
            if rc.is_file() and gc.is_file():
                ps = image.psnr(image.read_rgb(rc), image.read_rgb(gc))
            out[i] = (l1, ps)
    return out


def diagnose(run_dir: str | Path, settings: DiagnosticsConfig | None = None) -> tuple[list[FrameRow], list[Failure], list[str]]:
    """Per-frame rows, failures and notes of a run folder (nothing written)."""
    from bench.eval import trajectory as tr

    run_dir = Path(run_dir)
    settings = settings or DiagnosticsConfig()
    notes: list[str] = []
    rows = read_frames(run_dir)
    by_t = {_key(r.timestamp): r for r in rows if r.timestamp is not None}
    if not by_t:
        notes.append("diagnostics: no frame timestamps (frames.csv missing): no per-frame trajectory errors")
    gt_p, est_p, kf_p = run_dir / rf.TRAJ_GT, run_dir / rf.TRAJ_EST, run_dir / rf.TRAJ_KF_EST
    if kf_p.is_file():
        for t in rf.read_tum(kf_p)[:, 0]:
            if _key(t) in by_t:
                by_t[_key(t)].is_keyframe = True
    rpe = None
    if by_t and gt_p.is_file() and est_p.is_file():
        est, gt = rf.read_tum(est_p), rf.read_tum(gt_p)
        try:
            al = tr.align_and_errors(est, gt)
            for t, e in zip(al.t, al.errors_cm):
                if _key(t) in by_t:
                    by_t[_key(t)].ate_cm = float(e)
            rpe = tr.relative_errors(est, gt, delta=settings.rpe_delta)
            for t, a, b in zip(rpe.t, rpe.trans_cm, rpe.rot_deg):
                if _key(t) in by_t:
                    by_t[_key(t)].rpe_trans_cm, by_t[_key(t)].rpe_rot_deg = float(a), float(b)
        except BenchError as e:
            notes.append(f"diagnostics: trajectory errors skipped: {e}")
    by_frame = {r.frame: r for r in rows}
    for i, (l1, ps) in _renders(run_dir).items():
        if i in by_frame:
            by_frame[i].depth_l1_cm, by_frame[i].psnr_db = l1, ps

    failures: list[Failure] = []
    for r in rows:
        r.events = []
    # tracking-state events over the frames the tracker saw (dropped / skipped frames are not its failures)
    prev_state, seen_ok, gen = None, False, None
    stretch: list[int] | None = None  # current lost stretch: [first frame, last frame, length]
    for r in (r for r in rows if r.state not in ("dropped", "skipped")):
        if r.state == "lost":
            if stretch is None:
                r.events.append("lost")
                stretch = [r.frame, r.frame, 0]
            stretch[1], stretch[2] = r.frame, stretch[2] + 1
        elif stretch is not None:
            if r.state == "ok":
                r.events.append("recovered")
            failures.append(Failure("lost", stretch[0], stretch[1], float(stretch[2])))
            stretch = None
        if r.state == "initializing" and seen_ok and prev_state != "initializing":
            r.events.append("reinit")
            failures.append(Failure("reinit", r.frame))
        if r.map_generation is not None:
            if gen is not None and r.map_generation > gen:
                r.events.append("new_map")
                failures.append(Failure("new_map", r.frame, value=float(r.map_generation)))
            gen = r.map_generation
        if r.pose_update in ("loop", "map_merge"):
            r.events.append(r.pose_update)
        seen_ok = seen_ok or r.state == "ok"
        prev_state = r.state
    if stretch is not None:
        failures.append(Failure("lost", stretch[0], stretch[1], float(stretch[2])))
    # RPE spikes
    if rpe is not None and len(rpe.t):
        for name, vals, floor, attr in (("trans", rpe.trans_cm, settings.spike_min_cm, "rpe_trans_cm"),
                                        ("rot", rpe.rot_deg, settings.spike_min_deg, "rpe_rot_deg")):
            thr = settings.spike_k * float(np.median(vals))
            for r in rows:
                v = getattr(r, attr)
                if v is not None and v > thr and v > floor:
                    if "rpe_spike" not in r.events:
                        r.events.append("rpe_spike")
                    failures.append(Failure("rpe_spike", r.frame, value=v, threshold=thr, detail=name))
    failures.sort(key=lambda f: (f.frame, f.kind))
    return rows, failures, notes


def summarise(rows: list[FrameRow], failures: list[Failure], settings: DiagnosticsConfig) -> dict:
    """Keys for the evaluation record (``diag_*``); list of failures capped at 50 (all in failures.csv)."""
    def med(attr: str) -> float | None:
        v = [getattr(r, attr) for r in rows if getattr(r, attr) is not None]
        return float(np.median(v)) if v else None

    def rmse(attr: str) -> float | None:
        v = np.array([getattr(r, attr) for r in rows if getattr(r, attr) is not None])
        return float(np.sqrt(np.mean(v**2))) if len(v) else None

    kinds = [f.kind for f in failures]
    return {
        "diag_n_frames": len(rows),
        "diag_n_lost_frames": sum(r.state == "lost" for r in rows),
        "diag_n_lost_stretches": kinds.count("lost"),
        "diag_n_rpe_spikes": len({f.frame for f in failures if f.kind == "rpe_spike"}),
        "diag_n_reinit": kinds.count("reinit"),
        "diag_n_new_map": kinds.count("new_map"),
        "diag_first_failure_frame": failures[0].frame if failures else None,
        "diag_rpe_trans_cm_median": med("rpe_trans_cm"), "diag_rpe_trans_cm_rmse": rmse("rpe_trans_cm"),
        "diag_rpe_rot_deg_median": med("rpe_rot_deg"), "diag_rpe_rot_deg_rmse": rmse("rpe_rot_deg"),
        "diag_spike_k": settings.spike_k, "diag_rpe_delta": settings.rpe_delta,
        "failures": [{k: v for k, v in f.__dict__.items() if v not in (None, "")} for f in failures[:50]],
    }


def write_tables(run_dir: Path, rows: list[FrameRow], failures: list[Failure]) -> None:
    lines = [PER_FRAME_HEADER]
    for r in rows:
        lines.append(",".join(_cell(v) for v in (
            r.frame, None if r.timestamp is None else f"{r.timestamp:.6f}", r.state, int(r.is_keyframe), ";".join(r.events or []), r.ate_cm, r.rpe_trans_cm,
            r.rpe_rot_deg, r.depth_l1_cm, r.psnr_db)))
    rf.write_text(run_dir / PER_FRAME, "\n".join(lines) + "\n")
    lines = [FAILURES_HEADER] + [",".join(_cell(v) for v in (f.kind, f.frame, f.end_frame, f.value, f.threshold, f.detail))
                                 for f in failures]
    rf.write_text(run_dir / FAILURES, "\n".join(lines) + "\n")


def settings_from_config(cfg: dict) -> DiagnosticsConfig:
    """From ``config.yaml``'s ``eval.diagnostics`` (defaults where absent, e.g. older runs)."""
    ev = cfg.get("eval") if isinstance(cfg.get("eval"), dict) else {}
    d = ev.get("diagnostics") if isinstance(ev.get("diagnostics"), dict) else {}
    try:
        return DiagnosticsConfig(**d)
    except (TypeError, ConfigError) as e:
        raise BenchError(f"config.yaml: eval.diagnostics: {e}") from None


def run_diagnostics(run_dir: str | Path, cfg: dict, res: dict, notes: list[str]) -> None:
    """Evaluator step: write per_frame.csv and failures.csv, add the summary keys to ``res``."""
    run_dir = Path(run_dir)
    s = settings_from_config(cfg)
    rows, failures, n = diagnose(run_dir, s)
    notes.extend(n)
    write_tables(run_dir, rows, failures)
    res.update(summarise(rows, failures, s))
