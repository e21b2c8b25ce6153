"""The run-folder contract: every file a run folder holds, its format, who writes it, and how to read it.

A run folder is written by :mod:`bench.runner` (and :mod:`bench.render_eval`) and read by the
evaluators, tables, figures, report, sweep and regression, only through this module.

Files (names are the constants below; all whole-file writes are atomic, see :mod:`bench.io`):

==========================  ==========  =================================================================
``config.yaml``             runner      the resolved :class:`~ngel.config.RunConfig` (written first)
``run.log``                 runner      text log
``latency.csv``             runner      per replayed frame, :data:`LATENCY_HEADER` (simulated seconds)
``latency_kf.csv``          runner      per keyframe, :data:`KF_HEADER` (simulated seconds)
``memory.csv``              runner      per integrated keyframe, :data:`MEMORY_HEADER` (bytes)
``schedule.csv``            runner      time-budgeted mapping only: per keyframe, :data:`SCHEDULE_HEADER`
                                        (simulated seconds; iteration counts; written when replay ends)
``frames.csv``              runner      per consumed frame, :data:`FRAMES_HEADER` (timestamp [s], tracking
                                        state or dropped/skipped, tracker map generation, pose-update kind)
``traj_online.tum``         runner      pose as estimated when each frame was tracked
``traj_est.tum``            runner      the tracker's final trajectory
``traj_kf_est.tum``         runner      final poses of the keyframes
``traj_gt.tum``             runner      reference poses of the replayed frames
``renders/<protocol>/<pose>/%06d.{rgb.png,depth.png,unc.npy,submap.png}``  render step (see below)
``renders/<protocol>/frames.txt``, ``renders/gt_frames/``, ``renders/loop/``  render step
``mesh.ply``                render      fused mesh (binary PLY, metres, world frame of the estimate)
``gt_mesh.txt``             render      path of the dataset's reference mesh
``gt_to_est.json``          render      ``{"T": 4x4}`` reference frame -> estimate's world frame
``checkpoint.pt``           runner      resume state (lock-step only; removed when the run finishes)
``metrics.json``            runner      the **summary record** (written last)
``eval.json``               evaluator   the **evaluation record** (``bench eval`` rewrites it)
``.lock``                   runner      ``flock``-ed by the process writing the folder (holds its pid)
``.replaced/``              runner      an older run's files while ``--overwrite`` replaces it
``per_frame.csv``           evaluator   per replayed frame, :data:`PER_FRAME_HEADER` (``bench/eval/diagnostics.py``)
``failures.csv``            evaluator   one row per detected failure, :data:`FAILURES_HEADER`
``report.html``             report      ``bench report`` (self-contained HTML)
``view.rrd``, ``live.rrd``  viewer      Rerun recordings (``bench view``; ``bench run --viewer rerun``)
==========================  ==========  =================================================================

TUM trajectories: one line ``t tx ty tz qx qy qz qw`` per pose, camera-to-world, metres, OpenCV axes.
Depth renders: 16-bit PNG, metres = value / :data:`DEPTH_PNG_SCALE` (0 = no depth), whatever the
dataset's own depth scale. Colour renders: 8-bit RGB PNG. ``unc.npy``: float32 variance sigma^2 [m^2].
``submap.png``: 16-bit, chosen sub-map index + 1.

Records and their one precedence rule
-------------------------------------
* The **summary record** ``metrics.json`` is written by the runner when a run ends: the evaluation
  made at the end of the run overlaid by the runner's own measurements (counts, final map size,
  wall time: the runner saw them happen), plus ``status`` (:data:`FINISHED` or :data:`FAILED`, with
  ``error``). A folder with ``config.yaml`` and no summary record is :data:`RUNNING` (or was killed;
  a checkpoint lets ``bench run --resume`` continue it). Summaries written before the ``status``
  field existed count as finished (their presence marked a finished run).
* The **evaluation record** ``eval.json`` is written by the evaluator, from the folder's files only;
  ``bench eval`` may rewrite it later (e.g. with LPIPS), so it is the newest evaluation.
* **Precedence** (:func:`merge_records`, used by everyone who shows a run's metrics): start from the
  summary record; every non-null value of the evaluation record replaces it; a null evaluation value
  only fills a key the summary lacks.
"""
from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from bench.errors import BenchError
from bench.io import AppendLog, OutputError, write_bytes, write_image, write_json, write_npy, write_text
from ngel.textfile import read_text

__all__ = ["AppendLog", "OutputError", "write_bytes", "write_image", "write_json", "write_npy", "write_text"]

# ----------------------------------------------------------------------------- names
CONFIG = "config.yaml"
RUN_LOG = "run.log"
LATENCY = "latency.csv"
LATENCY_KF = "latency_kf.csv"
MEMORY = "memory.csv"
SCHEDULE = "schedule.csv"
FRAMES = "frames.csv"
PER_FRAME = "per_frame.csv"
FAILURES = "failures.csv"
TRAJ_ONLINE = "traj_online.tum"
TRAJ_EST = "traj_est.tum"
TRAJ_KF_EST = "traj_kf_est.tum"
TRAJ_GT = "traj_gt.tum"
MESH = "mesh.ply"
GT_MESH = "gt_mesh.ply"  # a reference mesh copied into the folder (optional)
GT_MESH_REF = "gt_mesh.txt"
GT_TO_EST = "gt_to_est.json"
CHECKPOINT = "checkpoint.pt"
SUMMARY = "metrics.json"
EVALUATION = "eval.json"
ORB_LOG = "orbslam3.log"
ORB_EVENTS = "orbslam3_events"  # loop / map-merge updates the ORB-SLAM3 tracker recorded (<log stem>_events)
RENDERS = "renders"
GT_FRAMES = "gt_frames"
LOOP_RENDERS = "loop"
FRAMES_TXT = "frames.txt"
LOCK = ".lock"  # see bench.outdir
REPLACED = ".replaced"
REPORT_HTML = "report.html"  # bench report (bench/report.py)
VIEW_RRD = "view.rrd"  # bench view (bench/viewer.py): Rerun recording of the finished folder
LIVE_RRD = "live.rrd"  # bench run --viewer rerun: Rerun recording logged while the run went
APPEND_LOGS = (LATENCY, LATENCY_KF, TRAJ_ONLINE, MEMORY, FRAMES)  # flushed per line; truncated on resume
RENDER_SUFFIXES = (".rgb.png", ".depth.png", ".unc.npy", ".submap.png")

# ----------------------------------------------------------------------------- headers
LATENCY_HEADER = "frame,scheduled_s,start_s,end_s,state,keyframe,dropped"
KF_HEADER = "kf_id,arrival_s,tracked_s,integrated_s,iters,loss_first,loss_last,loss_settled_iter"
MEMORY_HEADER = "kf_index,map_bytes,n_submaps"
# per keyframe of the time-budgeted schedule (ngel.mapping.scheduler.KeyframeRecord): times on the mapper's
# clock (the replay's simulated seconds; empty = never), own-iteration counts
SCHEDULE_HEADER = ("kf_id,submap,arrival_s,inserted_s,integrated_s,next_arrival_s,first_block,iters_before_next,"
                   "iters,backfill_iters")
FRAMES_HEADER = "frame,timestamp,state,map_generation,pose_update"
PER_FRAME_HEADER = "frame,timestamp,state,is_keyframe,event,ate_cm,rpe_trans_cm,rpe_rot_deg,depth_l1_cm,psnr_db"
FAILURES_HEADER = "kind,frame,end_frame,value,threshold,detail"
LATENCY_COLS = tuple(LATENCY_HEADER.split(","))
KF_COLS = tuple(KF_HEADER.split(","))
MEMORY_COLS = tuple(MEMORY_HEADER.split(","))
SCHEDULE_COLS = tuple(SCHEDULE_HEADER.split(","))

# ----------------------------------------------------------------------------- encodings
DEPTH_PNG_SCALE = 5000.0  # renders/*.depth.png: metres = value / 5000

# ----------------------------------------------------------------------------- status
FINISHED, FAILED, RUNNING = "finished", "failed", "running"
RECORD_FIELDS = ("status", "error")  # summary-record fields that are not metrics


def render_name(position: int, suffix: str) -> str:
    """``%06d<suffix>`` (suffix one of :data:`RENDER_SUFFIXES`)."""
    return f"{position:06d}{suffix}"


def depth_png(depth_m: np.ndarray) -> np.ndarray:
    """Float depth [m] (NaN = none) -> uint16 PNG values (metres x :data:`DEPTH_PNG_SCALE`, clipped)."""
    return np.clip(np.round(np.nan_to_num(depth_m) * DEPTH_PNG_SCALE), 0, 65535).astype(np.uint16)


def rgb8(rgb: np.ndarray) -> np.ndarray:
    """Float colour in [0, 1] -> uint8 (rounded, clipped)."""
    return np.clip(np.round(rgb * 255.0), 0, 255).astype(np.uint8)


# ----------------------------------------------------------------------------- writers

def write_tum(path: str | Path, traj: list[tuple[float, np.ndarray]]) -> Path:
    """TUM trajectory of (timestamp [s], 4x4 camera-to-world) pairs, atomically."""
    from ngel.geometry import se3

    return write_text(path, "".join(se3.pose_to_tum(t, T) + "\n" for t, T in traj))


def write_mesh_ply(path: str | Path, vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray | None) -> Path:
    """Binary PLY (:func:`ngel.mesh.ply_bytes`: float32 xyz [m], uint8 rgb, int32 triangles), atomically."""
    from ngel.mesh import ply_bytes

    return write_bytes(path, ply_bytes(vertices, faces, colors))


def write_config(run_dir: Path, yaml_text: str) -> Path:
    return write_text(Path(run_dir) / CONFIG, yaml_text)


def write_summary(run_dir: Path, record: dict[str, Any], status: str = FINISHED, error: str = "") -> Path:
    """The summary record (``metrics.json``) with its ``status`` (and ``error`` when failed)."""
    rec = {**record, "status": status}
    if error:
        rec["error"] = error
    return write_json(Path(run_dir) / SUMMARY, rec)


def write_evaluation(run_dir: Path, record: dict[str, Any]) -> Path:
    return write_json(Path(run_dir) / EVALUATION, record)


def summary_of(evaluation: dict[str, Any], run_stats: dict[str, Any]) -> dict[str, Any]:
    """The runner's summary: the end-of-run evaluation overlaid by the runner's own measurements."""
    return {**evaluation, **run_stats}


# ----------------------------------------------------------------------------- readers

def read_json_dict(path: str | Path) -> dict[str, Any]:
    """A JSON object file as a dict; {} when absent, unreadable or not an object."""
    p = Path(path)
    if not p.is_file():
        return {}
    try:
        d = json.loads(p.read_text())
    except (ValueError, OSError):
        return {}
    return d if isinstance(d, dict) else {}


def read_summary(run_dir: str | Path) -> dict[str, Any]:
    return read_json_dict(Path(run_dir) / SUMMARY)


def read_evaluation(run_dir: str | Path) -> dict[str, Any]:
    return read_json_dict(Path(run_dir) / EVALUATION)


def merge_records(summary: dict[str, Any], evaluation: dict[str, Any]) -> dict[str, Any]:
    """The one precedence rule (module docstring): evaluation's non-null values win."""
    vals = dict(summary)
    vals.update({k: v for k, v in evaluation.items() if v is not None or k not in vals})
    return vals


def read_metrics(run_dir: str | Path) -> dict[str, Any]:
    """A run's metrics: :func:`merge_records` of its summary and evaluation records ({} when neither)."""
    return merge_records(read_summary(run_dir), read_evaluation(run_dir))


def run_status(run_dir: str | Path) -> str | None:
    """:data:`FINISHED`, :data:`FAILED`, :data:`RUNNING` (config written, no summary yet: running or
    killed), or None when ``run_dir`` is not a run folder. A summary without ``status`` (older runs),
    or with an unreadable one, counts as finished / failed respectively."""
    d = Path(run_dir)
    p = d / SUMMARY
    if p.is_file():
        rec = read_json_dict(p)
        if not rec:
            return FAILED
        st = rec.get("status", FINISHED)
        return st if st in (FINISHED, FAILED, RUNNING) else FAILED
    return RUNNING if (d / CONFIG).is_file() else None


def is_finished_run(run_dir: str | Path) -> bool:
    """True when the runner completed this folder (its summary record says finished)."""
    return run_status(run_dir) == FINISHED


def unfinished_reason(run_dir: str | Path) -> str | None:
    """None for a finished run, else why ``run_dir`` is not one (one line naming the folder or file):
    not a folder, not a run folder, running or killed, failed (with its error), or a summary record
    that is not a JSON object. The one test evaluators, reports, tables and sweeps apply."""
    d = Path(run_dir)
    if not d.is_dir():
        return f"{d}: not a folder"
    p = d / SUMMARY
    if not p.is_file():
        if not (d / CONFIG).is_file():
            return f"{d}: not a run folder (no {CONFIG}, no {SUMMARY})"
        return f"{d}: not a finished run (running or killed: no {SUMMARY}; continue it with bench run --resume)"
    try:
        rec = json.loads(read_text(p, "summary record"))
    except ValueError as e:
        return f"{p}: not valid JSON ({str(e).splitlines()[0]})"
    if not isinstance(rec, dict):
        return f"{p}: not a JSON object"
    status = rec.get("status", FINISHED)
    if status == FAILED:
        return f"{d}: run failed ({rec.get('error') or 'no error recorded'})"
    if status != FINISHED:
        return f"{d}: not a finished run (status {status!r})"
    return None


def require_finished(run_dir: str | Path) -> Path:
    """``run_dir`` as a Path when it is a finished run, else BenchError with :func:`unfinished_reason`."""
    why = unfinished_reason(run_dir)
    if why is not None:
        raise BenchError(why)
    return Path(run_dir)


def read_config(run_dir: str | Path) -> dict[str, Any] | None:
    """The resolved ``config.yaml`` as a plain dict (safe YAML; {} for an empty file), None when absent,
    unreadable or not a mapping (:func:`config_problem` says which)."""
    try:
        return _read_config(run_dir)
    except BenchError:
        return None


def config_problem(run_dir: str | Path) -> str | None:
    """None when ``config.yaml`` reads as a mapping, else one line naming the file and what is wrong."""
    try:
        _read_config(run_dir)
    except BenchError as e:
        return str(e)
    return None


def _read_config(run_dir: str | Path) -> dict[str, Any]:
    import yaml

    from ngel.textfile import TextFileError

    p = Path(run_dir) / CONFIG
    if not p.is_file():
        raise BenchError(f"{p}: missing")
    try:
        data = yaml.safe_load(read_text(p, "config file"))
    except TextFileError as e:
        raise BenchError(str(e)) from None
    except yaml.YAMLError as e:
        raise BenchError(f"{p}: invalid YAML ({str(e).splitlines()[0]})") from None
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise BenchError(f"{p}: not a YAML mapping")
    return data


def read_gt_to_est(run_dir: str | Path) -> np.ndarray | None:
    """``gt_to_est.json``: the 4x4 mapping the reference frame into the tracker's world (written by the
    render step), None when absent; BenchError naming the file when it is not a finite 4x4 matrix."""
    p = Path(run_dir) / GT_TO_EST
    if not p.is_file():
        return None
    try:
        A = np.asarray(json.loads(p.read_text())["T"], dtype=np.float64)
        if A.shape != (4, 4) or not np.isfinite(A).all():
            raise ValueError("not a finite 4x4 matrix")
    except (ValueError, KeyError, TypeError) as e:
        raise BenchError(f"{p}: {e}") from None
    return A


def read_tum(path: str | Path) -> np.ndarray:
    """(N, 8) float64 array ``t tx ty tz qx qy qz qw`` from a TUM file (``#`` comments allowed)."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such trajectory file")
    rows = []
    for ln, line in enumerate(read_text(path, "trajectory").splitlines(), 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = s.replace(",", " ").split()
        if len(parts) != 8:
            raise BenchError(f"{path}:{ln}: expected 8 numbers 't tx ty tz qx qy qz qw', got {len(parts)}")
        try:
            row = [float(p) for p in parts]
        except ValueError:
            raise BenchError(f"{path}:{ln}: not a number in '{s}'") from None
        if not np.isfinite(row).all():  # the runner writes no pose it does not have (lost frames)
            raise BenchError(f"{path}:{ln}: not a finite number in '{s}'")
        rows.append(row)
    return np.asarray(rows, dtype=np.float64).reshape(-1, 8)


@dataclass(frozen=True)
class CsvTable:
    """A run-folder CSV as its text cells (stripped; a short row is padded with ""), by column:
    :meth:`num` for numbers (float64, NaN where a cell is not a number), :meth:`text` for labels.
    What the evaluation of a run reads instead of a DataFrame: pandas alone took ~0.5 s to import."""

    path: Path
    columns: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]

    def __len__(self) -> int:
        return len(self.rows)

    def has(self, column: str) -> bool:
        return column in self.columns

    def text(self, column: str) -> list[str]:
        """The cells of ``column`` ("" for every row when the column is absent)."""
        if column not in self.columns:
            return [""] * len(self.rows)
        k = self.columns.index(column)
        return [r[k] for r in self.rows]

    def num(self, column: str) -> np.ndarray:
        """The cells of ``column`` as float64 (NaN where empty, not a number, or the column is absent)."""
        def f(c: str) -> float:
            try:
                return float(c)
            except ValueError:
                return float("nan")

        return np.array([f(c) for c in self.text(column)], dtype=np.float64)


def read_table(path: str | Path, required: tuple[str, ...]) -> CsvTable:
    """A run-folder CSV (header line, comma-separated cells, no quoting) as a :class:`CsvTable`;
    FileNotFoundError / BenchError naming the file when it is absent, empty, has a row longer than
    its header, or lacks a ``required`` column."""
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    lines = [ln for ln in read_text(path, "CSV file").splitlines() if ln.strip()]
    if not lines:
        raise BenchError(f"{path}: unreadable CSV (no header line)")
    cols = tuple(c.strip() for c in lines[0].split(","))
    rows = []
    for n, ln in enumerate(lines[1:], 2):
        cells = tuple(c.strip() for c in ln.split(","))
        if len(cells) > len(cols):
            raise BenchError(f"{path}:{n}: unreadable CSV ({len(cells)} cells, the header has {len(cols)})")
        rows.append(cells + ("",) * (len(cols) - len(cells)))
    missing = [c for c in required if c not in cols]
    if missing:
        raise BenchError(f"{path}: missing column(s) {', '.join(missing)}")
    return CsvTable(path, cols, tuple(rows))


@dataclass(frozen=True)
class MemoryLog:
    """``memory.csv`` as float arrays (NaN where a cell is not a number); ``n_submaps`` None when the
    column is absent."""

    kf_index: np.ndarray
    map_bytes: np.ndarray
    n_submaps: np.ndarray | None


def read_memory(path: str | Path) -> MemoryLog:
    """``memory.csv`` (needs ``kf_index`` and ``map_bytes``)."""
    t = read_table(path, MEMORY_COLS[:2])
    return MemoryLog(t.num("kf_index"), t.num("map_bytes"), t.num("n_submaps") if t.has("n_submaps") else None)
