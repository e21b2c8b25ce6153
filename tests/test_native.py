"""The native kernels (ngel/native) against their torch references: traversal and Morton codes bit-identical,
occupancy / training decode (values and gradients) and whole-ray rendering within float rounding,
early termination within its stated bound, and the torch fallback when the library is off."""
import numpy as np
import pytest
import torch

from ngel import native
from ngel.native import ops
from ngel.render.sampling import sample_in_voxels, traverse, traverse_torch
from tests.test_sampling import _scene
from ngel.mapping import renderer, training
from tests.planes import K, make_submap, pose

pytestmark = [pytest.mark.usefixtures("one_thread"),
              pytest.mark.skipif(not native.available(), reason="native library not built (no g++)")]


def test_morton_codes_are_the_torch_integers(monkeypatch):
    from ngel.octree import morton

    g = torch.Generator().manual_seed(3)
    xyz = torch.randint(0, morton.MAX_COORD, (40, 25, 3), generator=g)  # 1000 codes: native (>= NATIVE_MIN)
    xyz[0, 0] = morton.MAX_COORD - 1
    ref = morton._spread3(xyz[..., 0]) | (morton._spread3(xyz[..., 1]) << 1) | (morton._spread3(xyz[..., 2]) << 2)
    code = morton.morton_encode(xyz)
    assert code.shape == (40, 25) and torch.equal(code, ref) and int(code[0, 0]) == 2 ** 63 - 1  # all 63 bits
    dec = morton.morton_decode(code)
    assert dec.shape == (40, 25, 3) and torch.equal(dec, xyz)
    assert torch.equal(morton.morton_decode(code[:1, :2]), xyz[:1, :2]) and morton._native(code, 2) is not None
    monkeypatch.setattr(morton, "NATIVE_MIN", 10**9)  # the torch ops
    assert torch.equal(morton.morton_decode(code), xyz) and torch.equal(morton.morton_encode(xyz), ref)


@pytest.mark.parametrize("start_nodes", [1, 64, 10**6])
def test_traversal_is_bit_identical_to_torch(start_nodes):
    oc, o, d, tn, tf = _scene(2)
    ref = traverse_torch(oc, o, d, tn, tf, start_nodes=start_nodes)
    nat = ops.traverse(oc, o, d, tn, tf, start_nodes)
    assert ref.ray_id.numel() > 100
    for a, b in zip((ref.ray_id, ref.voxel, ref.t_in, ref.t_out), nat):
        assert torch.equal(a, b)


def test_traversal_split_over_threads_is_identical():
    oc, o, d, tn, tf = _scene(3)
    o, d, tn, tf = (x.repeat(8, *([1] * (x.dim() - 1))) for x in (o, d, tn, tf))  # 1600 rays: several parts
    one = traverse_torch(oc, o, d, tn, tf)
    torch.set_num_threads(2)
    try:
        two = ops.traverse(oc, o, d, tn, tf)
    finally:
        torch.set_num_threads(1)
    assert all(torch.equal(a, b) for a, b in zip((one.ray_id, one.voxel, one.t_in, one.t_out), two))


@pytest.fixture(scope="module")
def trained():
    torch.set_num_threads(1)
    sm = make_submap()
    sm.train(60)
    return sm


def _samples(sm, n=300, jitter=True):
    b = sm.sample_rays(sm.keyframe_ids, n)
    return b, renderer.trace(sm, b.origins, b.dirs, b.depth, jitter=jitter)


def test_occupancy_matches_torch(trained):
    _, s = _samples(trained)
    with torch.no_grad():
        z = trained.features.interpolate(s.hits.voxel, s.u)
        ref = trained.decoders.occupancy(z.reshape(-1, z.shape[-1]))
    nat = ops.occupancy(trained.features, trained.decoders, s.hits.voxel, s.u)
    assert nat.shape == ref.shape and (nat - ref).abs().max() < 1e-5


def test_stopping_pre_pass_keeps_the_same_samples(trained):
    from ngel.render.volume import exclusive_transmittance

    _, s = _samples(trained)
    eps, ray = 1e-2, s.sample_ray_id()  # a threshold that the young plane's rays do reach
    full = ops.occupancy(trained.features, trained.decoders, s.hits.voxel, s.u)
    stop = ops.occupancy(trained.features, trained.decoders, s.hits.voxel, s.u, s.hits.ray_id, eps)
    skipped = stop == 0
    assert skipped.sum() > 0  # some rays turn opaque before their segment ends
    t_full = exclusive_transmittance(full, ray, s.hits.n_rays)
    assert (t_full[skipped] < 2 * eps).all()  # only samples behind an opaque stretch are skipped
    w_full = t_full * full
    w_stop = exclusive_transmittance(stop, ray, s.hits.n_rays) * stop
    assert torch.equal(w_full > eps, w_stop > eps)


def test_training_decode_matches_torch_values_and_gradients(trained):
    _, s = _samples(trained)
    k = s.t.shape[1]
    keep = torch.arange(0, s.n_samples, 3)  # every third sample, as a skip pass would pick a subset
    vox, u = s.hits.voxel[keep // k], s.u.reshape(-1, 3)[keep]
    params = [trained.features.weight, *trained.decoders.parameters()]
    g = torch.Generator().manual_seed(0)
    g_occ, g_rgb = torch.randn(keep.numel(), generator=g), torch.randn(keep.numel(), 3, generator=g)
    z = trained.features.interpolate(vox, u[:, None, :]).reshape(-1, trained.features.feature_dim)
    occ_ref, rgb_ref = trained.decoders(z)
    grads_ref = torch.autograd.grad([occ_ref, rgb_ref], params, [g_occ, g_rgb])
    occ, rgb = ops.decode_train(trained.features, trained.decoders, vox, u)
    grads = torch.autograd.grad([occ, rgb], params, [g_occ, g_rgb])
    assert (occ - occ_ref).abs().max() < 1e-5 and (rgb - rgb_ref).abs().max() < 1e-5
    for a, b in zip(grads_ref, grads):
        assert a.shape == b.shape
        assert (a - b).norm() <= 1e-4 * a.norm() + 1e-7


def test_train_step_native_and_torch_paths_agree(trained, monkeypatch):
    from ngel.mapping.losses import mapping_loss

    batch, s = _samples(trained)
    trained.kept_fraction = 0.0

    def grads():
        out, _ = training.render_samples_train(trained, s)
        loss, _ = mapping_loss(out.rgb, out.depth, batch.rgb, batch.depth, trained.train_cfg.lambda_color)
        return out, torch.cat([g.reshape(-1) for g in torch.autograd.grad(loss, [trained.features.weight,
                                                                                *trained.decoders.parameters()])])

    out_n, g_n = grads()
    monkeypatch.setattr(native, "_lib", None)
    out_t, g_t = grads()
    eps, t_max = trained.train_cfg.skip_weight, float(s.t.max())  # the native pre-pass stops rays at T < eps
    assert torch.allclose(out_n.depth, out_t.depth, atol=eps * t_max + 1e-5)
    assert torch.allclose(out_n.rgb, out_t.rgb, atol=eps + 1e-5)
    assert torch.nn.functional.cosine_similarity(g_n, g_t, dim=0) > 0.9999


def test_fused_training_render_matches_torch(trained, monkeypatch):
    """The fused training render (ops.train_render): eps = 0 is the full differentiable render
    (values and gradients to float rounding); eps > 0 keeps the samples the torch skipping pass
    keeps, within the early-stop bound, with the same gradients."""
    batch, s = _samples(trained, 500)
    params = [trained.features.weight, *trained.decoders.parameters()]

    def grads(out):
        loss = ((out.rgb - batch.rgb) ** 2).mean() + (out.depth - batch.depth).abs().mean() + 0.01 * out.acc.sum()
        return torch.cat([g.reshape(-1) for g in torch.autograd.grad(loss, params)])

    trained.train_cfg.skip_weight = 0.0
    try:
        full_n, n_full = training.render_samples_train(trained, s)
        ref = renderer.render_samples(trained, s)  # torch autograd, every sample decoded
        assert n_full == s.n_samples and torch.equal(full_n.n_samples, ref.n_samples)
        for name in ("depth", "rgb", "acc", "uncertainty"):
            assert (getattr(full_n, name) - getattr(ref, name)).abs().max() < 1e-5, name
        g_n, g_t = grads(full_n), grads(ref)
        assert (g_n - g_t).norm() <= 1e-4 * g_t.norm()
        eps = 1e-4
        trained.train_cfg.skip_weight = eps
        trained.kept_fraction = 0.0
        skip_n, n_kept = training.render_samples_train(trained, s)
        assert n_kept < s.n_samples and trained.kept_fraction == n_kept / s.n_samples
        g_skip_n = grads(skip_n)
        monkeypatch.setattr(native, "_lib", None)
        trained.kept_fraction = 0.0
        skip_t, n_kept_t = training.render_samples_train(trained, s)
    finally:
        trained.train_cfg.skip_weight = 1e-4
    assert n_kept == n_kept_t
    t_max = float(s.t.max())
    assert (skip_n.depth - skip_t.depth).abs().max() < eps * t_max + 1e-5
    assert (skip_n.acc - skip_t.acc).abs().max() < eps + 1e-5
    assert (skip_n.rgb - skip_t.rgb).abs().max() < 1e-5
    assert torch.nn.functional.cosine_similarity(g_skip_n, grads(skip_t), dim=0) > 0.9999


def test_render_matches_torch_eval_path_and_early_stop_bound(trained):
    c2w = pose(0.0, 0.01, 0.0)
    T = torch.from_numpy(trained.to_submap(c2w)).float()
    v, u = np.mgrid[0:K.height, 0:K.width].astype(np.float32)
    d = torch.stack([(torch.from_numpy(u) - K.cx) / K.fx, (torch.from_numpy(v) - K.cy) / K.fy,
                     torch.ones(K.height, K.width)], -1).reshape(-1, 3) @ T[:3, :3].T
    o = T[:3, 3].expand_as(d).contiguous()
    far = trained.octree.side * 2.0
    with torch.no_grad():
        ref = renderer.render_samples_eval(trained, renderer.trace(trained, o, d, None, jitter=False, near=0.01, far=far))
    args = (trained.octree, trained.features, trained.decoders, o, d, 0.01, far,
            trained.octree_cfg.n_points_per_voxel)
    full = ops.render_rays(*args, 0.0)
    assert torch.equal(full.n_samples, ref.n_samples)
    for name, tol in (("depth", 1e-4), ("rgb", 1e-5), ("acc", 1e-5), ("uncertainty", 1e-5)):
        assert (getattr(full, name) - getattr(ref, name)).abs().max() < tol, name
    eps = 1e-4
    fast = ops.render_rays(*args, eps)
    assert (fast.n_samples <= ref.n_samples).all() and fast.n_samples.sum() < ref.n_samples.sum()
    assert (fast.depth - ref.depth).abs().max() < eps * far + 1e-4
    assert (fast.acc - ref.acc).abs().max() < eps + 1e-5
    assert (fast.rgb - ref.rgb).abs().max() < eps + 1e-5
    assert torch.equal(fast.uncertainty == 0.25, ref.uncertainty == 0.25)


def _view_rays(sm, c2w):
    T = torch.from_numpy(sm.to_submap(c2w)).float()
    v, u = np.mgrid[0:K.height, 0:K.width].astype(np.float32)
    d = torch.stack([(torch.from_numpy(u) - K.cx) / K.fx, (torch.from_numpy(v) - K.cy) / K.fy,
                     torch.ones(K.height, K.width)], -1).reshape(-1, 3) @ T[:3, :3].T
    return T[:3, 3].expand_as(d).contiguous(), d


def _bits(*ts):
    return [t.contiguous().view(torch.int32) if t.dtype == torch.float32 else t for t in ts]


def _reference_render(args, threads=1):
    """ops.render with the reference arithmetic (dense layers, libm sigmoids) on ``threads`` threads."""
    lib = native.lib()
    lib.ngel_set_reference(1)
    torch.set_num_threads(threads)
    try:
        return ops.render(*args)
    finally:
        lib.ngel_set_reference(0)
        torch.set_num_threads(1)


@pytest.mark.parametrize("eps", [0.0, 1e-4])
def test_render_fast_paths_are_bit_identical_to_the_reference_arithmetic(trained, eps):
    """Skipping the hidden inputs that are 0 in a whole block, the vector sigmoid and the ray
    chunks handed to free threads change no float of the render (nor its sample counts)."""
    o, d = _view_rays(trained, pose(0.0, 0.01, 0.0))
    args = (trained.octree, trained.features, trained.decoders, o, d, 0.01, trained.octree.side * 2.0,
            trained.octree_cfg.n_points_per_voxel, eps)
    ref = _reference_render(args)
    assert int(ref[4].sum()) > 1000 and (ref[2] > 0.5).any()
    h1 = torch.relu(trained.decoders.occ[0](trained.features.weight[:, :trained.decoders.occ[0].in_features]))
    assert (h1 == 0).any()  # some hidden inputs are 0: the sparse path has something to skip
    for threads in (1, 2):
        torch.set_num_threads(threads)
        try:
            fast = ops.render(*args)
        finally:
            torch.set_num_threads(1)
        for a, b in zip(_bits(*ref), _bits(*fast)):
            assert torch.equal(a, b)
    assert all(torch.equal(a, b) for a, b in zip(_bits(*ref), _bits(*_reference_render(args, 2))))


def test_render_with_a_non_finite_weight_keeps_the_dense_arithmetic(trained):
    """0 * inf is NaN (which the ReLU makes 0, where skipping the input would leave a finite
    sum): with a non-finite weight after the first layer no input is skipped."""
    import copy

    dec = copy.deepcopy(trained.decoders)
    h1 = torch.relu(dec.occ[0](trained.features.weight[:, :dec.occ[0].in_features]))
    unit = int((h1 == 0).float().mean(0).argmax())  # the hidden input most often 0
    with torch.no_grad():
        dec.occ[2].weight[:, unit] = float("inf")
    o, d = _view_rays(trained, pose(0.0, 0.01, 0.0))
    args = (trained.octree, trained.features, dec, o[::7].contiguous(), d[::7].contiguous(), 0.01,
            trained.octree.side * 2.0, trained.octree_cfg.n_points_per_voxel, 0.0)
    ref, fast = _reference_render(args), ops.render(*args)
    finite = _reference_render((*args[:2], trained.decoders, *args[3:]))
    assert not torch.equal(ref[0], finite[0])  # the weight matters
    assert all(torch.equal(a, b) for a, b in zip(_bits(*ref), _bits(*fast)))


def test_training_kernels_skip_zero_inputs_bit_identically(trained):
    """The training render (forward and backward) and decode with sparse hidden inputs: the floats
    of the reference arithmetic."""
    _, s = _samples(trained, 500)
    params = [trained.features.weight, *trained.decoders.parameters()]
    k = s.t.shape[1]

    def run():
        out = ops.train_render(trained.features, trained.decoders, s.hits.ray_id, s.hits.voxel, s.u, s.t,
                               s.hits.n_rays, 1e-4)
        occ, rgb = ops.decode_train(trained.features, trained.decoders, s.hits.voxel.repeat_interleave(k),
                                    s.u.reshape(-1, 3))
        loss = out[0].sum() + (out[1] ** 2).sum() + out[2].sum() + occ.sum() + rgb.sum()
        return [*out[:4], occ, rgb, *torch.autograd.grad(loss, params)]

    fast = run()
    native.lib().ngel_set_reference(1)
    try:
        ref = run()
    finally:
        native.lib().ngel_set_reference(0)
    assert all(torch.equal(a, b) for a, b in zip(_bits(*ref), _bits(*fast)))


def test_vector_sigmoid_is_the_libm_sigmoid():
    lib = native.lib()
    g = torch.Generator().manual_seed(5)
    bits = torch.randint(-2 ** 31, 2 ** 31 - 1, (1 << 20,), generator=g, dtype=torch.int64).to(torch.int32)
    dense = torch.linspace(-120.0, 120.0, 1 << 20)
    special = torch.tensor([0.0, -0.0, float("inf"), -float("inf"), float("nan"), 88.0, -88.0, 88.7, -88.7, 89.0,
                            -104.0, 1e-40, -1e-40, 3.4e38, -3.4e38] * 8)
    x = torch.cat([bits.view(torch.float32), dense, special, dense[:5]])  # the tail (n % 8) as well
    fast, ref = torch.empty_like(x), torch.empty_like(x)
    lib.ngel_sigmoid(x.numel(), x.data_ptr(), fast.data_ptr())
    lib.ngel_set_reference(1)
    try:
        lib.ngel_sigmoid(x.numel(), x.data_ptr(), ref.data_ptr())
    finally:
        lib.ngel_set_reference(0)
    assert torch.equal(fast.view(torch.int32), ref.view(torch.int32))
    assert torch.allclose(ref[~torch.isnan(x)], torch.sigmoid(x[~torch.isnan(x)]), atol=1e-6)


def test_fallback_without_library(monkeypatch):
    oc, o, d, tn, tf = _scene(4)
    monkeypatch.setattr(native, "_lib", None)
    assert ops.traverse(oc, o, d, tn, tf) is None
    hits = traverse(oc, o, d, tn, tf)  # the torch implementation
    ref = traverse_torch(oc, o, d, tn, tf)
    assert torch.equal(hits.voxel, ref.voxel)
    s = sample_in_voxels(oc, hits, o, d, 4, False)
    sm = make_submap()
    assert ops.occupancy(sm.features, sm.decoders, s.hits.voxel, s.u) is None
    assert renderer.render_native(sm, o, d, 0.01, 1.0) is None
    r = sm.render(pose(), K)  # still renders (torch path)
    assert r.depth.shape == (K.height, K.width)


def test_build_is_cached_and_keyed(tmp_path, monkeypatch):
    path = native.build()
    assert path.exists() and path.parent == native.cache_dir()
    assert native.build() == path  # no rebuild


def test_module_entry_point_builds_and_exits_zero():
    """``make setup`` runs ``python -m ngel.native``; it must exist and not fail the set-up."""
    import subprocess
    import sys

    r = subprocess.run([sys.executable, "-m", "ngel.native"], capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stderr
    assert "ngel.native: " in r.stdout or "build failed" in r.stderr
