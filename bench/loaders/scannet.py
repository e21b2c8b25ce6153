"""ScanNet, NICE-SLAM layout.

    <scene>/frames/color/<i>.jpg   1296x968 colour (resized to the depth size on load)
    <scene>/frames/depth/<i>.png   640x480 uint16 millimetres (scale 1000)
    <scene>/frames/pose/<i>.txt    4x4 camera-to-world; rows of -inf/nan = no pose (gt_pose None)

``<scene>/color|depth|pose`` directly (no ``frames/``) is accepted too. Intrinsics are for the
640x480 depth image: fx 577.59, fy 578.73, cx 318.91, cy 242.68. A 10 pixel border is cropped
from both images (dataset.crop_edge > 0 overrides). Frame i is at i / 30 s.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from bench.loaders.base import DataError
from bench.loaders.common import (FrameSpec, ImageSequence, check_pose, intrinsics_from_cfg, numeric_stems,
                                  parse_matrix, read_meta)
from ngel.config import DatasetConfig
from ngel.types import Intrinsics

DEPTH_SCALE = 1000.0
INTRINSICS = Intrinsics(577.590698, 578.729797, 318.905426, 242.683609, 640, 480)
CROP_EDGE = 10
FPS = 30.0


def root_of(path: Path) -> Path | None:
    for r in (path / "frames", path):
        if (r / "color").is_dir() and (r / "depth").is_dir() and (r / "pose").is_dir():
            return r
    return None


def looks_like(path: Path) -> bool:
    return root_of(path) is not None


def open_scannet(cfg: DatasetConfig, path: Path) -> ImageSequence:
    root = root_of(path)
    if root is None:
        raise DataError(f"{path}: not a scannet folder (no frames/color, frames/depth, frames/pose)")
    colors = numeric_stems(root / "color", "*.jpg")
    depths = numeric_stems(root / "depth", "*.png")
    idx = sorted(set(colors) | set(depths))
    if not idx:
        raise DataError(f"{path}: empty sequence (no color/<i>.jpg or depth/<i>.png)")
    frames, warnings, pose_warnings = [], [], {}
    for k, i in enumerate(range(idx[-1] + 1)):
        pf = root / "pose" / f"{i}.txt"
        where = f"frame {k} (pose/{i}.txt)"
        if not pf.is_file():
            T, msg = None, f"{where}: missing pose file"
        else:
            M = parse_matrix(read_meta(pf, "pose file"), str(pf))
            if not np.all(np.isfinite(M)):
                T, msg = None, None  # ScanNet marks frames without a pose with -inf: not an error
            else:
                T, msg = check_pose(M, where)
        if msg:
            warnings.append(msg)
            pose_warnings[k] = msg
        frames.append(FrameSpec(root / "color" / f"{i}.jpg", root / "depth" / f"{i}.png", k / FPS, T))
    return ImageSequence(kind="scannet", path=path, frames=frames, raw_intrinsics=intrinsics_from_cfg(cfg, INTRINSICS),
                         depth_scale=cfg.depth_scale or DEPTH_SCALE, crop_edge=cfg.crop_edge or CROP_EDGE,
                         resize_width=cfg.resize_width, color_to_depth=True, warnings=warnings,
                         pose_warnings=pose_warnings)
