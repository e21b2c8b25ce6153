"""Frame store (ngel/mapping/frame_store.py): bounded pixel subsets of tracked frames, poses relative to
their reference keyframe, rays drawn from keyframes and frames by valid pixels."""
import numpy as np
import pytest
import torch

from ngel.geometry import se3
from ngel.mapping.frame_store import BYTES_PER_PIXEL, FrameStore
from ngel.mapping.keyframes import KeyframeStore
from ngel.types import Frame, Intrinsics

K = Intrinsics(40.0, 40.0, 15.5, 11.5, 32, 24)


def _frame(i: int, depth: float = 1.5, holes: bool = False) -> Frame:
    rng = np.random.default_rng(i)
    d = np.full((24, 32), depth, np.float32)
    if holes:
        d[:, :16] = 0.0  # half the pixels without depth
    return Frame(i, i * 0.1, rng.integers(0, 255, (24, 32, 3), dtype=np.uint8), d, K)


def _pose(x: float, yaw: float = 0.0) -> np.ndarray:
    return se3.make(se3.exp_so3(np.array([0.0, yaw, 0.0])), np.array([x, 0.0, 0.0]))


def test_store_is_bounded_in_frames_and_pixels_and_keeps_the_frames_pixels():
    fs = FrameStore(n_pixels=50, max_frames=3, seed=0)
    for i in range(40):
        fs.add(_frame(i, holes=True), 0, 0, np.eye(4))
    assert len(fs) == 3 and fs.n_seen == 40
    assert fs.nbytes() == 3 * 50 * BYTES_PER_PIXEL
    assert max(f.index for f in fs.frames) > 2  # the reservoir replaces early frames by later ones
    for f in fs.frames:
        src = _frame(f.index, holes=True)
        assert f.weight == 24 * 16  # valid pixels of the whole frame
        # each kept pixel's colour and depth are the frame's at the pixel its direction points to
        u = np.rint(f.dirs_cam[:, 0].numpy() * K.fx + K.cx).astype(int)
        v = np.rint(f.dirs_cam[:, 1].numpy() * K.fy + K.cy).astype(int)
        assert (u >= 16).all() and len(set(zip(u, v))) == 50  # valid pixels only, no repeats
        np.testing.assert_array_equal(f.rgb.numpy(), src.rgb[v, u])
        np.testing.assert_array_equal(f.depth.numpy(), src.depth[v, u])


def test_frame_without_depth_is_not_stored():
    fs = FrameStore(10, 4)
    f = _frame(0)
    assert not fs.add(Frame(0, 0.0, f.rgb, np.zeros_like(f.depth), K), 0, 0, np.eye(4))
    assert len(fs) == 0 and fs.n_seen == 0


def _stores(frame_depth: float = 3.0):
    ks = KeyframeStore(torch.device("cpu"))
    ks.add(0, _frame(0), np.eye(4))
    ks.add(1, _frame(1), _pose(0.2, 0.1))
    fs = FrameStore(n_pixels=100, max_frames=8)
    rel = _pose(0.05, -0.2)
    fs.add(_frame(5, depth=frame_depth), 0, 1, rel)
    return ks, fs, rel


def _points(batch, mask):
    return (batch.origins[mask] + batch.dirs[mask] * batch.depth[mask, None]).double().numpy()


def test_frame_rays_follow_their_reference_keyframe():
    ks, fs, rel = _stores()
    f = fs.frames[0]
    cam = (f.dirs_cam * f.depth[:, None]).double().numpy()  # the frame's points in its camera frame
    for T_ref in (_pose(0.2, 0.1), _pose(-0.3, 0.5)):  # the reference keyframe as stored, then moved
        ks[1].rel = T_ref
        np.testing.assert_allclose(fs.pose_in_submap(ks, f), T_ref @ rel)
        b = fs.sample(0, ks, [0, 1], 2000, torch.Generator().manual_seed(0))
        frame_rays = b.depth == 3.0
        assert 0 < int(frame_rays.sum()) < 2000
        T = T_ref @ rel
        np.testing.assert_allclose(b.origins[frame_rays].double().numpy(), np.broadcast_to(T[:3, 3], (int(frame_rays.sum()), 3)),
                                   atol=1e-6)
        pts = _points(b, frame_rays)  # every frame ray ends on one of the frame's points placed by T
        want = cam @ T[:3, :3].T + T[:3, 3]
        d = np.linalg.norm(pts[:, None] - want[None], axis=2).min(1)
        assert d.max() < 1e-5
        assert set(b.kf[frame_rays].tolist()) == {1}  # exposure id: the reference keyframe's


def test_views_are_weighted_by_their_valid_pixels():
    ks, fs, _ = _stores()
    b = fs.sample(0, ks, [0, 1], 6000, torch.Generator().manual_seed(1))
    share = float((b.depth == 3.0).float().mean())  # 3 views of 768 valid pixels each
    assert abs(share - 1 / 3) < 0.03
    assert b.pix is None and b.kf is not None and set(b.kf.tolist()) == {0, 1}


def test_without_frames_the_drawing_is_the_keyframes_own():
    ks, _, _ = _stores()
    fs = FrameStore(100, 8)
    a = fs.sample(0, ks, [0, 1], 500, torch.Generator().manual_seed(3))
    b = ks.sample_rays([0, 1], 500, torch.Generator().manual_seed(3))
    for x, y in zip((a.origins, a.dirs, a.rgb, a.depth, a.kf), (b.origins, b.dirs, b.rgb, b.depth, b.kf)):
        assert torch.equal(x, y)


def test_forgetting_a_keyframe_drops_its_frames():
    ks, fs, rel = _stores()
    fs.add(_frame(6), 0, 0, rel)
    fs.forget_keyframe(1)
    assert [f.ref for f in fs.frames] == [0]
    ks.remove(1)
    b = fs.sample(0, ks, [0], 100, torch.Generator().manual_seed(0))
    assert b.origins.shape == (100, 3)
    fs.add(_frame(7), 0, 1, rel)  # a frame whose keyframe the sub-map no longer holds
    with pytest.raises(ValueError, match="does not hold"):
        fs.sample(0, ks, [0], 10, torch.Generator())


def test_a_frame_that_becomes_a_keyframe_later_is_dropped_and_never_stored_again():
    fs = FrameStore(20, 8)
    fs.add(_frame(4), 0, 0, np.eye(4))
    fs.add(_frame(5), 0, 0, np.eye(4))
    fs.keyframe_added(4)  # e.g. ORB-SLAM3 reporting keyframe 4 a frame late
    assert [f.index for f in fs.frames] == [5]
    assert not fs.add(_frame(4), 0, 0, np.eye(4))
