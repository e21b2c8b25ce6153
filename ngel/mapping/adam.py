"""Adam for the sub-map's parameter groups: the update of ``torch.optim.Adam(fused=True)`` (the same
ATen kernel, ``torch._fused_adam_``, called with the same arguments: bit-identical parameters and
moments), without ``torch.optim``'s per-step Python layer (hooks, grouping by device, profiler
records: 0.74 -> 0.30 ms of a 14-16 ms mapping iteration at M = 1000, one thread, torch.profiler) and
without its first construction in a process, which imports ``torch._dynamo`` (a first iteration
1.6 s against 36 ms; 9-15 s were measured on the loaded 2-core machine).

The shape ``torch.optim`` code relies on is kept: ``param_groups`` (dicts with ``params`` and
``lr``; a caller may change ``lr`` between steps) and ``state`` (parameter -> ``step`` (0-d float32),
``exp_avg``, ``exp_avg_sq``), which :func:`ngel.octree.features.grow_param_in_optimizer` pads when
a parameter grows. Without ``torch._fused_adam_`` (an older torch) the step is the same formula in
tensor operations (equal up to rounding)."""
from __future__ import annotations

from typing import Any, Iterable

import torch


class Adam:
    """Adam (no weight decay, no amsgrad) over ``groups``: dicts with ``params`` (tensors) and
    ``lr``; ``betas`` and ``eps`` as ``torch.optim.Adam``'s defaults. A parameter gets its state
    (zero moments, step 0) at its first step with a gradient; parameters without a gradient are
    skipped (their moments do not decay), as in ``torch.optim.Adam``."""

    def __init__(self, groups: Iterable[dict[str, Any]], betas: tuple[float, float] = (0.9, 0.999),
                 eps: float = 1e-8) -> None:
        self.param_groups: list[dict[str, Any]] = [{**g, "params": list(g["params"]), "lr": float(g["lr"])}
                                                   for g in groups]
        self.state: dict[torch.Tensor, dict[str, torch.Tensor]] = {}
        self.betas, self.eps = (float(betas[0]), float(betas[1])), float(eps)

    def zero_grad(self, set_to_none: bool = True) -> None:
        """Drop (``set_to_none``) or zero every parameter's gradient."""
        for g in self.param_groups:
            for p in g["params"]:
                if p.grad is None:
                    continue
                if set_to_none:
                    p.grad = None
                else:
                    p.grad.detach_().zero_()

    def _state(self, p: torch.Tensor) -> dict[str, torch.Tensor]:
        st = self.state.get(p)
        if not st:
            st = self.state[p] = {"step": torch.zeros((), dtype=torch.float32, device=p.device),
                                  "exp_avg": torch.zeros_like(p, memory_format=torch.preserve_format),
                                  "exp_avg_sq": torch.zeros_like(p, memory_format=torch.preserve_format)}
        return st

    @torch.no_grad()
    def step(self) -> None:
        """One Adam update of every parameter with a gradient, group by group at its ``lr``."""
        b1, b2 = self.betas
        for g in self.param_groups:
            ps = [p for p in g["params"] if p.grad is not None]
            if not ps:
                continue
            sts = [self._state(p) for p in ps]
            steps = [s["step"] for s in sts]
            torch._foreach_add_(steps, 1)
            args = (ps, [p.grad for p in ps], [s["exp_avg"] for s in sts], [s["exp_avg_sq"] for s in sts])
            if hasattr(torch, "_fused_adam_"):
                torch._fused_adam_(*args, [], steps, amsgrad=False, lr=float(g["lr"]), beta1=b1, beta2=b2,
                                   weight_decay=0.0, eps=self.eps, maximize=False, grad_scale=None, found_inf=None)
            else:
                _adam_tensor_ops(*args, steps, float(g["lr"]), b1, b2, self.eps)


def _adam_tensor_ops(params: list[torch.Tensor], grads: list[torch.Tensor], exp_avgs: list[torch.Tensor],
                     exp_avg_sqs: list[torch.Tensor], steps: list[torch.Tensor], lr: float, b1: float, b2: float,
                     eps: float) -> None:
    """The Adam update in tensor operations (steps already incremented)."""
    for p, gr, m, v, s in zip(params, grads, exp_avgs, exp_avg_sqs, steps):
        t = float(s)
        m.lerp_(gr, 1.0 - b1)
        v.mul_(b2).addcmul_(gr, gr, value=1.0 - b2)
        denom = (v.sqrt() / (1.0 - b2 ** t) ** 0.5).add_(eps)
        p.addcdiv_(m, denom, value=-lr / (1.0 - b1 ** t))
