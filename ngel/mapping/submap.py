"""A self-contained neural sparse-octree sub-map.

Frames: the sub-map frame is the camera frame of its anchor keyframe; ``pose`` is the anchor's
camera-to-world 4x4 (float64). Keyframe poses are stored relative to the anchor
(``T_anchor^-1 T_kf``), the octree and every parameter live in the sub-map frame, so changing
``pose`` moves the whole sub-map rigidly without touching parameters. World-frame inputs
(``render``, ``render_rays(frame='world')``, ``occupied_fraction``) are converted with ``pose``.
"""
from __future__ import annotations

import contextlib
import time
from dataclasses import dataclass

import numpy as np
import torch

from ngel.config import PRECISIONS, ConfigError, DecoderConfig, OctreeConfig, TrainConfig
from ngel.geometry import se3
from ngel.geometry.camera import backproject
from ngel.mapping.decoders import Decoders
from ngel.mapping.losses import mapping_loss
from ngel.mapping.reports import TrainStats, TrainStepStats
from ngel.octree.features import CornerFeatures
from ngel.octree.octree import Octree
from ngel.render.sampling import PackedSamples, sample_in_voxels, traverse, traverse_window
from ngel.render.volume import (EMPTY_VARIANCE, EarlyStopAccumulator, RayRender, exclusive_transmittance, render_packed,
                                render_packed_lazy_color, render_packed_skip)
from ngel.types import Frame, Intrinsics, Mesh, RenderOutput


SKIP_MAX_KEPT = 0.7  # sample skipping is used while at most this fraction of the samples is kept
SKIP_PROBE_EVERY = 10  # ... and the fraction is re-measured every this many iterations otherwise


@dataclass
class _StoredKeyframe:
    rgb: torch.Tensor  # (H*W, 3) uint8
    depth: torch.Tensor  # (H*W,) float32 metres
    valid: torch.Tensor  # (Nv,) int64 flat indices of valid-depth pixels
    dirs_cam: torch.Tensor  # (Nv, 3) float32 camera-frame ray directions (unit z) of valid pixels
    rel: np.ndarray  # (4, 4) float64, T_anchor^-1 T_kf
    K: Intrinsics


@dataclass
class RayBatch:
    """Training rays in the sub-map frame: origins, dirs (M, 3); rgb (M, 3) in [0, 1]; depth (M,)."""

    origins: torch.Tensor
    dirs: torch.Tensor
    rgb: torch.Tensor
    depth: torch.Tensor


def _cam_dirs(K: Intrinsics, u: torch.Tensor, v: torch.Tensor) -> torch.Tensor:
    return torch.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, torch.ones_like(u)], dim=-1)


class SubMap:
    """Octree + corner features + decoders + keyframes (relative poses); see module docstring."""

    def __init__(self, pose: np.ndarray, octree: OctreeConfig | None = None, decoder: DecoderConfig | None = None,
                 train: TrainConfig | None = None, device: torch.device | str = "cpu", seed: int = 0,
                 precision: str = "fp32") -> None:
        if precision not in PRECISIONS:
            raise ConfigError(f"mapper.precision must be one of {'|'.join(PRECISIONS)}, got {precision!r}")
        self.precision = precision  # decoders' matmuls (features, parameters and Adam state stay fp32)
        self.octree_cfg = octree or OctreeConfig()
        self.decoder_cfg = decoder or DecoderConfig()
        self.train_cfg = train or TrainConfig()
        self.device = torch.device(device)
        self._pose = np.asarray(pose, dtype=np.float64).copy()
        oc = self.octree_cfg
        self.octree = Octree(oc.bound, oc.voxel_size, self.device)
        self.features = CornerFeatures(oc.feature_levels, oc.feature_dim, init_std=oc.feature_init_std,
                                       device=self.device, seed=seed)
        torch.manual_seed(seed)
        self.decoders = Decoders(oc.feature_dim, self.decoder_cfg.hidden, self.decoder_cfg.blocks).to(self.device)
        self.keyframes: dict[int, _StoredKeyframe] = {}
        self._gen = torch.Generator().manual_seed(seed)
        self._rng = np.random.default_rng(seed)
        self._opt: torch.optim.Optimizer | None = None
        self._decoders_fn = None  # torch.compile'd decoders (see compile())
        self.n_iters = 0
        self.loss_log: list[float] = []
        self.samples_per_ray_log: list[float] = []
        self.render_work = (0, 0)  # evaluation renders so far: (samples traced, samples decoded)
        self._kept_fraction = 0.0  # samples kept by the last skipping pre-pass / samples traced

    # ------------------------------------------------------------------ pose / frames
    @property
    def pose(self) -> np.ndarray:
        """Anchor camera-to-world (4, 4) float64 (a copy)."""
        return self._pose.copy()

    @pose.setter
    def pose(self, T: np.ndarray) -> None:
        self._pose = np.asarray(T, dtype=np.float64).copy()

    def to_submap(self, T_world: np.ndarray) -> np.ndarray:
        """World-frame pose -> sub-map-frame pose."""
        return se3.inv(self._pose) @ np.asarray(T_world, dtype=np.float64)

    def keyframe_pose(self, kf_id: int) -> np.ndarray:
        """World camera-to-world pose of a stored keyframe (through the current anchor)."""
        return self._pose @ self.keyframes[kf_id].rel

    @property
    def keyframe_ids(self) -> list[int]:
        return list(self.keyframes)

    # ------------------------------------------------------------------ keyframes / growth
    def _optimizer(self) -> torch.optim.Optimizer:
        if self._opt is None:
            tc = self.train_cfg
            kw = {}
            if "fused" in torch.optim.Adam.__init__.__code__.co_varnames:
                kw["fused"] = True
            self._opt = torch.optim.Adam([
                {"params": [self.features.weight], "lr": tc.lr_features},
                {"params": list(self.decoders.parameters()), "lr": tc.lr_decoder},
            ], **kw)
        return self._opt

    def _grow(self, points_sub: np.ndarray) -> int:
        n = self.octree.insert(torch.from_numpy(np.ascontiguousarray(points_sub, dtype=np.float32)))
        self.features.grow(self.octree, self._opt)
        return n

    def _frame_points(self, frame: Frame, rel: np.ndarray) -> np.ndarray:
        K = frame.intrinsics
        n_valid = int((frame.depth > 0).sum())
        cap = self.octree_cfg.max_points_per_frame
        stride = 1
        while cap > 0 and n_valid / (stride * stride) > cap:
            stride += 1
        pts = backproject(frame.depth, K, stride=stride)
        return (pts @ rel[:3, :3].T.astype(np.float32)) + rel[:3, 3].astype(np.float32)

    def add_keyframe(self, kf_id: int, frame: Frame, pose_world: np.ndarray) -> int:
        """Store a keyframe (pose relative to the anchor) and grow the octree from its depth.
        Returns the number of new finest voxels."""
        rel = self.to_submap(pose_world)
        K = frame.intrinsics
        h, w = frame.depth.shape
        depth = torch.from_numpy(np.ascontiguousarray(frame.depth, dtype=np.float32)).reshape(-1)
        rgb = torch.from_numpy(np.ascontiguousarray(frame.rgb, dtype=np.uint8)).reshape(-1, 3)
        valid = torch.nonzero(depth > 0).squeeze(1)
        u = (valid % w).to(torch.float32)
        v = (valid // w).to(torch.float32)
        self.keyframes[kf_id] = _StoredKeyframe(rgb.to(self.device), depth.to(self.device), valid.to(self.device),
                                                _cam_dirs(K, u, v).to(self.device), rel, K)
        return self._grow(self._frame_points(frame, rel))

    def set_keyframe_pose(self, kf_id: int, pose_world: np.ndarray, grow: bool = True) -> int:
        """Update a keyframe's world pose (stored relative to the anchor). With ``grow`` its depth
        is re-inserted at the new pose (new voxels only; nothing is removed). Returns new voxels."""
        kf = self.keyframes[kf_id]
        kf.rel = self.to_submap(pose_world)
        if not grow:
            return 0
        pts_cam = (kf.dirs_cam * kf.depth[kf.valid][:, None]).cpu().numpy()
        cap = self.octree_cfg.max_points_per_frame
        if cap > 0 and pts_cam.shape[0] > cap:
            pts_cam = pts_cam[:: int(np.ceil(pts_cam.shape[0] / cap))]
        return self._grow(pts_cam @ kf.rel[:3, :3].T.astype(np.float32) + kf.rel[:3, 3].astype(np.float32))

    def remove_keyframe(self, kf_id: int) -> None:
        self.keyframes.pop(kf_id, None)

    # ------------------------------------------------------------------ rays
    def default_window(self) -> list[int]:
        """Newest keyframe + (window - 1) earlier keyframes drawn at random."""
        ids = list(self.keyframes)
        if not ids:
            return []
        newest, rest = ids[-1], ids[:-1]
        k = min(len(rest), max(0, self.train_cfg.window - 1))
        pick = list(self._rng.choice(len(rest), size=k, replace=False)) if k else []
        return [rest[i] for i in sorted(pick)] + [newest]

    def sample_rays(self, window_ids: list[int], n_rays: int) -> RayBatch:
        """``n_rays`` pixels uniformly among valid-depth pixels of the window, in the sub-map frame."""
        kfs = [self.keyframes[i] for i in window_ids]
        counts = torch.tensor([k.valid.numel() for k in kfs])
        if int(counts.sum()) == 0:
            raise ValueError(f"keyframes {window_ids} have no valid-depth pixels")
        offs = torch.cumsum(counts, 0) - counts
        pick = torch.randint(0, int(counts.sum()), (n_rays,), generator=self._gen)
        which = torch.searchsorted(torch.cumsum(counts, 0), pick, right=True)
        local = pick - offs[which]
        R = torch.stack([torch.from_numpy(k.rel[:3, :3]).float() for k in kfs]).to(self.device)
        t = torch.stack([torch.from_numpy(k.rel[:3, 3]).float() for k in kfs]).to(self.device)
        dirs = torch.empty(n_rays, 3, device=self.device)
        rgb = torch.empty(n_rays, 3, dtype=torch.uint8, device=self.device)
        depth = torch.empty(n_rays, device=self.device)
        for j, k in enumerate(kfs):
            m = torch.nonzero(which == j).squeeze(1)
            if m.numel() == 0:
                continue
            li = local[m]
            dirs[m] = k.dirs_cam[li]
            pix = k.valid[li]
            rgb[m] = k.rgb[pix]
            depth[m] = k.depth[pix]
        which = which.to(self.device)
        dirs_s = torch.bmm(R[which], dirs[:, :, None]).squeeze(-1)
        return RayBatch(t[which].contiguous(), dirs_s, rgb.float() / 255.0, depth)

    def _trace(self, origins: torch.Tensor, dirs: torch.Tensor, depth: torch.Tensor | None, jitter: bool,
               near: float = 0.01, far: float | None = None) -> PackedSamples:
        n = origins.shape[0]
        far = self.octree.side * 2.0 if far is None else far
        trunc = self.octree_cfg.truncation
        t_near = torch.full((n,), near, device=self.device)
        t_far = torch.full((n,), far, device=self.device)
        if depth is not None and trunc > 0:
            t_near = torch.clamp(depth - trunc, min=near)
            t_far = depth + trunc
        elif depth is not None and self.octree_cfg.train_far_margin > 0:
            t_far = torch.where(depth > 0, depth + self.octree_cfg.train_far_margin, t_far)
        hits = traverse(self.octree, origins, dirs, t_near, t_far)
        return sample_in_voxels(self.octree, hits, origins, dirs, self.octree_cfg.n_points_per_voxel, jitter, self._gen)

    def compile(self, **kwargs) -> None:
        """``torch.compile`` the per-sample decoders (dynamic shapes; first call compiles)."""
        self._decoders_fn = torch.compile(self.decoders, dynamic=True, **kwargs)

    def _autocast(self):
        """bf16 autocast for the decoders when ``precision == 'bf16'`` (outputs are cast back to fp32)."""
        if self.precision == "bf16":
            return torch.autocast(self.device.type, dtype=torch.bfloat16)
        return contextlib.nullcontext()

    def _occupancy(self, z: torch.Tensor) -> torch.Tensor:
        with self._autocast():
            return self.decoders.occupancy(z).float()

    def _color(self, z: torch.Tensor) -> torch.Tensor:
        with self._autocast():
            return self.decoders.color(z).float()

    def _decode(self, samples: PackedSamples) -> tuple[torch.Tensor, torch.Tensor]:
        z = self.features.interpolate(samples.hits.voxel, samples.u)  # (H, K, F)
        return self._decode_z(z.reshape(-1, z.shape[-1]))

    def _decode_z(self, z: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        fn = self._decoders_fn if self._decoders_fn is not None else self.decoders
        with self._autocast():
            occ, rgb = fn(z)
        return occ.float(), rgb.float()

    def _render_samples(self, samples: PackedSamples) -> RayRender:
        occ, rgb = self._decode(samples)
        return render_packed(occ, rgb, samples.t.reshape(-1), samples.sample_ray_id(), samples.hits.n_rays)

    def _render_samples_eval(self, samples: PackedSamples) -> RayRender:
        """No-grad rendering of every traced sample: occupancy for all, colour only where the
        weight matters (:func:`render_packed_lazy_color`)."""
        z = self.features.interpolate(samples.hits.voxel, samples.u)
        z = z.reshape(-1, z.shape[-1])
        occ = self._occupancy(z)
        self.render_work = (self.render_work[0] + occ.numel(), self.render_work[1] + occ.numel())
        return render_packed_lazy_color(occ, lambda idx: self._color(z.index_select(0, idx)),
                                        samples.t.reshape(-1), samples.sample_ray_id(), samples.hits.n_rays)

    def _render_early_stop(self, origins: torch.Tensor, dirs: torch.Tensor, near: float, far: float) -> RayRender:
        """No-grad rendering with early ray termination: the segment ``[near, far]`` is traced in
        windows of doubling length (:func:`traverse_window`: the same hits as one traversal) and
        composited front to back (:class:`EarlyStopAccumulator`); a ray whose transmittance is
        below ``OctreeConfig.render_min_transmittance`` is neither traced nor decoded further.
        ``n_samples`` counts the samples traced (those of stopped rays' later windows are not)."""
        n, k = origins.shape[0], self.octree_cfg.n_points_per_voxel
        accu = EarlyStopAccumulator(n, self.device, self.octree_cfg.render_min_transmittance)
        counts = torch.zeros(n, dtype=torch.long, device=self.device)
        a, b = near, max(near * 2, 0.5)
        while a < far:
            rays = torch.nonzero(accu.active()).squeeze(1)
            if rays.numel() == 0:
                break
            o, d = origins.index_select(0, rays), dirs.index_select(0, rays)
            hits = traverse_window(self.octree, o, d, a, b, near, far)
            a, b = b, b * 2
            if hits.ray_id.numel() == 0:
                continue
            smp = sample_in_voxels(self.octree, hits, o, d, k, False)
            z = self.features.interpolate(hits.voxel, smp.u)
            z = z.reshape(-1, z.shape[-1])
            ray = rays.index_select(0, hits.ray_id).repeat_interleave(k)
            counts.index_add_(0, ray, torch.ones_like(ray))
            accu.add(ray, smp.t.reshape(-1), self._occupancy(z), lambda idx: self._color(z.index_select(0, idx)))
        self.render_work = (self.render_work[0] + int(counts.sum()), self.render_work[1] + accu.decoded)
        return accu.result(counts)

    def _render_samples_train(self, samples: PackedSamples) -> tuple[RayRender, int]:
        """Differentiable rendering for training; returns (render, samples decoded with grad).
        With ``TrainConfig.skip_weight`` > 0 a no-grad pass decodes occupancy for every sample and
        the gradient pass (interpolation + both decoders) runs only on samples whose weight exceeds
        it (:func:`render_packed_skip`); else every sample is decoded with gradient. Skipping pays
        only when few samples are kept (by operation count the pre-pass is about a sixth of a full
        iteration's decoder work): while the last measured kept fraction is above
        ``SKIP_MAX_KEPT`` (a young map, occupancy still ~0.5 everywhere) the full path runs,
        re-measured every ``SKIP_PROBE_EVERY`` iterations."""
        eps = self.train_cfg.skip_weight
        if eps <= 0 or (self._kept_fraction > SKIP_MAX_KEPT and self.n_iters % SKIP_PROBE_EVERY):
            return self._render_samples(samples), samples.n_samples
        hits, k = samples.hits, samples.t.shape[1]
        ray_id, t = samples.sample_ray_id(), samples.t.reshape(-1)
        with torch.no_grad():
            z0 = self.features.interpolate(hits.voxel, samples.u)
            occ0 = self._occupancy(z0.reshape(-1, z0.shape[-1]))
            w0 = exclusive_transmittance(occ0, ray_id, hits.n_rays) * occ0
            keep = torch.nonzero(w0 > eps).squeeze(1)
            self._kept_fraction = keep.numel() / max(1, samples.n_samples)
            hit_of = torch.div(keep, k, rounding_mode="floor")
            hit_keep, local_hit = torch.unique_consecutive(hit_of, return_inverse=True)
            local = local_hit * k + (keep - hit_of * k)
        z = self.features.interpolate(hits.voxel.index_select(0, hit_keep), samples.u.index_select(0, hit_keep))
        occ_k, rgb_k = self._decode_z(z.reshape(-1, z.shape[-1]).index_select(0, local))
        return render_packed_skip(occ0, t, ray_id, hits.n_rays, keep, occ_k, rgb_k), int(keep.numel())

    # ------------------------------------------------------------------ training
    def train_step(self, batch: RayBatch) -> TrainStepStats:
        """One iteration: trace + render + loss + backward + Adam step. Returns stats."""
        opt = self._optimizer()
        samples = self._trace(batch.origins, batch.dirs, batch.depth, jitter=True)
        out, n_grad = self._render_samples_train(samples)
        loss, parts = mapping_loss(out.rgb, out.depth, batch.rgb, batch.depth, self.train_cfg.lambda_color)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        self.n_iters += 1
        n = max(1, batch.origins.shape[0])
        return TrainStepStats(float(loss.detach()), parts["color"], parts["depth"], samples.n_samples / n, n_grad / n)

    def train(self, iters: int, window_ids: list[int] | None = None, n_rays: int | None = None) -> TrainStats:
        """``iters`` iterations on ``n_rays`` (default TrainConfig.rays_per_iter) rays per iteration
        from the window (default :meth:`default_window`)."""
        window = list(window_ids) if window_ids is not None else self.default_window()
        n_rays = n_rays or self.train_cfg.rays_per_iter
        losses, ms, spr, gspr = [], [], [], []
        if not window or iters <= 0:
            return TrainStats(window=tuple(window))
        for _ in range(iters):
            t0 = time.perf_counter()
            st = self.train_step(self.sample_rays(window, n_rays))
            ms.append((time.perf_counter() - t0) * 1e3)
            losses.append(st.loss)
            spr.append(st.samples_per_ray)
            gspr.append(st.grad_samples_per_ray)
        self.loss_log += losses
        self.samples_per_ray_log += spr
        return TrainStats(tuple(losses), tuple(ms), tuple(spr), tuple(gspr), tuple(window))

    # ------------------------------------------------------------------ rendering
    @torch.no_grad()
    def render_rays(self, origins: torch.Tensor, dirs: torch.Tensor, frame: str = "world", near: float = 0.01,
                    far: float | None = None, chunk: int = 4096) -> RayRender:
        """Render rays (N, 3) given in the ``world`` or ``submap`` frame (t is preserved: rigid
        transform). Eval mode (stratum midpoints), chunked over rays (4096 keeps the per-chunk MLP
        activations cache-sized: ~1.4x faster than 16384 on 2 cores); colour is decoded only for
        samples with weight > 1e-6 (:func:`render_packed_lazy_color`). ``weights`` is not kept."""
        origins = origins.to(self.device, torch.float32)
        dirs = dirs.to(self.device, torch.float32)
        if frame == "world":
            Tinv = torch.from_numpy(se3.inv(self._pose)).float().to(self.device)
            origins = origins @ Tinv[:3, :3].T + Tinv[:3, 3]
            dirs = dirs @ Tinv[:3, :3].T
        elif frame != "submap":
            raise ValueError(f"frame must be 'world' or 'submap', got {frame!r}")
        outs = []
        far_ = self.octree.side * 2.0 if far is None else far
        for s in range(0, origins.shape[0], chunk):
            o, d = origins[s:s + chunk], dirs[s:s + chunk]
            if self.octree_cfg.render_min_transmittance > 0:
                outs.append(self._render_early_stop(o, d, near, far_))
            else:
                outs.append(self._render_samples_eval(self._trace(o, d, None, jitter=False, near=near, far=far)))
        if not outs:
            z = torch.zeros(0, device=self.device)
            return RayRender(z, z.reshape(0, 3), z, z, z.long(), z)
        cat = lambda name: torch.cat([getattr(r, name) for r in outs])  # noqa: E731
        return RayRender(cat("depth"), cat("rgb"), cat("acc"), cat("uncertainty"), cat("n_samples"), outs[0].weights)

    def render(self, c2w_world: np.ndarray, K: Intrinsics, stride: int = 1, chunk: int = 4096,
               window: tuple[int, int, int, int] | None = None) -> RenderOutput:
        """Render an (H/stride, W/stride) image from camera-to-world ``c2w_world``. ``window``
        (u0, u1, v0, v1), pixel bounds with u1/v1 exclusive: only those pixels are traced, the rest
        are unobserved (depth 0, sigma^2 = 0.25), exactly what tracing them would give when the
        window contains the projection of the sub-map's occupied box."""
        h, w = len(range(0, K.height, stride)), len(range(0, K.width, stride))
        u0, u1, v0, v1 = window if window is not None else (0, K.width, 0, K.height)
        u0, v0 = -(-max(0, u0) // stride) * stride, -(-max(0, v0) // stride) * stride
        us_ = torch.arange(u0, min(u1, K.width), stride, dtype=torch.float32)
        vs_ = torch.arange(v0, min(v1, K.height), stride, dtype=torch.float32)
        depth, acc = np.zeros((h, w), np.float32), np.zeros((h, w), np.float32)
        rgb, unc = np.zeros((h, w, 3), np.float32), np.full((h, w), EMPTY_VARIANCE, np.float32)
        if len(us_) and len(vs_):
            vs, us = torch.meshgrid(vs_, us_, indexing="ij")
            T = torch.from_numpy(self.to_submap(c2w_world)).float()
            d = _cam_dirs(K, us.reshape(-1), vs.reshape(-1)) @ T[:3, :3].T
            o = T[:3, 3].expand_as(d).contiguous()
            r = self.render_rays(o, d, frame="submap", chunk=chunk)
            hh, ww = vs.shape
            rs, cs = slice(v0 // stride, v0 // stride + hh), slice(u0 // stride, u0 // stride + ww)
            f = lambda x, *s: x.reshape(hh, ww, *s).cpu().numpy().astype(np.float32)  # noqa: E731
            depth[rs, cs], acc[rs, cs] = f(r.depth), f(r.acc)
            rgb[rs, cs], unc[rs, cs] = f(r.rgb.clamp(0, 1), 3), f(r.uncertainty)
        return RenderOutput(depth=depth, rgb=rgb, acc=acc, uncertainty=unc)

    # ------------------------------------------------------------------ queries
    @torch.no_grad()
    def query_voxel_points(self, voxel: torch.Tensor, u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """Occupancy (H, K) and colour (H, K, 3) at local coords u (H, K, 3) of finest voxels."""
        z = self.features.interpolate(voxel, u)
        occ, rgb = self.decoders(z.reshape(-1, z.shape[-1]))
        return occ.reshape(u.shape[:2]), rgb.reshape(*u.shape[:2], 3)

    @torch.no_grad()
    def query_points(self, points_sub: torch.Tensor, eps: float = 1e-5) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """Occupancy (N,), colour (N, 3) and a found mask (N,) at sub-map-frame points; points on
        a face of an occupied voxel use that voxel even if the floor voxel is empty."""
        p = points_sub.to(self.device, torch.float32)
        idx = self.octree.lookup_points(p)
        for k in range(1, 8):
            miss = idx < 0
            if not bool(miss.any()):
                break
            shift = torch.tensor([k & 1, (k >> 1) & 1, (k >> 2) & 1], dtype=torch.float32, device=self.device) * eps
            idx[miss] = self.octree.lookup_points(p[miss] - shift)
        found = idx >= 0
        vi = idx.clamp(min=0)
        vmin = self.octree.voxel_min()[vi]
        u = ((p - vmin) / self.octree.voxel_size).clamp(0, 1)
        occ, rgb = self.query_voxel_points(vi, u[:, None, :])
        return occ[:, 0] * found, rgb[:, 0] * found[:, None], found

    def anchor_covisibility(self, points_world: np.ndarray) -> float:
        """Fraction of world points (N, 3) the anchor keyframe saw (see
        :func:`ngel.mapping.local_map_selection.depth_covisibility`); 0 without keyframes."""
        from ngel.mapping.local_map_selection import depth_covisibility

        if not self.keyframes:
            return 0.0
        kf = self.keyframes[next(iter(self.keyframes))]  # the first keyframe is the anchor
        depth = kf.depth.reshape(kf.K.height, kf.K.width).cpu().numpy()
        return depth_covisibility(np.asarray(points_world, dtype=np.float64), self._pose @ kf.rel, depth, kf.K)

    def occupied_fraction(self, points_world: np.ndarray | torch.Tensor) -> float:
        """Fraction of world points (N, 3) that fall in occupied finest voxels of this sub-map."""
        p = torch.as_tensor(np.asarray(points_world), dtype=torch.float64)
        if p.numel() == 0:
            return 0.0
        Tinv = torch.from_numpy(se3.inv(self._pose))
        ps = (p @ Tinv[:3, :3].T + Tinv[:3, 3]).float()
        return float((self.octree.lookup_points(ps) >= 0).float().mean())

    def extract_mesh(self, world: bool = True, resolution: int = 4) -> Mesh:
        """Marching cubes at o = 0.5 inside occupied voxels (``resolution`` cells per voxel edge);
        vertices in the world frame (``world``) or the sub-map frame."""
        from ngel.mesh import extract_octree_mesh, transform_mesh

        mesh = extract_octree_mesh(self, resolution=resolution)
        return transform_mesh(mesh, self._pose) if world else mesh

    # ------------------------------------------------------------------ accounting
    def memory_breakdown(self) -> dict[str, int]:
        """Bytes: features (table), feature_index (corner codes/rows), decoders, octree (codes +
        child tables), caches (per-voxel corner rows/offsets, decoded coords)."""
        dec = sum(p.numel() * p.element_size() for p in self.decoders.parameters())
        feat = self.features.weight.numel() * self.features.weight.element_size()
        coords = sum(c.numel() * c.element_size() for c in self.octree._coords_cache.values())
        return {"features": int(feat), "feature_index": int(self.features.memory_bytes() - feat), "decoders": int(dec),
                "octree": self.octree.memory_bytes(), "caches": self.features.cache_bytes() + int(coords)}

    def memory_bytes(self) -> int:
        """Exact bytes of the map state: features + decoders + octree/feature index tables (no
        rebuildable caches, no keyframe images)."""
        b = self.memory_breakdown()
        return b["features"] + b["feature_index"] + b["decoders"] + b["octree"]
