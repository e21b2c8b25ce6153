"""Apartment, NICE-SLAM "azure" layout.

    <scene>/color/*.jpg             1280x720 colour
    <scene>/depth/*.png             uint16 millimetres (scale 1000), same stems as colour
    <scene>/scene/trajectory.log    Open3D .log: per frame a header ``i j n`` then 4 matrix rows
                                    (camera-to-world), in frame order

Intrinsics fx 607.47, fy 607.45, cx 636.99, cy 369.27. Frame i is at i / 30 s.
"""
from __future__ import annotations

from pathlib import Path

from bench.loaders.base import DataError
from bench.loaders.common import FrameSpec, ImageSequence, check_pose, intrinsics_from_cfg, parse_matrix, read_meta
from ngel.config import DatasetConfig
from ngel.types import Intrinsics

DEPTH_SCALE = 1000.0
INTRINSICS = Intrinsics(607.4694213867188, 607.4534912109375, 636.9967041015625, 369.2689514160156, 1280, 720)
FPS = 30.0


def looks_like(path: Path) -> bool:
    return (path / "color").is_dir() and (path / "depth").is_dir() and (path / "scene" / "trajectory.log").is_file()


def read_log(path: Path) -> list:
    """Open3D trajectory .log -> list of raw 4x4 arrays. DataError on a malformed block."""
    lines = [ln for ln in read_meta(path, "trajectory").splitlines() if ln.strip()]
    if len(lines) % 5:
        raise DataError(f"{path}: {len(lines)} non-empty lines is not a multiple of 5 (header + 4 matrix rows per frame)")
    out = []
    for b in range(0, len(lines), 5):
        if len(lines[b].split()) != 3:
            raise DataError(f"{path} line {b + 1}: expected a header 'i j n', got '{lines[b].strip()}'")
        out.append(parse_matrix(" ".join(lines[b + 1:b + 5]), f"{path} lines {b + 2}-{b + 5}"))
    return out


def open_apartment(cfg: DatasetConfig, path: Path) -> ImageSequence:
    if not looks_like(path):
        raise DataError(f"{path}: not an apartment folder (needs color/, depth/, scene/trajectory.log)")
    stems = sorted({p.stem for p in (path / "color").glob("*.jpg")} | {p.stem for p in (path / "depth").glob("*.png")},
                   key=lambda s: (int(s) if s.isdigit() else 0, s))
    if not stems:
        raise DataError(f"{path}: empty sequence (no color/*.jpg or depth/*.png)")
    log = path / "scene" / "trajectory.log"
    poses = read_log(log)
    if len(poses) < len(stems):
        raise DataError(f"{log}: has {len(poses)} poses but there are {len(stems)} frames "
                        f"(missing pose for frame {len(poses)})")
    frames, warnings, pose_warnings = [], [], {}
    for i, s in enumerate(stems):
        T, msg = check_pose(poses[i], f"frame {i} (trajectory.log block {i + 1})")
        if msg:
            warnings.append(msg)
            pose_warnings[i] = msg
        frames.append(FrameSpec(path / "color" / f"{s}.jpg", path / "depth" / f"{s}.png", i / FPS, T))
    return ImageSequence(kind="apartment", path=path, frames=frames, raw_intrinsics=intrinsics_from_cfg(cfg, INTRINSICS),
                         depth_scale=cfg.depth_scale or DEPTH_SCALE, crop_edge=cfg.crop_edge,
                         resize_width=cfg.resize_width, warnings=warnings, pose_warnings=pose_warnings)
