"""Open3D RGB-D odometry tracker on frames rendered from the synthetic room (analytic GT)."""
import numpy as np
import pytest

from ngel.config import ConfigError, O3dConfig, load_config
from ngel.geometry import se3
from ngel.types import Frame

pytest.importorskip("open3d")


def _frames(n: int = 8):
    from bench.loaders.fixtures import renderer
    from bench.synth import intrinsics_for, trajectory

    K = intrinsics_for((160, 120))
    poses = trajectory(n, seed=0)
    out = []
    for i, T in enumerate(poses):
        rgb, d = renderer().render(K, T)
        out.append(Frame(i, 0.1 * i, rgb, d.astype(np.float32), K, T))
    return out


@pytest.fixture(scope="module")
def frames():
    return _frames()


def _rel_err_cm(traj, frames):
    """Position error [cm] of each pose relative to the first, against the GT's."""
    g0, e0 = frames[0].gt_pose, traj[0][1]
    return np.array([np.linalg.norm((se3.inv(e0) @ T)[:3, 3] - (se3.inv(g0) @ f.gt_pose)[:3, 3]) * 100
                     for (t, T), f in zip(traj, frames)])


@pytest.mark.parametrize("mode", ["frame_to_frame", "frame_to_model"])
def test_tracks_synthetic_motion(frames, mode):
    from ngel.tracking.o3d_odometry import O3dOdometryTracker

    # hybrid in both modes: the synthetic room is mostly planar walls, where point-to-plane alone
    # (auto's choice frame to model) is under-constrained
    tr = O3dOdometryTracker(frames[0].intrinsics, O3dConfig(mode=mode, method="hybrid"), keyframe_every=3)
    res = [tr.track(f) for f in frames]
    assert all(r.ok for r in res)
    np.testing.assert_allclose(res[0].pose, np.eye(4))  # world = first camera, no GT used
    traj = tr.final_trajectory()
    travelled = np.linalg.norm(frames[-1].gt_pose[:3, 3] - frames[0].gt_pose[:3, 3]) * 100
    err = _rel_err_cm(traj, frames)
    assert travelled > 5.0
    assert err.max() < 0.2 * travelled, (err, travelled)
    assert [k.kf_id for r in res for k in r.new_keyframes] == [0, 3, 6]
    tr.close()


def test_auto_method():
    from ngel.tracking.o3d_odometry import O3dOdometryTracker

    K = _frames(1)[0].intrinsics
    assert O3dOdometryTracker(K, O3dConfig()).method == "hybrid"
    assert O3dOdometryTracker(K, O3dConfig(mode="frame_to_model")).method == "point_to_plane"
    assert O3dOdometryTracker(K, O3dConfig(mode="frame_to_model", method="intensity")).method == "intensity"


def test_empty_depth_is_lost_and_not_a_reference(frames):
    from ngel.tracking.o3d_odometry import O3dOdometryTracker

    tr = O3dOdometryTracker(frames[0].intrinsics, O3dConfig(), keyframe_every=100)
    blank = Frame(1, 0.1, np.zeros_like(frames[1].rgb), np.zeros_like(frames[1].depth), frames[1].intrinsics)
    seq = [frames[0], blank, frames[1], frames[2]]
    res = [tr.track(f) for f in seq]
    assert [r.ok for r in res] == [True, False, True, True]
    assert res[1].pose is None
    assert len(tr.final_trajectory()) == 3


def test_implausible_motion_is_lost(frames):
    from ngel.tracking.o3d_odometry import O3dOdometryTracker

    tr = O3dOdometryTracker(frames[0].intrinsics, O3dConfig(max_translation_m=1e-4))
    res = [tr.track(f) for f in frames[:3]]
    assert [r.ok for r in res] == [True, False, False]


@pytest.mark.parametrize("key,value", [("tracker.o3d.mode", "f2f"), ("tracker.o3d.min_fitness", 1.5),
                                       ("tracker.o3d.iterations", [0, 2]), ("tracker.o3d.voxel_size", -1)])
def test_bad_config_is_one_line(key, value):
    with pytest.raises(ConfigError, match=key.replace(".", r"\.")):
        load_config(None, {key: value})
