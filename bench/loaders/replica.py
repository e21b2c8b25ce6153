"""Replica, NICE-SLAM preprocessed layout (also the ``synthetic`` layout written by bench.synth).

    <scene>/results/frame%06d.jpg   colour 1200x680
    <scene>/results/depth%06d.png   uint16, metres * 6553.5
    <scene>/traj.txt                one row-major 4x4 camera-to-world per line, frame order
    <scene>/mesh.ply or <scene>/../<scene>_mesh.ply   optional GT mesh (world frame)

Intrinsics fx = fy = 600, cx = 599.5, cy = 339.5. No timestamps: frame i is at i / 10 s.
``synthetic`` folders also carry ``scene.yaml`` whose dataset.intrinsics / depth_scale are used
unless the run config sets them.
"""
from __future__ import annotations

from pathlib import Path

import yaml

from bench.loaders.base import DataError
from bench.loaders.common import (FrameSpec, ImageSequence, check_pose, intrinsics_from_cfg, numeric_stems,
                                  parse_matrix, read_meta)
from ngel.config import DatasetConfig
from ngel.types import Intrinsics

DEPTH_SCALE = 6553.5
INTRINSICS = Intrinsics(600.0, 600.0, 599.5, 339.5, 1200, 680)
FPS = 10.0


def looks_like(path: Path) -> bool:
    return (path / "results").is_dir() and any((path / "results").glob("frame*.jpg"))


def _scene_yaml(path: Path) -> tuple[Intrinsics | None, float]:
    f = path / "scene.yaml"
    if not f.is_file():
        return None, 0.0
    text = read_meta(f, "scene file")
    try:
        ds = (yaml.safe_load(text) or {}).get("dataset", {})
        k = ds.get("intrinsics") or {}
        K = Intrinsics(float(k["fx"]), float(k["fy"]), float(k["cx"]), float(k["cy"]), int(k["width"]), int(k["height"]))
        return K, float(ds.get("depth_scale") or 0.0)
    except (yaml.YAMLError, KeyError, TypeError, ValueError, AttributeError):
        raise DataError(f"{f}: cannot read dataset.intrinsics (fx, fy, cx, cy, width, height)") from None


def open_replica(cfg: DatasetConfig, path: Path, kind: str = "replica") -> ImageSequence:
    res = path / "results"
    if not res.is_dir():
        raise DataError(f"{path}: not a {kind} folder (no results/ with frame%06d.jpg)")
    colors = numeric_stems(res, "frame*.jpg", prefix="frame")
    depths = numeric_stems(res, "depth*.png", prefix="depth")
    if not colors and not depths:
        raise DataError(f"{path}: empty sequence (no results/frame*.jpg or results/depth*.png)")
    n = max(list(colors) + list(depths)) + 1
    traj = path / "traj.txt"
    if not traj.is_file():
        raise DataError(f"{traj}: missing trajectory file")
    lines = [ln for ln in read_meta(traj, "trajectory").splitlines() if ln.strip()]
    if len(lines) < n:
        raise DataError(f"{traj}: has {len(lines)} poses but results/ has {n} frames "
                        f"(missing pose line {len(lines) + 1})")
    default, yaml_scale = (INTRINSICS, 0.0)
    if kind == "synthetic":
        K_yaml, yaml_scale = _scene_yaml(path)
        default = K_yaml or INTRINSICS
    K = intrinsics_from_cfg(cfg, default)
    frames: list[FrameSpec] = []
    warnings: list[str] = []
    pose_warnings: dict[int, str] = {}
    for i in range(n):
        T, msg = check_pose(parse_matrix(lines[i], f"{traj} line {i + 1}"), f"frame {i} (traj.txt line {i + 1})")
        if msg:
            warnings.append(msg)
            pose_warnings[i] = msg
        frames.append(FrameSpec(res / f"frame{i:06d}.jpg", res / f"depth{i:06d}.png", i / FPS, T))
    mesh = None
    for m in (path / "mesh.ply", path.parent / f"{path.name}_mesh.ply"):
        if m.is_file():
            mesh = m
            break
    return ImageSequence(kind=kind, path=path, frames=frames, raw_intrinsics=K,
                         depth_scale=cfg.depth_scale or yaml_scale or DEPTH_SCALE, crop_edge=cfg.crop_edge,
                         resize_width=cfg.resize_width, mesh=mesh, warnings=warnings, pose_warnings=pose_warnings)
