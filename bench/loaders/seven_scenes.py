"""Microsoft 7-Scenes layout (one ``seq-XX`` folder).

    frame-%06d.color.png (or .jpg)   640x480 colour
    frame-%06d.depth.png             uint16 millimetres; 0 and 65535 mean invalid
    frame-%06d.pose.txt              4x4 camera-to-world (rotation re-orthonormalised when within
                                     1e-2 of orthonormal, otherwise the pose is dropped)
    camera-intrinsics.txt            optional 3x3 K (default fx = fy = 585, cx = 320, cy = 240)

Depth is not registered to colour (two uncalibrated Kinect cameras); the K above is the depth
camera's. ``dataset.color_registration`` resamples colour into the depth camera (configs/7scenes:
parameters estimated by ``bench calibrate color``); disabled, colour is used as if registered.
Frame i is at i / 30 s.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from bench.loaders.base import DataError
from bench.loaders.common import (FrameSpec, ImageSequence, check_pose, color_registration_from_cfg,
                                  intrinsics_from_cfg, numeric_stems, parse_matrix, read_meta)
from ngel.config import DatasetConfig
from ngel.types import Intrinsics

DEPTH_SCALE = 1000.0
INTRINSICS = Intrinsics(585.0, 585.0, 320.0, 240.0, 640, 480)
INVALID = (65535,)
FPS = 30.0


def looks_like(path: Path) -> bool:
    return any(path.glob("frame-*.color.*")) or any(path.glob("frame-*.depth.png"))


def _read_K(path: Path) -> Intrinsics:
    f = path / "camera-intrinsics.txt"
    if not f.is_file():
        return INTRINSICS
    text = read_meta(f, "intrinsics file")
    try:
        K = np.array([float(x) for x in text.split()]).reshape(3, 3)
    except ValueError:
        raise DataError(f"{f}: expected a 3x3 matrix of numbers") from None
    return Intrinsics(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), INTRINSICS.width, INTRINSICS.height)


def open_seven_scenes(cfg: DatasetConfig, path: Path) -> ImageSequence:
    if not looks_like(path):
        seqs = sorted(p.name for p in path.glob("seq-*") if p.is_dir())
        hint = f"; point dataset.path at one of {', '.join(seqs)}" if seqs else ""
        raise DataError(f"{path}: not a 7scenes folder (no frame-%06d.color.png/jpg){hint}")
    colors = numeric_stems(path, "frame-*.color.*", prefix="frame-", suffix_strip=".color.png")
    colors.update(numeric_stems(path, "frame-*.color.jpg", prefix="frame-", suffix_strip=".color.jpg"))
    depths = numeric_stems(path, "frame-*.depth.png", prefix="frame-", suffix_strip=".depth.png")
    idx = sorted(set(colors) | set(depths))
    frames, warnings, pose_warnings = [], [], {}
    for k, i in enumerate(range(idx[-1] + 1)):
        pf = path / f"frame-{i:06d}.pose.txt"
        where = f"frame {k} ({pf.name})"
        if pf.is_file():
            T, msg = check_pose(parse_matrix(read_meta(pf, "pose file"), str(pf)), where)
        else:
            T, msg = None, f"{where}: missing pose file"
        if msg:
            warnings.append(msg)
            pose_warnings[k] = msg
        color = colors.get(i, path / f"frame-{i:06d}.color.png")
        frames.append(FrameSpec(color, path / f"frame-{i:06d}.depth.png", k / FPS, T))
    K = intrinsics_from_cfg(cfg, _read_K(path))
    return ImageSequence(kind="7scenes", path=path, frames=frames, raw_intrinsics=K,
                         color_registration=color_registration_from_cfg(cfg, K),
                         depth_scale=cfg.depth_scale or DEPTH_SCALE, crop_edge=cfg.crop_edge,
                         resize_width=cfg.resize_width, invalid_depth=INVALID, warnings=warnings,
                         pose_warnings=pose_warnings)
