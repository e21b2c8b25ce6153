"""TUM RGB-D layout.

    rgb.txt, depth.txt     ``timestamp filename`` per line, ``#`` comments
    groundtruth.txt        ``timestamp tx ty tz qx qy qz qw`` (camera-to-world, colour camera)
    rgb/*.png, depth/*.png 640x480; depth uint16, scale 5000

Frames are colour images, sorted by timestamp, that have a depth image associated by TUM's
``associate.py`` rule: candidate pairs with |dt| < 0.02 s, taken greedily by increasing |dt|, each
image used at most once. The same rule matches ground truth to the colour timestamp (no match ->
gt_pose None). ``associate.txt`` is ignored: the association is always recomputed from rgb.txt and
depth.txt, so both come from one rule. Duplicated or decreasing timestamps in rgb.txt/depth.txt
are a DataError.

Intrinsics by camera (folder name contains freiburg1/2/3 or fr1/2/3); fr1/fr2 colour is undistorted
(bilinear) and depth, which TUM registers to colour, with nearest-neighbour remapping. Yielded
intrinsics have no distortion.
"""
from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from bench.loaders.base import DataError
from bench.loaders.common import FrameSpec, ImageSequence, check_pose, intrinsics_from_cfg, read_meta
from ngel.config import DatasetConfig
from ngel.geometry.se3 import tum_to_pose
from ngel.types import Intrinsics

DEPTH_SCALE = 5000.0
MAX_DT = 0.02
CAMERAS: dict[str, Intrinsics] = {
    "freiburg1": Intrinsics(517.3, 516.5, 318.6, 255.3, 640, 480, (0.2624, -0.9531, -0.0054, 0.0026, 1.1633)),
    "freiburg2": Intrinsics(520.9, 521.0, 325.1, 249.7, 640, 480, (0.2312, -0.7849, -0.0033, -0.0001, 0.9172)),
    "freiburg3": Intrinsics(535.4, 539.2, 320.1, 247.6, 640, 480),
}


def looks_like(path: Path) -> bool:
    return (path / "rgb.txt").is_file() and (path / "depth.txt").is_file()


def camera_of(path: Path) -> str | None:
    """'freiburg1'|'freiburg2'|'freiburg3' from the folder name (or its parents), else None."""
    for part in [path.name] + [p.name for p in path.parents]:
        m = re.search(r"(?:freiburg|fr)([123])", part.lower())
        if m:
            return f"freiburg{m[1]}"
    return None


def read_list(path: Path, monotonic: bool = True) -> list[tuple[float, str, int]]:
    """(timestamp, rest of line, line number) rows of a TUM list; DataError on bad lines.

    ``monotonic``: duplicated or decreasing timestamps are an error (naming the line)."""
    if not path.is_file():
        raise DataError(f"{path}: missing file")
    rows: list[tuple[float, str, int]] = []
    for n, line in enumerate(read_meta(path).splitlines(), 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = s.split(None, 1)
        try:
            t = float(parts[0])
        except ValueError:
            raise DataError(f"{path} line {n}: bad timestamp '{parts[0]}'") from None
        if not np.isfinite(t):  # NaN passes every ordering test below
            raise DataError(f"{path} line {n}: bad timestamp '{parts[0]}' (not a finite number)")
        if len(parts) < 2:
            raise DataError(f"{path} line {n}: expected 'timestamp value', got '{s}'")
        if monotonic and rows:
            prev = rows[-1][0]
            if t == prev:
                raise DataError(f"{path} line {n}: duplicated timestamp {parts[0]} (same as line {rows[-1][2]})")
            if t < prev:
                raise DataError(f"{path} line {n}: timestamp {parts[0]} is earlier than line {rows[-1][2]} "
                                f"({prev:.6f}); timestamps must increase")
        rows.append((t, parts[1].strip(), n))
    return rows


def associate(a: np.ndarray, b: np.ndarray, max_dt: float = MAX_DT, offset: float = 0.0) -> dict[int, int]:
    """TUM associate.py: {index in a: index in b} for pairs with |a - (b + offset)| < max_dt, chosen
    greedily by increasing |dt| (ties by a, then b), one-to-one. ``b`` must be sorted."""
    a = np.asarray(a, np.float64)
    b = np.asarray(b, np.float64) + offset
    cands: list[tuple[float, float, float, int, int]] = []
    lo = np.searchsorted(b, a - max_dt, side="left")
    hi = np.searchsorted(b, a + max_dt, side="right")
    for i in range(len(a)):
        for j in range(lo[i], hi[i]):
            d = abs(a[i] - b[j])
            if d < max_dt:
                cands.append((d, a[i], b[j], i, j))
    cands.sort()
    used_a: set[int] = set()
    used_b: set[int] = set()
    out: dict[int, int] = {}
    for _, _, _, i, j in cands:
        if i not in used_a and j not in used_b:
            used_a.add(i)
            used_b.add(j)
            out[i] = j
    return out


def open_tum(cfg: DatasetConfig, path: Path) -> ImageSequence:
    if not looks_like(path):
        raise DataError(f"{path}: not a tum folder (needs rgb.txt and depth.txt)")
    rgb = read_list(path / "rgb.txt")
    dep = read_list(path / "depth.txt")
    if not rgb:
        raise DataError(f"{path / 'rgb.txt'}: empty sequence (no entries)")
    if cfg.intrinsics.fx > 0:
        K = intrinsics_from_cfg(cfg, CAMERAS["freiburg3"])
    else:
        cam = camera_of(path)
        if cam is None:
            raise DataError(f"{path}: cannot tell the TUM camera (freiburg1/2/3) from the folder name; "
                            "set dataset.intrinsics")
        K = CAMERAS[cam]
    warnings: list[str] = []
    gt_t = np.zeros(0)
    gt_vals = np.zeros((0, 7))
    gt_file = path / "groundtruth.txt"
    if gt_file.is_file():
        rows = read_list(gt_file, monotonic=False)
        vals = []
        for t, rest, n in rows:
            try:
                v = [float(x) for x in rest.split()]
            except ValueError:
                raise DataError(f"{gt_file} line {n}: expected 'timestamp tx ty tz qx qy qz qw'") from None
            if len(v) != 7:
                raise DataError(f"{gt_file} line {n}: expected 7 values after the timestamp, got {len(v)}")
            vals.append([t] + v)
        if vals:
            arr = np.array(vals)
            arr = arr[np.argsort(arr[:, 0], kind="stable")]
            gt_t, gt_vals = arr[:, 0], arr[:, 1:]
    else:
        warnings.append(f"{gt_file}: missing; no ground truth")
    rt = np.array([r[0] for r in rgb])
    dt = np.array([d[0] for d in dep])
    pairs = associate(rt, dt)
    dropped = len(rgb) - len(pairs)
    if dropped:
        warnings.append(f"{path / 'rgb.txt'}: {dropped} colour frame(s) have no depth within {MAX_DT} s and are skipped")
    gt_match = associate(rt, gt_t) if len(gt_t) else {}
    frames: list[FrameSpec] = []
    pose_warnings: dict[int, str] = {}
    for i in sorted(pairs):
        k = len(frames)
        where = f"frame {k} (rgb.txt line {rgb[i][2]}, t={rt[i]:.6f})"
        T, msg = None, None
        if i in gt_match:
            v = gt_vals[gt_match[i]]
            if not np.all(np.isfinite(v)) or np.linalg.norm(v[3:7]) < 1e-6:
                msg = f"{where}: ground-truth row has NaN/inf or a zero quaternion; ground truth unavailable"
            else:
                T, msg = check_pose(tum_to_pose(v), where)
        elif len(gt_t):
            msg = f"{where}: no ground truth within {MAX_DT} s"
        if msg:
            warnings.append(msg)
            pose_warnings[k] = msg
        frames.append(FrameSpec(path / rgb[i][1], path / dep[pairs[i]][1], float(rt[i]), T))
    if not frames:
        raise DataError(f"{path}: empty sequence (no colour frame has a depth image within {MAX_DT} s)")
    return ImageSequence(kind="tum", path=path, frames=frames, raw_intrinsics=K,
                         depth_scale=cfg.depth_scale or DEPTH_SCALE, crop_edge=cfg.crop_edge,
                         resize_width=cfg.resize_width, warnings=warnings, pose_warnings=pose_warnings)
