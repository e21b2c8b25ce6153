"""Keyframe store: insertion order and anchor, windows (newest + random earlier ones), training
rays in the sub-map frame that end on the stored surface, re-inserted points at a new pose."""
import numpy as np
import pytest
import torch

from ngel.mapping.keyframes import KeyframeStore, frame_points
from tests.planes import PLANE_Z, plane_frame, pose

pytestmark = pytest.mark.usefixtures("one_thread")


def _store(n=4):
    st = KeyframeStore(torch.device("cpu"))
    for i in range(n):
        c2w = pose(0.02 * i, 0.0, 0.03 * i)
        st.add(10 + i, plane_frame(i, c2w), c2w)  # anchor at the world origin: sub-map frame = world
    return st


def test_order_anchor_and_removal():
    st = _store()
    assert st.ids == [10, 11, 12, 13] and len(st) == 4 and 12 in st and st.anchor() is st[10]
    st.remove(12)
    st.remove(99)  # unknown ids are ignored
    assert st.ids == [10, 11, 13] and KeyframeStore(torch.device("cpu")).anchor() is None


def test_window_is_newest_plus_random_earlier_in_order():
    st = _store(6)
    rng = np.random.default_rng(0)
    for _ in range(10):
        w = st.window(3, rng)
        assert len(w) == 3 and w[-1] == 15 and w == sorted(w) and len(set(w)) == 3
    assert st.window(10, rng) == st.ids and st.window(1, rng) == [15]


def test_rays_end_on_the_stored_surface_in_the_submap_frame():
    st = _store()
    b = st.sample_rays([10, 13], 500, torch.Generator().manual_seed(0))
    assert b.origins.shape == b.dirs.shape == (500, 3) and b.rgb.max() <= 1.0
    hit = b.origins + b.depth[:, None] * b.dirs  # unit camera-z directions: depth is the ray parameter
    np.testing.assert_allclose(hit[:, 2].numpy(), PLANE_Z, atol=1e-4)
    o = b.origins.numpy()
    from_10, from_13 = np.all(np.abs(o) < 1e-6, axis=1), np.all(np.abs(o - [0.06, 0.0, 0.0]) < 1e-6, axis=1)
    assert np.all(from_10 | from_13) and from_10.any() and from_13.any()  # keyframes 10 and 13 only
    st[10].valid = st[10].valid[:0]
    st[13].valid = st[13].valid[:0]
    with pytest.raises(ValueError, match="no valid-depth pixels"):
        st.sample_rays([10, 13], 5, torch.Generator())


def test_points_follow_the_pose_and_respect_the_cap():
    st = _store(1)
    fr = plane_frame(0, pose())
    np.testing.assert_allclose(st.points(10, 0), frame_points(fr, pose(), 0), atol=1e-5)
    assert len(st.points(10, 100)) <= 100 and len(frame_points(fr, pose(), 100)) <= 100
    T = pose(0.5, 0.0, 0.0)
    st[10].rel = T
    np.testing.assert_allclose(st.points(10, 0)[:, 2], PLANE_Z, atol=1e-5)  # a translation along x keeps the plane
    np.testing.assert_allclose(st.points(10, 0)[:, 0] - 0.5, frame_points(fr, pose(), 0)[:, 0], atol=1e-5)


def _rays_reference(st, kfs, which, local):
    """The per-keyframe loop the store used before (one masked gather per keyframe and kind)."""
    n = which.numel()
    dirs, rgb, depth = torch.empty(n, 3), torch.empty(n, 3, dtype=torch.uint8), torch.empty(n)
    for j, k in enumerate(kfs):
        m = torch.nonzero(which == j).squeeze(1)
        li = local[m]
        dirs[m] = k.dirs_cam[li]
        rgb[m] = k.rgb[k.valid[li]]
        depth[m] = k.depth[k.valid[li]]
    return dirs, rgb.float() / 255.0, depth


def test_rays_at_equals_the_per_keyframe_gathers():
    """Bit-identical to a per-keyframe loop, with two cameras, a keyframe that draws no ray and no ray at all."""
    from dataclasses import replace

    from tests.planes import K

    st = _store(3)
    c2w = pose(0.1, 0.0, 0.0)
    K2 = replace(K, fx=K.fx * 1.1)
    fr = plane_frame(5, c2w)
    st.add(20, replace(fr, intrinsics=K2), c2w)
    assert st[20].grid is not st[10].grid and st[11].grid is st[10].grid
    ids = [10, 11, 12, 20]
    kfs = [st[i] for i in ids]
    g = torch.Generator().manual_seed(0)
    for cams in (ids, ids[:3]):
        ks = [st[i] for i in cams]
        which = torch.randint(0, len(cams), (700,), generator=g)
        which[which == 1] = 0  # keyframe 11 draws no ray
        local = torch.stack([torch.randint(0, ks[int(w)].valid.numel(), (), generator=g) for w in which])
        b = st.rays_at(cams, ks, which, local)
        dirs, rgb, depth = _rays_reference(st, ks, which, local)
        R = torch.stack([torch.from_numpy(k.rel[:3, :3]).float() for k in ks])
        assert torch.equal(b.dirs, torch.bmm(R[which], dirs[:, :, None]).squeeze(-1))
        assert torch.equal(b.rgb, rgb) and torch.equal(b.depth, depth) and torch.equal(b.pix, local)
    e = st.rays_at(ids, kfs, torch.zeros(0, dtype=torch.long), torch.zeros(0, dtype=torch.long))
    assert e.dirs.shape == (0, 3) and e.rgb.shape == (0, 3) and e.depth.shape == (0,)
