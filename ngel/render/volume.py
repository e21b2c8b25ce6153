"""Packed volume rendering with occupancy as alpha, and per-ray occupancy uncertainty.

Samples are packed: sample s belongs to ray ``ray_id[s]``; a ray's samples are contiguous and
sorted by depth. With alpha_i = o_i, transmittance T_i = prod_{j<i} (1 - o_j) (exclusive) and
w_i = T_i o_i; depth = sum w t, colour = sum w c, acc = sum w. Uncertainty
sigma^2 = mean_i o_i (1 - o_i) over the ray's samples, 0.25 for rays without samples.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Callable

import torch

EMPTY_VARIANCE = 0.25


@dataclass
class RayRender:
    """Per-ray outputs (R rays): depth (R,), rgb (R, 3), acc (R,), uncertainty (R,),
    n_samples (R,) int64; weights (S,) per sample (for losses / analysis)."""

    depth: torch.Tensor
    rgb: torch.Tensor
    acc: torch.Tensor
    uncertainty: torch.Tensor
    n_samples: torch.Tensor
    weights: torch.Tensor


def segment_starts(ray_id: torch.Tensor, n_rays: int) -> tuple[torch.Tensor, torch.Tensor]:
    """Counts (R,) and first-sample index (R,) of each ray's contiguous segment."""
    counts = torch.bincount(ray_id, minlength=n_rays)
    starts = torch.cumsum(counts, 0) - counts
    return counts, starts


def exclusive_transmittance(occ: torch.Tensor, ray_id: torch.Tensor, n_rays: int, eps: float = 1e-6) -> torch.Tensor:
    """T_i = prod_{j<i, same ray} (1 - o_j) for packed, ray-contiguous samples (S,).

    Computed as exp of a segmented exclusive cumsum of log(1 - o); the global cumsum runs in
    float64 so long packed batches keep precision."""
    return torch.exp(segment_exclusive_cumsum(torch.log1p(-occ.clamp(max=1.0 - eps)), ray_id, n_rays)).to(occ.dtype)


def segment_exclusive_cumsum(x: torch.Tensor, ray_id: torch.Tensor, n_rays: int) -> torch.Tensor:
    """sum_{j<i, same ray} x_j (S,) in float64, for packed ray-contiguous samples (differentiable)."""
    x = x.double()
    excl = torch.cumsum(x, 0) - x
    _, starts = segment_starts(ray_id, n_rays)
    return excl - excl.index_select(0, starts.index_select(0, ray_id))


def _weights_depth_acc_uncertainty(occ: torch.Tensor, t: torch.Tensor, ray_id: torch.Tensor, n_rays: int):
    """The colour-free part of rendering: weights w (S,), per-ray depth, acc, sigma^2 and counts."""
    w = exclusive_transmittance(occ, ray_id, n_rays) * occ
    z = occ.new_zeros(n_rays)
    depth = z.index_add(0, ray_id, w * t)
    acc = z.index_add(0, ray_id, w)
    counts = torch.bincount(ray_id, minlength=n_rays)
    var_sum = z.index_add(0, ray_id, (occ * (1 - occ)).detach())
    unc = torch.where(counts > 0, var_sum / counts.clamp(min=1).to(occ.dtype), torch.full_like(var_sum, EMPTY_VARIANCE))
    return w, depth, acc, unc, counts


def render_packed(occ: torch.Tensor, rgb: torch.Tensor, t: torch.Tensor, ray_id: torch.Tensor, n_rays: int) -> RayRender:
    """occ (S,) in [0, 1], rgb (S, 3), t (S,) depths, ray_id (S,) int64 (contiguous, sorted)."""
    w, depth, acc, unc, counts = _weights_depth_acc_uncertainty(occ, t, ray_id, n_rays)
    col = occ.new_zeros(n_rays, 3).index_add(0, ray_id, w[:, None] * rgb)
    return RayRender(depth, col, acc, unc, counts, w)


def render_packed_lazy_color(occ: torch.Tensor, color_fn: Callable[[torch.Tensor], torch.Tensor], t: torch.Tensor,
                             ray_id: torch.Tensor, n_rays: int, min_weight: float = 1e-6) -> RayRender:
    """Inference form of :func:`render_packed`: ``color_fn(idx) -> (len(idx), 3)`` is evaluated only
    for samples with weight ``w_i > min_weight``. Depth, acc and uncertainty are exact (every sample's
    occupancy is used); each colour channel differs from the full sum by at most the sum of the
    skipped weights (``<= n_samples * min_weight`` per ray). ``weights`` is returned empty."""
    w, depth, acc, unc, counts = _weights_depth_acc_uncertainty(occ, t, ray_id, n_rays)
    keep = torch.nonzero(w > min_weight).squeeze(1)
    col = occ.new_zeros(n_rays, 3)
    if keep.numel():
        col.index_add_(0, ray_id.index_select(0, keep), w.index_select(0, keep)[:, None] * color_fn(keep))
    return RayRender(depth, col, acc, unc, counts, w[:0])


def _segment_sum(x: torch.Tensor, ray_id: torch.Tensor, n_rays: int) -> torch.Tensor:
    return x.new_zeros(n_rays).index_add_(0, ray_id, x)


def render_packed_skip(occ_all: torch.Tensor, t: torch.Tensor, ray_id: torch.Tensor, n_rays: int, keep: torch.Tensor,
                       occ_keep: torch.Tensor, rgb_keep: torch.Tensor, eps: float = 1e-6) -> RayRender:
    """Training form of :func:`render_packed` with weight-based sample skipping.

    ``occ_all`` (S,): occupancies of every sample from a no-grad pass; ``keep`` (K,) sorted sample
    indices (those with weight above a threshold); ``occ_keep`` (K,), ``rgb_keep`` (K, 3): the
    differentiable decodes at those samples (same values as ``occ_all[keep]``).

    Forward: transmittance, weights, depth and acc are those of the full render (the skipped
    samples enter as constants); colour sums only the kept samples, so each channel differs from
    the full sum by at most the skipped weight. Backward: exact for the kept samples' occupancy
    (including their effect on the transmittance of every later sample, skipped or not) and
    colour; the skipped samples' own occupancy and colour get no gradient. Since
    d w_i / d logit(o_i) = o_i (1 - o_i) T_i <= w_i, what is lost is bounded by the skipped weights.
    ``weights`` (S,) is detached.
    """
    occ_all = occ_all.detach()
    t_all = exclusive_transmittance(occ_all, ray_id, n_rays)
    w_all = t_all * occ_all
    # value from the full pass, gradient through the kept samples' factors (1 - o_j), j < i
    log1m = torch.zeros(occ_all.shape[0], dtype=torch.float64, device=occ_all.device)
    log1m = log1m.index_put((keep,), torch.log1p(-occ_keep.clamp(max=1.0 - eps)).double())
    e = segment_exclusive_cumsum(log1m, ray_id, n_rays).to(occ_keep.dtype)
    w = t_all * torch.exp(e - e.detach()) * occ_all.index_put((keep,), occ_keep)
    depth = _segment_sum(w * t, ray_id, n_rays)
    acc = _segment_sum(w, ray_id, n_rays)
    col = occ_keep.new_zeros(n_rays, 3).index_add(0, ray_id.index_select(0, keep), w.index_select(0, keep)[:, None] * rgb_keep)
    counts = torch.bincount(ray_id, minlength=n_rays)
    var_sum = _segment_sum(occ_all * (1 - occ_all), ray_id, n_rays)
    unc = torch.where(counts > 0, var_sum / counts.clamp(min=1).to(var_sum.dtype), torch.full_like(var_sum, EMPTY_VARIANCE))
    return RayRender(depth, col, acc, unc, counts, w_all)


@dataclass(frozen=True)
class EarlyStopStats:
    """Work of an early-terminated render: samples traced and samples decoded (occupancy) / coloured."""

    traced: int
    decoded: int
    coloured: int


class EarlyStopAccumulator:
    """Front-to-back compositing of R rays in pieces, for early ray termination (no grad).

    Each :meth:`add` takes the next samples of some rays (packed, ray-contiguous, sorted by depth,
    all behind every sample added before for those rays), composites them with the
    transmittance carried per ray and accumulates depth, acc, colour (decoded only for weights
    above ``min_weight``) and the o (1 - o) sum of the uncertainty. :meth:`active` says which
    rays still have transmittance above ``min_transmittance``.
    """

    def __init__(self, n_rays: int, device: torch.device | str, min_transmittance: float = 1e-4,
                 min_weight: float = 1e-6) -> None:
        self.n_rays, self.min_weight = n_rays, min_weight
        self.log_min = math.log(min_transmittance) if min_transmittance > 0 else -math.inf  # 0: never stop
        self.log_t = torch.zeros(n_rays, dtype=torch.float64, device=device)
        z = torch.zeros(n_rays, device=device)
        self.depth, self.acc, self.var_sum, self.n_dec = z, z.clone(), z.clone(), z.clone()
        self.col = torch.zeros(n_rays, 3, device=device)
        self.decoded = self.coloured = 0

    def active(self) -> torch.Tensor:
        """(R,) bool: rays whose transmittance is still above the threshold."""
        return self.log_t > self.log_min

    def add(self, ray: torch.Tensor, t: torch.Tensor, occ: torch.Tensor, color_fn: Callable[[torch.Tensor], torch.Tensor]) -> None:
        """ray (S,) int64 in [0, R), t (S,) depths, occ (S,); ``color_fn(idx)`` -> (len(idx), 3)."""
        if ray.numel() == 0:
            return
        log1m = torch.log1p(-occ.clamp(max=1.0 - 1e-6)).double()
        w = torch.exp(segment_exclusive_cumsum(log1m, ray, self.n_rays) + self.log_t.index_select(0, ray)).to(occ.dtype) * occ
        self.log_t.index_add_(0, ray, log1m)
        self.depth.index_add_(0, ray, w * t)
        self.acc.index_add_(0, ray, w)
        self.var_sum.index_add_(0, ray, occ * (1 - occ))
        self.n_dec.index_add_(0, ray, torch.ones_like(occ))
        keep = torch.nonzero(w > self.min_weight).squeeze(1)
        if keep.numel():
            self.col.index_add_(0, ray.index_select(0, keep), w.index_select(0, keep)[:, None] * color_fn(keep))
        self.decoded += occ.numel()
        self.coloured += keep.numel()

    def result(self, n_samples: torch.Tensor) -> RayRender:
        """The per-ray render; ``n_samples`` (R,): samples traced per ray (reported as is)."""
        unc = torch.where(self.n_dec > 0, self.var_sum / self.n_dec.clamp(min=1), torch.full_like(self.var_sum, EMPTY_VARIANCE))
        return RayRender(self.depth, self.col, self.acc, unc, n_samples, self.depth[:0])


def render_hits_early_stop(decode: Callable[[torch.Tensor], tuple[torch.Tensor, Callable[[torch.Tensor], torch.Tensor]]],
                           t: torch.Tensor, hit_ray: torch.Tensor, n_rays: int, min_transmittance: float = 1e-4,
                           min_weight: float = 1e-6, first_hits: int = 1) -> tuple[RayRender, EarlyStopStats]:
    """No-grad rendering with early ray termination over ray-grouped voxel hits.

    t: (H, K) sample depths of H hits (grouped by ray, front to back), hit_ray: (H,) ray of each
    hit. ``decode(hit_idx)`` returns the occupancies (n, K) of those hits and a colour function of
    flat sample indices into that (n * K) block. Hits are decoded in rounds of growing size
    (``first_hits``, then doubling) per ray; a ray stops once its transmittance is below
    ``min_transmittance``, so the weight left undecoded is below it: depth differs from the full
    render by at most ``min_transmittance * t_max``, acc and each colour channel by at most
    ``min_transmittance`` plus, for colour, the skipped weights ``<= min_weight`` each.
    Uncertainty sigma^2 is the mean o (1 - o) over the samples decoded (the ray up to where it
    stops; 0.25 without samples). ``weights`` is returned empty.
    """
    h, k = t.shape
    counts, starts = segment_starts(hit_ray, n_rays)
    rank = torch.arange(h, device=t.device) - starts.index_select(0, hit_ray)
    accu = EarlyStopAccumulator(n_rays, t.device, min_transmittance, min_weight)
    lo, step = 0, max(1, first_hits)
    max_count = int(counts.max()) if n_rays else 0
    while lo < max_count:
        sel = torch.nonzero((rank >= lo) & (rank < lo + step) & accu.active().index_select(0, hit_ray)).squeeze(1)
        lo, step = lo + step, step * 2
        if sel.numel():
            occ, color_fn = decode(sel)
            accu.add(hit_ray.index_select(0, sel).repeat_interleave(k), t.index_select(0, sel).reshape(-1), occ.reshape(-1), color_fn)
    return accu.result(counts * k), EarlyStopStats(h * k, accu.decoded, accu.coloured)
