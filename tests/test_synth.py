"""Synthetic room renderer: determinism, depth consistent with the GT mesh, trajectory properties."""
from __future__ import annotations

import math
from pathlib import Path

import cv2
import numpy as np
import pytest

from bench.synth import build_room, generate, intrinsics_for, trajectory
from bench.synth_presets import ensure_synthetic
from ngel.config import DatasetConfig

from conftest import assert_depth_matches_mesh


@pytest.fixture(scope="module")
def seq(tmp_path_factory) -> Path:
    return generate(tmp_path_factory.mktemp("synth") / "a", frames=4, size=(80, 60), seed=3, loop=False)


def test_deterministic_for_a_seed(seq, tmp_path):
    other = generate(tmp_path / "b", frames=4, size=(80, 60), seed=3, loop=False)
    for name in [f"results/depth{i:06d}.png" for i in range(4)] + [f"results/frame{i:06d}.jpg" for i in range(4)] + ["traj.txt", "mesh.ply"]:
        assert (seq / name).read_bytes() == (other / name).read_bytes(), name
    third = generate(tmp_path / "c", frames=1, size=(80, 60), seed=4, loop=False)
    assert (third / "results/depth000000.png").read_bytes() != (seq / "results/depth000000.png").read_bytes()


def test_depth_matches_mesh(seq):
    assert_depth_matches_mesh(seq, intrinsics_for((80, 60)))


def test_loop_returns_to_start_and_speed():
    for n in (300, 40):
        P = trajectory(n, loop=True)
        assert np.linalg.norm(P[0][:3, 3] - P[-1][:3, 3]) < 1e-9
        np.testing.assert_allclose(P[0][:3, :3], P[-1][:3, :3], atol=1e-9)
        step = np.linalg.norm(np.diff([T[:3, 3] for T in P], axis=0), axis=1)
        assert 0.1 <= step.mean() * 10 <= 0.3, step.mean()  # m/s at 10 Hz
    P = trajectory(300, loop=False)
    assert np.linalg.norm(P[0][:3, 3] - P[-1][:3, 3]) > 0.5
    for T in P:
        R = T[:3, :3]
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(R) == pytest.approx(1.0)


def test_camera_keeps_clear_of_surfaces():
    import open3d as o3d

    room = build_room(0)
    m = o3d.t.geometry.TriangleMesh()
    m.vertex.positions = o3d.core.Tensor(room.vertices.astype(np.float32))
    m.triangle.indices = o3d.core.Tensor(room.faces)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(m)
    centres = np.array([T[:3, 3] for T in trajectory(300, loop=True)], np.float32)
    assert scene.compute_distance(o3d.core.Tensor(centres)).numpy().min() >= 0.5
    lo, hi = room.vertices.min(0), room.vertices.max(0)
    np.testing.assert_allclose(hi - lo, [5.0, 4.0, 2.6], atol=1e-6)


def test_intrinsics_fov():
    K = intrinsics_for((640, 480))
    assert 2 * math.degrees(math.atan(320 / K.fx)) == pytest.approx(70.0)
    assert (K.cx, K.cy, K.fx) == (319.5, 239.5, K.fy)


def test_texture_has_features(seq):
    rgb = cv2.imread(str(seq / "results/frame000000.jpg"))
    assert rgb.std() > 30  # high contrast


def test_ensure_synthetic_generates_preset_once(tmp_path):
    cfg = DatasetConfig(kind="synthetic", path=str(tmp_path / "f3_32x24_s0_loop"))
    p = ensure_synthetic(cfg)
    assert len(list((p / "results").glob("frame*.jpg"))) == 3 and (p / "scene.yaml").is_file()
    mtime = (p / "traj.txt").stat().st_mtime_ns
    assert ensure_synthetic(cfg) == p and (p / "traj.txt").stat().st_mtime_ns == mtime


def test_bench_synth_cli(tmp_path, capsys):
    from bench.cli import main

    assert main(["synth", "--out", str(tmp_path / "s"), "--frames", "2", "--size", "32x24", "--loop"]) == 0
    out = capsys.readouterr().out
    assert out.startswith(f"wrote 2 frames 32x24 to {tmp_path / 's'}")
    assert main(["synth", "--out", str(tmp_path), "--frames", "2", "--size", "32x24"]) == 2  # not a synth folder


def test_ensure_synthetic_unknown_name(tmp_path):
    from bench.loaders.base import DataError

    with pytest.raises(DataError) as e:
        ensure_synthetic(DatasetConfig(kind="synthetic", path=str(tmp_path / "mine")))
    assert str(e.value) == (f"{tmp_path / 'mine'}: no such folder, and 'mine' is not a synthetic preset "
                            f"(default, tiny, apartment, apartment_tiny, or f<frames>_<W>x<H>_s<seed>[_loop]); run `bench synth --out {tmp_path / 'mine'}`")
