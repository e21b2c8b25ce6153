"""Training functions: the weight-skipping pre-pass equals the full differentiable render (values
and gradients) on a trained map, the young-map fallback and its probing, bf16 decoders, the
optimiser holder and the iteration loop's window."""
import numpy as np
import pytest
import torch

from ngel.mapping import training
from ngel.mapping.renderer import render_samples, trace
from ngel.mapping.submap import SubMap
from tests.planes import depth_err, make_submap, pose

pytestmark = pytest.mark.usefixtures("one_thread")


def _grads(sm, out, batch):
    loss, _ = training.loss_of(sm, out, batch)
    params = [sm.features.weight, *sm.decoders.parameters()]
    return torch.cat([g.reshape(-1) for g in torch.autograd.grad(loss, params)])


def test_weight_skipping_matches_full_render_and_gradients_on_trained_map():
    sm = make_submap()
    sm.train_cfg.skip_weight = 0.0
    sm.train(150)
    batch = sm.sample_rays(sm.keyframe_ids, 400)
    samples = trace(sm, batch.origins, batch.dirs, batch.depth, jitter=True)
    full = render_samples(sm, samples)
    sm.train_cfg.skip_weight = 1e-4
    pruned, n_grad = training.render_samples_train(sm, samples)
    assert n_grad < 0.5 * samples.n_samples  # a trained plane: most samples carry no weight
    # the pre-pass stops a ray once its transmittance T < skip_weight (native kernel): the weight
    # left out after that sums to at most T, so depth moves by <= eps * t_max and acc by <= eps
    eps, t_max = sm.train_cfg.skip_weight, float(samples.t.max())
    assert torch.allclose(pruned.depth, full.depth, atol=eps * t_max + 1e-5)
    assert torch.allclose(pruned.acc, full.acc, atol=eps + 1e-5)
    assert (pruned.rgb - full.rgb).abs().max() < 1e-4 * samples.t.numel() / 400 * 3
    assert torch.equal(pruned.n_samples, full.n_samples)
    g_full, g_pruned = _grads(sm, full, batch), _grads(sm, pruned, batch)
    cos = torch.nn.functional.cosine_similarity(g_full, g_pruned, dim=0)
    assert cos > 0.99, float(cos)
    assert (g_pruned.norm() / g_full.norm() - 1).abs() < 0.05


@pytest.mark.parametrize("native_lib", [True, False])
def test_young_map_uses_the_full_path_and_probes_again(native_lib, monkeypatch):
    from ngel import native

    if not native_lib:
        monkeypatch.setattr(native, "_lib", None)  # the torch path
    sm = make_submap()  # untrained: occupancy ~0.5, most samples carry weight
    batch = sm.sample_rays(sm.keyframe_ids, 200)
    samples = trace(sm, batch.origins, batch.dirs, batch.depth, jitter=True)
    _, n1 = training.render_samples_train(sm, samples)  # probe: measures the kept fraction
    assert n1 < samples.n_samples and sm.kept_fraction == n1 / samples.n_samples
    sm.kept_fraction = training.SKIP_MAX_KEPT + 0.1
    sm.n_iters = 1
    _, n2 = training.render_samples_train(sm, samples)
    assert n2 == samples.n_samples  # full path, like skip_weight = 0
    sm.n_iters = training.SKIP_PROBE_EVERY
    _, n3 = training.render_samples_train(sm, samples)
    assert n3 == n1


def test_bf16_precision_trains_and_renders_close_to_fp32():
    from ngel.config import ConfigError

    with pytest.raises(ConfigError, match="mapper.precision"):
        SubMap(pose(), precision="fp16")
    ref, bf = make_submap(), make_submap()
    bf.precision = "bf16"
    ref.train(120)
    bf.train(120)
    assert bf.features.weight.dtype == torch.float32 and all(p.dtype == torch.float32 for p in bf.decoders.parameters())
    c2w = pose(0.0, 0.01, 0.0)
    e_ref, _ = depth_err(ref, c2w)
    e_bf, r = depth_err(bf, c2w)
    assert r.depth.dtype == np.float32 and e_bf < 0.015 and abs(e_bf - e_ref) < 0.005, (e_bf, e_ref)


def test_optimizer_is_built_once_and_follows_growth():
    sm = make_submap()
    assert sm.opt is None  # no training yet: growth needs no optimiser
    opt = training.optimizer(sm)
    assert training.optimizer(sm) is opt and sm.opt is opt
    n0 = sm.features.weight.shape[0]
    training.train(sm, 2)
    sm.set_keyframe_pose(2, pose(0.6, 0.0, 0.0), grow=True)  # new voxels -> more corner features
    assert sm.features.weight.shape[0] > n0 and opt.param_groups[0]["params"][0] is sm.features.weight
    st = training.train(sm, 1, window_ids=[2])
    assert st.window == (2,) and np.isfinite(st.losses[0])


def test_train_without_window_or_iterations_does_nothing():
    sm = make_submap()
    assert training.train(sm, 0).losses == () and sm.n_iters == 0
    assert training.train(sm, 3, window_ids=[]).losses == () and sm.opt is None


def test_lr_factor_cosine_from_one_to_lr_end():
    assert training.lr_factor(0, 5, 1.0) == training.lr_factor(4, 5, 1.0) == 1.0
    f = [training.lr_factor(i, 5, 0.1) for i in range(5)]
    assert f[0] == pytest.approx(1.0) and f[-1] == pytest.approx(0.1) and f[2] == pytest.approx(0.55)
    assert all(a > b for a, b in zip(f, f[1:]))
    assert training.lr_factor(0, 1, 0.1) == 1.0  # a single iteration keeps the configured rate


def test_train_decays_the_learning_rates_and_restores_them(monkeypatch):
    sm = make_submap()
    base = [g["lr"] for g in training.optimizer(sm).param_groups]
    seen = []
    step = training.train_step

    def spy(sm_, batch):
        seen.append([g["lr"] for g in sm_.opt.param_groups])
        return step(sm_, batch)

    monkeypatch.setattr(training, "train_step", spy)
    sm.train(3, lr_end=0.2)
    assert seen[0] == pytest.approx(base) and seen[-1] == pytest.approx([0.2 * b for b in base])
    assert [g["lr"] for g in sm.opt.param_groups] == base  # the configured rates are back
    sm.train(2)
    assert seen[-1] == pytest.approx(base)  # default: constant
