"""Shared parts of the layout parsers: frame records, image reading/validation, crop/resize/undistort.

Each layout module builds a list of ``FrameSpec`` (file names, timestamp, raw pose) plus the raw
intrinsics of the images on disk, and hands them to ``ImageSequence``, which implements the
``Sequence`` protocol (lazy per-frame loading, validation, crop/resize/undistortion).
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from bench.loaders.base import BadFrameError, DataError
from ngel.config import DatasetConfig
from ngel.geometry.se3 import orthonormalize
from ngel.types import Frame, Intrinsics

REPO_ROOT = Path(__file__).resolve().parents[2]
POSE_TOL = 1e-2


def resolve_path(p: str | os.PathLike) -> Path:
    """Config paths are relative to the repository root; absolute paths are kept."""
    p = Path(os.path.expanduser(str(p)))
    return Path(os.path.normpath(p if p.is_absolute() else REPO_ROOT / p))


def rel(path: Path, root: Path) -> str:
    """``path`` relative to ``root`` when inside it (for short messages)."""
    try:
        return str(path.relative_to(root))
    except ValueError:
        return str(path)


@dataclass
class FrameSpec:
    """One frame's files and metadata. ``pose``: validated camera-to-world or None."""

    color: Path
    depth: Path
    timestamp: float
    pose: np.ndarray | None = None


def check_pose(T: np.ndarray | None, where: str) -> tuple[np.ndarray | None, str | None]:
    """Validate a raw 4x4 camera-to-world: (re-orthonormalised pose, None) or (None, warning).

    NaN/inf entries or a rotation further than 1e-2 from orthonormal make the pose invalid.
    """
    if T is None:
        return None, f"{where}: no pose"
    T = np.asarray(T, dtype=np.float64)
    if T.shape != (4, 4):
        return None, f"{where}: pose is not 4x4"
    if not np.all(np.isfinite(T)):
        return None, f"{where}: pose has NaN/inf values; ground truth unavailable for this frame"
    R = T[:3, :3]
    err = float(np.abs(R @ R.T - np.eye(3)).max())
    if err > POSE_TOL or abs(np.linalg.det(R) - 1.0) > POSE_TOL:
        return None, (f"{where}: rotation is not orthonormal (max |R R^T - I| = {err:.3g}, "
                      f"det {np.linalg.det(R):.4g}); ground truth unavailable for this frame")
    if not np.allclose(T[3], [0, 0, 0, 1], atol=1e-6):
        return None, f"{where}: last pose row is not 0 0 0 1"
    out = T.copy()
    out[:3, :3] = orthonormalize(R)
    out[3] = [0, 0, 0, 1]
    return out, None


def parse_matrix(text: str, where: str) -> np.ndarray:
    """A 4x4 matrix from 16 whitespace-separated numbers (``nan``/``-inf`` allowed). DataError otherwise."""
    try:
        vals = [float(x) for x in text.split()]
    except ValueError:
        raise DataError(f"{where}: not a 4x4 matrix of numbers") from None
    if len(vals) != 16:
        raise DataError(f"{where}: expected 16 numbers for a 4x4 pose, got {len(vals)}")
    return np.array(vals, dtype=np.float64).reshape(4, 4)


def color_registration_from_cfg(cfg: DatasetConfig, depth_K: Intrinsics) -> tuple[Intrinsics, tuple[float, float, float]] | None:
    """(colour K, t) from ``dataset.color_registration`` when enabled (colour image assumed the
    depth image's size), else None. Raises DataError on an invalid setting."""
    r = cfg.color_registration
    if not r.enabled:
        return None
    if r.fx <= 0 or len(r.t) != 3:
        raise DataError(f"dataset.color_registration: needs fx > 0 and t of 3 numbers (got fx={r.fx}, t={r.t})")
    Kc = Intrinsics(float(r.fx), float(r.fy or r.fx), float(r.cx or depth_K.cx), float(r.cy or depth_K.cy),
                    depth_K.width, depth_K.height)
    return Kc, (float(r.t[0]), float(r.t[1]), float(r.t[2]))


def intrinsics_from_cfg(cfg: DatasetConfig, default: Intrinsics) -> Intrinsics:
    """cfg.intrinsics when fx > 0 (width/height 0 = the layout default), else ``default``."""
    c = cfg.intrinsics
    if c.fx <= 0:
        return default
    return Intrinsics(float(c.fx), float(c.fy or c.fx), float(c.cx), float(c.cy),
                      int(c.width or default.width), int(c.height or default.height), tuple(c.distortion))


def read_meta(path: Path, what: str = "metadata file") -> str:
    """A metadata text file (pose file, trajectory, association list, intrinsics) as UTF-8 text;
    DataError with one line naming the file for bytes that are not text, another encoding or no
    read permission."""
    from ngel.textfile import TextFileError, read_text

    try:
        return read_text(path, what)
    except TextFileError as e:
        raise DataError(str(e)) from None


# ----------------------------------------------------------------------------- image reading

def _file_complete(path: Path) -> bool:
    """Cheap truncation check: JPEG ends with the EOI marker, PNG with the IEND chunk."""
    suf = path.suffix.lower()
    try:
        size = path.stat().st_size
        with open(path, "rb") as f:
            f.seek(max(0, size - 32))
            tail = f.read()
    except OSError:
        return False
    if suf in (".jpg", ".jpeg"):
        return tail.rstrip(b"\x00\r\n ").endswith(b"\xff\xd9")
    if suf == ".png":
        return tail.endswith(b"IEND\xaeB`\x82")
    return True


def read_color(path: Path, index: int, root: Path) -> np.ndarray:
    """uint8 RGB (H, W, 3). BadFrameError for a missing, unreadable or truncated file."""
    import cv2

    name = rel(path, root)
    if not path.is_file():
        raise BadFrameError(index, f"frame {index}: missing colour file {name}")
    if not _file_complete(path):
        raise BadFrameError(index, f"frame {index}: {name}: truncated or unreadable image")
    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None:
        raise BadFrameError(index, f"frame {index}: {name}: truncated or unreadable image")
    return np.ascontiguousarray(img[..., ::-1])


def read_depth(path: Path, index: int, root: Path, scale: float, invalid: tuple[int, ...] = ()) -> np.ndarray:
    """float32 metres (H, W), 0 = invalid. 16-bit PNG is divided by ``scale``; float images are metres.

    Rejects 8-bit PNGs, multi-channel images, NaN/inf values and all-zero depth (BadFrameError).
    """
    import cv2

    name = rel(path, root)
    if not path.is_file():
        raise BadFrameError(index, f"frame {index}: missing depth file {name}")
    if not _file_complete(path):
        raise BadFrameError(index, f"frame {index}: {name}: truncated or unreadable image")
    raw = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if raw is None:
        raise BadFrameError(index, f"frame {index}: {name}: truncated or unreadable image")
    if raw.ndim != 2:
        raise BadFrameError(index, f"frame {index}: {name}: depth has {raw.shape[2]} channels, expected 1")
    if raw.dtype == np.uint8:
        raise BadFrameError(index, f"frame {index}: {name}: 8-bit depth PNG, expected 16-bit")
    if raw.dtype == np.uint16:
        d = raw.astype(np.float32) / np.float32(scale)
        for bad in invalid:
            d[raw == bad] = 0.0
    elif raw.dtype in (np.float32, np.float64):
        if not np.all(np.isfinite(raw)):
            n = int((~np.isfinite(raw)).sum())
            raise BadFrameError(index, f"frame {index}: {name}: depth has {n} NaN/inf values")
        d = raw.astype(np.float32)
        d[d < 0] = 0.0
    else:
        raise BadFrameError(index, f"frame {index}: {name}: unsupported depth type {raw.dtype}")
    if not np.any(d > 0):
        raise BadFrameError(index, f"frame {index}: {name}: depth all zero (no valid pixels)")
    return d


def image_size(path: Path) -> tuple[int, int] | None:
    """(width, height) of an image file, None when it cannot be read."""
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    return None if img is None else (img.shape[1], img.shape[0])


# ----------------------------------------------------------------------------- the sequence

@dataclass
class ImageSequence:
    """``Sequence`` over per-frame colour/depth files.

    raw_intrinsics: of the images on disk (for ``color_to_depth`` layouts: of the depth image);
    color_to_depth: resize colour to the depth image size first (ScanNet);
    invalid_depth: raw 16-bit values that mean invalid besides 0 (7-Scenes: 65535);
    color_registration: (colour-camera K, depth-to-colour t) to resample colour into the depth camera
    (:mod:`bench.loaders.registration`), None = colour already registered;
    warnings: one line per frame whose pose was rejected (that frame's gt_pose is None), and
    other non-fatal notes; pose_warnings maps frame -> its pose warning.
    Processing order: (colour resize to depth | colour registration) -> undistort -> crop edge -> resize width.
    """

    kind: str
    path: Path
    frames: list[FrameSpec] = field(repr=False)
    raw_intrinsics: Intrinsics
    depth_scale: float
    crop_edge: int = 0
    resize_width: int = 0
    color_to_depth: bool = False
    invalid_depth: tuple[int, ...] = ()
    color_registration: tuple[Intrinsics, tuple[float, float, float]] | None = None  # (colour K, t [m])
    mesh: Path | None = None
    warnings: list[str] = field(default_factory=list, repr=False)
    pose_warnings: dict[int, str] = field(default_factory=dict, repr=False)

    def __post_init__(self) -> None:
        if not self.frames:
            raise DataError(f"{self.path}: empty sequence (no frames found)")
        K = self.raw_intrinsics
        if not (K.fx > 0 and K.fy > 0 and K.width > 0 and K.height > 0):  # NaN compares false
            raise DataError(f"{self.path}: invalid intrinsics fx={K.fx} fy={K.fy} size {K.width}x{K.height}")
        if not np.isfinite([K.fx, K.fy, K.cx, K.cy, *K.distortion]).all():
            raise DataError(f"{self.path}: invalid intrinsics fx={K.fx} fy={K.fy} cx={K.cx} cy={K.cy} "
                            f"distortion={list(K.distortion)} (not finite)")
        self._check_intrinsics_vs_images()
        self._maps = None
        if K.distortion and any(abs(x) > 0 for x in K.distortion):
            import cv2

            self._maps = cv2.initUndistortRectifyMap(K.K, np.array(K.distortion, np.float64), None, K.K,
                                                     (K.width, K.height), cv2.CV_32FC1)
        out = K.without_distortion()
        e = self.crop_edge
        if e:
            if 2 * e >= min(out.width, out.height):
                raise DataError(f"{self.path}: crop_edge {e} is too large for {out.width}x{out.height} images")
            out = out.cropped(e)
        if self.resize_width and self.resize_width != out.width:
            W = self.resize_width
            H = int(round(out.height * W / out.width))
            out = out.scaled(W / out.width, H / out.height)
            out = Intrinsics(out.fx, out.fy, out.cx, out.cy, W, H, ())
        self.intrinsics = out

    def _check_intrinsics_vs_images(self) -> None:
        K = self.raw_intrinsics
        for fs in self.frames[:5]:
            src = fs.depth if self.color_to_depth or fs.depth.is_file() else fs.color
            if not src.is_file():
                continue
            wh = image_size(src)
            if wh is None:
                continue
            if wh != (K.width, K.height):
                raise DataError(f"{self.path}: intrinsics are for {K.width}x{K.height} images but "
                                f"{rel(src, self.path)} is {wh[0]}x{wh[1]}; set dataset.intrinsics for this size")
            break
        if not (0 < K.cx < K.width and 0 < K.cy < K.height):
            raise DataError(f"{self.path}: principal point ({K.cx}, {K.cy}) lies outside the "
                            f"{K.width}x{K.height} image; intrinsics inconsistent with image size")

    def __len__(self) -> int:
        return len(self.frames)

    def timestamp(self, i: int) -> float:
        return self.frames[i].timestamp

    def gt_mesh(self) -> Path | None:
        return self.mesh

    def gt_count(self) -> int:
        return sum(f.pose is not None for f in self.frames)

    def load(self, i: int) -> Frame:
        import cv2

        if not 0 <= i < len(self.frames):
            raise IndexError(f"frame {i} out of range (sequence has {len(self.frames)} frames)")
        fs = self.frames[i]
        K = self.raw_intrinsics
        rgb = read_color(fs.color, i, self.path)
        depth = read_depth(fs.depth, i, self.path, self.depth_scale, self.invalid_depth)
        dh, dw = depth.shape
        if (dw, dh) != (K.width, K.height):
            raise BadFrameError(i, f"frame {i}: size mismatch: depth {rel(fs.depth, self.path)} is {dw}x{dh}, "
                                   f"intrinsics are for {K.width}x{K.height}")
        if self.color_to_depth:
            if rgb.shape[:2] != depth.shape:
                rgb = cv2.resize(rgb, (dw, dh), interpolation=cv2.INTER_AREA)
        elif self.color_registration is not None:
            from bench.loaders.registration import register_color

            Kc, t = self.color_registration
            if (rgb.shape[1], rgb.shape[0]) != (Kc.width, Kc.height):
                raise BadFrameError(i, f"frame {i}: colour {rel(fs.color, self.path)} is {rgb.shape[1]}x{rgb.shape[0]}, "
                                       f"dataset.color_registration is for {Kc.width}x{Kc.height}")
            rgb = register_color(rgb, depth, K, Kc, t)
        elif rgb.shape[:2] != depth.shape:
            raise BadFrameError(i, f"frame {i}: size mismatch: colour {rel(fs.color, self.path)} is "
                                   f"{rgb.shape[1]}x{rgb.shape[0]}, depth {rel(fs.depth, self.path)} is {dw}x{dh}")
        if self._maps is not None:
            m1, m2 = self._maps
            rgb = cv2.remap(rgb, m1, m2, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT)
            depth = cv2.remap(depth, m1, m2, cv2.INTER_NEAREST, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
        e = self.crop_edge
        if e:
            rgb, depth = rgb[e:-e, e:-e], depth[e:-e, e:-e]
        out = self.intrinsics
        if (out.width, out.height) != (depth.shape[1], depth.shape[0]):
            rgb = cv2.resize(rgb, (out.width, out.height), interpolation=cv2.INTER_AREA)
            depth = cv2.resize(depth, (out.width, out.height), interpolation=cv2.INTER_NEAREST)
        return Frame(index=i, timestamp=fs.timestamp, rgb=np.ascontiguousarray(rgb),
                     depth=np.ascontiguousarray(depth, dtype=np.float32), intrinsics=out,
                     gt_pose=None if fs.pose is None else fs.pose.copy(), source=str(fs.color))


def numeric_stems(folder: Path, pattern: str, prefix: str = "", suffix_strip: str = "") -> dict[int, Path]:
    """{int(stem without prefix/suffix): path} for files matching ``pattern`` whose stem is numeric."""
    out: dict[int, Path] = {}
    for p in folder.glob(pattern):
        s = p.name[len(prefix):] if p.name.startswith(prefix) else p.name
        s = s[: len(s) - len(suffix_strip)] if suffix_strip and s.endswith(suffix_strip) else Path(s).stem
        if s.isdigit():
            out[int(s)] = p
    return out
