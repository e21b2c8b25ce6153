"""Multi-level features on voxel corners, shared between neighbouring voxels.

Feature level ``j = 0 .. n_levels-1`` lives on octree level ``depth - j`` (voxel edge
``voxel_size * 2**j``). A corner at feature level ``j`` has integer coordinates in
``[0, 2**(depth-j)]^3`` and is keyed by its Morton code, so rows of the feature table never move:
growth only appends rows (zero Adam moments for the new rows, see :func:`grow_param_in_optimizer`), into spare
rows of the same buffer where there are (:func:`extend_rows`).

Per finest voxel a cache stores the table rows of its 8 corners at every feature level
(``(N_vox, 8 * n_levels)``; corner ``k`` has offset ``(k >> 2 & 1, k >> 1 & 1, k & 1)``, i.e.
x-major) and its sub-offset inside each coarser voxel; it is updated only when the octree grows,
and then only for the new voxels (the octree only grows: the finest codes cached last are a subset
of the new ones, whose rows keep their values and move to their new ranks).
Interpolation gathers a voxel's corner features once and shares them across all samples in that
voxel with one batched matmul: ``z = W^T @ F_corners`` with corner-major ``W (H, 8 * n_levels, K)``.
"""
from __future__ import annotations

from typing import Any, MutableMapping, Protocol

import torch
from torch import nn

from ngel.octree.morton import morton_decode, morton_encode
from ngel.octree.octree import Octree, lookup_sorted

# corner k -> offset (x, y, z), x-major: k = 4x + 2y + z (matches trilinear_weights' flatten order)
CORNER_OFFSETS = torch.tensor([[(k >> 2) & 1, (k >> 1) & 1, k & 1] for k in range(8)], dtype=torch.long)


# ----------------------------------------------------------------------------- pure ops

def trilinear_weights(u: torch.Tensor) -> torch.Tensor:
    """Local coordinates ``u`` (..., 3) in [0, 1] -> corner weights (..., 8), x-major corners."""
    wx = torch.stack([1 - u[..., 0], u[..., 0]], dim=-1)
    wy = torch.stack([1 - u[..., 1], u[..., 1]], dim=-1)
    wz = torch.stack([1 - u[..., 2], u[..., 2]], dim=-1)
    w = wx[..., :, None, None] * wy[..., None, :, None] * wz[..., None, None, :]
    return w.flatten(-3)


def multilevel_weights_cm(u: torch.Tensor, sub: torch.Tensor) -> torch.Tensor:
    """Corner-major weights of all feature levels for samples inside finest voxels.

    u: (H, K, 3) local coordinates in the finest voxel, [0, 1] (any strides; a transposed view
    of an (H, 3, K) tensor is cheapest); sub: (H, n_levels, 3) float integer offset of the finest
    voxel inside the level-j voxel (0 for j = 0). Level j's local coordinate is
    ``(sub_j + u) / 2**j``. Returns (H, 8 * n_levels, K) contiguous: row ``8 j + c`` is the weight
    of level j's corner c (x-major), so each hit's weights are contiguous per corner.
    """
    h, k, _ = u.shape
    n_levels = sub.shape[1]
    ut = u.transpose(1, 2)  # (H, 3, K)
    if n_levels == 1:
        uj = ut[:, None]
    else:
        scale = torch.tensor([1.0 / (1 << j) for j in range(n_levels)], dtype=u.dtype, device=u.device)
        uj = (sub[:, :, :, None] + ut[:, None]) * scale[None, :, None, None]  # (H, L, 3, K)
    x1, y1, z1 = uj.unbind(2)
    x0, y0, z0 = 1 - x1, 1 - y1, 1 - z1
    ws = []
    for a in (x0 * y0, x0 * y1, x1 * y0, x1 * y1):
        ws += [a * z0, a * z1]
    return torch.stack(ws, dim=2).reshape(h, 8 * n_levels, k)


def multilevel_weights(u: torch.Tensor, sub: torch.Tensor) -> torch.Tensor:
    """Same as :func:`multilevel_weights_cm` in sample-major layout (H, K, 8 * n_levels)."""
    return multilevel_weights_cm(u, sub).transpose(1, 2)


class _SharedInterp(torch.autograd.Function):
    """z = W^T @ F[rows] per hit, with W corner-major (H, C, K); backward scatters with index_add."""

    @staticmethod
    def forward(ctx, features, corner_rows, w_cm):
        h, c = corner_rows.shape
        fc = features.index_select(0, corner_rows.reshape(-1)).view(h, c, features.shape[1])
        ctx.save_for_backward(corner_rows, w_cm, fc if ctx.needs_input_grad[2] else None)
        ctx.n_rows = features.shape[0]
        return torch.bmm(w_cm.transpose(1, 2), fc)  # (H, K, F)

    @staticmethod
    def backward(ctx, gz):
        corner_rows, w_cm, fc = ctx.saved_tensors
        gz = gz.contiguous()
        g_feat = g_w = None
        if ctx.needs_input_grad[0]:
            g_fc = torch.bmm(w_cm, gz)  # (H, C, F)
            g_feat = gz.new_zeros(ctx.n_rows, gz.shape[-1]).index_add_(0, corner_rows.reshape(-1), g_fc.reshape(-1, gz.shape[-1]))
        if ctx.needs_input_grad[2]:
            g_w = torch.bmm(fc, gz.transpose(1, 2))  # (H, C, K)
        return g_feat, None, g_w


def interpolate_shared(features: torch.Tensor, corner_rows: torch.Tensor, weights_cm: torch.Tensor) -> torch.Tensor:
    """Sum over levels of trilinear interpolation, one gather per voxel hit.

    features: (N_corners, F); corner_rows: (H, C) int32/int64 rows of each hit voxel's corners;
    weights_cm: (H, C, K) corner-major weights (:func:`multilevel_weights_cm`).
    Returns z (H, K, F) = weights_cm^T @ features[corner_rows] (one gather + one batched matmul).
    """
    return _SharedInterp.apply(features, corner_rows, weights_cm)


def merge_sorted(codes: torch.Tensor, rows: torch.Tensor, new_codes: torch.Tensor,
                 new_rows: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Sorted ``codes`` (N,) with their ``rows`` plus sorted ``new_codes`` (M,), none of them in
    ``codes``, with ``new_rows`` -> the merged sorted codes and rows (what sorting the concatenation
    gives, without the sort: each new code goes to its rank among the old ones plus its own index)."""
    at_new = torch.searchsorted(codes, new_codes) + torch.arange(new_codes.numel(), device=codes.device)
    keep = torch.ones(codes.numel() + new_codes.numel(), dtype=torch.bool, device=codes.device)
    keep[at_new] = False
    at_old = torch.nonzero(keep).squeeze(1)
    out_c = codes.new_empty(keep.numel()).index_copy_(0, at_old, codes).index_copy_(0, at_new, new_codes)
    out_r = rows.new_empty(keep.numel()).index_copy_(0, at_old, rows).index_copy_(0, at_new, new_rows)
    return out_c, out_r


class ParamOptimizer(Protocol):
    """What :func:`grow_param_in_optimizer` needs of an optimiser: ``torch.optim.Optimizer`` or
    :class:`ngel.mapping.adam.Adam` (groups of parameters, per-parameter state tensors)."""

    @property
    def param_groups(self) -> list[dict[str, Any]]: ...

    @property
    def state(self) -> MutableMapping[Any, Any]: ...


def extend_rows(t: torch.Tensor, n: int, spare: float = 0.0) -> torch.Tensor:
    """``t`` (N, ...) with ``n - N`` zero rows appended (the first N rows keep their values).

    ``spare`` = 0: a new tensor of exactly n rows (``torch.cat``). ``spare`` > 0 (amortised growth):
    when ``t`` is contiguous and its storage holds ``n`` rows from ``t``'s start (the spare rows of an
    earlier call), the result is a view of that storage and ``t``'s rows are not copied; otherwise a
    buffer of ``n * (1 + spare)`` rows is allocated and the result is a view of its first ``n`` rows.
    Either way only rows ``N .. n`` are written (zeros); the old ``t`` aliases the result's first rows,
    so only the newest tensor of a chain may be extended again."""
    n_old = t.shape[0]
    if spare <= 0:
        return torch.cat([t, t.new_zeros((n - n_old,) + tuple(t.shape[1:]))], dim=0)
    row = t[0].numel() if n_old else int(torch.Size(t.shape[1:]).numel())
    shape = (n,) + tuple(t.shape[1:])
    st = t.untyped_storage()
    if t.is_contiguous() and (t.storage_offset() + n * row) * t.element_size() <= st.nbytes():
        out = t.new_empty(0).set_(st, t.storage_offset(), shape)
    else:
        buf = t.new_empty((max(n, int(n * (1.0 + spare))),) + tuple(t.shape[1:]))
        out = buf[:n]
        out[:n_old].copy_(t)
    out[n_old:].zero_()
    return out


def grow_param_in_optimizer(opt: ParamOptimizer | None, old: nn.Parameter, new: nn.Parameter, spare: float = 0.0) -> None:
    """Swap ``old`` for ``new`` (same trailing shape, more leading rows) in ``opt``, padding the
    per-parameter state tensors of matching leading size with zeros (Adam moments; ``spare``: as
    :func:`extend_rows`, 0 = exact-size copies); scalar state (``step``) is kept."""
    if opt is None:
        return
    for group in opt.param_groups:
        for i, p in enumerate(group["params"]):
            if p is old:
                group["params"][i] = new
    state = opt.state.pop(old, None)
    if state is None:
        return
    n_add = new.shape[0] - old.shape[0]
    for k, v in list(state.items()):
        if torch.is_tensor(v) and v.dim() > 0 and v.shape == old.shape:
            state[k] = extend_rows(v, v.shape[0] + n_add, spare)
    opt.state[new] = state


# ----------------------------------------------------------------------------- container

class CornerFeatures(nn.Module):
    """Corner feature table over the feature levels of an :class:`Octree` (see module docstring).

    ``weight``: (N_corners, F) float32 parameter (a view of the used rows of a buffer with ``spare``
    extra rows, so that growth appends without copying the table; its Adam moments likewise);
    ``voxel_rows``: (N_vox, 8 * n_levels) int64
    cache; ``voxel_sub``: (N_vox, n_levels, 3) float32 cache; both follow the octree's finest
    voxel indexing at ``cache_version``.
    """

    def __init__(self, n_levels: int, feature_dim: int, init_std: float = 0.01, device: torch.device | str = "cpu", seed: int = 0,
                 spare: float = 0.5) -> None:
        super().__init__()
        self.spare = float(spare)  # growth: rows reserved beyond the used ones, as a share (extend_rows)
        self.n_levels = int(n_levels)
        self.feature_dim = int(feature_dim)
        self.init_std = float(init_std)
        self.device = torch.device(device)
        self._gen = torch.Generator().manual_seed(seed)
        self.weight = nn.Parameter(torch.zeros(0, feature_dim, device=self.device))
        empty = torch.zeros(0, dtype=torch.long, device=self.device)
        self.corner_codes = [empty.clone() for _ in range(self.n_levels)]  # sorted, per level
        self.corner_rows = [empty.to(torch.int32) for _ in range(self.n_levels)]  # int32 row of each sorted code
        self.voxel_rows = torch.zeros(0, 8 * self.n_levels, dtype=torch.long, device=self.device)
        self.voxel_sub = torch.zeros(0, self.n_levels, 3, device=self.device)
        self.cache_version = -1
        self._cached_fine = empty.clone()  # the octree's finest codes the caches were built for

    @property
    def n_corners(self) -> int:
        return int(self.weight.shape[0])

    def _level_corner_codes(self, octree: Octree, j: int) -> torch.Tensor:
        c = octree.coords(octree.depth - j)  # (N_l, 3)
        corners = c[:, None, :] + CORNER_OFFSETS.to(c.device)  # (N_l, 8, 3)
        return morton_encode(corners)

    def grow(self, octree: Octree, opt: ParamOptimizer | None = None) -> int:
        """Append rows for corners of new voxels (existing rows untouched) and rebuild the voxel
        caches. ``opt``: optimiser holding ``weight`` (its state is padded). Returns rows added."""
        if octree.version == self.cache_version:
            return 0
        n_total = self.n_corners
        new_rows = []
        fine = octree.codes[octree.depth]
        prev = self._cached_fine
        is_new = lookup_sorted(prev, fine) < 0 if prev.numel() else None
        new_xyz = morton_decode(fine[is_new]) if is_new is not None else None  # finest coords of new voxels
        for j in range(self.n_levels):
            if new_xyz is None:
                codes = torch.unique(self._level_corner_codes(octree, j))
            else:  # only level-j voxels holding a new finest voxel can bring new corners
                cj = torch.unique(morton_encode(new_xyz >> j))
                codes = torch.unique(morton_encode(morton_decode(cj)[:, None, :] + CORNER_OFFSETS.to(cj.device)))
            old = self.corner_codes[j]
            fresh = codes[lookup_sorted(old, codes) < 0] if old.numel() else codes
            if fresh.numel():
                rows = torch.arange(n_total, n_total + fresh.numel(), device=self.device, dtype=torch.int32)
                n_total += fresh.numel()
                self.corner_codes[j], self.corner_rows[j] = merge_sorted(old, self.corner_rows[j], fresh, rows)
                new_rows.append(fresh.numel())
        n_add = n_total - self.n_corners
        if n_add:
            init = torch.randn(n_add, self.feature_dim, generator=self._gen) * self.init_std
            old_p = self.weight
            rows_p = extend_rows(old_p.detach(), n_total, self.spare)
            rows_p[n_total - n_add:].copy_(init)
            new_p = nn.Parameter(rows_p)
            grow_param_in_optimizer(opt, old_p, new_p, self.spare)
            self.weight = new_p
        if is_new is None:
            self.voxel_rows, self.voxel_sub = self._voxel_cache(octree.coords(octree.depth))
        else:  # old voxels keep their cache rows at their new ranks; only the new ones are computed
            rows_new, sub_new = self._voxel_cache(new_xyz)
            at_old = torch.searchsorted(fine, prev)  # prev is a subset of fine, both sorted
            at_new = torch.nonzero(is_new).squeeze(1)
            rows = self.voxel_rows.new_empty((fine.numel(), self.voxel_rows.shape[1]))
            sub = self.voxel_sub.new_empty((fine.numel(),) + tuple(self.voxel_sub.shape[1:]))
            rows.index_copy_(0, at_old, self.voxel_rows).index_copy_(0, at_new, rows_new)
            sub.index_copy_(0, at_old, self.voxel_sub).index_copy_(0, at_new, sub_new)
            self.voxel_rows, self.voxel_sub = rows, sub
        self._cached_fine = fine
        self.cache_version = octree.version
        return n_add

    def _voxel_cache(self, fine: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Cache rows of finest voxels with coords ``fine`` (N, 3): corner table rows (N, 8 * n_levels)
        int64 and sub-offsets (N, n_levels, 3) float32."""
        rows, subs = [], []
        for j in range(self.n_levels):
            cj = fine >> j
            corners = morton_encode(cj[:, None, :] + CORNER_OFFSETS.to(fine.device))  # (N, 8)
            r = lookup_sorted(self.corner_codes[j], corners)
            assert bool((r >= 0).all()), "corner table out of date"
            rows.append(self.corner_rows[j][r].long())
            subs.append((fine - (cj << j)).to(torch.float32))
        return torch.cat(rows, dim=1).contiguous(), torch.stack(subs, dim=1).contiguous()

    def corner_features(self, octree: Octree, j: int, corner_coords: torch.Tensor) -> torch.Tensor:
        """Features (..., F) of corners with integer coords (..., 3) at feature level j (0 where absent)."""
        r = lookup_sorted(self.corner_codes[j], morton_encode(corner_coords))
        rows = torch.where(r >= 0, self.corner_rows[j][r.clamp(min=0)].long(), torch.zeros_like(r))
        return torch.where((r >= 0)[..., None], self.weight[rows], torch.zeros((), device=self.device))

    def interpolate(self, voxel_idx: torch.Tensor, u: torch.Tensor) -> torch.Tensor:
        """Features z (H, K, F) for K samples in each of H finest voxels (indices ``voxel_idx`` (H,),
        local coordinates ``u`` (H, K, 3) in [0, 1]), summed over feature levels."""
        w = multilevel_weights_cm(u, self.voxel_sub.index_select(0, voxel_idx))
        return interpolate_shared(self.weight, self.voxel_rows.index_select(0, voxel_idx), w)

    def memory_bytes(self) -> int:
        """Bytes of the feature table and the corner code/row tables (persistent state)."""
        n = self.weight.numel() * self.weight.element_size()
        n += sum(c.numel() * c.element_size() for c in self.corner_codes)
        n += sum(c.numel() * c.element_size() for c in self.corner_rows)
        return int(n)

    def cache_bytes(self) -> int:
        return int(self.voxel_rows.numel() * self.voxel_rows.element_size() + self.voxel_sub.numel() * self.voxel_sub.element_size()
                   + self._cached_fine.numel() * self._cached_fine.element_size())
