"""The neural field of a sub-map: corner features interpolated at points, decoded to occupancy and
colour (paper Sec. III-A). Functions of a :class:`~ngel.mapping.state.SubMapState`; points and
voxel-local coordinates are in the sub-map frame (metres; ``u`` in [0, 1]^3 within a voxel)."""
from __future__ import annotations

import contextlib

import numpy as np
import torch

from ngel.geometry import se3
from ngel.mapping.state import SubMapState
from ngel.native import ops as native_ops
from ngel.render.sampling import PackedSamples
from ngel.render.volume import EMPTY_VARIANCE, RayRender


def autocast(sm: SubMapState):
    """bf16 autocast for the decoders when ``sm.precision == 'bf16'`` (outputs are cast back to fp32)."""
    if sm.precision == "bf16":
        return torch.autocast(sm.device.type, dtype=torch.bfloat16)
    return contextlib.nullcontext()


def features_at(sm: SubMapState, voxel: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """Interpolated features (H*K, F) at local coords u (H, K, 3) of finest voxels (H,)."""
    z = sm.features.interpolate(voxel, u)
    return z.reshape(-1, z.shape[-1])


def occupancy(sm: SubMapState, z: torch.Tensor) -> torch.Tensor:
    """Occupancy (N,) fp32 of features z (N, F)."""
    with autocast(sm):
        return sm.decoders.occupancy(z).float()


def color(sm: SubMapState, z: torch.Tensor) -> torch.Tensor:
    """Colour (N, 3) fp32 in [0, 1] of features z (N, F)."""
    with autocast(sm):
        return sm.decoders.color(z).float()


def decode(sm: SubMapState, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """(occupancy (N,), colour (N, 3)) of features z (N, F), through the compiled decoders if any."""
    fn = sm.decoders_fn if sm.decoders_fn is not None else sm.decoders
    with autocast(sm):
        occ, rgb = fn(z)
    return occ.float(), rgb.float()


def decode_samples(sm: SubMapState, samples: PackedSamples) -> tuple[torch.Tensor, torch.Tensor]:
    """:func:`decode` at every packed sample (S = H*K)."""
    return decode(sm, features_at(sm, samples.hits.voxel, samples.u))


def native_ok(sm: SubMapState) -> bool:
    """The native kernels (:mod:`ngel.native`) may stand in for the torch decoders: fp32, not compiled."""
    return sm.precision == "fp32" and sm.decoders_fn is None


@torch.no_grad()
def occupancy_samples(sm: SubMapState, samples: PackedSamples, stop_below: float = 0.0) -> torch.Tensor:
    """No-grad occupancy (S = H*K,) at every packed sample: the fused native kernel where it
    serves (:func:`ngel.native.ops.occupancy`), else interpolation + :func:`occupancy`. With
    ``stop_below`` > 0 the native kernel stops decoding a ray once its transmittance is below it
    (later samples get 0: their weights are below ``stop_below`` either way)."""
    occ = native_ops.occupancy(sm.features, sm.decoders, samples.hits.voxel, samples.u, samples.hits.ray_id,
                               stop_below) if native_ok(sm) else None
    return occ if occ is not None else occupancy(sm, features_at(sm, samples.hits.voxel, samples.u))


def decode_points_native(sm: SubMapState, voxel: torch.Tensor, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor] | None:
    """Differentiable (occupancy (S,), colour (S, 3)) at local coords u (S, 3) of finest voxels
    (S,): fused interpolation + both decoders, forward and backward (:func:`ngel.native.ops.decode_train`);
    None where the native kernels do not serve (then use :func:`features_at` + :func:`decode`)."""
    return native_ops.decode_train(sm.features, sm.decoders, voxel, u) if native_ok(sm) else None


def render_train_native(sm: SubMapState, samples: PackedSamples, eps: float) -> tuple[RayRender, int] | None:
    """The differentiable training render of every traced sample with weight-based skipping at
    ``eps`` (0: every sample kept), fused natively (:func:`ngel.native.ops.train_render`):
    (render, samples kept), or None where the native kernels do not serve. ``weights`` is empty."""
    if not native_ok(sm):
        return None
    hits = samples.hits
    r = native_ops.train_render(sm.features, sm.decoders, hits.ray_id, hits.voxel, samples.u, samples.t,
                                hits.n_rays, eps)
    if r is None:
        return None
    depth, rgb, acc, var, n_kept = r
    counts = torch.bincount(hits.ray_id, minlength=hits.n_rays) * samples.t.shape[1]
    unc = torch.where(counts > 0, var / counts.clamp(min=1).to(var.dtype), torch.full_like(var, EMPTY_VARIANCE))
    return RayRender(depth, rgb, acc, unc, counts, depth[:0].detach()), int(n_kept)


@torch.no_grad()
def query_voxel_points(sm: SubMapState, voxel: torch.Tensor, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Occupancy (H, K) and colour (H, K, 3) at local coords u (H, K, 3) of finest voxels."""
    occ, rgb = sm.decoders(features_at(sm, voxel, u))
    return occ.reshape(u.shape[:2]), rgb.reshape(*u.shape[:2], 3)


@torch.no_grad()
def query_voxel_occupancy(sm: SubMapState, voxel: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
    """Occupancy (H, K) at local coords u (H, K, 3) of finest voxels (H,), no grad: the occupancy
    of :func:`query_voxel_points` without decoding colour."""
    return sm.decoders.occupancy(features_at(sm, voxel, u)).reshape(u.shape[:2])


@torch.no_grad()
def query_points(sm: SubMapState, points_sub: torch.Tensor, eps: float = 1e-5) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Occupancy (N,), colour (N, 3) and a found mask (N,) at sub-map-frame points; points on
    a face of an occupied voxel use that voxel even if the floor voxel is empty."""
    p = points_sub.to(sm.device, torch.float32)
    idx = sm.octree.lookup_points(p)
    for k in range(1, 8):
        miss = idx < 0
        if not bool(miss.any()):
            break
        shift = torch.tensor([k & 1, (k >> 1) & 1, (k >> 2) & 1], dtype=torch.float32, device=sm.device) * eps
        idx[miss] = sm.octree.lookup_points(p[miss] - shift)
    found = idx >= 0
    vi = idx.clamp(min=0)
    vmin = sm.octree.voxel_min()[vi]
    u = ((p - vmin) / sm.octree.voxel_size).clamp(0, 1)
    occ, rgb = query_voxel_points(sm, vi, u[:, None, :])
    return occ[:, 0] * found, rgb[:, 0] * found[:, None], found


def occupied_fraction(sm: SubMapState, points_world: np.ndarray | torch.Tensor) -> float:
    """Fraction of world points (N, 3) that fall in occupied finest voxels of the sub-map."""
    p = torch.as_tensor(np.asarray(points_world), dtype=torch.float64)
    if p.numel() == 0:
        return 0.0
    Tinv = torch.from_numpy(se3.inv(sm.pose))
    ps = (p @ Tinv[:3, :3].T + Tinv[:3, 3]).float()
    return float((sm.octree.lookup_points(ps) >= 0).float().mean())
