"""Training of a sub-map (paper Sec. III-A, mapping): the loss over a :class:`RayBatch`, one
gradient step (with the weight-skipping pre-pass) and the iteration loop over a keyframe window.
Functions of a :class:`~ngel.mapping.state.SubMapState`, whose ``opt`` holds the Adam optimiser
(features and decoders, built by the first step; octree growth extends its state)."""
from __future__ import annotations

import dataclasses
import math
import time
from typing import Callable

import torch

from ngel.mapping import field
from ngel.mapping.adam import Adam
from ngel.mapping.keyframes import RayBatch
from ngel.mapping.losses import mapping_loss
from ngel.mapping.renderer import render_samples, trace
from ngel.mapping.reports import TrainStats, TrainStepStats
from ngel.mapping.state import SubMapState
from ngel.render.sampling import PackedSamples
from ngel.render.volume import RayRender, exclusive_transmittance, render_packed_skip

SKIP_MAX_KEPT = 0.7  # sample skipping is used while at most this fraction of the samples is kept
SKIP_PROBE_EVERY = 10  # ... and the fraction is re-measured every this many iterations otherwise


def optimizer(sm: SubMapState) -> Adam:
    """The sub-map's Adam (:class:`ngel.mapping.adam.Adam`: the fused ``torch.optim.Adam`` update),
    built on first use with the learning rates of ``TrainConfig`` (features, decoders, exposure
    corrections) and kept in ``sm.opt``."""
    if sm.opt is None:
        tc = sm.train_cfg
        groups = [{"params": [sm.features.weight], "lr": tc.lr_features},
                  {"params": list(sm.decoders.parameters()), "lr": tc.lr_decoder}]
        if sm.exposure is not None:
            groups.append({"params": [sm.exposure.weight], "lr": tc.lr_exposure})
        sm.opt = Adam(groups)
    return sm.opt


def render_samples_train(sm: SubMapState, samples: PackedSamples) -> tuple[RayRender, int]:
    """Differentiable rendering for training; returns (render, samples decoded with grad).
    With ``TrainConfig.skip_weight`` > 0 a no-grad pass decodes occupancy for every sample and
    the gradient pass (interpolation + both decoders) runs only on samples whose weight exceeds
    it (:func:`render_packed_skip`); else every sample is decoded with gradient. Skipping pays
    only when few samples are kept (by operation count the pre-pass is about a sixth of a full
    iteration's decoder work): while the last measured kept fraction (``sm.kept_fraction``) is
    above ``SKIP_MAX_KEPT`` (a young map, occupancy still ~0.5 everywhere) the full path runs,
    re-measured every ``SKIP_PROBE_EVERY`` iterations. With the native kernels either render is one
    fused call per direction (:func:`field.render_train_native`; the full one is eps = 0)."""
    eps = sm.train_cfg.skip_weight
    full = eps <= 0 or (sm.kept_fraction > SKIP_MAX_KEPT and bool(sm.n_iters % SKIP_PROBE_EVERY))
    fused = field.render_train_native(sm, samples, 0.0 if full else eps)
    if fused is not None:
        if not full:
            sm.kept_fraction = fused[1] / max(1, samples.n_samples)
        return fused
    if full:
        return render_samples(sm, samples), samples.n_samples
    hits, k = samples.hits, samples.t.shape[1]
    ray_id, t = samples.sample_ray_id(), samples.t.reshape(-1)
    with torch.no_grad():
        occ0 = field.occupancy_samples(sm, samples, stop_below=eps)  # w <= T: once T < eps, nothing is kept
        w0 = exclusive_transmittance(occ0, ray_id, hits.n_rays) * occ0
        keep = torch.nonzero(w0 > eps).squeeze(1)
        sm.kept_fraction = keep.numel() / max(1, samples.n_samples)
        hit_of = torch.div(keep, k, rounding_mode="floor")
    fused = field.decode_points_native(sm, hits.voxel.index_select(0, hit_of), samples.u.reshape(-1, 3).index_select(0, keep))
    if fused is not None:
        occ_k, rgb_k = fused
    else:  # torch: interpolate the kept hits once (corners shared by their samples), decode the kept samples
        with torch.no_grad():
            hit_keep, local_hit = torch.unique_consecutive(hit_of, return_inverse=True)
            local = local_hit * k + (keep - hit_of * k)
        z = field.features_at(sm, hits.voxel.index_select(0, hit_keep), samples.u.index_select(0, hit_keep))
        occ_k, rgb_k = field.decode(sm, z.index_select(0, local))
    return render_packed_skip(occ0, t, ray_id, hits.n_rays, keep, occ_k, rgb_k), int(keep.numel())


def loss_of(sm: SubMapState, out: RayRender, batch: RayBatch) -> tuple[torch.Tensor, dict[str, float]]:
    """Mapping loss (colour + depth, ``TrainConfig.lambda_color``) of a render of ``batch``; with an
    exposure table the rendered colour is seen through each ray's keyframe correction."""
    return mapping_loss(seen_rgb(sm, out, batch), out.depth, batch.rgb, batch.depth, sm.train_cfg.lambda_color)


def seen_rgb(sm: SubMapState, out: RayRender, batch: RayBatch) -> torch.Tensor:
    """(M, 3) rendered colour as each ray's keyframe saw it (its exposure correction; the render's
    own colour without an exposure table or keyframe ids)."""
    return out.rgb if sm.exposure is None or batch.kf is None else sm.exposure.correct(out.rgb, batch.kf)


def ray_errors(sm: SubMapState, out: RayRender, batch: RayBatch) -> torch.Tensor:
    """(M,) each ray's own mapping loss (no gradient): ``lambda_color`` x its colour squared error
    (mean over RGB, through the exposure correction) + its depth absolute error [m] (0 without depth)."""
    with torch.no_grad():
        col = ((seen_rgb(sm, out, batch) - batch.rgb) ** 2).mean(1)
        return sm.train_cfg.lambda_color * col + (out.depth - batch.depth).abs() * (batch.depth > 0)


def train_step(sm: SubMapState, batch: RayBatch) -> TrainStepStats:
    """One iteration: trace + render + loss + backward + Adam step (+ the rays' tile errors with
    ``TrainConfig.error_rays``). Returns stats."""
    opt = optimizer(sm)
    samples = trace(sm, batch.origins, batch.dirs, batch.depth, jitter=True)
    out, n_grad = render_samples_train(sm, samples)
    loss, parts = loss_of(sm, out, batch)
    if sm.train_cfg.error_rays > 0:  # feeds the error-weighted drawing of the next iterations
        sm.keyframes.record_errors(batch, ray_errors(sm, out, batch))
    opt.zero_grad(set_to_none=True)
    loss.backward()
    opt.step()
    sm.n_iters += 1
    n = max(1, batch.origins.shape[0])
    return TrainStepStats(float(loss.detach()), parts["color"], parts["depth"], samples.n_samples / n, n_grad / n)


def default_window(sm: SubMapState) -> list[int]:
    """Newest keyframe + (TrainConfig.window - 1) earlier keyframes drawn at random; every keyframe
    with ``TrainConfig.rays_from = all``."""
    if sm.train_cfg.rays_from == "all":
        return sm.keyframes.ids
    return sm.keyframes.window(sm.train_cfg.window, sm.rng)


def sample_rays(sm: SubMapState, window_ids: list[int], n_rays: int) -> RayBatch:
    """``n_rays`` training rays from the window's keyframes (sub-map frame; ``sm.gen``), a share
    ``TrainConfig.error_rays`` of them drawn by tile error."""
    return sm.keyframes.sample_rays(window_ids, n_rays, sm.gen, sm.train_cfg.error_rays)


def lr_factor(i: int, iters: int, lr_end: float) -> float:
    """Learning-rate multiplier of iteration ``i`` of ``iters``: cosine from 1 (first) to ``lr_end`` (last)."""
    if lr_end == 1.0 or iters <= 1:
        return 1.0
    return lr_end + (1.0 - lr_end) * 0.5 * (1.0 + math.cos(math.pi * i / (iters - 1)))


def train(sm: SubMapState, iters: int, window_ids: list[int] | None = None, n_rays: int | None = None,
          lr_end: float = 1.0, rays: Callable[[int], RayBatch] | None = None,
          exposure: str = "train") -> TrainStats:
    """``iters`` iterations on ``n_rays`` (default TrainConfig.rays_per_iter) rays per iteration
    from the window (default :func:`default_window`), or from ``rays(n_rays)`` when given (e.g. the
    frame store's drawing, :mod:`ngel.mapping.frame_store`; ``window_ids`` is then only reported).
    ``lr_end`` < 1: every learning rate follows :func:`lr_factor` over these iterations (the rates of
    ``TrainConfig`` are restored afterwards).
    ``exposure`` (with an exposure table; ``TrainConfig.final_exposure`` for the final refinement):
    train (the table is trained like the map) | freeze (its learning rate is 0 over these iterations)
    | raw (the rays are compared with the canonical colour, no correction: the map's colour is fitted
    to the recorded colours again, the table is untouched)."""
    if exposure not in ("train", "freeze", "raw"):
        raise ValueError(f"exposure must be train|freeze|raw, got {exposure!r}")
    window = list(window_ids) if window_ids is not None else default_window(sm)
    n_rays = n_rays or sm.train_cfg.rays_per_iter
    losses, ms, spr, gspr = [], [], [], []
    if not window or iters <= 0:
        return TrainStats(window=tuple(window))
    groups = optimizer(sm).param_groups
    base = [g["lr"] for g in groups]
    fixed = [sm.exposure is not None and exposure != "train" and any(p is sm.exposure.weight for p in g["params"])
             for g in groups]
    for i in range(iters):
        t0 = time.perf_counter()
        for g, lr, fix in zip(groups, base, fixed):
            g["lr"] = 0.0 if fix else lr * lr_factor(i, iters, lr_end)
        batch = sample_rays(sm, window, n_rays) if rays is None else rays(n_rays)
        st = train_step(sm, batch if exposure != "raw" else dataclasses.replace(batch, kf=None))
        ms.append((time.perf_counter() - t0) * 1e3)
        losses.append(st.loss)
        spr.append(st.samples_per_ray)
        gspr.append(st.grad_samples_per_ray)
    for g, lr in zip(groups, base):
        g["lr"] = lr
    sm.loss_log += losses
    sm.samples_per_ray_log += spr
    return TrainStats(tuple(losses), tuple(ms), tuple(spr), tuple(gspr), tuple(window))
