import pytest
import torch

from ngel.octree import CornerFeatures, Octree
from ngel.octree.features import interpolate_shared, multilevel_weights, multilevel_weights_cm, trilinear_weights


pytestmark = pytest.mark.usefixtures("one_thread")


def _dense_trilinear(grid: torch.Tensor, x: torch.Tensor) -> torch.Tensor:
    """Reference: grid (R+1, R+1, R+1, F) corner values, x (N, 3) in corner units."""
    i = torch.floor(x).long().clamp(max=grid.shape[0] - 2)
    f = x - i
    out = 0
    for dx in (0, 1):
        for dy in (0, 1):
            for dz in (0, 1):
                w = (f[:, 0] if dx else 1 - f[:, 0]) * (f[:, 1] if dy else 1 - f[:, 1]) * (f[:, 2] if dz else 1 - f[:, 2])
                out = out + w[:, None] * grid[i[:, 0] + dx, i[:, 1] + dy, i[:, 2] + dz]
    return out


def test_trilinear_weights_partition_of_unity_and_corners():
    u = torch.rand(50, 3)
    w = trilinear_weights(u)
    assert torch.allclose(w.sum(-1), torch.ones(50))
    corner = torch.tensor([[1.0, 0.0, 1.0]])
    assert trilinear_weights(corner)[0].argmax().item() == 4 * 1 + 2 * 0 + 1


def test_interpolation_matches_dense_reference():
    torch.manual_seed(0)
    oc = Octree(bound=0.64, voxel_size=0.04)  # 16^3 finest
    pts = torch.rand(60, 3) * 0.6 - 0.3
    oc.insert(pts)
    feats = CornerFeatures(n_levels=2, feature_dim=3, init_std=1.0)
    feats.grow(oc)
    # dense reference grids per level
    grids = []
    for j in range(2):
        r = (oc.res >> j) + 1
        g = torch.stack(torch.meshgrid(*[torch.arange(r)] * 3, indexing="ij"), -1)
        grids.append(feats.corner_features(oc, j, g).detach())
    # samples inside occupied voxels
    vox = torch.randint(0, oc.n_voxels, (40,))
    u = torch.rand(40, 5, 3)
    z = feats.interpolate(vox, u).detach()
    x = (oc.coords(oc.depth)[vox].float()[:, None] + u).reshape(-1, 3)  # finest units
    ref = sum(_dense_trilinear(grids[j], x / (1 << j)) for j in range(2))
    assert torch.allclose(z.reshape(-1, 3), ref, atol=1e-5)


def test_corner_major_weights_match_trilinear():
    u = torch.rand(7, 5, 3)
    sub = torch.randint(0, 2, (7, 2, 3)).float()
    sub[:, 0] = 0
    w = multilevel_weights_cm(u, sub)
    assert w.shape == (7, 16, 5) and w.is_contiguous()
    assert torch.allclose(w[:, :8].transpose(1, 2), trilinear_weights(u), atol=1e-6)
    assert torch.allclose(w[:, 8:].transpose(1, 2), trilinear_weights((sub[:, 1:2] + u) / 2), atol=1e-6)
    assert torch.allclose(multilevel_weights(u, sub), w.transpose(1, 2))


def test_gradcheck_float64():
    torch.manual_seed(0)
    feats = torch.randn(30, 4, dtype=torch.float64, requires_grad=True)
    rows = torch.randint(0, 30, (6, 16))
    u = torch.rand(6, 3, 3, dtype=torch.float64, requires_grad=True)
    sub = torch.randint(0, 2, (6, 2, 3)).double()
    sub[:, 0] = 0

    def f(feats, u):
        return interpolate_shared(feats, rows, multilevel_weights_cm(u, sub))

    assert torch.autograd.gradcheck(f, (feats, u), eps=1e-6, atol=1e-6)


def test_merge_sorted_equals_sorting_the_concatenation():
    from ngel.octree.features import merge_sorted

    g = torch.Generator().manual_seed(0)
    allc = torch.randperm(5000, generator=g)[:1200].long() * 7
    old, new = torch.sort(allc[:900]).values, torch.sort(allc[900:]).values
    r_old, r_new = torch.arange(900, dtype=torch.int32), torch.arange(900, 1200, dtype=torch.int32)
    c, r = merge_sorted(old, r_old, new, r_new)
    cat_c, cat_r = torch.cat([old, new]), torch.cat([r_old, r_new])
    order = torch.argsort(cat_c)
    assert torch.equal(c, cat_c[order]) and torch.equal(r, cat_r[order])
    c0, r0 = merge_sorted(old[:0], r_old[:0], new, r_new)  # into an empty table
    assert torch.equal(c0, new) and torch.equal(r0, r_new)


def test_extend_rows_reuses_spare_rows_and_equals_the_concatenation():
    from ngel.octree.features import extend_rows

    t = torch.arange(12.0).reshape(4, 3)
    a = extend_rows(t, 6, spare=0.5)  # a new buffer of 9 rows
    assert torch.equal(a, torch.cat([t, torch.zeros(2, 3)])) and a.is_contiguous()
    a[4:].fill_(7.0)
    b = extend_rows(a, 9, spare=0.5)  # fits: same storage, a's rows not copied
    assert b.data_ptr() == a.data_ptr() and torch.equal(b[:6], a) and torch.equal(b[6:], torch.zeros(3, 3))
    c = extend_rows(b, 10, spare=0.5)  # does not fit: a new buffer
    assert c.data_ptr() != b.data_ptr() and torch.equal(c[:9], b) and not c[9:].any()
    assert torch.equal(extend_rows(t, 6), torch.cat([t, torch.zeros(2, 3)]))  # spare 0: an exact copy
    assert torch.equal(extend_rows(torch.zeros(0, 3), 2, spare=0.5), torch.zeros(2, 3))


def test_growth_into_spare_rows_is_bit_identical_to_exact_copies():
    """Growth + Adam steps on a table with spare rows give the same parameters, moments and
    memory_bytes as exact-size copies (spare = 0), and the parameter is a view of fewer rows than
    its buffer."""
    from ngel.mapping.adam import Adam

    g = torch.Generator().manual_seed(1)
    runs = []
    for spare in (0.0, 0.5):
        oc = Octree(bound=0.64, voxel_size=0.04)
        feats = CornerFeatures(n_levels=2, feature_dim=4, seed=3, spare=spare)
        opt = Adam([{"params": [], "lr": 1e-2}])
        g.manual_seed(1)
        ptrs = []
        for step in range(6):
            oc.insert((torch.rand(40, 3, generator=g) - 0.5) * 0.6)
            if not opt.param_groups[0]["params"]:
                feats.grow(oc)
                opt.param_groups[0]["params"] = [feats.weight]
            else:
                feats.grow(oc, opt)
            ptrs.append(feats.weight.data_ptr())
            feats.weight.grad = torch.randn(feats.weight.shape, generator=g)
            opt.step()
        st = opt.state[feats.weight]
        runs.append((feats.weight.detach().clone(), st["exp_avg"].clone(), st["exp_avg_sq"].clone(), feats.memory_bytes(),
                     ptrs, feats.weight.untyped_storage().nbytes()))
    (w0, m0, v0, b0, _, _), (w1, m1, v1, b1, ptrs, nbytes) = runs
    assert torch.equal(w0, w1) and torch.equal(m0, m1) and torch.equal(v0, v1) and b0 == b1
    assert len(set(ptrs)) < len(ptrs)  # some growth appended into spare rows
    assert nbytes > w1.numel() * w1.element_size()  # the buffer holds spare rows; memory_bytes counts the used ones
