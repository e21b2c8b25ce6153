"""Colour-to-depth registration for RGB-D layouts whose two cameras are not calibrated to each other
(7-Scenes): every depth pixel is back-projected with the depth intrinsics, shifted into the colour
camera by ``t`` (metres, rotation taken as identity) and projected with the colour intrinsics; the
colour image is sampled there (bilinear). The result is a colour image in the depth camera, so the
frame's pose (the depth camera's, from KinectFusion) holds for both. Pixels without depth take the
depth of the nearest pixel with depth (so a hole's colour comes with the parallax of its
surroundings instead of jumping by f·t/z ≈ 14 px at 1 m); an image without any depth is mapped
through the plane at infinity."""
from __future__ import annotations

import functools

import numpy as np

from ngel.geometry.camera import pixel_dirs, project
from ngel.types import Intrinsics


@functools.lru_cache(maxsize=4)
def _depth_pixel_dirs(K_depth: Intrinsics, h: int, w: int) -> np.ndarray:
    """(H, W, 3) float64 unit-z directions through every pixel of the depth camera, read-only: the
    same for every frame of a sequence, built once."""
    u, v = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    dirs = pixel_dirs(K_depth, u, v)
    dirs.setflags(write=False)
    return dirs


def color_sample_coords(depth: np.ndarray, K_depth: Intrinsics, K_color: Intrinsics,
                        t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Colour-image pixel coordinates (map_x, map_y), float32 (H, W), of each depth pixel."""
    h, w = depth.shape
    dirs = _depth_pixel_dirs(K_depth, h, w)  # (H, W, 3), unit z
    ok = depth > 0
    if not ok.any():  # plane at infinity
        mx, my = project(K_color, dirs)
        return mx.astype(np.float32), my.astype(np.float32)
    z = depth.astype(np.float64)
    if not ok.all():  # holes: depth of the nearest pixel with depth
        from scipy.ndimage import distance_transform_edt

        iy, ix = distance_transform_edt(~ok, return_distances=False, return_indices=True)
        z = z[iy, ix]
    P = dirs * z[..., None] + np.asarray(t, dtype=np.float64)  # colour-camera frame
    mx, my = project(K_color, P, np.maximum(P[..., 2], 1e-6))
    return mx.astype(np.float32), my.astype(np.float32)


def register_color(rgb: np.ndarray, depth: np.ndarray, K_depth: Intrinsics, K_color: Intrinsics,
                   t: np.ndarray | list[float]) -> np.ndarray:
    """(H, W, 3) uint8 colour resampled into the depth camera (see module docstring); ``depth`` in
    metres (0 = invalid), same size as the output."""
    import cv2

    mx, my = color_sample_coords(depth, K_depth, K_color, np.asarray(t, dtype=np.float64))
    return cv2.remap(rgb, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
