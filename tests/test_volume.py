import pytest
import torch

from ngel.render.volume import EMPTY_VARIANCE, exclusive_transmittance, render_packed, render_packed_lazy_color


pytestmark = pytest.mark.usefixtures("one_thread")


def test_step_profile_gives_analytic_depth():
    # ray 0: occupancy 0,0,1,... -> all weight at the first occupied sample (t = 2.0)
    # ray 1: no samples; ray 2: two half-occupied samples at t = 1, 3
    occ = torch.tensor([0.0, 0.0, 1.0, 1.0, 0.5, 0.5])
    t = torch.tensor([1.0, 1.5, 2.0, 2.5, 1.0, 3.0])
    rid = torch.tensor([0, 0, 0, 0, 2, 2])
    rgb = torch.tensor([[1.0, 0, 0]] * 4 + [[0, 1.0, 0], [0, 0, 1.0]])
    out = render_packed(occ, rgb, t, rid, 3)
    assert torch.allclose(out.depth, torch.tensor([2.0, 0.0, 0.5 * 1 + 0.25 * 3]), atol=1e-5)
    assert torch.allclose(out.acc, torch.tensor([1.0, 0.0, 0.75]), atol=1e-5)
    assert torch.allclose(out.rgb[2], torch.tensor([0.0, 0.5, 0.25]), atol=1e-6)
    assert torch.allclose(out.rgb[0], torch.tensor([1.0, 0, 0]), atol=1e-5)
    assert out.uncertainty[1] == EMPTY_VARIANCE
    assert torch.allclose(out.uncertainty[0], torch.tensor(0.0), atol=1e-5)
    assert torch.allclose(out.uncertainty[2], torch.tensor(0.25))
    assert out.n_samples.tolist() == [4, 0, 2]


def test_exclusive_product_matches_loop_and_gradients():
    g = torch.Generator().manual_seed(0)
    counts = [0, 3, 7, 1, 0, 12]
    rid = torch.repeat_interleave(torch.arange(len(counts)), torch.tensor(counts))
    occ = torch.rand(rid.numel(), generator=g, dtype=torch.float64)
    T = exclusive_transmittance(occ, rid, len(counts))
    s = 0
    for c in counts:
        acc = 1.0
        for i in range(s, s + c):
            assert abs(float(T[i]) - acc) < 1e-9
            acc *= 1 - float(occ[i])
        s += c
    occ = occ.clone().requires_grad_()
    t = torch.rand(rid.numel(), generator=g, dtype=torch.float64)
    rgb = torch.rand(rid.numel(), 3, generator=g, dtype=torch.float64)
    assert torch.autograd.gradcheck(lambda o: render_packed(o, rgb, t, rid, len(counts)).depth, (occ,))


def test_long_batch_precision():
    # many saturated samples before: the segmented cumsum must not lose precision
    n_rays, k = 2000, 60
    rid = torch.arange(n_rays).repeat_interleave(k)
    occ = torch.full((n_rays * k,), 0.999)
    occ.view(n_rays, k)[:, 0] = 0.0
    T = exclusive_transmittance(occ, rid, n_rays).view(n_rays, k)
    assert torch.allclose(T[:, 1], torch.ones(n_rays), atol=1e-4)


def test_lazy_color_matches_full_render_and_skips_negligible_samples():
    g = torch.Generator().manual_seed(0)
    n_rays, per = 6, 40
    ray_id = torch.arange(n_rays).repeat_interleave(per)
    t = torch.linspace(0.1, 4.0, per).repeat(n_rays)
    occ = torch.rand(n_rays * per, generator=g) ** 4  # many near-zero occupancies
    occ[per * 2: per * 2 + 5] = 0.999  # an opaque ray: everything behind it has ~0 weight
    rgb = torch.rand(n_rays * per, 3, generator=g)
    ref = render_packed(occ, rgb, t, ray_id, n_rays)
    asked = []

    def color_fn(idx):
        asked.append(idx)
        return rgb.index_select(0, idx)

    lazy = render_packed_lazy_color(occ, color_fn, t, ray_id, n_rays, min_weight=1e-6)
    for k in ("depth", "acc", "uncertainty"):
        assert torch.equal(getattr(lazy, k), getattr(ref, k)), k
    skipped = ref.weights <= 1e-6
    assert skipped.any() and len(asked) == 1 and asked[0].numel() == int((~skipped).sum())
    bound = torch.zeros(n_rays).index_add(0, ray_id, ref.weights * skipped)
    assert torch.all((lazy.rgb - ref.rgb).abs() <= bound[:, None] + 1e-7)


def _random_hits(seed=0, k=5):
    g = torch.Generator().manual_seed(seed)
    counts = torch.tensor([0, 1, 3, 9, 30, 2, 17])
    hit_ray = torch.repeat_interleave(torch.arange(len(counts)), counts)
    h = hit_ray.numel()
    t = torch.cumsum(torch.rand(h, k, generator=g).reshape(-1), 0).reshape(h, k) * 0.1
    logits = torch.randn(h, k, generator=g) * 3 - 1
    rgb = torch.rand(h, k, 3, generator=g)
    return counts, hit_ray, t, torch.sigmoid(logits), rgb


def test_early_stop_render_matches_full_within_stated_bounds():
    from ngel.render.volume import render_hits_early_stop

    counts, hit_ray, t, occ, rgb = _random_hits()
    n, k = len(counts), t.shape[1]
    ray_s = hit_ray.repeat_interleave(k)
    full = render_packed(occ.reshape(-1), rgb.reshape(-1, 3), t.reshape(-1), ray_s, n)

    def decode(idx):
        return occ[idx], lambda s: rgb[idx].reshape(-1, 3)[s]

    stop = 1e-3
    out, st = render_hits_early_stop(decode, t, hit_ray, n, min_transmittance=stop, first_hits=1)
    assert st.traced == occ.numel() and st.decoded < st.traced  # the long rays stop early
    assert torch.allclose(out.depth, full.depth, atol=stop * float(t.max()) + 1e-5)
    assert torch.allclose(out.acc, full.acc, atol=stop + 1e-6)
    assert torch.allclose(out.rgb, full.rgb, atol=stop + 1e-6 * occ.numel())
    assert torch.equal(out.n_samples, full.n_samples)
    assert out.uncertainty[0] == EMPTY_VARIANCE and (out.uncertainty <= 0.25).all()
    exact, st0 = render_hits_early_stop(decode, t, hit_ray, n, min_transmittance=0.0, min_weight=0.0)
    assert st0.decoded == st0.traced
    assert torch.allclose(exact.depth, full.depth, atol=1e-5) and torch.allclose(exact.rgb, full.rgb, atol=1e-5)
    assert torch.allclose(exact.uncertainty, full.uncertainty, atol=1e-6)


def test_skip_render_forward_exact_and_gradient_bounded_by_skipped_weight():
    from ngel.render.volume import render_packed_skip

    counts, hit_ray, t, occ, rgb = _random_hits(1)
    n, k = len(counts), t.shape[1]
    ray_s = hit_ray.repeat_interleave(k)
    logits = torch.logit(occ.reshape(-1)).double().requires_grad_(True)
    col = rgb.reshape(-1, 3).double().requires_grad_(True)
    tt, o = t.reshape(-1).double(), torch.sigmoid(logits)
    full = render_packed(o, col, tt, ray_s, n)
    w = full.weights.detach()
    keep = torch.nonzero(w > 1e-3).squeeze(1)
    part = render_packed_skip(o.detach(), tt, ray_s, n, keep, o[keep], col[keep])
    assert torch.allclose(part.depth, full.depth, atol=1e-9) and torch.allclose(part.acc, full.acc, atol=1e-9)
    skipped = torch.zeros(n, dtype=torch.float64).index_add_(0, ray_s, w.index_fill(0, keep, 0.0))
    assert ((part.rgb - full.rgb).abs() <= skipped[:, None] + 1e-12).all()
    target = torch.rand(n, dtype=torch.float64)
    gf = torch.autograd.grad(((full.depth - target) ** 2).sum(), logits, retain_graph=True)[0]
    gp = torch.autograd.grad(((part.depth - target) ** 2).sum(), logits)[0]
    assert torch.allclose(gp[keep], gf[keep], atol=1e-9)  # the kept samples' gradient is exact
    drop = torch.ones_like(w, dtype=torch.bool).index_fill(0, keep, False)
    bound = 2 * (full.depth - target).abs().max() * float(tt.max()) * w
    assert (gf[drop].abs() <= bound[drop] + 1e-12).all() and (gp[drop] == 0).all()
