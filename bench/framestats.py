"""Frame statistics of a dataset folder: how busy its colour images are, compared across datasets.

Two numbers per frame, on the grey image (OpenCV BGR->grey weights) normalised to [0, 1]:

- ``gradient_fraction``: fraction of pixels whose Sobel gradient magnitude (3x3 kernels divided
  by 8, i.e. a grey-level change per pixel) exceeds 0.02;
- ``spectrum_slope``: slope of log power against log spatial frequency of the radially averaged
  power spectrum (mean removed, Hann window), least squares over radii 4 .. min(H, W) / 2 cycles
  per image (integer radius bins). Natural images fall near -2; blur and smooth surfaces steepen it.

``dataset_stats`` reads evenly spaced frames through the loaders (any supported layout) and
reports the mean, standard deviation, min and max of both over the sampled frames.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

GRAD_THRESHOLD = 0.02
SLOPE_MIN_RADIUS = 4


def grey01(rgb: np.ndarray) -> np.ndarray:
    """(H, W) float64 grey in [0, 1] of an RGB uint8 image (ITU-R 601 weights, as cv2)."""
    import cv2

    return cv2.cvtColor(np.ascontiguousarray(rgb), cv2.COLOR_RGB2GRAY).astype(np.float64) / 255.0


def gradient_fraction(grey: np.ndarray, threshold: float = GRAD_THRESHOLD) -> float:
    """Fraction of pixels with Sobel gradient magnitude / 8 > ``threshold`` (grey in [0, 1])."""
    import cv2

    gx = cv2.Sobel(grey, cv2.CV_64F, 1, 0, ksize=3) / 8.0
    gy = cv2.Sobel(grey, cv2.CV_64F, 0, 1, ksize=3) / 8.0
    return float((np.hypot(gx, gy) > threshold).mean())


def spectrum_slope(grey: np.ndarray, min_radius: int = SLOPE_MIN_RADIUS) -> float:
    """Slope of the log-log radially averaged power spectrum (see the module docstring)."""
    h, w = grey.shape
    x = (grey - grey.mean()) * np.outer(np.hanning(h), np.hanning(w))
    P = np.abs(np.fft.fftshift(np.fft.fft2(x))) ** 2
    yy, xx = np.indices(P.shape)
    r = np.hypot(yy - h // 2, xx - w // 2).astype(np.int64).ravel()
    prof = np.bincount(r, P.ravel()) / np.maximum(np.bincount(r), 1)
    f = np.arange(len(prof))
    sel = (f >= min_radius) & (f <= min(h, w) // 2) & (prof > 0)
    if sel.sum() < 3:
        raise ValueError(f"image {w}x{h} too small for a spectrum slope")
    return float(np.polyfit(np.log(f[sel]), np.log(prof[sel]), 1)[0])


@dataclass(frozen=True)
class StatSummary:
    mean: float
    std: float
    min: float
    max: float


@dataclass(frozen=True)
class FrameStats:
    path: str
    kind: str
    frames: int
    sampled_frames: tuple[int, ...]
    image_size: tuple[int, int]
    gradient_fraction: StatSummary
    spectrum_slope: StatSummary
    gradient_threshold: float = GRAD_THRESHOLD

    def to_json(self) -> dict:
        return asdict(self)


def _summary(v: list[float]) -> StatSummary:
    a = np.asarray(v, float)
    return StatSummary(round(float(a.mean()), 4), round(float(a.std()), 4), round(float(a.min()), 4), round(float(a.max()), 4))


def dataset_stats(path: Path, kind: str | None = None, samples: int = 20) -> FrameStats:
    """Statistics over ``samples`` evenly spaced frames of the dataset at ``path`` (DataError if none)."""
    from bench.loaders import DataError
    from bench.loaders.base import BadFrameError
    from bench.loaders.folder import evenly_spaced, open_folder

    if samples < 1:
        raise DataError(f"--samples must be >= 1, got {samples}")
    seq = open_folder(path, kind)
    n = len(seq)
    picks = evenly_spaced(n, samples)
    grads, slopes, used = [], [], []
    for i in picks:
        try:
            g = grey01(seq.load(i).rgb)
        except BadFrameError:
            continue
        grads.append(gradient_fraction(g))
        slopes.append(spectrum_slope(g))
        used.append(i)
    if not used:
        raise DataError(f"{path}: none of the sampled frames could be read")
    K = seq.intrinsics
    return FrameStats(str(seq.path), seq.kind, n, tuple(used), (K.width, K.height), _summary(grads), _summary(slopes))
