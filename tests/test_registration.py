"""Colour-to-depth registration (7-Scenes) and its photo-consistency calibration, on the synthetic
room rendered by two cameras with a known relative calibration."""
from __future__ import annotations

import numpy as np
import pytest

from bench.calibrate import calibrate_color
from bench.loaders import DataError, open_sequence
from bench.loaders.fixtures import renderer, write_all
from bench.loaders.registration import register_color
from bench.synth import intrinsics_for, trajectory
from ngel.config import ColorRegistrationConfig, DatasetConfig
from ngel.types import Frame, Intrinsics

T_DC = np.array([-0.025, 0.0, 0.0])  # colour-camera point = depth-camera point + T_DC


def _two_camera_frames(n: int, size=(160, 120)) -> tuple[list[Frame], list[np.ndarray], Intrinsics, Intrinsics]:
    """Depth from a 'depth camera' K_d at the trajectory poses; colour from a wider 'colour camera'
    (focal 0.9x) displaced by -T_DC in the depth camera frame."""
    Kd = intrinsics_for(size, 60.0)
    Kc = Intrinsics(Kd.fx * 0.9, Kd.fy * 0.9, Kd.cx, Kd.cy, Kd.width, Kd.height)
    frames, rgb_in_depth_cam = [], []
    for i, T in enumerate(trajectory(n, loop=False, seed=0)):
        off = np.eye(4)
        off[:3, 3] = -T_DC
        rgb_c, _ = renderer().render(Kc, T @ off)
        rgb_d, depth = renderer().render(Kd, T)
        frames.append(Frame(i, i / 10.0, rgb_c, depth.astype(np.float32), Kd, T, f"synthetic/{i}"))
        rgb_in_depth_cam.append(rgb_d)
    return frames, rgb_in_depth_cam, Kd, Kc


def test_register_color_recovers_depth_camera_colour():
    frames, truth, Kd, Kc = _two_camera_frames(3)
    for f, ref in zip(frames, truth):
        reg = register_color(f.rgb, f.depth, Kd, Kc, T_DC)
        assert reg.shape == ref.shape and reg.dtype == np.uint8
        v = f.depth > 0
        err_reg = np.abs(reg.astype(float) - ref)[v].mean()
        err_raw = np.abs(f.rgb.astype(float) - ref)[v].mean()
        assert err_reg < 0.35 * err_raw, (err_reg, err_raw)
        assert err_reg < 12.0  # 8-bit levels; bilinear resampling of a high-frequency texture


def test_calibrate_color_finds_focal_and_offset():
    frames, _, Kd, Kc = _two_camera_frames(16)
    res = calibrate_color(frames.__getitem__, len(frames), gaps=(3, 6), every=2, stride=2,
                          f_range=(Kd.fx * 0.75, Kd.fx * 1.1))
    assert abs(res["fx"] - Kc.fx) < 0.01 * Kc.fx, res
    assert np.abs(np.array(res["t"]) - T_DC).max() < 0.01, res
    assert res["photo_error"] < res["photo_error_nominal"]


def test_seven_scenes_loader_applies_registration(tmp_path):
    fx = write_all(tmp_path)
    p = fx["7scenes"].path
    raw = open_sequence(DatasetConfig(kind="7scenes", path=str(p))).load(0)
    reg_cfg = ColorRegistrationConfig(enabled=True, fx=raw.intrinsics.fx * 0.9, t=list(T_DC))
    reg = open_sequence(DatasetConfig(kind="7scenes", path=str(p), color_registration=reg_cfg)).load(0)
    assert reg.rgb.shape == raw.rgb.shape and np.array_equal(reg.depth, raw.depth)
    Kc = Intrinsics(raw.intrinsics.fx * 0.9, raw.intrinsics.fx * 0.9, raw.intrinsics.cx, raw.intrinsics.cy,
                    raw.intrinsics.width, raw.intrinsics.height)
    assert np.array_equal(reg.rgb, register_color(raw.rgb, raw.depth, raw.intrinsics, Kc, T_DC))
    assert not np.array_equal(reg.rgb, raw.rgb)


def test_registration_on_other_layouts_is_a_one_line_error(tmp_path):
    fx = write_all(tmp_path)
    cfg = DatasetConfig(kind="tum", path=str(fx["tum"].path),
                        color_registration=ColorRegistrationConfig(enabled=True, fx=500.0))
    with pytest.raises(DataError, match="only supported for 7scenes") as e:
        open_sequence(cfg)
    assert "\n" not in str(e.value)
    bad = DatasetConfig(kind="7scenes", path=str(fx["7scenes"].path),
                        color_registration=ColorRegistrationConfig(enabled=True, fx=0.0))
    with pytest.raises(DataError, match="color_registration: needs fx > 0"):
        open_sequence(bad)


def test_depth_holes_take_the_nearest_depth():
    """On a fronto-parallel plane, pixels with a depth hole are registered exactly as with the full
    depth (nearest-valid depth), not through the plane at infinity (a jump of f*t/z pixels)."""
    frames, _, Kd, Kc = _two_camera_frames(1)
    rgb = frames[0].rgb
    full = np.full(rgb.shape[:2], 1.5, np.float32)
    holed = full.copy()
    holed[40:80, 50:110] = 0.0
    a = register_color(rgb, full, Kd, Kc, T_DC)
    b = register_color(rgb, holed, Kd, Kc, T_DC)
    assert np.array_equal(a, b)
    inf = register_color(rgb, np.zeros_like(full), Kd, Kc, T_DC)  # no depth at all: plane at infinity
    assert not np.array_equal(a, inf)


def test_pixel_directions_are_built_once_per_camera_and_never_written():
    """The per-pixel directions are cached per (intrinsics, size), read-only; registering twice gives
    the same image and leaves the cache unchanged."""
    from bench.loaders import registration

    frames, _, Kd, Kc = _two_camera_frames(1)
    f = frames[0]
    a = register_color(f.rgb, f.depth, Kd, Kc, T_DC)
    x, y = registration._depth_pixel_dirs(Kd, *f.depth.shape)
    before = x.copy(), y.copy()
    assert not x.flags.writeable and not y.flags.writeable
    assert np.array_equal(register_color(f.rgb, f.depth, Kd, Kc, T_DC), a)
    again = registration._depth_pixel_dirs(Kd, *f.depth.shape)
    assert again[0] is x and again[1] is y and np.array_equal(x, before[0]) and np.array_equal(y, before[1])
    v, u = 7, 11
    assert x.shape == (1, f.depth.shape[1]) and y.shape == (f.depth.shape[0], 1)
    assert np.allclose([x[0, u], y[v, 0]], [(u - Kd.cx) / Kd.fx, (v - Kd.cy) / Kd.fy])


def test_sample_coords_match_backprojection_and_projection():
    """One coordinate at a time gives what back-projecting every pixel (pixel_dirs) and projecting
    the shifted points (project) gives, float64 throughout, to the bit."""
    from bench.loaders.registration import color_sample_coords
    from ngel.geometry.camera import pixel_dirs, project

    frames, _, Kd, Kc = _two_camera_frames(1)
    depth = frames[0].depth.astype(np.float64)
    t = np.asarray(T_DC, dtype=np.float64)
    u, v = np.meshgrid(np.arange(depth.shape[1], dtype=np.float64), np.arange(depth.shape[0], dtype=np.float64))
    P = pixel_dirs(Kd, u, v) * depth[..., None] + t
    ref = project(Kc, P, np.maximum(P[..., 2], 1e-6))
    got = color_sample_coords(depth, Kd, Kc, t)
    assert depth.min() > 0
    for g, r in zip(got, ref):
        assert g.dtype == np.float32 and np.array_equal(g, r.astype(np.float32))
