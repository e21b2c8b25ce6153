"""ORB-SLAM3 RGB-D tracker (the only module that imports ``pyorbslam3``).

The binding has no live keyframe API, so keyframes and their pose changes are recovered by
polling ``save_keyframe_trajectory_tum`` (a fraction of a millisecond at ~100 keyframes; written
to ``/dev/shm``) every ``poll_every`` frames and diffing it with what was reported before:

- keyframes are identified by their timestamp (we map every timestamp we fed back to its frame
  index; ``Keyframe.kf_id`` is that frame index). New keyframes show up about one frame late, so a
  small buffer of recent Frames is kept to hand the right Frame to mapping;
- a known keyframe whose pose moved more than ``pose_eps_m`` / ``pose_eps_deg`` since it was last
  reported -> ``PoseUpdate(LOCAL_BA)`` with the moved ones; keyframes culled by ORB-SLAM3 are listed
  in ``removed`` of that update;
- ``map_changed()`` (loop correction / global BA) -> ``PoseUpdate(LOOP)`` with every current pose;
- keyframes of an earlier (inactive) map reappearing in the export (ORB-SLAM3 merged maps, which
  ``map_changed`` does not report) -> ``PoseUpdate(MAP_MERGE)`` with every current pose.

Early keyframes (``tracker.orb.keyframe_signal: track``; ``auto`` is ``track`` in real-time replay):
ORB-SLAM3 adds a keyframe to its map (and so to the export) only when its local-mapping thread
takes it, ~0.17 s after the frame's release on 7-Scenes, and the binding has no keyframe call. But
when Tracking makes the current frame a keyframe (RGB-D), it creates map points from that frame's
close depth pixels right away and leaves them in the frame's matches, which ``tracked_map_points``
returns: each such point lies *exactly* at its pixel's depth at the frame's pose (unprojected from
it), while points tracked from earlier keyframes differ from the measured depth by noise and BA
(:class:`KeyframeSignal`: 7-Scenes redkitchen 0-299, every 3rd frame, lock-step: 275-794 such points
on every frame the final export lists as a keyframe, 0-1 on the others). Such a frame is handed to
mapping when ``track`` returns, at its tracking pose (the motion-only-BA pose ORB-SLAM3 gives the
new keyframe too); the export confirms it later and a local-BA pose change arrives as a LOCAL_BA
update like any other (:class:`KeyframeBook`, pending keyframes). A keyframe the signal misses is
still handed out when the export lists it. Lock-step keeps the export path (deterministic order).

Lost tracking: ``TrackResult.state`` is LOST and ``pose`` None whenever the native result is not
``ok`` (RECENTLY_LOST gives identity poses, so ``pose_valid`` is never used). After ~3 s lost,
ORB-SLAM3 starts a new map with its own world frame: we detect it (native state goes through
LOST / NOT_INITIALIZED after having been initialised and then OK again), log
``new map <generation> at frame <i>``, park the old map's keyframes (not reported as removed; they
come back through MAP_MERGE if ORB-SLAM3 merges the maps) and count ``map_generation``.

Co-visibility (``Keyframe.covisible``): there are no map-point ids either, so per keyframe we keep
the world positions of ``tracked_map_points()`` (the map points matched when that frame was
tracked). The score for an earlier keyframe j is the fraction of the new keyframe's points that
have one of j's points within ``covis_radius_m`` (2 cm), i.e. an estimate of "fraction of this
keyframe's tracked map points also seen by j". Positions are compared as they were when each
frame was tracked, so BA moving a point by more than the radius between the two observations
undercounts, and distinct points closer than the radius overcount. Computed within the current
map only, against at most ``covis_max_kfs`` most recent keyframes; scores below ``covis_min`` are
dropped. (A 1 cm voxel-key variant undercounted badly: ~0.15 between neighbouring keyframes.)

Native output (ORB-SLAM3 prints a lot to stdout) goes to a log file: in the worker process
(``ngel.tracking.worker``) fd 1/2 are redirected for the whole child; in-process, fd 1 is
redirected to the log from construction to ``close()`` while Python's ``sys.stdout`` keeps writing
to the original stdout (other native libraries printing to fd 1 meanwhile also land in the log).
"""
from __future__ import annotations

import collections
import contextlib
import math
import os
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ngel.config import OrbConfig
from ngel.geometry import se3
from ngel.tracking import vocab as V
from ngel.types import Frame, Intrinsics, Keyframe, PoseUpdate, PoseUpdateKind, TrackingState, TrackResult

STEREO_BASELINE_M = 0.07732  # virtual stereo baseline for RGB-D (ORB-SLAM3's TUM example value)
VIEWER_KEYS = {
    "Viewer.KeyFrameSize": 0.05, "Viewer.KeyFrameLineWidth": 1.0, "Viewer.GraphLineWidth": 0.9,
    "Viewer.PointSize": 2.0, "Viewer.CameraSize": 0.08, "Viewer.CameraLineWidth": 3.0,
    "Viewer.ViewpointX": 0.0, "Viewer.ViewpointY": -0.7, "Viewer.ViewpointZ": -1.8,
    "Viewer.ViewpointF": 500.0,
}
_instances = 0  # ORB-SLAM3 leaks ~270 MB per Slam object: one per process


class OrbSlam3Error(RuntimeError):
    """ORB-SLAM3 could not be set up (bad settings/vocabulary); one line naming the file."""


# ----------------------------------------------------------------------------- settings

def _real(x: float) -> str:
    """A float OpenCV's YAML reads as real (ORB-SLAM3 rejects '585' where it wants a real)."""
    s = repr(float(x))
    return s if any(c in s for c in ".eEn") else s + ".0"


def settings_text(intr: Intrinsics, cfg: OrbConfig, fps: float = 30.0, depth_factor: float = 1.0) -> str:
    """ORB-SLAM3 (File.version 1.0) RGB-D settings for pinhole ``intr`` and ``cfg``."""
    d = list(intr.distortion) + [0.0] * max(0, 4 - len(intr.distortion))
    lines = ["%YAML:1.0", "---", 'File.version: "1.0"', 'Camera.type: "PinHole"',
             f"Camera1.fx: {_real(intr.fx)}", f"Camera1.fy: {_real(intr.fy)}",
             f"Camera1.cx: {_real(intr.cx)}", f"Camera1.cy: {_real(intr.cy)}",
             f"Camera1.k1: {_real(d[0])}", f"Camera1.k2: {_real(d[1])}",
             f"Camera1.p1: {_real(d[2])}", f"Camera1.p2: {_real(d[3])}"]
    if len(d) > 4:
        lines.append(f"Camera1.k3: {_real(d[4])}")
    lines += [f"Camera.width: {int(intr.width)}", f"Camera.height: {int(intr.height)}",
              f"Camera.fps: {int(round(fps))}", "Camera.RGB: 1",
              f"Stereo.ThDepth: {_real(cfg.th_depth)}", f"Stereo.b: {_real(STEREO_BASELINE_M)}",
              f"RGBD.DepthMapFactor: {_real(depth_factor)}",
              f"ORBextractor.nFeatures: {int(cfg.n_features)}",
              f"ORBextractor.scaleFactor: {_real(cfg.scale_factor)}",
              f"ORBextractor.nLevels: {int(cfg.n_levels)}",
              f"ORBextractor.iniThFAST: {int(cfg.ini_th_fast)}",
              f"ORBextractor.minThFAST: {int(cfg.min_th_fast)}"]
    lines += [f"{k}: {_real(v)}" for k, v in VIEWER_KEYS.items()]
    return "\n".join(lines) + "\n"


_REQUIRED_REAL = ["Camera1.fx", "Camera1.fy", "Camera1.cx", "Camera1.cy", "Camera1.k1", "Camera1.k2",
                  "Camera1.p1", "Camera1.p2", "Stereo.ThDepth", "Stereo.b", "RGBD.DepthMapFactor",
                  "ORBextractor.scaleFactor", *VIEWER_KEYS]
_REQUIRED_INT = ["Camera.width", "Camera.height", "Camera.fps", "Camera.RGB", "ORBextractor.nFeatures",
                 "ORBextractor.nLevels", "ORBextractor.iniThFAST", "ORBextractor.minThFAST"]


def validate_settings(path: str | os.PathLike) -> None:
    """Check a settings file with OpenCV's reader the way ORB-SLAM3 will (it exit()s on errors)."""
    import cv2

    p = Path(path)
    if not p.is_file():
        raise OrbSlam3Error(f"{p}: settings file not found")
    fs = cv2.FileStorage(str(p), cv2.FILE_STORAGE_READ)
    try:
        if not fs.isOpened():
            raise OrbSlam3Error(f"{p}: OpenCV cannot parse the settings file")
        ver = fs.getNode("File.version")
        if ver.empty() or not ver.isString() or ver.string() != "1.0":
            raise OrbSlam3Error(f"{p}: File.version must be the string \"1.0\"")
        for key in _REQUIRED_REAL:
            n = fs.getNode(key)
            if n.empty() or not n.isReal():
                raise OrbSlam3Error(f"{p}: {key} missing or not a real number (write e.g. 1.0, not 1)")
        for key in _REQUIRED_INT:
            n = fs.getNode(key)
            if n.empty() or not n.isInt():
                raise OrbSlam3Error(f"{p}: {key} missing or not an integer")
        get = lambda k: fs.getNode(k).real()  # noqa: E731
        checks = [("Camera1.fx", get("Camera1.fx") > 0), ("Camera1.fy", get("Camera1.fy") > 0),
                  ("Camera.width", get("Camera.width") > 0), ("Camera.height", get("Camera.height") > 0),
                  ("Camera.fps", get("Camera.fps") > 0),
                  ("RGBD.DepthMapFactor", get("RGBD.DepthMapFactor") > 0),
                  ("Stereo.ThDepth", get("Stereo.ThDepth") > 0), ("Stereo.b", get("Stereo.b") > 0),
                  ("ORBextractor.nFeatures", get("ORBextractor.nFeatures") > 0),
                  ("ORBextractor.scaleFactor", get("ORBextractor.scaleFactor") > 1.0),
                  ("ORBextractor.nLevels", get("ORBextractor.nLevels") >= 1),
                  ("ORBextractor.minThFAST", 0 < get("ORBextractor.minThFAST") <= get("ORBextractor.iniThFAST"))]
        for key, ok in checks:
            if not ok:
                raise OrbSlam3Error(f"{p}: {key} has an invalid value")
    finally:
        fs.release()


def write_settings(path: str | os.PathLike, intr: Intrinsics, cfg: OrbConfig, fps: float = 30.0,
                   depth_factor: float = 1.0) -> Path:
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = p.with_name(f".{p.name}.tmp")
    tmp.write_text(settings_text(intr, cfg, fps, depth_factor))
    os.replace(tmp, p)
    validate_settings(p)
    return p


# ----------------------------------------------------------------------------- TUM export parsing

def ts_key(t: float) -> int:
    """Timestamp key: ORB-SLAM3 writes timestamps with 6 decimals (fixed)."""
    return int(round(float(t) * 1e6))


def parse_tum(text: str, source: str = "<export>") -> list[tuple[float, np.ndarray]]:
    """``t tx ty tz qx qy qz qw`` lines -> [(t, 4x4 camera-to-world)], in file order."""
    out = []
    for n, line in enumerate(text.splitlines(), start=1):
        f = line.split()
        if not f or f[0].startswith("#"):
            continue
        if len(f) != 8:
            raise ValueError(f"{source}:{n}: expected 8 fields (t tx ty tz qx qy qz qw), got {len(f)}")
        v = [float(x) for x in f]
        T = np.eye(4)
        T[:3, :3] = se3.quat_to_rot(np.array(v[4:8]))
        T[:3, 3] = v[1:4]
        out.append((v[0], T))
    return out


def pose_diff(a: np.ndarray, b: np.ndarray) -> tuple[float, float]:
    """(translation [cm], rotation [deg]) between two camera-to-world poses."""
    return float(np.linalg.norm(a[:3, 3] - b[:3, 3]) * 100.0), se3.rotation_angle_deg(a[:3, :3].T @ b[:3, :3])


def pose_shift_summary(before: dict[int, np.ndarray], after: dict[int, np.ndarray], top: int = 5) -> str:
    """One line: how far the keyframes in both dicts moved (camera-to-world; translation [cm],
    rotation [deg]): median and max, and the ``top`` most moved keyframe ids (frame indices)."""
    ids = sorted(set(before) & set(after))
    if not ids:
        return "no previously reported keyframe in the update"
    dt, dr_deg = np.array([pose_diff(before[i], after[i]) for i in ids]).T
    order = np.argsort(-dt)[:top]
    most = ", ".join(f"{ids[k]} ({dt[k]:.1f} cm, {dr_deg[k]:.2f} deg)" for k in order)
    return (f"keyframes {ids[0]}..{ids[-1]} moved: translation median {np.median(dt):.2f} cm, max {dt.max():.2f} cm; "
            f"rotation median {np.median(dr_deg):.3f} deg, max {dr_deg.max():.3f} deg; most moved: {most}")


def pose_moved(a: np.ndarray, b: np.ndarray, eps_m: float, eps_deg: float) -> bool:
    return float(np.linalg.norm(a[:3, 3] - b[:3, 3])) > eps_m or se3.rotation_angle_deg(a[:3, :3].T @ b[:3, :3]) > eps_deg


@dataclass
class BookUpdate:
    new: list[tuple[int, np.ndarray]] = field(default_factory=list)  # (kf_id, pose), ascending id
    update: PoseUpdate | None = None
    unknown: int = 0  # exported timestamps that match no frame we fed
    held: int = 0  # keyframes of a loop-like pose change held back, waiting for map_changed
    confirmed: list[tuple[int, np.ndarray, np.ndarray]] = field(default_factory=list)  # early: (kf_id, handed-out pose, exported)
    refuted: list[int] = field(default_factory=list)  # early keyframes the export never listed (reported removed)


class KeyframeBook:
    """Turns successive keyframe exports into new keyframes and pose updates (no C++ involved).

    Early keyframes (:meth:`accept_early`): handed out before the export lists them, they are
    *pending* until it does (not reported as removed meanwhile); the first export that lists one
    confirms it (``BookUpdate.confirmed``; a pose change against the handed-out pose is a LOCAL_BA
    update as usual). ORB-SLAM3's local mapping takes keyframes in order, so a pending keyframe that
    the export still lacks once it lists a later one, or after ``pending_polls`` polls, was culled or
    never was one: it is reported in ``removed`` (``BookUpdate.refuted``).

    Loop-correction race: ORB-SLAM3 moves the keyframes (loop correction, essential graph) before it
    raises ``map_changed``, so one export can show a loop's pose changes without the flag. A
    pose diff that moves more than ``loop_like_min`` keyframes and more than half of them (local BA
    only moves the current keyframe's neighbourhood) is therefore held back for up to
    ``hold_polls`` polls: if ``map_changed`` comes meanwhile, the whole change is reported as the
    LOOP it is (so the mapper fine-tunes); otherwise it is reported as LOCAL_BA after all.
    """

    def __init__(self, pose_eps_m: float = 1e-3, pose_eps_deg: float = 0.05, loop_like_min: int = 30,
                 hold_polls: int = 3, pending_polls: int = 50) -> None:
        self.pending_polls = pending_polls
        self.pending: dict[int, int] = {}  # early keyframes not yet in the export -> polls since handed out
        self.pose_eps_m = pose_eps_m
        self.pose_eps_deg = pose_eps_deg
        self.loop_like_min = loop_like_min
        self.hold_polls = hold_polls
        self.held = 0  # consecutive polls a loop-like LOCAL_BA diff has been held back
        self.ts_index: dict[int, int] = {}
        self.current: dict[int, np.ndarray] = {}  # kf_id -> pose last reported (current map)
        self.parked: dict[int, np.ndarray] = {}  # keyframes of inactive maps
        self.emitted: set[int] = set()
        self.ignored: set[int] = set()  # keyframes we could not hand out (frame no longer buffered)
        self.generation = 0

    def register_frame(self, timestamp: float, index: int) -> None:
        self.ts_index[ts_key(timestamp)] = index

    def new_map(self) -> None:
        """ORB-SLAM3 started a new map: the current keyframes become an inactive map."""
        self.parked.update(self.current)
        self.current = {}
        self.pending.clear()
        self.generation += 1

    def _settle_pending(self, exported: dict[int, np.ndarray], out: BookUpdate) -> set[int]:
        """Confirm the pending keyframes ``exported`` lists, refute the overdue ones (class docstring);
        returns the ids still pending."""
        last = max(exported, default=-1)
        for i in sorted(self.pending):
            if i in exported:
                out.confirmed.append((i, self.current[i].copy(), exported[i].copy()))
                del self.pending[i]
            elif last > i or self.pending[i] >= self.pending_polls:
                out.refuted.append(i)
                del self.pending[i]
            else:
                self.pending[i] += 1
        return set(self.pending)

    def update(self, entries: list[tuple[float, np.ndarray]], frame_index: int,
               map_changed: bool = False) -> BookUpdate:
        out = BookUpdate()
        exported: dict[int, np.ndarray] = {}
        for t, pose in entries:
            idx = self.ts_index.get(ts_key(t))
            if idx is None:
                out.unknown += 1
                continue
            if idx not in self.ignored:
                exported[idx] = pose
        waiting = self._settle_pending(exported, out)
        reappeared = [i for i in exported if i not in self.current and i in self.parked]
        fresh = sorted(i for i in exported if i not in self.emitted)
        removed = tuple(sorted(i for i in self.current if i not in exported and i not in waiting))
        out.new = [(i, exported[i]) for i in fresh]
        known = [i for i in exported if i in self.emitted]  # incl. reappeared
        if reappeared:
            kind = PoseUpdateKind.MAP_MERGE
            for i in reappeared:
                self.parked.pop(i, None)
            poses = {i: exported[i] for i in known}
        elif map_changed:
            kind = PoseUpdateKind.LOOP
            poses = {i: exported[i] for i in known}
        else:
            kind = PoseUpdateKind.LOCAL_BA
            poses = {i: exported[i] for i in known
                     if i not in self.current or pose_moved(self.current[i], exported[i], self.pose_eps_m, self.pose_eps_deg)}
            loop_like = len(poses) > self.loop_like_min and len(poses) > len(self.current) / 2
            if loop_like and self.held < self.hold_polls:
                self.held += 1  # not applied: the next export diffs against the same poses
                out.held = len(poses)
                return out
        self.held = 0
        if poses or removed or kind is not PoseUpdateKind.LOCAL_BA:
            out.update = PoseUpdate(kind, frame_index, {i: p.copy() for i, p in poses.items()}, removed)
        for i in removed:
            self.current.pop(i, None)
        for i, p in poses.items():
            self.current[i] = p.copy()
        return out

    def accept(self, kf_id: int, pose: np.ndarray) -> None:
        """The tracker handed keyframe ``kf_id`` out."""
        self.emitted.add(kf_id)
        self.current[kf_id] = pose.copy()

    def accept_early(self, kf_id: int, pose: np.ndarray) -> None:
        """The tracker handed keyframe ``kf_id`` out before the export listed it (pending)."""
        self.accept(kf_id, pose)
        self.pending[kf_id] = 0

    def ignore(self, kf_id: int) -> None:
        self.ignored.add(kf_id)


# ----------------------------------------------------------------------------- early keyframes

def distort(intr: Intrinsics, x: np.ndarray, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """OpenCV radial-tangential distortion (k1, k2, p1, p2[, k3]) of normalised coordinates."""
    d = list(intr.distortion) + [0.0] * max(0, 5 - len(intr.distortion))
    k1, k2, p1, p2, k3 = d[:5]
    if not any(d[:5]):
        return x, y
    r2 = x * x + y * y
    rad = 1.0 + r2 * (k1 + r2 * (k2 + r2 * k3))
    return x * rad + 2 * p1 * x * y + p2 * (r2 + 2 * x * x), y * rad + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y


class KeyframeSignal:
    """Did ORB-SLAM3 make the frame just tracked a keyframe? (module docstring, early keyframes)

    :meth:`created` counts the tracked map points (world, (N, 3)) whose camera-frame depth at the
    tracked pose equals the frame's depth image at the pixel ORB-SLAM3 read it from (the distorted
    keypoint position, truncated to integers) within ``tol_m`` (float32 round-off is ~1e-6 m) and that
    the previous frame did not track (bit-identical positions: a static camera re-observing the last
    keyframe's points); ``min_points`` of them make the frame a keyframe."""

    def __init__(self, intr: Intrinsics, tol_m: float = 1e-5, min_points: int = 50) -> None:
        self.intr, self.tol_m, self.min_points = intr, tol_m, min_points
        self._prev: set[bytes] = set()

    def created(self, points: np.ndarray, pose: np.ndarray | None, depth: np.ndarray) -> int:
        pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        keys = [p.tobytes() for p in pts]
        prev, self._prev = self._prev, set(keys)
        if pose is None or not keys:
            return 0
        K = self.intr
        pc = (pts - pose[:3, 3]) @ pose[:3, :3]  # world -> camera
        z = pc[:, 2]
        front = z > 1e-6
        zs = np.where(front, z, 1.0)
        xd, yd = distort(K, pc[:, 0] / zs, pc[:, 1] / zs)
        u, v = K.fx * xd + K.cx, K.fy * yd + K.cy
        h, w = depth.shape
        ok = front & (u >= 0) & (v >= 0) & (u < w) & (v < h)
        d = np.zeros_like(z)
        d[ok] = depth[v[ok].astype(np.int64), u[ok].astype(np.int64)]
        ok &= (d > 0) & (np.abs(z - d) < self.tol_m)
        ok &= np.array([k not in prev for k in keys])
        return int(ok.sum())

    def is_keyframe(self, points: np.ndarray, pose: np.ndarray | None, depth: np.ndarray) -> bool:
        return self.created(points, pose, depth) >= self.min_points


# ----------------------------------------------------------------------------- co-visibility

def clean_points(points: np.ndarray) -> np.ndarray:
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    return pts[np.isfinite(pts).all(axis=1)]


def covisibility(new_points: np.ndarray, earlier: dict[int, Any], radius: float = 0.02,
                 min_score: float = 0.01) -> dict[int, float]:
    """Fraction of ``new_points`` (N, 3) with a point of keyframe j within ``radius``, per j.

    ``earlier`` maps kf_id -> scipy cKDTree over that keyframe's tracked map points.
    """
    if len(new_points) == 0:
        return {}
    out = {}
    for kf_id, tree in earlier.items():
        if tree.n == 0:
            continue
        d, _ = tree.query(new_points, k=1, distance_upper_bound=radius)
        s = float(np.count_nonzero(np.isfinite(d))) / len(new_points)
        if s >= min_score:
            out[kf_id] = round(s, 4)
    return out


# ----------------------------------------------------------------------------- native stdout

class NativeStdout:
    """Redirect fd 1 (C++ std::cout) to a log file while Python's sys.stdout keeps its target."""

    def __init__(self, log_path: Path) -> None:
        self.log_path = log_path
        self._saved: int | None = None
        self._py_stdout: Any = None

    def start(self) -> None:
        if self._saved is not None:
            return
        sys.stdout.flush()
        self._saved = os.dup(1)
        fd = os.open(self.log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
        os.dup2(fd, 1)
        os.close(fd)
        self._py_stdout = sys.stdout
        try:
            if sys.stdout is not None and sys.stdout.fileno() == 1:
                sys.stdout = os.fdopen(os.dup(self._saved), "w", buffering=1)
        except (AttributeError, OSError, ValueError):  # pytest capture etc.: leave sys.stdout alone
            pass

    def stop(self) -> None:
        if self._saved is None:
            return
        try:
            if sys.stdout is not self._py_stdout:
                sys.stdout.flush()
                sys.stdout.close()
                sys.stdout = self._py_stdout
        finally:
            os.dup2(self._saved, 1)
            os.close(self._saved)
            self._saved = None


# ----------------------------------------------------------------------------- tracker

def _shm_dir() -> Path:
    d = Path("/dev/shm")
    return d if d.is_dir() and os.access(d, os.W_OK) else Path(tempfile.gettempdir())


def resolve_vocab(vocab_path: str | os.PathLike | None) -> Path:
    """The vocabulary path given by the caller (the harness resolves its default,
    ``bench.vocab_asset.resolve_vocab``), else ``$NGEL_ORB_VOCAB``."""
    if vocab_path:
        return Path(vocab_path)
    env = os.environ.get("NGEL_ORB_VOCAB", "")
    if not env:
        raise FileNotFoundError("no ORB vocabulary: pass its path (tracker.orb.vocab) or set NGEL_ORB_VOCAB")
    return Path(env)


def check_frame(frame: Frame, intr: Intrinsics) -> None:
    """ValueError naming the frame unless it is uint8 RGB with matching depth at ``intr``'s size."""
    h, w = frame.rgb.shape[:2]
    src = frame.source or f"frame {frame.index}"
    if frame.rgb.dtype != np.uint8 or frame.rgb.ndim != 3 or frame.rgb.shape[2] != 3:
        raise ValueError(f"{src}: rgb must be uint8 (H, W, 3), got {frame.rgb.dtype} {frame.rgb.shape}")
    if frame.depth.shape != (h, w):
        raise ValueError(f"{src}: depth shape {frame.depth.shape} does not match rgb {frame.rgb.shape[:2]}")
    if (w, h) != (intr.width, intr.height):
        raise ValueError(f"{src}: image is {w}x{h} but ORB-SLAM3 was set up for {intr.width}x{intr.height}")


def record_event(events_dir: Path, update: PoseUpdate, before: dict[int, np.ndarray]) -> str | None:
    """Keep a loop / map-merge update on disk (``<events_dir>/frame<N>.npz``: keyframe ids, their
    poses as last reported and as corrected, camera-to-world) so that it can be replayed through a
    mapper without ORB-SLAM3 (tests/data holds one). Returns an error message instead of raising."""
    ids = np.array(sorted(update.poses), np.int64)
    prev = np.stack([before.get(int(i), np.full((4, 4), np.nan)) for i in ids]) if len(ids) else np.zeros((0, 4, 4))
    new = np.stack([update.poses[int(i)] for i in ids]) if len(ids) else np.zeros((0, 4, 4))
    try:
        events_dir.mkdir(parents=True, exist_ok=True)
        tmp = events_dir / f".frame{update.frame_index:06d}.npz"
        with open(tmp, "wb") as f:
            np.savez_compressed(f, kind=update.kind.value, frame=update.frame_index, ids=ids, before=prev, after=new,
                                removed=np.array(update.removed, np.int64))
        os.replace(tmp, events_dir / f"frame{update.frame_index:06d}.npz")
    except OSError as e:
        return f"frame {update.frame_index}: could not record the {update.kind.value} event: {e}"
    return None


@dataclass
class _Buffered:
    frame: Frame
    points: np.ndarray


class FeedClock:
    """Timestamps handed to ORB-SLAM3: strictly increasing (a repeated or decreasing one becomes the
    last one + 1/30 s) and keyed back (:func:`ts_key`) to (frame index, original timestamp)."""

    def __init__(self) -> None:
        self.last = -math.inf
        self.original: dict[int, tuple[int, float]] = {}

    def feed(self, frame: Frame) -> tuple[float, str | None]:
        """(timestamp for ORB-SLAM3, a log line when it had to be replaced)."""
        ts, msg = float(frame.timestamp), None
        if not ts > self.last or ts_key(ts) in self.original:
            sub = (self.last if math.isfinite(self.last) else 0.0) + 1.0 / 30.0
            msg = f"frame {frame.index}: timestamp {ts!r} not increasing; using {sub:.6f} for ORB-SLAM3"
            ts = sub
        self.last = ts
        self.original[ts_key(ts)] = (frame.index, float(frame.timestamp))
        return ts, msg


class OnlineTrajectory:
    """Poses of the frames tracked OK (camera-to-world, as tracked), the map generation each was
    tracked in, and the generations whose world frame is the current map's (itself + merged ones)."""

    def __init__(self) -> None:
        self.poses: list[tuple[int, float, np.ndarray]] = []  # (index, t, pose)
        self.generation_of: dict[int, int] = {}
        self.merged: set[int] = {0}

    def add(self, index: int, t: float, pose: np.ndarray, generation: int) -> None:
        self.poses.append((index, t, pose))
        self.generation_of[index] = generation

    def in_current_frame(self) -> set[int]:
        """Indices of the frames whose poses are in the current map's world frame."""
        return {i for i, g in self.generation_of.items() if g in self.merged}

    def final(self, export: list[tuple[float, np.ndarray]], clock: FeedClock) -> tuple[list[tuple[float, np.ndarray]], int]:
        """(the native full-trajectory ``export`` keyed back to the frames' original timestamps, or the
        online poses when it matches none; frames outside the current world frame left out, their count)."""
        keep = self.in_current_frame()
        out = [(t, p.copy()) for i, t, p in self.poses if i in keep]
        mapped = {}
        for t, p in export:
            hit = clock.original.get(ts_key(t))
            if hit is not None and hit[0] in keep:
                mapped[hit[0]] = (hit[1], p)
        if mapped:
            out = [mapped[i] for i in sorted(mapped)]
        return out, sum(1 for i, _, _ in self.poses if i not in keep)


class KeyframePoller:
    """New keyframes and pose updates recovered from ORB-SLAM3's keyframe export (module docstring):
    the export diffed by a :class:`KeyframeBook`, a buffer of recent frames (a keyframe is reported
    about a poll late), co-visibility against the KD-trees of the most recent ``covis_max_kfs``
    keyframes of the current map, and loop / map-merge events recorded in ``events_dir``."""

    def __init__(self, book: KeyframeBook, export_path: Path, events_dir: Path, log, buffer_frames: int,
                 covis_radius_m: float, covis_max_kfs: int, covis_min: float) -> None:
        from scipy.spatial import cKDTree  # imported here so the first poll is not slow

        self.book, self.export_path, self.events_dir, self._log = book, export_path, events_dir, log
        self._buf: collections.OrderedDict[int, _Buffered] = collections.OrderedDict()
        self._nbuf = buffer_frames
        self._kdtree = cKDTree
        self._kf_trees: collections.OrderedDict[int, Any] = collections.OrderedDict()
        self.covis_radius_m, self.covis_max_kfs, self.covis_min = covis_radius_m, covis_max_kfs, covis_min
        self.map_has_kf = False  # the current map has exported a keyframe
        self.poll_ms: list[float] = []  # whole poll: export + parse + diff + co-visibility
        self.export_ms: list[float] = []  # map_changed + save_keyframe_trajectory_tum + read + parse
        self.settle_polls = 10  # early keyframes: pose compared again this many polls after hand-out
        self._settle: list[tuple[int, int, np.ndarray]] = []  # (due poll, kf_id, handed-out pose)
        self.early_diff: dict[str, list[tuple[float, float]]] = {"export": [], "settled": []}  # (cm, deg)
        self.early_refuted = 0

    def buffer(self, frame: Frame, points: np.ndarray) -> None:
        self._buf[frame.index] = _Buffered(frame, points)
        while len(self._buf) > self._nbuf:
            self._buf.popitem(last=False)

    def new_map(self) -> None:
        self.book.new_map()
        self._kf_trees.clear()
        self.map_has_kf = False

    def _export(self, slam: Any) -> tuple[bool, list[tuple[float, np.ndarray]]]:
        changed = bool(slam.map_changed())
        slam.save_keyframe_trajectory_tum(str(self.export_path))
        try:
            text = self.export_path.read_text()
        except OSError:
            text = ""
        return changed, parse_tum(text, str(self.export_path))

    def _keyframe(self, frame_index: int, kf_id: int, pose: np.ndarray, early: bool = False) -> Keyframe | None:
        b = self._buf.get(kf_id)
        if b is None:
            self._log(f"frame {frame_index}: keyframe {kf_id} appeared after its frame left the buffer; skipped")
            self.book.ignore(kf_id)
            return None
        cov = covisibility(b.points, self._kf_trees, self.covis_radius_m, self.covis_min)
        self._kf_trees[kf_id] = self._kdtree(b.points)
        while len(self._kf_trees) > self.covis_max_kfs:
            self._kf_trees.popitem(last=False)
        if early:
            self.book.accept_early(kf_id, pose)
            self._settle.append((len(self.poll_ms) + self.settle_polls, kf_id, pose.copy()))
        else:
            self.book.accept(kf_id, pose)
        return Keyframe(kf_id, b.frame, pose.copy(), cov, map_generation=self.book.generation)

    def early(self, frame_index: int, pose: np.ndarray) -> Keyframe | None:
        """The frame just buffered became a keyframe (:class:`KeyframeSignal`): hand it out now, at
        ``pose`` (its tracking pose), pending the export's confirmation."""
        return self._keyframe(frame_index, frame_index, pose, early=True)

    def early_stats(self) -> dict[str, float]:
        """Early keyframes: how many were handed out (``early_kf``), refuted, and the tracking pose vs
        exported pose (:meth:`_early_diffs`): median / p95 / max translation [cm] and rotation [deg]."""
        out: dict[str, float] = {"early_kf": float(len(self.early_diff["export"]) + len(self.book.pending) + self.early_refuted),
                                 "early_kf_refuted": float(self.early_refuted)}
        for key, d in self.early_diff.items():
            a = np.array(d, dtype=np.float64).reshape(-1, 2)
            for name, col in (("cm", 0), ("deg", 1)):
                for q in (50, 95, 100):
                    out[f"early_{key}_{name}_p{q}"] = float(np.percentile(a[:, col], q)) if len(a) else math.nan
        return out

    def early_summary(self) -> str:
        """One log line of :meth:`early_stats`."""
        e = self.early_stats()
        q = lambda k, n: " / ".join(f"{e[f'early_{k}_p{p}']:.{n}f}" for p in (50, 95, 100))  # noqa: E731
        return (f"early keyframes: {e['early_kf']:.0f} handed out at track() return, {e['early_kf_refuted']:.0f} never "
                f"exported; tracking pose vs first export: {q('export_cm', 2)} cm, {q('export_deg', 3)} deg (p50 / p95 / max); "
                f"vs {self.settle_polls} polls later: {q('settled_cm', 2)} cm, {q('settled_deg', 3)} deg")

    def _early_diffs(self, bu: BookUpdate) -> None:
        """Tracking pose vs exported pose of early keyframes: at confirmation and ``settle_polls``
        polls after they were handed out (last reported pose: local BA by then)."""
        for i, handed, exported in bu.confirmed:
            self.early_diff["export"].append(pose_diff(handed, exported))
        due = [e for e in self._settle if e[0] <= len(self.poll_ms)]
        self._settle = [e for e in self._settle if e[0] > len(self.poll_ms)]
        for _, i, handed in due:
            if i in self.book.current and i not in self.book.pending:
                self.early_diff["settled"].append(pose_diff(handed, self.book.current[i]))
        self.early_refuted += len(bu.refuted)

    def poll(self, slam: Any, frame_index: int) -> tuple[tuple[Keyframe, ...], PoseUpdate | None]:
        t0 = time.perf_counter()
        changed, entries = self._export(slam)
        self.export_ms.append((time.perf_counter() - t0) * 1e3)
        before = dict(self.book.current)  # poses last reported, to log how far a loop moved them
        bu = self.book.update(entries, frame_index, map_changed=changed)
        if entries:
            self.map_has_kf = True
        if bu.unknown:
            self._log(f"frame {frame_index}: {bu.unknown} exported keyframe timestamps match no frame")
        if bu.held:
            self._log(f"frame {frame_index}: {bu.held} keyframes moved without map_changed (loop correction "
                      f"in progress?); held back ({self.book.held}/{self.book.hold_polls})")
        kfs = [kf for kf_id, pose in bu.new if (kf := self._keyframe(frame_index, kf_id, pose)) is not None]
        self._early_diffs(bu)
        if bu.refuted:
            self._log(f"frame {frame_index}: early keyframes {bu.refuted} never exported; reported removed")
        if bu.update is not None:
            for i in bu.update.removed:
                self._kf_trees.pop(i, None)
            if bu.update.kind is not PoseUpdateKind.LOCAL_BA:
                self._log(f"frame {frame_index}: {bu.update.kind.value}: {len(bu.update.poses)} keyframe poses, "
                          f"{len(bu.update.removed)} removed; {pose_shift_summary(before, bu.update.poses)}")
                err = record_event(self.events_dir, bu.update, before)
                if err:
                    self._log(err)
        self.poll_ms.append((time.perf_counter() - t0) * 1e3)
        return tuple(kfs), bu.update


class NativeStates:
    """The binding's tracking states -> ours, and new-map detection (module docstring, lost
    tracking): after initialisation, native LOST / not-initialised means ORB-SLAM3 will start a new
    map, and the next OK frame is in it."""

    def __init__(self, states: Any) -> None:
        self.ok = {states.OK, getattr(states, "OK_KLT", states.OK)}
        self.init = {getattr(states, n) for n in ("SYSTEM_NOT_READY", "NO_IMAGES_YET", "NOT_INITIALIZED")
                     if hasattr(states, n)}
        self.lost = getattr(states, "LOST", None)
        self.initialised = False
        self.pending_new_map = False

    def classify(self, res: Any) -> tuple[bool, TrackingState]:
        """(pose usable, our state) of a native track result (RECENTLY_LOST's identity pose is not)."""
        ok = bool(res.ok) and res.state in self.ok and res.pose_wc is not None
        if ok:
            return True, TrackingState.OK
        return False, TrackingState.INITIALIZING if (res.state in self.init and not self.initialised) else TrackingState.LOST

    def observe(self, ok: bool, nstate: Any) -> str | None:
        """Advance on a tracked frame: "lost" when a new map became pending (first time), "new_map"
        on the first OK frame in it, else None."""
        event = None
        if self.initialised and not ok and (nstate in self.init or nstate == self.lost):
            event = None if self.pending_new_map else "lost"
            self.pending_new_map = True
        if ok and self.pending_new_map:
            self.pending_new_map = False
            event = "new_map"
        if ok:
            self.initialised = True
        return event


class OrbSlam3Tracker:
    """Tracker protocol on ORB-SLAM3 RGB-D. Use one per process (see ``worker.TrackerProcess``).

    ``binding``: a module-like object with ``Slam``, ``Sensor``, ``TrackingState`` (default
    ``pyorbslam3``; tests pass a fake). ``log_path``: native output and tracker events.
    The native object's lifecycle and the per-frame state (lost / new map) are here; keyframes and
    pose updates come from :class:`KeyframePoller`, timestamps from :class:`FeedClock`, the
    trajectory from :class:`OnlineTrajectory`.
    """

    def __init__(self, intrinsics: Intrinsics, cfg: OrbConfig | None = None, vocab_path: str | os.PathLike | None = None,
                 log_path: str | os.PathLike | None = None, work_dir: str | os.PathLike | None = None,
                 fps: float = 30.0, binding: Any = None, capture_stdout: bool = True,
                 pose_eps_m: float = 1e-3, pose_eps_deg: float = 0.05, covis_radius_m: float = 0.02, covis_max_kfs: int = 200,
                 covis_min: float = 0.01, buffer_frames: int = 0, depth_scale: float = 1.0) -> None:
        self.cfg = cfg or OrbConfig()
        if self.cfg.poll_every < 1:
            raise ValueError("tracker.orb.poll_every must be >= 1")
        self.intr = intrinsics
        self._own_work = work_dir is None
        self.work_dir = Path(work_dir) if work_dir else Path(tempfile.mkdtemp(prefix="ngel_orb_"))
        self.work_dir.mkdir(parents=True, exist_ok=True)
        self.log_path = Path(log_path) if log_path else self.work_dir / "orbslam3.log"
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        self._logf = open(self.log_path, "a", buffering=1)
        self.book = KeyframeBook(pose_eps_m, pose_eps_deg)
        self._export = _shm_dir() / f"ngel_kf_{os.getpid()}_{id(self):x}.txt"
        self.poller = KeyframePoller(self.book, self._export, self.log_path.parent / f"{self.log_path.stem}_events",
                                     self._log, buffer_frames or max(16, 3 * self.cfg.poll_every + 4),
                                     covis_radius_m, covis_max_kfs, covis_min)
        self.clock = FeedClock()
        self.trajectory = OnlineTrajectory()
        self._n_frames = 0
        self._final: list[tuple[float, np.ndarray]] | None = None
        self._closed = False
        self.events: list[str] = []
        vocab = resolve_vocab(vocab_path)
        self.vocab_info = V.validate_vocab_file(vocab, min_levels=5)  # ORB-SLAM3 crashes on bad files
        if not depth_scale > 0:
            raise ValueError(f"depth_scale must be > 0, got {depth_scale}")
        self._depth_scale = float(depth_scale)
        self._signal = KeyframeSignal(intrinsics) if self.cfg.keyframe_signal == "track" else None
        settings = write_settings(self.work_dir / "orbslam3_settings.yaml", intrinsics, self.cfg, fps, depth_scale)
        self._start(binding, vocab, settings, capture_stdout)

    def _start(self, binding: Any, vocab: Path, settings: Path, capture_stdout: bool) -> None:
        """Build the native ``Slam`` (fd 1 to the log first; only one per process: see ``_instances``)."""
        global _instances
        if binding is None:
            import pyorbslam3 as binding  # type: ignore[no-redef]  # noqa: PLW0127 - the only import of the binding
        self.states = NativeStates(binding.TrackingState)
        self._native = NativeStdout(self.log_path) if capture_stdout else None
        _instances += 1
        if _instances > 1:
            self._log("warning: more than one ORB-SLAM3 instance in this process (~270 MB leaked each)")
        if self._native is not None:
            self._logf.flush()
            self._native.start()
        t0 = time.perf_counter()
        try:
            self._slam = binding.Slam(str(vocab), str(settings), binding.Sensor.RGBD, use_viewer=False)
        except BaseException:
            _instances -= 1
            if self._native is not None:
                self._native.stop()
            self._logf.close()
            raise
        self.load_s = time.perf_counter() - t0
        info = self.vocab_info
        self._log(f"ORB-SLAM3 ready: vocabulary {vocab} (k={info.k} L={info.levels}, {info.n_words} words) "
                  f"loaded in {self.load_s:.1f}s; settings {settings}")

    # -- helpers

    def _log(self, msg: str) -> None:
        self.events.append(msg)
        self._logf.write(f"[ngel.orbslam3] {msg}\n")

    def _capture(self):
        """fd 1 is redirected for the tracker's whole life (ORB-SLAM3's threads print at any time);
        this only flushes our own log lines first so the two streams interleave in order."""
        self._logf.flush()
        return contextlib.nullcontext()

    def _observe_map(self, frame_index: int, ok: bool, nstate: Any) -> None:
        event = self.states.observe(ok, nstate)
        if event == "lost":
            self._log(f"frame {frame_index}: tracking lost ({nstate}); ORB-SLAM3 will start a new map")
        elif event == "new_map":
            self.poller.new_map()
            self.trajectory.merged = {self.book.generation}
            self._log(f"frame {frame_index}: new map {self.book.generation} started (own world frame)")

    def _early(self, frame: Frame, points: np.ndarray, pose: np.ndarray | None) -> tuple[Keyframe, ...]:
        """The frame as an early keyframe, when the signal says ORB-SLAM3 just made it one."""
        if self._signal is None:
            return ()
        depth = frame.depth if self._depth_scale == 1.0 else frame.depth / np.float32(self._depth_scale)
        if not self._signal.is_keyframe(points, pose, depth) or pose is None or frame.index in self.book.emitted:
            return ()
        kf = self.poller.early(frame.index, pose)
        return () if kf is None else (kf,)

    # -- Tracker protocol

    def track(self, frame: Frame) -> TrackResult:
        if self._closed:
            raise RuntimeError("OrbSlam3Tracker.track after close()")
        check_frame(frame, self.intr)
        ts, msg = self.clock.feed(frame)
        if msg:
            self._log(msg)
        self.book.register_frame(ts, frame.index)
        depth = np.ascontiguousarray(frame.depth, dtype=np.float32)
        rgb = np.ascontiguousarray(frame.rgb)
        t0 = time.perf_counter()
        with self._capture():
            res = self._slam.track_rgbd(rgb, depth, ts)
        track_ms = (time.perf_counter() - t0) * 1e3
        ok, state = self.states.classify(res)
        pose = np.array(res.pose_wc, dtype=np.float64).reshape(4, 4) if ok else None
        points = clean_points(self._slam.tracked_map_points()) if ok else np.zeros((0, 3))
        self._observe_map(frame.index, ok, res.state)
        self.poller.buffer(frame, points)
        early = self._early(frame, points, pose)
        if pose is not None:
            self.trajectory.add(frame.index, float(frame.timestamp), pose, self.book.generation)
        self._n_frames += 1
        new_kfs: tuple[Keyframe, ...] = ()
        update = None
        if ok and self._n_frames % self.cfg.poll_every == 0:
            with self._capture():
                new_kfs, update = self.poller.poll(self._slam, frame.index)
            if update is not None and update.kind is PoseUpdateKind.MAP_MERGE:  # earlier maps share this world frame
                self.trajectory.merged = set(range(self.book.generation + 1))
        new_kfs = new_kfs + early  # the export's are of earlier frames
        return TrackResult(frame.index, float(frame.timestamp), state, pose, new_keyframes=new_kfs,
                           pose_update=update, track_ms=track_ms, n_tracked_points=int(res.num_tracked_points or 0),
                           map_generation=self.book.generation)

    @property
    def map_generation(self) -> int:
        return self.book.generation

    def stats(self) -> dict[str, Any]:
        pm = np.array(self.poller.poll_ms) if self.poller.poll_ms else np.zeros(1)
        em = np.array(self.poller.export_ms) if self.poller.export_ms else np.zeros(1)
        return {"frames": self._n_frames, "tracked": len(self.trajectory.poses), "keyframes_emitted": len(self.book.emitted),
                "keyframes_current": len(self.book.current), "map_generation": self.book.generation,
                "poll_ms_p50": float(np.percentile(pm, 50)), "poll_ms_p95": float(np.percentile(pm, 95)),
                "poll_ms_max": float(pm.max()), "export_ms_p50": float(np.percentile(em, 50)),
                "export_ms_p95": float(np.percentile(em, 95)), "polls": len(self.poller.poll_ms), "load_s": self.load_s,
                **self.poller.early_stats(), "events": list(self.events)}

    def final_trajectory(self) -> list[tuple[float, np.ndarray]]:
        """ORB-SLAM3's own full-trajectory export (after loop closure / BA), keyed back to the frames'
        timestamps, restricted to frames that were tracked OK online and belong to the current map
        or to a map merged into it (an unmerged earlier map has its own world frame, so its frames
        are dropped and the count is logged). Falls back to the online poses (same restriction) when
        the current map has no keyframe (the native export would segfault) or the export is empty."""
        if self._final is None:
            entries: list[tuple[float, np.ndarray]] = []
            if self.poller.map_has_kf and not self.states.pending_new_map and not self._closed:
                path = self.work_dir / "trajectory_tum.txt"
                with self._capture():
                    self._slam.save_trajectory_tum(str(path))
                try:
                    entries = parse_tum(path.read_text(), str(path))
                except OSError:
                    entries = []
            self._final, dropped = self.trajectory.final(entries, self.clock)
            if dropped:
                self._log(f"final trajectory: {dropped} tracked frames of unmerged earlier maps left out")
        return [(t, p.copy()) for t, p in self._final]

    def close(self) -> None:
        global _instances
        if self._closed:
            return
        self._closed = True
        try:
            with self._capture():
                self._slam.shutdown()
        finally:
            _instances -= 1
            if self._native is not None:
                self._native.stop()
            self._export.unlink(missing_ok=True)
            if self._signal is not None:
                self._log(self.poller.early_summary())
            self._log(f"closed after {self._n_frames} frames")
            self._logf.close()
            if self._own_work:
                import shutil

                shutil.rmtree(self.work_dir, ignore_errors=True)


def make_inprocess_tracker(vocab: str | os.PathLike, intrinsics: Intrinsics, cfg: OrbConfig | None = None,
                           log_path: str | os.PathLike | None = None, depth_scale: float = 1.0,
                           work_dir: str | os.PathLike | None = None, fps: float = 30.0) -> OrbSlam3Tracker:
    """An ``OrbSlam3Tracker`` in this process (picklable, so also the worker's factory)."""
    return OrbSlam3Tracker(intrinsics, cfg, vocab_path=vocab, log_path=log_path, work_dir=work_dir, fps=fps,
                           depth_scale=depth_scale)


def make_tracker(vocab: str | os.PathLike, intrinsics: Intrinsics, cfg: OrbConfig | None = None,
                 log_path: str | os.PathLike | None = None, depth_scale: float = 1.0,
                 work_dir: str | os.PathLike | None = None, fps: float = 30.0):
    """Runner entry point. With ``cfg.worker`` (default) ORB-SLAM3 runs in a child process
    (``worker.TrackerProcess``: a native crash becomes ``TrackerCrashed``, its ~270 MB leak dies
    with the child); otherwise in this process (only one per process).

    ``depth_scale``: ORB-SLAM3's ``RGBD.DepthMapFactor``; 1.0 for ``Frame.depth`` in metres.
    """
    cfg = cfg or OrbConfig()
    if cfg.worker:
        from ngel.tracking.worker import TrackerProcess

        return TrackerProcess(make_inprocess_tracker, str(vocab), intrinsics, cfg,
                              None if log_path is None else str(log_path), depth_scale,
                              None if work_dir is None else str(work_dir), fps,
                              log_path=log_path, name="orbslam3")
    return make_inprocess_tracker(vocab, intrinsics, cfg, log_path, depth_scale, work_dir, fps)
