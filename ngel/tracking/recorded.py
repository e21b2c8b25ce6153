"""Record a tracker's output and replay it: the same keyframes, poses and pose updates for every
mapper variant (ORB-SLAM3 is multi-threaded and nondeterministic, so two runs of it do not give
the same input twice).

``RecordingTracker`` wraps any tracker and appends one JSON line per ``TrackResult`` to a record
file (``tracker.record: true`` writes ``<run folder>/tracker_record.jsonl``); ``RecordedTracker``
(``--tracker replay --set tracker.replay.path=RUN_DIR``) hands those results back frame by frame,
with the keyframes' images taken from the frames it is fed. Poses are camera-to-world 4x4 [m],
written as 16 row-major floats (JSON floats round-trip exactly).

Record lines, in order: a header ``{"record": VERSION, "tracker": kind}``, one ``{"frame": ...}``
line per tracked frame (index, timestamp [s], state, pose or null, new keyframes with their pose,
co-visibility and map generation, the pose update with all its poses, track_ms, tracked points,
map generation) and, once the tracker's final trajectory was asked for, ``{"final": [[t, pose],
...]}``.
"""
from __future__ import annotations

import collections
import json
import math
from pathlib import Path
from typing import Any

import numpy as np

from ngel.textfile import TextFileError, read_text
from ngel.types import Frame, Keyframe, PoseUpdate, PoseUpdateKind, TrackingState, TrackResult

RECORD = "tracker_record.jsonl"
VERSION = 1


def _pose(p: np.ndarray | None) -> list[float] | None:
    return None if p is None else [float(x) for x in np.asarray(p, np.float64).reshape(16)]


def result_record(res: TrackResult) -> dict[str, Any]:
    """One record line's content for ``res`` (the keyframes' images are left out: replay takes
    them from the frames it is fed)."""
    upd = res.pose_update
    return {
        "frame": res.frame_index, "t": res.timestamp, "state": res.state.value, "pose": _pose(res.pose),
        "keyframes": [{"id": kf.kf_id, "pose": _pose(kf.pose), "covis": {str(k): v for k, v in kf.covisible.items()},
                       "gen": kf.map_generation} for kf in res.new_keyframes],
        "update": None if upd is None else {
            "kind": upd.kind.value, "frame": upd.frame_index, "removed": list(upd.removed),
            "poses": {str(k): _pose(p) for k, p in upd.poses.items()}},
        "track_ms": res.track_ms, "points": res.n_tracked_points, "gen": res.map_generation,
    }


class RecordingTracker:
    """``inner`` with every ``TrackResult`` (and the final trajectory) appended to ``path``."""

    def __init__(self, inner: Any, path: str | Path, kind: str) -> None:
        self.inner, self.path = inner, Path(path)
        self._f = open(self.path, "w", buffering=1)
        self._f.write(json.dumps({"record": VERSION, "tracker": kind}) + "\n")

    def track(self, frame: Frame) -> TrackResult:
        res = self.inner.track(frame)
        self._f.write(json.dumps(result_record(res)) + "\n")
        return res

    def final_trajectory(self) -> list[tuple[float, np.ndarray]]:
        final = self.inner.final_trajectory()
        if not self._f.closed:
            self._f.write(json.dumps({"final": [[t, _pose(p)] for t, p in final]}) + "\n")
        return final

    def close(self) -> None:
        try:
            self.inner.close()
        finally:
            self._f.close()

    def __getattr__(self, name: str) -> Any:  # stats(), map_generation, ... of the wrapped tracker
        if name in ("inner", "path", "_f"):
            raise AttributeError(name)
        return getattr(self.inner, name)


def _mat(v: Any, where: str) -> np.ndarray:
    a = np.asarray(v, np.float64)
    if a.shape != (16,) or not np.isfinite(a).all():
        raise TextFileError(f"{where}: a pose must be 16 finite numbers")
    return a.reshape(4, 4)


def _parse(line: dict[str, Any], where: str) -> dict[str, Any]:
    """A frame line checked and converted (poses to 4x4 arrays, enums)."""
    try:
        upd = line["update"]
        return {
            "t": float(line["t"]), "state": TrackingState(line["state"]),
            "pose": None if line["pose"] is None else _mat(line["pose"], where),
            "keyframes": [(int(k["id"]), _mat(k["pose"], where), {int(a): float(b) for a, b in k["covis"].items()},
                           int(k["gen"])) for k in line["keyframes"]],
            "update": None if upd is None else PoseUpdate(
                PoseUpdateKind(upd["kind"]), int(upd["frame"]),
                {int(k): _mat(p, where) for k, p in upd["poses"].items()}, tuple(int(i) for i in upd["removed"])),
            "track_ms": float(line["track_ms"]), "points": int(line["points"]), "gen": int(line["gen"]),
        }
    except (KeyError, TypeError, ValueError, AttributeError) as e:
        if isinstance(e, TextFileError):
            raise
        raise TextFileError(f"{where}: not a tracker record line ({type(e).__name__}: {e})") from None


def load_record(path: str | Path) -> tuple[str, dict[int, dict[str, Any]], list[tuple[float, np.ndarray]] | None]:
    """(recorded tracker kind, frame index -> parsed line, final trajectory or None) of a record
    file or of a run folder holding ``tracker_record.jsonl``; ``TextFileError`` naming the file and
    line on anything else."""
    p = Path(path)
    if p.is_dir():
        p = p / RECORD
    lines = read_text(p, "tracker record").splitlines()
    try:
        head = json.loads(lines[0]) if lines else None
    except json.JSONDecodeError:
        head = None
    if not isinstance(head, dict) or head.get("record") != VERSION:
        raise TextFileError(f"{p}:1: not a tracker record (expected the header {{\"record\": {VERSION}, ...}})")
    frames: dict[int, dict[str, Any]] = {}
    final = None
    for n, text in enumerate(lines[1:], start=2):
        where = f"{p}:{n}"
        try:
            line = json.loads(text)
        except json.JSONDecodeError as e:
            raise TextFileError(f"{where}: not JSON ({e.msg})") from None
        if isinstance(line, dict) and "final" in line:
            try:
                final = [(float(t), _mat(q, where)) for t, q in line["final"]]
            except (TypeError, ValueError) as e:
                raise TextFileError(f"{where}: bad final trajectory ({e})") from None
        elif isinstance(line, dict) and "frame" in line:
            frames[int(line["frame"])] = _parse(line, where)
        else:
            raise TextFileError(f"{where}: neither a frame nor the final trajectory")
    if not frames:
        raise TextFileError(f"{p}: the record holds no frames")
    return str(head.get("tracker", "?")), frames, final


class RecordedTracker:
    """Tracker protocol over a record: ``track(frame)`` returns what the recorded tracker returned
    for ``frame.index`` (the frame's timestamp must match), its keyframes built from the frames fed
    so far (the last ``buffer_frames``); ``final_trajectory`` is the recorded one (or, in a record
    whose run did not finish, the recorded online poses)."""

    def __init__(self, path: str | Path, buffer_frames: int = 64) -> None:
        self.path = Path(path)
        self.kind, self.frames, self.final = load_record(self.path)
        self._buf: collections.OrderedDict[int, Frame] = collections.OrderedDict()
        self._nbuf = buffer_frames
        self._fed: list[int] = []

    def _frame(self, kf_id: int, fed: Frame) -> Frame:
        f = self._buf.get(kf_id)
        if f is None:
            raise TextFileError(f"{self.path}: frame {fed.index}: keyframe {kf_id} refers to a frame not fed in the "
                                f"last {self._nbuf} frames (the replay must feed the recorded run's frames)")
        return f

    def track(self, frame: Frame) -> TrackResult:
        rec = self.frames.get(frame.index)
        if rec is None:
            lo, hi = min(self.frames), max(self.frames)
            raise TextFileError(f"{self.path}: frame {frame.index} is not in the record (frames {lo}..{hi}, "
                                f"{len(self.frames)} recorded)")
        if not math.isclose(rec["t"], float(frame.timestamp), abs_tol=1e-6):
            raise TextFileError(f"{self.path}: frame {frame.index}: timestamp {frame.timestamp!r} but the record has "
                                f"{rec['t']!r} (another sequence?)")
        self._buf[frame.index] = frame
        while len(self._buf) > self._nbuf:
            self._buf.popitem(last=False)
        self._fed.append(frame.index)
        kfs = tuple(Keyframe(i, self._frame(i, frame), pose.copy(), dict(cov), map_generation=gen)
                    for i, pose, cov, gen in rec["keyframes"])
        pose = None if rec["pose"] is None else rec["pose"].copy()
        return TrackResult(frame.index, float(frame.timestamp), rec["state"], pose, new_keyframes=kfs,
                           pose_update=rec["update"], track_ms=rec["track_ms"], n_tracked_points=rec["points"],
                           map_generation=rec["gen"])

    def final_trajectory(self) -> list[tuple[float, np.ndarray]]:
        fed = [self.frames[i] for i in self._fed]
        if self.final is not None:  # restricted to the frames fed (a replay of part of the sequence)
            ts = {round(r["t"], 6) for r in fed}
            return [(t, p.copy()) for t, p in self.final if round(t, 6) in ts]
        return [(r["t"], r["pose"].copy()) for r in fed if r["pose"] is not None]

    def close(self) -> None:
        self._buf.clear()
