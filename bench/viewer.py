"""Rerun recording (``.rrd``) of a run folder: ``bench view RUN_DIR``, and live logging during a run
(``bench run --viewer rerun``).

World frame: the run's (camera-to-world poses, metres, OpenCV camera axes: x right, y down, z
forward; logged as ``RDF``). Timelines: ``frame`` (sequence position of the replayed frame) and
``time`` (dataset timestamp, seconds). Entities written from a finished run folder:

- ``world/trajectory/{gt,est,online}``: ground truth (mapped into the map's world by
  ``gt_to_est.json``, the first frame's rigid transform), the tracker's final estimate and the pose
  as estimated when each frame was tracked; mesh, cameras and keyframes share that world frame;
- ``world/camera``: the estimated camera per frame (pinhole with the run's intrinsics);
- ``world/keyframes/<id>``: each keyframe's pose (and its image and depth when the dataset named
  in ``config.yaml`` is on disk, or the evaluation frames hold that frame);
- ``world/mesh``: the fused mesh (``mesh.ply``); ``world/submaps/anchors`` when the run folder
  records sub-map anchors;
- ``eval/{render,gt}/{rgb,depth}``, ``eval/uncertainty``, ``eval/depth_error``: fused renders
  next to the reference frames of one evaluation protocol, their sigma^2 and |depth error|;
- ``errors/*``: per-frame errors (``per_frame.csv`` when the run wrote it, else ATE per frame
  computed from the trajectories), ``stats/*``: map memory and per-frame tracking time;
- ``events/loop``: loop / pose-graph events.

What the run folder lacks is listed in ``ViewSummary.missing`` (and printed by ``bench view``).
"""
from __future__ import annotations

import contextlib
import csv
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterator

import numpy as np

from bench import runfolder as rf
from bench.errors import BenchError
from ngel.geometry import se3

UNC_LOG10_RANGE = (-4.0, 0.0)  # eval/uncertainty colour scale: log10 sigma^2 (depth variance, m^2)
ERR_RANGE_M = (0.0, 0.10)  # eval/depth_error colour scale [m]
PER_FRAME_ERRORS = ("ate_cm", "rpe_trans_cm", "rpe_rot_deg", "depth_l1_cm", "psnr_db")


class ViewerError(BenchError):
    """The viewer cannot run (rerun-sdk missing, no run folder)."""


@dataclass(frozen=True)
class ViewSummary:
    """Where the recording went, the entity paths written and what the run folder did not hold."""

    path: Path
    entities: tuple[str, ...]
    missing: tuple[str, ...] = field(default=())


def _rr():
    try:
        import rerun as rr
    except ImportError:
        raise ViewerError("rerun-sdk is not installed (pip install rerun-sdk==0.46.1, pinned in pyproject.toml)") from None
    return rr


def _colormap(x: np.ndarray, lo: float, hi: float, name: str = "turbo") -> np.ndarray:
    """uint8 RGB of ``x`` on a fixed [lo, hi] scale (NaN -> black)."""
    from matplotlib import colormaps

    t = np.clip((np.nan_to_num(x, nan=lo) - lo) / max(hi - lo, 1e-12), 0.0, 1.0)
    rgb = (colormaps[name](t)[..., :3] * 255).astype(np.uint8)
    rgb[~np.isfinite(x)] = 0
    return rgb


def _read_png(path: Path, flags: int | None = None) -> np.ndarray:
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED if flags is None else flags)
    if img is None:
        raise BenchError(f"{path}: unreadable image")
    return img[..., ::-1].copy() if img.ndim == 3 else img


# ----------------------------------------------------------------------------- run-folder reading
class _Run:
    """Thin reads of one run folder (names as written by bench.runner / bench.render_eval)."""

    def __init__(self, run_dir: Path) -> None:
        self.dir = run_dir
        self.missing: list[str] = []

    @contextlib.contextmanager
    def skip_bad(self, name: str, what: str) -> Iterator[None]:
        """Run the block; a malformed value in ``name`` (a bad number, a missing column) skips the rest of
        the block and is named in ``missing`` (``what``: what was not logged)."""
        try:
            yield
        except (ValueError, KeyError, TypeError, IndexError, AttributeError) as e:
            self.missing.append(f"{name} ({what} skipped: {type(e).__name__}: {e})")

    def tum(self, name: str) -> np.ndarray | None:
        p = self.dir / name
        if not p.is_file():
            self.missing.append(f"{name} (trajectory)")
            return None
        arr = rf.read_tum(p)
        return arr if len(arr) else None

    def csv_rows(self, name: str) -> list[dict[str, str]] | None:
        p = self.dir / name
        if not p.is_file():
            return None
        with open(p, newline="") as f:
            return list(csv.DictReader(f))

    def config(self) -> dict:
        cfg = rf.read_config(self.dir)
        if cfg is None:
            bad = "not a readable YAML mapping: " if (self.dir / rf.CONFIG).is_file() else ""
            self.missing.append(f"{rf.CONFIG} ({bad}intrinsics, dataset)")
        return cfg or {}

    def metrics(self) -> dict:
        """The run's metrics (:func:`bench.runfolder.read_metrics`); a record that is present but not a JSON
        object is named in ``missing``."""
        records = []
        for name in (rf.SUMMARY, rf.EVALUATION):
            p = self.dir / name
            records.append(rf.read_json_dict(p))
            if p.is_file() and not records[-1]:
                self.missing.append(f"{name} (not a readable JSON object: its counts and loop events absent)")
        if not (self.dir / rf.SUMMARY).is_file():
            self.missing.append(f"{rf.SUMMARY} (run not finished: loop events and counts absent)")
        return rf.merge_records(*records)

    def frame_of_time(self) -> dict[float, int]:
        """Timestamp -> frame position: ``per_frame.csv`` when present, else the tracked rows of
        ``latency.csv`` zipped with ``traj_online.tum`` (both written in tracking order)."""
        rows = self.csv_rows(rf.PER_FRAME)
        if rows:
            return {round(float(r["timestamp"]), 6): int(r["frame"]) for r in rows if r.get("timestamp")}
        lat = self.csv_rows(rf.LATENCY) or []
        online = self.dir / rf.TRAJ_ONLINE
        if not online.is_file():
            return {}
        ts = rf.read_tum(online)[:, 0]
        ok = [int(r["frame"]) for r in lat if r.get("state") == "ok" and r.get("dropped") != "1"]
        return {round(float(t), 6): f for t, f in zip(ts, ok)}


def _intrinsics(cfg: dict, seq) -> tuple[np.ndarray, int, int] | None:
    """(K, width, height): the dataset's when it is on disk, else ``config.yaml``'s explicit
    ``dataset.intrinsics`` (fx > 0), else None (cameras without a frustum)."""
    if seq is not None:
        K = seq.intrinsics
        return K.K, K.width, K.height
    from bench.eval.evaluate import _intrinsics as config_intrinsics

    return config_intrinsics(cfg)


def _open_dataset(run: _Run, cfg: dict):
    """The run's sequence when its dataset folder is on disk (keyframe images, intrinsics), else None."""
    ds = cfg.get("dataset") or {}
    try:
        from bench.loaders import open_sequence
        from bench.loaders.common import resolve_path
        from ngel.config import load_config

        if ds.get("path") and resolve_path(ds["path"]).is_dir():
            return open_sequence(load_config(run.dir / rf.CONFIG).dataset)
        if ds.get("path"):
            run.missing.append(f"keyframe images (dataset {ds.get('path')} not on disk; poses only)")
    except Exception as e:  # any dataset problem: poses only, say why
        run.missing.append(f"keyframe images (dataset {ds.get('path')} unreadable: {e})")
    return None


# ----------------------------------------------------------------------------- recording
class Recorder:
    """One Rerun recording stream written to ``path`` (and to a spawned viewer when ``spawn``)."""

    def __init__(self, path: Path, app: str = "ngel-slam", spawn: bool = False) -> None:
        rr = _rr()
        self.rr = rr
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.tmp = self.path.with_name(f".{self.path.name}.tmp")
        self.rec = rr.RecordingStream(app, recording_id=self.path.stem)
        if spawn:
            rr.spawn(connect=False, recording=self.rec)
            self.rec.set_sinks(rr.FileSink(str(self.tmp)), rr.GrpcSink())
        else:
            self.rec.save(str(self.tmp))
        self.entities: set[str] = set()
        self.rec.log("world", rr.ViewCoordinates.RDF, static=True)

    def log(self, path: str, obj, static: bool = False) -> None:
        self.rec.log(path, obj, static=static)
        self.entities.add(path)

    def at(self, frame: int, timestamp: float | None = None) -> None:
        self.rec.set_time("frame", sequence=int(frame))
        if timestamp is not None and np.isfinite(timestamp):
            self.rec.set_time("time", duration=float(timestamp))

    def camera(self, path: str, T: np.ndarray, K: tuple[np.ndarray, int, int] | None) -> None:
        rr = self.rr
        self.log(path, rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3]))
        if K is not None:
            self.log(path, rr.Pinhole(image_from_camera=K[0], resolution=[K[1], K[2]], camera_xyz=rr.ViewCoordinates.RDF,
                                      image_plane_distance=0.15))

    def images(self, path: str, rgb: np.ndarray | None, depth_m: np.ndarray | None) -> None:
        rr = self.rr
        if rgb is not None:
            self.log(f"{path}/rgb", rr.Image(np.ascontiguousarray(rgb)).compress(jpeg_quality=85))
        if depth_m is not None:  # 16-bit PNG in millimetres (lossless at 1 mm; ~4x smaller than raw)
            import cv2

            mm = np.clip(np.round(np.nan_to_num(depth_m) * 1000.0), 0, 65535).astype(np.uint16)
            ok, buf = cv2.imencode(".png", mm)
            self.log(f"{path}/depth", rr.EncodedDepthImage(buf.tobytes(), media_type="image/png", meter=1000.0)
                     if ok else rr.DepthImage(mm, meter=1000.0))

    def close(self) -> Path:
        """Flush, close and move the recording into place (so a crash leaves no half file)."""
        self.rec.flush()
        self.rec.disconnect()
        os.replace(self.tmp, self.path)
        return self.path


def _gt_to_map(run: _Run, gt: np.ndarray, est: np.ndarray | None) -> np.ndarray:
    """4x4 taking reference poses into the map's world: ``gt_to_est.json`` when the render step wrote
    it, else the same rule computed here (T = T_est(f0) T_gt(f0)^-1 at the first frame with both
    poses), else identity."""
    T = rf.read_gt_to_est(run.dir)
    if T is not None:
        return T
    if est is not None:
        by_t = {round(row[0], 6): row for row in est}
        for row in gt:
            e = by_t.get(round(row[0], 6))
            if e is not None:
                return se3.tum_to_pose(e[1:]) @ se3.inv(se3.tum_to_pose(row[1:]))
    return np.eye(4)


def _log_trajectories(r: Recorder, run: _Run, t2f: dict[float, int], K):
    """Everything in the map's world (the estimate's frame): the estimate and online poses as
    written, the reference mapped by :func:`_gt_to_map`. Returns the ATE alignment (per-pose errors)."""
    rr = r.rr
    gt, est, online = run.tum(rf.TRAJ_GT), run.tum(rf.TRAJ_EST), run.tum(rf.TRAJ_ONLINE)
    if gt is not None:
        A = _gt_to_map(run, gt, est)
        pts = gt[:, 1:4] @ A[:3, :3].T + A[:3, 3]
        r.log("world/trajectory/gt", rr.LineStrips3D([pts], colors=[[40, 180, 60]], radii=0.005), static=True)
    else:
        run.missing.append("traj_gt.tum poses (no ground truth)")
    if online is not None:
        r.log("world/trajectory/online", rr.LineStrips3D([online[:, 1:4]], colors=[[160, 160, 160]], radii=0.003),
              static=True)
    if est is None:
        return None
    r.log("world/trajectory/est", rr.LineStrips3D([est[:, 1:4]], colors=[[220, 60, 40]], radii=0.005), static=True)
    for row in est:  # the camera at its final estimate
        f = t2f.get(round(row[0], 6))
        if f is None:
            continue
        r.at(f, row[0])
        r.camera("world/camera", se3.tum_to_pose(row[1:]), K)
    if gt is None:
        return None
    from bench.eval.trajectory import align_and_errors

    return align_and_errors(est, gt)


def _log_keyframes(r: Recorder, run: _Run, seq, t2f: dict[float, int], K, max_images: int) -> None:
    kf_traj = run.tum(rf.TRAJ_KF_EST)
    if kf_traj is None:
        return
    step = max(1, -(-len(kf_traj) // max(1, max_images)))
    for n, row in enumerate(kf_traj):  # traj_kf_est.tum: final estimate of each keyframe
        kid = t2f.get(round(row[0], 6))
        if kid is None:
            continue
        r.at(kid, row[0])
        path = f"world/keyframes/{kid:06d}"
        r.camera(path, se3.tum_to_pose(row[1:]), K)
        if seq is not None and n % step == 0:
            try:
                fr = seq.load(kid)
            except Exception:
                continue
            r.images(path, fr.rgb, fr.depth)


def _log_mesh(r: Recorder, run: _Run) -> None:
    rr = r.rr
    p = run.dir / rf.MESH
    if not p.is_file():
        run.missing.append("mesh.ply (no mapper, or an empty map)")
    else:
        from bench.figures import _read_ply_mesh

        v, f, c = _read_ply_mesh(p)
        cols = None if c is None else (np.clip(c, 0, 1) * 255).astype(np.uint8)
        r.log("world/mesh", rr.Mesh3D(vertex_positions=v.astype(np.float32), triangle_indices=f.astype(np.uint32),
                                      vertex_colors=cols), static=True)
    # the runner writes only the merged mesh: no per-sub-map mesh or anchor to show
    run.missing.append("per-sub-map meshes and anchors (the run folder holds only the merged mesh.ply)")


def _pick_render_dir(run: _Run) -> tuple[Path, str] | None:
    root = run.dir / rf.RENDERS
    for pose in ("est", "gt"):
        for proto in sorted(p.name for p in root.iterdir()) if root.is_dir() else []:
            d = root / proto / pose
            if proto not in (rf.GT_FRAMES, rf.LOOP_RENDERS) and d.is_dir() and any(d.glob("*.rgb.png")):
                return d, f"{proto}/{pose}"
    return None


def _log_renders(r: Recorder, run: _Run, f2t: dict[int, float]) -> None:
    rr = r.rr
    picked = _pick_render_dir(run)
    if picked is None:
        run.missing.append("renders/<protocol>/<pose>/ (no mapper or eval frames)")
        return
    d, label = picked
    gt_dir = run.dir / rf.RENDERS / rf.GT_FRAMES
    r.log("eval", rr.TextDocument(f"renders/{label} next to renders/gt_frames; uncertainty colour: log10 sigma^2 "
                                  f"in [{UNC_LOG10_RANGE[0]}, {UNC_LOG10_RANGE[1]}]; depth error colour: |depth - GT| "
                                  f"in [{ERR_RANGE_M[0]}, {ERR_RANGE_M[1]}] m"), static=True)
    from bench.eval.image import psnr

    for p in sorted(d.glob("*.rgb.png")):
        i = int(p.name.split(".")[0])
        r.at(i, f2t.get(i))
        rgb = _read_png(p)
        dp = d / f"{i:06d}.depth.png"
        dep = _read_png(dp).astype(np.float32) / rf.DEPTH_PNG_SCALE if dp.is_file() else None
        r.images("eval/render", rgb, dep)
        g_rgb_p, g_dep_p = gt_dir / f"{i:06d}.rgb.png", gt_dir / f"{i:06d}.depth.png"
        g_rgb = _read_png(g_rgb_p) if g_rgb_p.is_file() else None
        g_dep = _read_png(g_dep_p).astype(np.float32) / rf.DEPTH_PNG_SCALE if g_dep_p.is_file() else None
        r.images("eval/gt", g_rgb, g_dep)
        up = d / f"{i:06d}.unc.npy"
        if up.is_file():
            u = np.load(up)
            r.log("eval/uncertainty", rr.Image(_colormap(np.log10(np.maximum(u, 1e-12)), *UNC_LOG10_RANGE, "magma"))
                  .compress(jpeg_quality=85))
        if dep is not None and g_dep is not None and dep.shape == g_dep.shape:
            err = np.where(g_dep > 0, np.abs(dep - g_dep), np.nan)
            r.log("eval/depth_error", rr.Image(_colormap(err, *ERR_RANGE_M)).compress(jpeg_quality=85))
            if np.isfinite(err).any():
                r.log("errors/render_depth_l1_cm", rr.Scalars(float(np.nanmean(err)) * 100.0))
        if g_rgb is not None and g_rgb.shape == rgb.shape:
            r.log("errors/render_psnr_db", rr.Scalars(psnr(rgb / 255.0, g_rgb / 255.0)))


def _log_series(r: Recorder, run: _Run, aligned, t2f: dict[float, int]) -> None:
    rr = r.rr
    rows = run.csv_rows(rf.PER_FRAME)
    if rows:
        with run.skip_bad(rf.PER_FRAME, "errors over time from the first bad row on"):
            for row in rows:
                ts = float(row["timestamp"]) if row.get("timestamp") else None
                r.at(int(row["frame"]), ts)
                for k in PER_FRAME_ERRORS:
                    if row.get(k):
                        r.log(f"errors/{k}", rr.Scalars(float(row[k])))
                if row.get("event"):
                    r.log("events/frame", rr.TextLog(f"frame {row['frame']}: {row['event']}", level="INFO"))
    elif aligned is not None:  # ATE of each pose of the final estimate after the SE(3) alignment
        run.missing.append("per_frame.csv (error over time computed here: ATE per pose from the trajectories)")
        for t, e in zip(aligned.t, aligned.errors_cm):
            f = t2f.get(round(float(t), 6))
            if f is not None:
                r.at(f, float(t))
                r.log("errors/ate_cm", rr.Scalars(float(e)))
    with run.skip_bad(rf.LATENCY, "tracking times from the first bad row on"):
        for row in run.csv_rows(rf.LATENCY) or []:
            if row.get("start_s") and row.get("end_s"):
                r.at(int(row["frame"]))
                r.log("stats/track_ms", rr.Scalars((float(row["end_s"]) - float(row["start_s"])) * 1000.0))
    kf = run.csv_rows(rf.LATENCY_KF) or []
    mem = run.csv_rows(rf.MEMORY) or []
    with run.skip_bad(f"{rf.MEMORY} / {rf.LATENCY_KF}", "map memory from the first bad row on"):
        for m in mem:  # memory.csv row n = after the n-th mapped keyframe
            n = int(float(m["kf_index"]))
            if 1 <= n <= len(kf):
                r.at(int(float(kf[n - 1]["kf_id"])))
                r.log("stats/map_mb", rr.Scalars(float(m["map_bytes"]) / 1e6))
                if m.get("n_submaps"):
                    r.log("stats/n_submaps", rr.Scalars(float(m["n_submaps"])))


def _log_events(r: Recorder, run: _Run, metrics: dict) -> None:
    rr = r.rr
    events = list(metrics.get("loop_events") or [])
    with run.skip_bad(rf.SUMMARY, "loop events from the first bad one on"):
        for ev in events:
            f = ev.get("frame")
            if f is None:
                continue
            r.at(int(f))
            r.log("events/loop", rr.TextLog("pose update at frame {}: {}".format(
                f, ", ".join(f"{k}={v}" for k, v in ev.items() if k != "frame")), level="WARN"))
    with run.skip_bad(rf.SUMMARY, "loop-closing records from the first bad one on"):
        for ev in metrics.get("loop_closing") or []:
            f = ev.get("frame", ev.get("frame_index"))
            if f is not None:
                r.at(int(f))
                r.log("events/loop_closing", rr.TextLog(json.dumps(ev, default=str), level="INFO"))
    with run.skip_bad(rf.FAILURES, "failure events from the first bad row on"):
        for f in run.csv_rows(rf.FAILURES) or []:  # kind,frame,end_frame,value,threshold,detail
            if f.get("frame"):
                r.at(int(float(f["frame"])))
                r.log("events/failure", rr.TextLog(f"{f.get('kind')}: frames {f.get('frame')}-{f.get('end_frame') or f.get('frame')}"
                                                   f" {f.get('detail') or ''}".rstrip(), level="ERROR"))
    if not events and metrics:
        run.missing.append("loop events (none in metrics.json: the run had no loop / pose-graph update)")


def write_recording(run_dir: str | Path, out: str | Path | None = None, max_keyframe_images: int = 60) -> ViewSummary:
    """Write ``out`` (default ``RUN_DIR/view.rrd``) from the run folder ``run_dir`` (finished, or still
    running or killed: what it lacks is listed in the summary's ``missing``)."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"{run_dir}: no such run folder")
    if not (run_dir / rf.CONFIG).is_file() and not (run_dir / rf.SUMMARY).is_file():
        raise FileNotFoundError(f"{run_dir}: not a run folder (no {rf.CONFIG}, no {rf.SUMMARY})")
    run = _Run(run_dir)
    metrics = run.metrics()
    cfg = run.config()
    seq = _open_dataset(run, cfg)
    K = _intrinsics(cfg, seq)
    t2f: dict[float, int] = {}
    with run.skip_bad(f"{rf.PER_FRAME} / {rf.LATENCY}", "frame numbers of the timestamps"):
        t2f = run.frame_of_time()
    f2t = {f: t for t, f in t2f.items()}
    r = Recorder(Path(out) if out else run_dir / rf.VIEW_RRD, app="ngel-slam")
    try:
        r.log("run", r.rr.TextDocument(f"run folder {run_dir.resolve()}\n"
                                       f"tracker {(cfg.get('tracker') or {}).get('kind')}, mapper "
                                       f"{(cfg.get('mapper') or {}).get('kind')}, dataset {(cfg.get('dataset') or {}).get('path')}"),
              static=True)
        aligned = _log_trajectories(r, run, t2f, K)
        _log_keyframes(r, run, seq, t2f, K, max_keyframe_images)
        _log_mesh(r, run)
        _log_renders(r, run, f2t)
        _log_series(r, run, aligned, t2f)
        _log_events(r, run, metrics)
        path = r.close()
    except BaseException:
        r.tmp.unlink(missing_ok=True)
        raise
    return ViewSummary(path, tuple(sorted(r.entities)), tuple(dict.fromkeys(run.missing)))


def recording_entities(path: str | Path) -> set[str]:
    """Entity paths (with data) of a saved ``.rrd`` file, read back with the SDK."""
    _rr()
    from rerun.chunk import RrdReader

    return {c.entity_path.lstrip("/") for c in RrdReader(Path(path)).stream() if not c.is_empty}


# ----------------------------------------------------------------------------- live logging
def has_display() -> bool:
    return bool(os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


class LiveViewer:
    """``bench run --viewer rerun``: logs each tracked frame, keyframe and map event while the run
    goes, to ``RUN_DIR/live.rrd`` (and a spawned viewer when a display exists)."""

    def __init__(self, run_dir: Path, intrinsics, spawn: bool | None = None) -> None:
        self.r = Recorder(Path(run_dir) / rf.LIVE_RRD, app="ngel-slam-live", spawn=has_display() if spawn is None else spawn)
        self.K = (intrinsics.K, intrinsics.width, intrinsics.height) if intrinsics is not None else None
        self.path: list[np.ndarray] = []

    def frame(self, frame, res) -> None:
        """After ``Slam.step``: ``frame`` (ngel.types.Frame), ``res`` (TrackResult)."""
        r = self.r
        r.at(frame.index, frame.timestamp)
        if res.ok and res.pose is not None:
            r.camera("world/camera", np.asarray(res.pose), self.K)
            self.path.append(np.asarray(res.pose)[:3, 3].copy())
            r.log("world/trajectory/online", r.rr.LineStrips3D([np.array(self.path)], colors=[[160, 160, 160]],
                                                               radii=0.003))
        if frame.gt_pose is not None:
            r.log("world/gt_camera", r.rr.Points3D([np.asarray(frame.gt_pose)[:3, 3]], radii=0.01,
                                                   colors=[[40, 180, 60]]))
        for kf in res.new_keyframes:
            r.camera(f"world/keyframes/{kf.kf_id:06d}", np.asarray(kf.pose), self.K)
            r.images(f"world/keyframes/{kf.kf_id:06d}", kf.frame.rgb, kf.frame.depth)
        r.log("frame/state", r.rr.TextLog(f"frame {frame.index}: {res.state.value}"))

    def map_event(self, ev, mapper=None) -> None:
        r = self.r
        r.at(ev.kf_id)
        if ev.kind == "keyframe":
            if mapper is not None:
                r.log("stats/map_mb", r.rr.Scalars(mapper.memory_bytes() / 1e6))
        elif ev.kind == "pose_update":
            r.log("events/loop", r.rr.TextLog(f"pose update at frame {ev.kf_id}: {ev.kind}", level="WARN"))

    def close(self) -> Path:
        return self.r.close()
