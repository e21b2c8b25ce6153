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
def _depth_pixel_dirs(K_depth: Intrinsics, h: int, w: int) -> tuple[np.ndarray, np.ndarray]:
    """x (1, W) and y (H, 1), float64, read-only: the unit-z direction through depth pixel (u, v) is
    ``(x[0, u], y[v, 0], 1)``, as :func:`~ngel.geometry.camera.pixel_dirs` computes it; the same for
    every frame of a sequence, built once."""
    u, v = np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64)
    x = pixel_dirs(K_depth, u, np.zeros_like(u))[None, :, 0]
    y = pixel_dirs(K_depth, np.zeros_like(v), v)[:, None, 1]
    for a in (x, y):
        a.setflags(write=False)
    return x, y


def color_sample_coords(depth: np.ndarray, K_depth: Intrinsics, K_color: Intrinsics,
                        t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Colour-image pixel coordinates (map_x, map_y), float32 (H, W), of each depth pixel: the
    point ``z * dir + t`` in the colour camera, projected (float64, one coordinate at a time: the float
    operations of :func:`~ngel.geometry.camera.project` without the (H, W, 3) point array)."""
    h, w = depth.shape
    x, y = _depth_pixel_dirs(K_depth, h, w)
    ok = depth > 0
    if not ok.any():  # plane at infinity: the directions themselves
        mx, my = project(K_color, np.stack(np.broadcast_arrays(x, y, np.ones((1, 1))), axis=-1))
        return mx.astype(np.float32), my.astype(np.float32)
    z = depth.astype(np.float64)
    if not ok.all():  # holes: depth of the nearest pixel with depth
        from scipy.ndimage import distance_transform_edt

        iy, ix = distance_transform_edt(~ok, return_distances=False, return_indices=True)
        z = z[iy, ix]
    zc = np.maximum(z + t[2], 1e-6)  # colour-camera depth (the direction's z is 1)
    buf = np.empty_like(z)
    out = []
    for d, f, c, tc in ((x, K_color.fx, K_color.cx, t[0]), (y, K_color.fy, K_color.cy, t[1])):
        np.multiply(d, z, out=buf)
        buf += tc
        buf *= f
        buf /= zc
        buf += c
        out.append(buf.astype(np.float32))
    return out[0], out[1]


def register_color(rgb: np.ndarray, depth: np.ndarray, K_depth: Intrinsics, K_color: Intrinsics,
                   t: np.ndarray | list[float]) -> np.ndarray:
    """(H, W, 3) uint8 colour resampled into the depth camera (see module docstring); ``depth`` in
    metres (0 = invalid), same size as the output."""
    import cv2

    mx, my = color_sample_coords(depth, K_depth, K_color, np.asarray(t, dtype=np.float64))
    return cv2.remap(rgb, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
