"""The mapping's Adam: bit-identical to ``torch.optim.Adam(fused=True)`` through learning-rate changes,
a step without a gradient and a parameter growth; the tensor-operation fallback close to it;
zero_grad, pickling (checkpoints) and a zero learning rate."""
import pickle

import torch
from torch import nn

from ngel.mapping.adam import Adam
from ngel.octree.features import grow_param_in_optimizer


def _params(seed: int) -> list[nn.Parameter]:
    g = torch.Generator().manual_seed(seed)
    return [nn.Parameter(torch.randn(50, 8, generator=g)), nn.Parameter(torch.randn(32, 8, generator=g)),
            nn.Parameter(torch.randn(32, generator=g))]


def _run(opt_cls, params, steps: int = 12, **kw):
    """Two groups, changing learning rates, a step where one parameter has no gradient, and a
    growth of the first parameter half-way (its state padded): the parameters after ``steps``."""
    opt = opt_cls([{"params": [params[0]], "lr": 0.02}, {"params": params[1:], "lr": 0.005}], **kw)
    g = torch.Generator().manual_seed(7)
    for i in range(steps):
        if i == steps // 2:
            new = nn.Parameter(torch.cat([params[0].detach(), torch.randn(5, 8, generator=g)]))
            grow_param_in_optimizer(opt, params[0], new)
            params[0] = new
        for grp, f in zip(opt.param_groups, (1.0, 0.5 + 0.1 * i)):
            grp["lr"] = grp["lr"] * f
        opt.zero_grad(set_to_none=True)
        loss = sum(((p * torch.randn(p.shape, generator=g)) ** 2).sum() for p in params[:2 if i == 3 else 3])
        loss.backward()
        opt.step()
    return params, opt


def test_matches_fused_torch_adam_bit_for_bit():
    ref, ropt = _run(torch.optim.Adam, _params(0), fused=True)
    got, gopt = _run(Adam, _params(0))
    for a, b in zip(ref, got):
        assert torch.equal(a, b)
        for k in ("exp_avg", "exp_avg_sq", "step"):
            assert torch.equal(ropt.state[a][k], gopt.state[b][k])
    assert float(gopt.state[got[2]]["step"]) == 11  # no gradient at step 3: skipped, as torch.optim


def test_tensor_ops_fallback_is_close(monkeypatch):
    ref, _ = _run(torch.optim.Adam, _params(1), fused=True)
    monkeypatch.delattr(torch, "_fused_adam_")
    got, _ = _run(Adam, _params(1))
    for a, b, p0 in zip(ref, got, _params(1)):
        assert torch.allclose(a, b, rtol=1e-5, atol=1e-6) and not torch.allclose(b[:p0.shape[0]], p0, atol=1e-3)


def test_zero_grad_and_pickle_keep_state_with_the_parameters():
    params, opt = _run(Adam, _params(2), steps=3)
    opt.zero_grad(set_to_none=False)
    assert all(torch.count_nonzero(p.grad) == 0 for p in params if p.grad is not None)
    opt.zero_grad()
    assert all(p.grad is None for p in params)
    params2, opt2 = pickle.loads(pickle.dumps((params, opt)))
    assert opt2.param_groups[0]["params"][0] is params2[0] and params2[0] in opt2.state
    assert torch.equal(opt2.state[params2[0]]["exp_avg"], opt.state[params[0]]["exp_avg"])


def test_zero_learning_rate_moves_nothing():
    p = nn.Parameter(torch.ones(4))
    p.grad = torch.full((4,), 3.0)
    opt = Adam([{"params": [p], "lr": 0.0}])
    opt.step()
    assert torch.equal(p.detach(), torch.ones(4)) and float(opt.state[p]["step"]) == 1
