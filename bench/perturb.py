"""Deterministic input perturbations for stress tests (``replay.perturb``), applied by the replay.

Each kind is a pure function ``(frame, level, rng) -> Frame | None`` (None: the frame is dropped);
nothing is modified in place. The random stream of a perturbation on a frame depends only on
(``seed``, the frame's index, the kind), so a perturbed sequence is bit-identical between runs and
independent of which other frames were replayed or perturbed. Levels (``PerturbConfig.level``):

===============  =============================================================================
``color_noise``  additive Gaussian noise on RGB, std ``level`` in 8-bit units (0-255), clipped
``depth_noise``  additive Gaussian noise on valid depth, std ``level`` [m] at 1 m growing with z^2
                 (structured-light axial noise model); values that become <= 0 are invalid (0)
``depth_holes``  the image is cut into 16 x 16 px blocks; each block's depth is set invalid (0)
                 with probability ``level`` in [0, 1]
``motion_blur``  RGB convolved with a normalised line kernel of ``level`` px (>= 1; 1 = none)
                 in a random direction per frame (depth unchanged)
``exposure``     RGB multiplied by 2^e, e ~ N(0, ``level``) stops per frame, clipped to 255
``frame_drop``   the frame is dropped with probability ``level`` in [0, 1]
===============  =============================================================================
"""
from __future__ import annotations

import dataclasses
import hashlib
from typing import Callable

import numpy as np

from ngel.config import PERTURB_KINDS, PerturbConfig
from ngel.types import Frame

HOLE_BLOCK_PX = 16


def _rng(p: PerturbConfig, frame_index: int) -> np.random.Generator:
    kind_id = PERTURB_KINDS.index(p.kind)
    return np.random.default_rng([int(p.seed), int(frame_index), kind_id])


def color_noise(frame: Frame, level: float, rng: np.random.Generator) -> Frame:
    noisy = frame.rgb.astype(np.float32) + rng.normal(0.0, level, frame.rgb.shape).astype(np.float32)
    return dataclasses.replace(frame, rgb=np.clip(np.rint(noisy), 0, 255).astype(np.uint8))


def depth_noise(frame: Frame, level: float, rng: np.random.Generator) -> Frame:
    d = frame.depth
    valid = d > 0
    noisy = d + (rng.normal(0.0, 1.0, d.shape) * level * d.astype(np.float64) ** 2).astype(np.float32)
    out = np.where(valid & (noisy > 0), noisy, 0.0).astype(np.float32)
    return dataclasses.replace(frame, depth=out)


def depth_holes(frame: Frame, level: float, rng: np.random.Generator) -> Frame:
    H, W = frame.depth.shape
    bh, bw = -(-H // HOLE_BLOCK_PX), -(-W // HOLE_BLOCK_PX)
    holes = rng.random((bh, bw)) < level
    mask = np.repeat(np.repeat(holes, HOLE_BLOCK_PX, 0), HOLE_BLOCK_PX, 1)[:H, :W]
    return dataclasses.replace(frame, depth=np.where(mask, 0.0, frame.depth).astype(np.float32))


def motion_blur(frame: Frame, level: float, rng: np.random.Generator) -> Frame:
    import cv2

    n = int(round(level))
    angle = float(rng.uniform(0.0, np.pi))
    if n <= 1:
        return frame
    k = np.zeros((n, n), np.float32)
    c = (n - 1) / 2.0
    for s in np.linspace(-c, c, 4 * n):
        k[int(round(c + s * np.sin(angle))), int(round(c + s * np.cos(angle)))] = 1.0
    k /= k.sum()
    blurred = cv2.filter2D(frame.rgb, -1, k, borderType=cv2.BORDER_REFLECT)
    return dataclasses.replace(frame, rgb=blurred)


def exposure(frame: Frame, level: float, rng: np.random.Generator) -> Frame:
    gain = 2.0 ** rng.normal(0.0, level)
    out = np.clip(np.rint(frame.rgb.astype(np.float32) * np.float32(gain)), 0, 255).astype(np.uint8)
    return dataclasses.replace(frame, rgb=out)


def frame_drop(frame: Frame, level: float, rng: np.random.Generator) -> Frame | None:
    return None if rng.random() < level else frame


KINDS: dict[str, Callable[[Frame, float, np.random.Generator], Frame | None]] = {
    "color_noise": color_noise, "depth_noise": depth_noise, "depth_holes": depth_holes,
    "motion_blur": motion_blur, "exposure": exposure, "frame_drop": frame_drop,
}
assert tuple(KINDS) == PERTURB_KINDS


def apply(frame: Frame, perturbs: list[PerturbConfig] | tuple[PerturbConfig, ...]) -> Frame | None:
    """``frame`` after every perturbation in order; None as soon as one drops it."""
    out: Frame | None = frame
    for p in perturbs:
        if out is None:
            break
        out = KINDS[p.kind](out, float(p.level), _rng(p, frame.index))
    return out


def digest(frame: Frame | None) -> bytes:
    """SHA-256 of the delivered images (b"dropped" for a dropped frame): to show reruns see the same input."""
    if frame is None:
        return hashlib.sha256(b"dropped").digest()
    h = hashlib.sha256(np.ascontiguousarray(frame.rgb).tobytes())
    h.update(np.ascontiguousarray(frame.depth).tobytes())
    return h.digest()
