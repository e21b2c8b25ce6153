import pytest
import torch

from ngel.octree import CornerFeatures, Octree, morton_decode, morton_encode
from ngel.octree.octree import lookup_sorted


pytestmark = pytest.mark.usefixtures("one_thread")


def test_morton_round_trip_and_layout():
    g = torch.Generator().manual_seed(0)
    xyz = torch.randint(0, 1 << 21, (2000, 3), generator=g)
    assert torch.equal(morton_decode(morton_encode(xyz)), xyz)
    assert morton_encode(torch.tensor([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1, 1, 1]])).tolist() == [1, 2, 4, 7]
    # parent = code >> 3
    c = morton_encode(xyz)
    assert torch.equal(morton_decode(c >> 3), xyz >> 1)


def test_morton_encode_of_any_layout_is_the_bit_interleaving():
    """Batched (..., 3) and non-contiguous inputs (a transposed view, int32) give the codes of the
    bit-by-bit definition, in the input's shape."""
    g = torch.Generator().manual_seed(1)
    xyz = torch.randint(0, 1 << 21, (3, 50, 4), generator=g).permute(1, 2, 0)  # (50, 4, 3), strided
    assert not xyz.is_contiguous()
    want = torch.zeros(50, 4, dtype=torch.int64)
    for bit in range(21):
        for axis in range(3):
            want |= ((xyz[..., axis] >> bit) & 1) << (3 * bit + axis)
    assert torch.equal(morton_encode(xyz), want)
    assert torch.equal(morton_encode(xyz.int()), want)
    assert morton_encode(torch.tensor([3, 1, 2])).item() == 0b101011  # one point: (x, y, z) = (3, 1, 2)


def test_insert_levels_children_and_lookup():
    oc = Octree(bound=1.28, voxel_size=0.04)
    assert oc.depth == 5 and oc.res == 32
    pts = torch.tensor([[0.01, 0.01, 0.01], [0.05, 0.01, 0.01], [0.01, 0.01, 0.01], [-0.3, 0.2, 0.5], [9.0, 0, 0]])
    assert oc.insert(pts) == 3  # duplicate and outside point ignored
    assert oc.n_voxels == 3
    assert oc.insert(pts) == 0
    v0 = oc.version
    idx = oc.lookup_points(pts)
    assert (idx[:4] >= 0).all() and idx[4] == -1 and idx[0] == idx[2]
    assert oc.lookup_points(torch.tensor([[0.2, 0.2, 0.2]]))[0] == -1
    # every level is sorted, parents of each level are present, children tables consistent
    for lv in range(oc.depth + 1):
        assert torch.equal(oc.codes[lv], torch.sort(oc.codes[lv]).values)
    for lv in range(oc.depth):
        ch = oc.children[lv]
        for i in range(ch.shape[0]):
            for k in range(8):
                code = (int(oc.codes[lv][i]) << 3) | k
                present = bool((oc.codes[lv + 1] == code).any())
                assert (ch[i, k] >= 0) == present
                if present:
                    assert int(oc.codes[lv + 1][ch[i, k]]) == code
    assert oc.insert(torch.tensor([[0.3, -0.3, 0.1]])) == 1 and oc.version == v0 + 1
    assert lookup_sorted(oc.codes[oc.depth], torch.tensor([-5])).item() == -1


def test_incremental_growth_preserves_existing_features():
    oc = Octree(bound=2.56, voxel_size=0.04)
    feats = CornerFeatures(n_levels=2, feature_dim=4, init_std=0.1)
    g = torch.Generator().manual_seed(1)
    oc.insert(torch.rand(300, 3, generator=g) * 0.5)
    feats.grow(oc)
    with torch.no_grad():
        feats.weight.add_(torch.randn(feats.weight.shape, generator=g))  # pretend training
    old_codes = [c.clone() for c in feats.corner_codes]
    old_vals = [feats.weight[r].detach().clone() for r in feats.corner_rows]
    n_old = feats.n_corners
    old_voxel_codes = oc.codes[oc.depth].clone()
    opt = torch.optim.Adam([feats.weight], lr=0.1)
    feats.weight.grad = torch.ones_like(feats.weight)
    opt.step()
    with torch.no_grad():
        old_vals = [feats.weight[r].detach().clone() for r in feats.corner_rows]
    exp_avg_old = opt.state[feats.weight]["exp_avg"].clone()
    oc.insert(torch.rand(300, 3, generator=g) * 0.5 + 0.4)
    added = feats.grow(oc, opt)
    assert added > 0 and feats.n_corners == n_old + added
    # old rows untouched, same codes map to the same values
    for j in range(2):
        r = lookup_sorted(feats.corner_codes[j], old_codes[j])
        assert (r >= 0).all()
        assert torch.equal(feats.weight[feats.corner_rows[j][r]].detach(), old_vals[j])
    # optimiser now holds the new parameter, moments padded with zeros
    assert opt.param_groups[0]["params"][0] is feats.weight
    st = opt.state[feats.weight]
    assert torch.equal(st["exp_avg"][:n_old], exp_avg_old) and (st["exp_avg"][n_old:] == 0).all()
    # old voxels still present, caches rebuilt for the new indexing
    assert (oc.lookup(old_voxel_codes) >= 0).all()
    assert feats.voxel_rows.shape == (oc.n_voxels, 16) and feats.cache_version == oc.version


def test_growth_updates_the_caches_of_new_voxels_only_and_equals_a_full_rebuild():
    g = torch.Generator().manual_seed(3)
    oc = Octree(bound=2.56, voxel_size=0.04)
    inc = CornerFeatures(n_levels=3, feature_dim=4, init_std=0.1, seed=5)
    full = CornerFeatures(n_levels=3, feature_dim=4, init_std=0.1, seed=5)
    for step in range(5):  # overlapping clouds: new voxels interleave with old ones in Morton order
        oc.insert(torch.rand(400, 3, generator=g) * 0.6 + 0.15 * step - 0.3)
        n_vox_before = inc.voxel_rows.shape[0]
        inc.grow(oc)
        full._cached_fine = full._cached_fine[:0]  # forces the from-scratch path
        full.grow(oc)
        assert step == 0 or inc.voxel_rows.shape[0] > n_vox_before
        assert torch.equal(inc.weight, full.weight)
        for j in range(3):
            assert torch.equal(inc.corner_codes[j], full.corner_codes[j])
            assert torch.equal(inc.corner_rows[j], full.corner_rows[j])
        assert torch.equal(inc.voxel_rows, full.voxel_rows) and torch.equal(inc.voxel_sub, full.voxel_sub)
    assert inc.grow(oc) == 0  # unchanged octree: nothing to do


def test_recentred_cube_keeps_far_points_and_view_center_clamps():
    from ngel.octree.octree import view_center
    import numpy as np

    oc = Octree(bound=1.28, voxel_size=0.04)  # cube +-0.64 m
    far = torch.tensor([[0.0, 0.0, 0.9]])
    assert oc.insert(far) == 0
    pts = np.array([[0.0, 0.0, 0.8], [0.0, 0.0, 1.0], [0.1, -0.1, 0.9]])
    c = view_center(pts, oc.side, oc.voxel_size)
    assert np.allclose(c, [0.0, 0.0, 0.32])  # z clamped to side / 4 (the cube keeps side / 4 behind the camera)
    assert np.allclose(view_center(pts * [1, 1, 0.8], oc.side, oc.voxel_size), [0.0, 0.0, 0.24])  # just far enough
    assert np.array_equal(view_center(pts * 0.5, oc.side, oc.voxel_size), np.zeros(3))  # fits: centred at the camera
    oc.recenter(c)
    assert torch.allclose(oc.center, torch.tensor(c, dtype=torch.float32))
    assert oc.insert(far) == 1 and (oc.lookup_points(far) >= 0).all()
    assert (oc.voxel_min() >= oc.origin).all()
    with pytest.raises(ValueError):
        oc.recenter([0.0, 0.0, 0.0])  # not once it holds voxels
    assert np.allclose(view_center(np.zeros((0, 3)), 1.28, 0.04), 0.0)


def test_build_children_equals_looking_each_child_up():
    from ngel.octree.octree import build_children, build_levels, lookup_sorted

    g = torch.Generator().manual_seed(1)
    for n in (0, 1, 3000):
        levels = build_levels(torch.unique(torch.randint(0, 1 << 18, (n,), generator=g)), 6)
        got = build_children(levels)
        slots = torch.arange(8, dtype=torch.long)
        for lv in range(6):
            want = lookup_sorted(levels[lv + 1], (levels[lv][:, None] << 3) | slots).to(torch.int32)
            assert got[lv].dtype == torch.int32 and torch.equal(got[lv], want)
