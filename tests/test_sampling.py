import pytest
import torch

from ngel.octree import Octree
from ngel.render.sampling import _safe_inv, sample_in_voxels, slab, traverse


pytestmark = pytest.mark.usefixtures("one_thread")


def _scene(seed=0):
    g = torch.Generator().manual_seed(seed)
    oc = Octree(bound=1.28, voxel_size=0.04)
    # a noisy plane, a box shell and scattered voxels
    xy = torch.rand(800, 2, generator=g) * 1.0 - 0.5
    plane = torch.cat([xy, 0.3 + 0.02 * torch.randn(800, 1, generator=g)], 1)
    blob = torch.randn(300, 3, generator=g) * 0.15
    oc.insert(torch.cat([plane, blob]))
    n = 200
    o = torch.randn(n, 3, generator=g) * 0.1 - torch.tensor([0.0, 0.0, 0.4])
    d = torch.randn(n, 3, generator=g) * 0.4 + torch.tensor([0.0, 0.0, 1.0])
    d[:5, 0] = 0.0  # axis-parallel components
    d[5:8, :2] = 0.0
    tn = torch.rand(n, generator=g) * 0.2
    tf = tn + torch.rand(n, generator=g) * 2.0
    return oc, o, d, tn, tf


def _brute(oc, o, d, tn, tf):
    bm = oc.box_min(oc.depth)
    out = []
    for r in range(o.shape[0]):
        t0, t1 = slab(bm, oc.voxel_size, o[r].expand_as(bm), _safe_inv(d[r]).expand_as(bm))
        lo, hi = torch.maximum(t0, tn[r]), torch.minimum(t1, tf[r])
        idx = torch.nonzero(lo < hi).squeeze(1)
        out.append(idx[torch.argsort(lo[idx])])
    return out


@pytest.mark.parametrize("start_nodes", [1, 64, 10**6])
def test_traversal_matches_brute_force_slab(start_nodes):
    oc, o, d, tn, tf = _scene()
    hits = traverse(oc, o, d, tn, tf, start_nodes=start_nodes)
    ref = _brute(oc, o, d, tn, tf)
    assert sum(r.numel() for r in ref) > 100
    for r in range(o.shape[0]):
        mine = hits.voxel[hits.ray_id == r]
        assert torch.equal(mine, ref[r]), r
    # grouped by ray, sorted by entry within a ray
    assert (hits.ray_id[1:] >= hits.ray_id[:-1]).all()
    same = hits.ray_id[1:] == hits.ray_id[:-1]
    assert (hits.t_in[1:][same] >= hits.t_in[:-1][same] - 1e-6).all()
    assert (hits.t_in < hits.t_out).all()


def test_samples_per_voxel_sorted_and_inside():
    oc, o, d, tn, tf = _scene(1)
    hits = traverse(oc, o, d, tn, tf)
    for jitter in (True, False):
        s = sample_in_voxels(oc, hits, o, d, k=10, jitter=jitter)
        assert s.t.shape == (hits.ray_id.numel(), 10)
        assert (s.t >= hits.t_in[:, None] - 1e-6).all() and (s.t <= hits.t_out[:, None] + 1e-6).all()
        t = s.t.reshape(-1)
        rid = s.sample_ray_id()
        same = rid[1:] == rid[:-1]
        assert (t[1:][same] >= t[:-1][same]).all()
        # sample points lie in their voxel
        p = o[rid] + t[:, None] * d[rid]
        assert torch.equal(oc.lookup_points(p + 0 * p).clamp(min=-1)[(s.u.reshape(-1, 3) > 1e-3).all(1) & (s.u.reshape(-1, 3) < 1 - 1e-3).all(1)],
                           hits.voxel.repeat_interleave(10)[(s.u.reshape(-1, 3) > 1e-3).all(1) & (s.u.reshape(-1, 3) < 1 - 1e-3).all(1)])
    mid = sample_in_voxels(oc, hits, o, d, k=10, jitter=False)
    expect = hits.t_in[:, None] + (torch.arange(10) + 0.5) / 10 * (hits.t_out - hits.t_in)[:, None]
    assert torch.allclose(mid.t, expect)


def test_empty_octree_and_no_rays():
    oc = Octree(1.28, 0.04)
    o = torch.zeros(4, 3)
    d = torch.tensor([[0.0, 0.0, 1.0]]).expand(4, 3)
    h = traverse(oc, o, d, torch.zeros(4), torch.ones(4))
    assert h.ray_id.numel() == 0 and h.n_rays == 4


def test_windows_tile_the_full_traversal_exactly():
    from ngel.render.sampling import traverse_window

    g = torch.Generator().manual_seed(3)
    oc = Octree(2.56, 0.04, "cpu")
    oc.insert(torch.rand(3000, 3, generator=g) * 1.6 - 0.8)
    o = torch.zeros(200, 3) + torch.tensor([0.0, 0.0, -1.1])
    d = torch.nn.functional.normalize(torch.randn(200, 3, generator=g) * 0.3 + torch.tensor([0.0, 0.0, 1.0]), dim=1)
    near, far = 0.01, 5.0
    full = traverse(oc, o, d, torch.full((200,), near), torch.full((200,), far))
    parts, a, b = [], near, 0.5
    while a < far:
        parts.append(traverse_window(oc, o, d, a, b, near, far))
        a, b = b, b * 2
    got = sorted((int(r), int(v), float(ti), float(to)) for p in parts
                 for r, v, ti, to in zip(p.ray_id, p.voxel, p.t_in, p.t_out))
    want = sorted(zip(full.ray_id.tolist(), full.voxel.tolist(), full.t_in.tolist(), full.t_out.tolist()))
    assert len(want) > 300 and got == want
