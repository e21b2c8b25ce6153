"""Dataset loaders: ``open_sequence(cfg)`` -> Sequence, ``iter_frames`` applies start/frames/stride and
the bad-frame policy. One parser per layout (replica, scannet, tum, apartment, seven_scenes);
``synthetic`` is the Replica layout written by ``bench.synth`` (plus mesh.ply and scene.yaml).
"""
from __future__ import annotations

from pathlib import Path
from typing import Callable, Iterator

from bench.loaders.base import BadFrameError, DataError, Sequence, SkippedFrame
from bench.loaders.common import ImageSequence, resolve_path
from ngel.config import DatasetConfig
from ngel.types import Frame

KINDS = ("replica", "scannet", "tum", "apartment", "7scenes", "synthetic")
__all__ = ["KINDS", "BadFrameError", "DataError", "Sequence", "SkippedFrame", "ImageSequence",
           "detect_kind", "iter_frames", "open_sequence", "resolve_path"]


def detect_kind(path: str | Path) -> str | None:
    """Which layout a folder looks like ('synthetic' = Replica layout with a scene.yaml), or None."""
    from bench.loaders import apartment, replica, scannet, seven_scenes, tum

    p = Path(path)
    if not p.is_dir():
        return None
    if replica.looks_like(p):
        return "synthetic" if (p / "scene.yaml").is_file() else "replica"
    if tum.looks_like(p):
        return "tum"
    if apartment.looks_like(p):
        return "apartment"
    if scannet.looks_like(p):
        return "scannet"
    if seven_scenes.looks_like(p):
        return "7scenes"
    return None


def _compatible(kind: str, detected: str | None) -> bool:
    return detected is None or detected == kind or {kind, detected} == {"replica", "synthetic"}


def open_sequence(cfg: DatasetConfig) -> ImageSequence:
    """Parse the dataset folder ``cfg.path`` (relative paths: from the repo root) of layout ``cfg.kind``.

    A missing synthetic folder whose name is a preset is generated (``bench.synth_presets.ensure_synthetic``).
    Raises DataError (one line naming the folder/file) for unknown kinds, missing or malformed folders,
    a folder of another layout (naming the layout it looks like) and empty sequences.
    """
    from bench.loaders import apartment, replica, scannet, seven_scenes, tum

    kind = cfg.kind.lower()
    if kind not in KINDS:
        raise DataError(f"dataset.kind '{cfg.kind}' is not one of {', '.join(KINDS)}")
    if not cfg.path:
        raise DataError(f"dataset.path is empty (kind {kind})")
    path = resolve_path(cfg.path)
    if kind == "synthetic" and not path.exists():
        from bench.synth_presets import ensure_synthetic

        path = ensure_synthetic(cfg)
    if not path.is_dir():
        from bench.sources import fetch_command

        cmd = fetch_command(kind, cfg.path)
        raise DataError(f"{path}: no such dataset folder" + (f" (get it with: {cmd}; see datasets/README.md)" if cmd else ""))
    detected = detect_kind(path)
    if not _compatible(kind, detected):
        raise DataError(f"{path}: wrong dataset kind: expected a {kind} folder but it looks like {detected} "
                        f"(set dataset.kind: {detected})")
    if cfg.color_registration.enabled and kind != "7scenes":
        raise DataError(f"dataset.color_registration is only supported for 7scenes folders (kind {kind} is registered already)")
    if kind in ("replica", "synthetic"):
        return replica.open_replica(cfg, path, kind)
    if kind == "scannet":
        return scannet.open_scannet(cfg, path)
    if kind == "tum":
        return tum.open_tum(cfg, path)
    if kind == "apartment":
        return apartment.open_apartment(cfg, path)
    return seven_scenes.open_seven_scenes(cfg, path)


def iter_frames(seq: Sequence, start: int = 0, frames: int = 0, stride: int = 1, on_bad_frame: str = "skip",
                log: Callable[[str], None] = print) -> Iterator[Frame]:
    """Frames ``start, start+stride, ...`` (``frames`` of them, 0 = all) of ``seq``.

    on_bad_frame: 'skip' logs one line per bad frame and goes on; 'error' re-raises BadFrameError.
    A frame whose ground-truth pose was rejected at parse time is yielded with gt_pose None and
    its warning logged. DataError when ``frames`` exceeds what exists (says how many there are),
    when start is past the end, or when every selected frame is bad.
    """
    if on_bad_frame not in ("skip", "error"):
        raise DataError(f"dataset.on_bad_frame must be 'skip' or 'error', got '{on_bad_frame}'")
    if stride < 1:
        raise DataError(f"dataset.stride must be >= 1, got {stride}")
    n = len(seq)
    if n == 0:
        raise DataError(f"{seq.path}: empty sequence (no frames)")
    if not 0 <= start < n:
        raise DataError(f"{seq.path}: start frame {start} is out of range: the sequence has {n} frames")
    idx = range(start, n, stride)
    if frames > 0:
        if frames > len(idx):
            extra = f" from frame {start} with stride {stride}" if (start or stride != 1) else ""
            raise DataError(f"{seq.path}: {frames} frames requested but only {len(idx)} available{extra} "
                            f"(the sequence has {n} frames)")
        idx = idx[:frames]
    pose_warnings = getattr(seq, "pose_warnings", {})
    good = 0
    for i in idx:
        try:
            f = seq.load(i)
        except BadFrameError as e:
            if on_bad_frame == "error":
                raise
            log(f"skipping bad frame: {e}")
            continue
        if i in pose_warnings:
            log(pose_warnings[i])
        good += 1
        yield f
    if good == 0:
        raise DataError(f"{seq.path}: all {len(idx)} selected frames are bad (see the log)")
