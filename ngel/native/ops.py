"""Tensor-level API of the native kernels (see :mod:`ngel.native`); every function returns None
when the native library cannot serve the call (unavailable, not CPU float32, unsupported decoder
shape), and the caller then runs its torch implementation.

Frames and units as in :mod:`ngel.render.sampling`: rays, octree and features in the sub-map
frame, metres; directions need not be unit (``t`` is what they imply).
"""
from __future__ import annotations

import ctypes
import weakref
from concurrent.futures import ThreadPoolExecutor

import torch
from torch import nn

from ngel import native
from ngel.octree.features import CornerFeatures
from ngel.octree.octree import Octree, start_level
from ngel.render.volume import EMPTY_VARIANCE, RayRender

MAX_LAYERS = 16
MAX_WIDTH = 128  # kernels.cpp kMaxWidth
MAX_BLOCK = 64  # kernels.cpp kMaxBlock (samples per voxel hit)
MAX_LEVELS = 8  # feature levels (kernels.cpp: corner weights of one sample in a (8 * 8) array)
MIN_SPLIT = 256  # rays (or hits) per thread below which one thread does the work
CHUNKS_PER_THREAD = 16  # render: ray chunks per thread, handed out in order to the first free thread

_P = ctypes.c_void_p


class _TreeArgs(ctypes.Structure):
    _fields_ = [("depth", ctypes.c_int64), ("start_level", ctypes.c_int64), ("n_nodes", _P),
                ("children", _P * 32), ("bmin", _P * 33), ("size", _P)]


class _FeatArgs(ctypes.Structure):
    _fields_ = [("n_levels", ctypes.c_int64), ("dim", ctypes.c_int64), ("weight", _P), ("rows", _P), ("sub", _P)]


class _MlpArgs(ctypes.Structure):
    _fields_ = [("n_layers", ctypes.c_int64), ("dims", _P), ("wt", _P * MAX_LAYERS), ("w", _P * MAX_LAYERS),
                ("b", _P * MAX_LAYERS), ("x_off", ctypes.c_int64), ("ldx", ctypes.c_int64)]


class _Packed:
    """A ctypes argument struct and the tensors its pointers refer to (kept alive together)."""

    def __init__(self, args: ctypes.Structure, keep: list[torch.Tensor]) -> None:
        self.args, self.keep = args, keep

    @property
    def ref(self):
        return ctypes.byref(self.args)


_tree_cache: weakref.WeakKeyDictionary = weakref.WeakKeyDictionary()
_pool: ThreadPoolExecutor | None = None


def _ptr(t: torch.Tensor) -> int:
    return t.data_ptr()


def _cpu_f32(*ts: torch.Tensor) -> bool:
    return all(t.device.type == "cpu" and t.dtype == torch.float32 for t in ts)


def _feat_ok(f: CornerFeatures) -> bool:
    return _cpu_f32(f.weight) and f.feature_dim <= MAX_WIDTH and f.n_levels <= MAX_LEVELS


def _tree(octree: Octree, max_nodes: int) -> _Packed:
    hit = _tree_cache.get(octree)
    if hit is not None and hit[0] == (octree.version, max_nodes):
        return hit[1]
    d = octree.depth
    keep = [torch.tensor([octree.codes[lv].numel() for lv in range(d + 1)], dtype=torch.int64),
            torch.tensor([octree.level_size(lv) for lv in range(d + 1)], dtype=torch.float32)]
    a = _TreeArgs(depth=d, start_level=start_level(octree, max_nodes), n_nodes=_ptr(keep[0]), size=_ptr(keep[1]))
    for lv in range(d + 1):
        bm = octree.box_min(lv).contiguous()
        keep.append(bm)
        a.bmin[lv] = _ptr(bm)
        if lv < d:
            ch = octree.children_flat(lv).contiguous()
            keep.append(ch)
            a.children[lv] = _ptr(ch)
    packed = _Packed(a, keep)
    _tree_cache[octree] = ((octree.version, max_nodes), packed)
    return packed


def _feat(f: CornerFeatures) -> _Packed:
    w = f.weight.detach().contiguous()
    rows, sub = f.voxel_rows.contiguous(), f.voxel_sub.contiguous()
    return _Packed(_FeatArgs(n_levels=f.n_levels, dim=f.feature_dim, weight=_ptr(w), rows=_ptr(rows), sub=_ptr(sub)),
                   [w, rows, sub])


def _mlps(decoders: nn.Module, dim: int) -> tuple[_Packed, _Packed] | None:
    """Kernel arguments of ``decoders.occ`` and ``decoders.col``, each reading its channel slice of
    z (``decoders.occ_channels``: 0 = both read all ``dim`` channels, k: z[:k] / z[k:])."""
    k = int(getattr(decoders, "occ_channels", 0))
    mo = _mlp(decoders.occ, 0, dim)
    mc = _mlp(decoders.col, k, dim) if mo is not None else None
    if mo is None or mc is None:
        return None
    if int(mo.keep[0][0]) != (k or dim) or int(mc.keep[0][0]) != dim - k:
        return None
    return mo, mc


def _mlp(seq: nn.Module, x_off: int = 0, ldx: int = 0) -> _Packed | None:
    """Linear (ReLU Linear)* as kernel arguments (the first layer reads ``x[s * ldx + x_off:]``),
    or None for another structure or width."""
    mods = list(seq.children()) if isinstance(seq, nn.Sequential) else []
    lins: list[nn.Linear] = [m for m in mods[0::2] if isinstance(m, nn.Linear)]
    if not mods or len(lins) != len(mods[0::2]) or len(mods) % 2 == 0 or len(lins) > MAX_LAYERS:
        return None
    if not all(m.bias is not None for m in lins) or not all(isinstance(m, nn.ReLU) for m in mods[1::2]):
        return None
    dims: list[int] = [int(lins[0].in_features)] + [int(m.out_features) for m in lins]
    if max(dims) > MAX_WIDTH or not _cpu_f32(*(m.weight for m in lins)):
        return None
    keep = [torch.tensor(dims, dtype=torch.int64)]
    a = _MlpArgs(n_layers=len(lins), dims=_ptr(keep[0]), x_off=x_off, ldx=ldx or dims[0])
    for i, m in enumerate(lins):
        w = m.weight.detach().contiguous()
        wt = w.t().contiguous()
        b = torch.as_tensor(m.bias).detach().contiguous()
        keep += [w, wt, b]
        a.w[i], a.wt[i], a.b[i] = _ptr(w), _ptr(wt), _ptr(b)
    return _Packed(a, keep)


def _threads() -> int:
    return max(1, torch.get_num_threads())


def _pool_of(workers: int) -> ThreadPoolExecutor:
    """The native thread pool, (re)built with at least ``workers`` threads."""
    global _pool
    if _pool is None or _pool._max_workers < workers:
        _pool = ThreadPoolExecutor(max_workers=workers, thread_name_prefix="ngel-native")
    return _pool


def _run_split(n: int, fn, groups: torch.Tensor | None = None) -> list:
    """fn(lo, hi) over ``_threads()`` contiguous parts of range(n) (ctypes releases the GIL);
    with ``groups`` (n,) non-decreasing, parts end only where the group changes."""
    parts = min(_threads(), max(1, n // MIN_SPLIT))
    if parts <= 1:
        return [fn(0, n)]
    pool = _pool_of(parts)
    bounds = [n * i // parts for i in range(parts + 1)]
    if groups is not None:  # move each inner bound to the start of its group
        inner = torch.searchsorted(groups, groups[torch.tensor(bounds[1:-1])]).tolist()
        bounds = [0, *inner, n]
    futs = [pool.submit(fn, bounds[i], bounds[i + 1]) for i in range(parts) if bounds[i + 1] > bounds[i]]
    return [f.result() for f in futs]


def _run_chunks(n: int, fn, per_thread: int = CHUNKS_PER_THREAD) -> None:
    """fn(lo, hi) over chunks of range(n), ``per_thread`` chunks per thread of ``_threads()``
    (at least ``MIN_SPLIT`` items each), taken in order by whichever pool thread is free: the
    threads finish together where the work per item is uneven (the rays of a view: many miss
    everything, some cross many voxels)."""
    threads = min(_threads(), max(1, n // MIN_SPLIT))
    if threads <= 1:
        fn(0, n)
        return
    pool = _pool_of(threads)
    size = max(MIN_SPLIT, -(-n // (threads * per_thread)))
    for f in [pool.submit(fn, lo, min(n, lo + size)) for lo in range(0, n, size)]:
        f.result()


def traverse(octree: Octree, origins: torch.Tensor, dirs: torch.Tensor, t_near: torch.Tensor, t_far: torch.Tensor,
             start_nodes: int = 64):
    """Native :func:`ngel.render.sampling.traverse_torch` (same hits, same order, same floats):
    returns ``(ray_id, voxel, t_in, t_out)`` or None."""
    lib = native.lib()
    if lib is None or not _cpu_f32(origins, dirs, t_near, t_far) or octree.device.type != "cpu":
        return None
    tree = _tree(octree, start_nodes)
    o, d = origins.contiguous(), dirs.contiguous()
    tn, tf = t_near.contiguous(), t_far.contiguous()

    def part(lo: int, hi: int):
        n = hi - lo
        cap = max(1024, 16 * n)
        while True:
            ray = torch.empty(cap, dtype=torch.int64)
            vox = torch.empty(cap, dtype=torch.int64)
            ti, to = torch.empty(cap), torch.empty(cap)
            h = lib.ngel_traverse(tree.ref, n, _ptr(o) + 12 * lo, _ptr(d) + 12 * lo, _ptr(tn) + 4 * lo,
                                  _ptr(tf) + 4 * lo, cap, _ptr(ray), _ptr(vox), _ptr(ti), _ptr(to))
            if h <= cap:
                return ray[:h] + lo, vox[:h], ti[:h], to[:h]
            cap = int(h)

    outs = _run_split(origins.shape[0], part)
    if len(outs) == 1:
        return outs[0]
    return tuple(torch.cat([p[i] for p in outs]) for i in range(4))


def occupancy(features: CornerFeatures, decoders: nn.Module, voxel: torch.Tensor, u: torch.Tensor,
              hit_ray: torch.Tensor | None = None, min_transmittance: float = 0.0) -> torch.Tensor | None:
    """No-grad occupancy sigmoid(f_occ(z)) (H * K,) of samples at local coordinates ``u``
    (H, K, 3) in finest voxels ``voxel`` (H,), z interpolated as :meth:`CornerFeatures.interpolate`;
    None when not served natively. With ``hit_ray`` (H,) (hits grouped by ray, front to back) and
    ``min_transmittance`` > 0, a ray's hits after the one where its transmittance falls below
    ``min_transmittance`` are not decoded and get occupancy 0 (their weights are below it anyway)."""
    lib = native.lib()
    mlps = _mlps(decoders, features.feature_dim) if lib is not None else None
    if mlps is None or not _cpu_f32(u) or not _feat_ok(features) or u.shape[1] > MAX_BLOCK:
        return None
    mlp = mlps[0]
    feat = _feat(features)
    h, k = u.shape[0], u.shape[1]
    ut = u.transpose(1, 2).contiguous()  # (H, 3, K): free when u is the transposed view sample_in_voxels makes
    vox = voxel.contiguous().long()
    out = torch.empty(h * k)
    stop = hit_ray is not None and min_transmittance > 0
    ray = hit_ray.contiguous().long() if hit_ray is not None and stop else None

    def part(lo: int, hi: int) -> None:
        if ray is None:
            lib.ngel_occupancy(feat.ref, mlp.ref, hi - lo, k, _ptr(vox) + 8 * lo, _ptr(ut) + 12 * k * lo,
                               _ptr(out) + 4 * k * lo)
        else:
            lib.ngel_occupancy_stop(feat.ref, mlp.ref, hi - lo, k, _ptr(vox) + 8 * lo, _ptr(ut) + 12 * k * lo,
                                    _ptr(ray) + 8 * lo, min_transmittance, _ptr(out) + 4 * k * lo)

    with torch.no_grad():
        _run_split(h, part, ray)
    return out


def render(octree: Octree, features: CornerFeatures, decoders: nn.Module, origins: torch.Tensor,
           dirs: torch.Tensor, near: float, far: float, k: int, min_transmittance: float, min_weight: float = 1e-6):
    """Whole-ray no-grad rendering of rays (N, 3) over ``[near, far]``: ``k`` stratum-midpoint
    samples per crossed voxel, occupancy as alpha, colour where the weight exceeds ``min_weight``;
    a ray stops after the voxel where its transmittance falls below ``min_transmittance`` (0:
    never). Returns per-ray ``(depth, rgb (N, 3), acc, var_sum, n_decoded)`` (var_sum: sum of
    o (1 - o) over the decoded samples) or None."""
    lib = native.lib()
    mlps = _mlps(decoders, features.feature_dim) if lib is not None else None
    if mlps is None or not _cpu_f32(origins, dirs) or not _feat_ok(features) or k > MAX_BLOCK or octree.device.type != "cpu":
        return None
    mo, mc = mlps
    tree, feat = _tree(octree, 64), _feat(features)
    o, d = origins.contiguous(), dirs.contiguous()
    n = o.shape[0]
    depth, acc, var, rgb = torch.empty(n), torch.empty(n), torch.empty(n), torch.empty(n, 3)
    nd = torch.empty(n, dtype=torch.int64)
    inv = 1.0 / octree.voxel_size

    def part(lo: int, hi: int) -> None:
        lib.ngel_render(tree.ref, feat.ref, mo.ref, mc.ref, hi - lo, _ptr(o) + 12 * lo, _ptr(d) + 12 * lo, near, far, k,
                        inv, min_transmittance, min_weight, _ptr(depth) + 4 * lo, _ptr(acc) + 4 * lo,
                        _ptr(rgb) + 12 * lo, _ptr(var) + 4 * lo, _ptr(nd) + 8 * lo)

    _run_chunks(n, part)
    return depth, rgb, acc, var, nd


def render_rays(octree: Octree, features: CornerFeatures, decoders: nn.Module, origins: torch.Tensor,
                dirs: torch.Tensor, near: float, far: float, k: int, min_transmittance: float,
                min_weight: float = 1e-6) -> RayRender | None:
    """:func:`render` as a :class:`~ngel.render.volume.RayRender`: sigma^2 is the mean o (1 - o)
    over the samples decoded (0.25 without samples), ``n_samples`` the samples decoded per ray,
    ``weights`` empty. None when not served natively."""
    out = render(octree, features, decoders, origins, dirs, near, far, k, min_transmittance, min_weight)
    if out is None:
        return None
    depth, rgb, acc, var, nd = out
    unc = torch.where(nd > 0, var / nd.clamp(min=1).to(var.dtype), torch.full_like(var, EMPTY_VARIANCE))
    return RayRender(depth, rgb, acc, unc, nd, depth[:0])


def _linears(seq: nn.Module) -> list[nn.Linear]:
    return [m for m in seq.children() if isinstance(m, nn.Linear)]


class _FusedDecode(torch.autograd.Function):
    """(occ (S,), rgb (S, 3)) of samples at (voxel, u) with gradients for the feature table and
    every decoder parameter; the backward recomputes the MLP activations per sample (none stored)."""

    @staticmethod
    def forward(ctx, voxel, u, packs, weight, *params):
        feat, mo, mc = packs
        s = voxel.shape[0]
        occ, rgb, z = torch.empty(s), torch.empty(s, 3), torch.empty(s, feat.args.dim)
        lib = native.lib()
        assert lib is not None

        def part(lo: int, hi: int) -> None:
            lib.ngel_decode_fwd(feat.ref, mo.ref, mc.ref, hi - lo, _ptr(voxel) + 8 * lo, _ptr(u) + 12 * lo,
                                _ptr(occ) + 4 * lo, _ptr(rgb) + 12 * lo, _ptr(z) + 4 * feat.args.dim * lo)

        _run_split(s, part)
        ctx.save_for_backward(voxel, u, z, occ, rgb)
        ctx.packs = packs
        ctx.shapes = [p.shape for p in params]
        ctx.n_rows = weight.shape[0]
        return occ, rgb

    @staticmethod
    def backward(ctx, g_occ, g_rgb):
        voxel, u, z, occ, rgb = ctx.saved_tensors
        feat, mo, mc = ctx.packs
        lib = native.lib()
        assert lib is not None
        s, dim = voxel.shape[0], feat.args.dim
        g_occ = torch.zeros(s) if g_occ is None else g_occ.contiguous()
        g_rgb = torch.zeros(s, 3) if g_rgb is None else g_rgb.contiguous()
        n_o = sum(p.numel() for p in ctx.shapes[:2 * mo.args.n_layers])
        n_c = sum(p.numel() for p in ctx.shapes[2 * mo.args.n_layers:])

        def part(lo: int, hi: int):
            gf, go, gc = torch.zeros(ctx.n_rows, dim), torch.zeros(n_o), torch.zeros(n_c)
            lib.ngel_decode_bwd(feat.ref, mo.ref, mc.ref, hi - lo, _ptr(voxel) + 8 * lo, _ptr(u) + 12 * lo,
                                _ptr(z) + 4 * dim * lo, _ptr(occ) + 4 * lo, _ptr(rgb) + 12 * lo, _ptr(g_occ) + 4 * lo,
                                _ptr(g_rgb) + 12 * lo, _ptr(gf), _ptr(go), _ptr(gc))
            return gf, go, gc

        outs = _run_split(s, part)
        gf, go, gc = (torch.stack([o[i] for o in outs]).sum(0) if len(outs) > 1 else outs[0][i] for i in range(3))
        flat = torch.cat([go, gc])
        grads, off = [], 0
        for shp in ctx.shapes:  # params are (W, b) per layer, in the kernel's flat order
            n = shp.numel()
            grads.append(flat[off:off + n].view(shp))
            off += n
        return (None, None, None, gf, *grads)


def decode_train(features: CornerFeatures, decoders: nn.Module, voxel: torch.Tensor,
                 u: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor] | None:
    """Differentiable (occ (S,), rgb (S, 3)) = decoders(interpolate(voxel (S,), u (S, 3))) with the
    gradients of :meth:`CornerFeatures.interpolate` + both decoders (fused per sample, native);
    None when not served natively."""
    lib = native.lib()
    mlps = _mlps(decoders, features.feature_dim) if lib is not None else None
    if mlps is None or not _cpu_f32(u) or not _feat_ok(features):
        return None
    mo, mc = mlps
    params = [t for m in _linears(decoders.occ) + _linears(decoders.col) for t in (m.weight, m.bias)]
    return _FusedDecode.apply(voxel.contiguous().long(), u.contiguous(), (_feat(features), mo, mc), features.weight,
                              *params)


def _split_bounds(n: int, groups: torch.Tensor) -> list[tuple[int, int]]:
    """The (lo, hi) parts :func:`_run_split` uses for ``n`` items grouped by ``groups``."""
    parts = min(_threads(), max(1, n // MIN_SPLIT))
    if parts <= 1:
        return [(0, n)]
    inner = torch.searchsorted(groups, groups[torch.tensor([n * i // parts for i in range(1, parts)])]).tolist()
    b = [0, *inner, n]
    return [(b[i], b[i + 1]) for i in range(parts) if b[i + 1] > b[i]]


def _run_parts(bounds: list[tuple[int, int]], fn) -> list:
    """fn(lo, hi) for each part, in the native thread pool (ctypes releases the GIL)."""
    if len(bounds) <= 1:
        return [fn(lo, hi) for lo, hi in bounds]
    pool = _pool_of(len(bounds))
    return [f.result() for f in [pool.submit(fn, lo, hi) for lo, hi in bounds]]


_free_kept: list[list[torch.Tensor]] = []  # kept-sample buffers returned by a finished backward
MAX_FREE_KEPT = 4


def _kept_buffers(cap: int, dim: int, ao: int, ac: int) -> list[torch.Tensor]:
    """Buffers of ``ngel_train_fwd``'s kept samples (index, z, both MLPs' hidden activations, o,
    colour, T) for at least ``cap`` samples: a free set of the same widths when one is large enough
    (reused: no page faults for fresh memory every iteration), else new ones (25 % headroom)."""
    for i, kb in enumerate(_free_kept):
        if kb[0].numel() >= cap and kb[1].shape[1] == dim and kb[2].numel() == max(1, kb[0].numel() * ao) \
                and kb[3].numel() == max(1, kb[0].numel() * ac):
            return _free_kept.pop(i)
    if len(_free_kept) >= MAX_FREE_KEPT:
        _free_kept.pop(0)
    cap = max(1024, cap + cap // 4)
    return [torch.empty(cap, dtype=torch.int64), torch.empty(cap, dim), torch.empty(max(1, cap * ao)),
            torch.empty(max(1, cap * ac)), torch.empty(cap), torch.empty(cap, 3), torch.empty(cap)]


def _hidden(mlp: _Packed) -> int:
    """Floats of hidden activations per sample of an MLP (the widths of all but its last layer)."""
    return int(mlp.keep[0][1:-1].sum())


class _FusedTrainRender(torch.autograd.Function):
    """Per-ray (depth, rgb, acc, var_sum, n_kept) of the training render with weight-based sample
    skipping (``ngel_train_fwd``), gradients for the feature table and every decoder parameter
    through the kept samples (``ngel_train_bwd``, from the activations the forward kept)."""

    @staticmethod
    def forward(ctx, hit_ray, voxel, ut, t, eps, n_rays, packs, weight, *params):
        feat, mo, mc = packs
        lib = native.lib()
        assert lib is not None
        h, k = t.shape
        dim, ao, ac = feat.args.dim, _hidden(mo), _hidden(mc)
        occ_all, tr_all = torch.empty(h * k), torch.empty(h * k)
        depth, acc, var, rgb = torch.zeros(n_rays), torch.zeros(n_rays), torch.zeros(n_rays), torch.zeros(n_rays, 3)
        out = [depth, acc, rgb, var]

        def part(lo: int, hi: int):
            kb = _kept_buffers((hi - lo) * k, dim, ao, ac)
            cap = kb[0].numel()
            nk = lib.ngel_train_fwd(feat.ref, mo.ref, mc.ref, hi - lo, k, _ptr(voxel) + 8 * lo, _ptr(ut) + 12 * k * lo,
                                    _ptr(t) + 4 * k * lo, _ptr(hit_ray) + 8 * lo, eps, cap, _ptr(occ_all) + 4 * k * lo,
                                    _ptr(tr_all) + 4 * k * lo, *(_ptr(b) for b in kb), *(_ptr(o) for o in out))
            return lo, hi, int(nk), kb

        parts = _run_parts(_split_bounds(h, hit_ray), part)
        ctx.save_for_backward(hit_ray, voxel, ut, t, occ_all, tr_all)
        ctx.parts, ctx.packs, ctx.n_rows = parts, packs, weight.shape[0]
        ctx.shapes = [p.shape for p in params]
        ctx.mark_non_differentiable(var)
        return depth, rgb, acc, var, torch.tensor(sum(p[2] for p in parts))

    @staticmethod
    def backward(ctx, g_depth, g_rgb, g_acc, _g_var, _g_n):
        hit_ray, voxel, ut, t, occ_all, tr_all = ctx.saved_tensors
        feat, mo, mc = ctx.packs
        lib = native.lib()
        assert lib is not None
        k, dim, n_rays = t.shape[1], feat.args.dim, g_depth.shape[0] if g_depth is not None else g_rgb.shape[0]
        gs = [torch.zeros(n_rays) if g_depth is None else g_depth.contiguous(),
              torch.zeros(n_rays) if g_acc is None else g_acc.contiguous(),
              torch.zeros(n_rays, 3) if g_rgb is None else g_rgb.contiguous()]
        n_o = sum(p.numel() for p in ctx.shapes[:2 * mo.args.n_layers])
        n_c = sum(p.numel() for p in ctx.shapes[2 * mo.args.n_layers:])
        by_lo = {p[0]: p for p in ctx.parts}

        def part(lo: int, hi: int):
            _, _, nk, kb = by_lo[lo]
            gf, go, gc = torch.zeros(ctx.n_rows, dim), torch.zeros(n_o), torch.zeros(n_c)
            lib.ngel_train_bwd(feat.ref, mo.ref, mc.ref, hi - lo, k, _ptr(voxel) + 8 * lo, _ptr(ut) + 12 * k * lo,
                               _ptr(t) + 4 * k * lo, _ptr(hit_ray) + 8 * lo, _ptr(occ_all) + 4 * k * lo,
                               _ptr(tr_all) + 4 * k * lo, kb[0].numel(), nk, *(_ptr(b) for b in kb[:6]),
                               *(_ptr(g) for g in gs), _ptr(gf), _ptr(go), _ptr(gc))
            return gf, go, gc

        outs = _run_parts([(p[0], p[1]) for p in ctx.parts], part)
        for p in ctx.parts:  # the activations are used up: their buffers serve the next forward
            _free_kept.append(p[3])
        ctx.parts = []
        gf, go, gc = (torch.stack([o[i] for o in outs]).sum(0) if len(outs) > 1 else outs[0][i] for i in range(3))
        flat = torch.cat([go, gc])
        grads, off = [], 0
        for shp in ctx.shapes:
            grads.append(flat[off:off + shp.numel()].view(shp))
            off += shp.numel()
        return (None, None, None, None, None, None, None, gf, *grads)


def train_render(features: CornerFeatures, decoders: nn.Module, hit_ray: torch.Tensor, voxel: torch.Tensor,
                 u: torch.Tensor, t: torch.Tensor, n_rays: int, eps: float):
    """Differentiable training render of K samples in each of H ray-grouped voxel hits (``hit_ray``,
    ``voxel`` (H,), local coordinates ``u`` (H, K, 3), depths ``t`` (H, K)) with weight-based sample
    skipping: every sample's occupancy enters transmittance, depth and acc; samples whose weight
    exceeds ``eps`` get colour and gradients (the values of
    :func:`ngel.render.volume.render_packed_skip`; a ray's hits past the one where its
    transmittance falls below ``eps`` are not decoded: occupancy 0). ``eps`` <= 0: every sample is
    kept and decoded (the full render). Returns per-ray ``(depth, rgb (R, 3), acc, var_sum,
    n_kept)`` (var_sum: sum o (1 - o), not differentiable; n_kept: a 0-d int64 tensor) or None."""
    lib = native.lib()
    mlps = _mlps(decoders, features.feature_dim) if lib is not None else None
    if mlps is None or not _cpu_f32(u, t) or not _feat_ok(features) or u.shape[1] > MAX_BLOCK:
        return None
    mo, mc = mlps
    params = [p for m in _linears(decoders.occ) + _linears(decoders.col) for p in (m.weight, m.bias)]
    ut = u.transpose(1, 2).contiguous()
    return _FusedTrainRender.apply(hit_ray.contiguous().long(), voxel.contiguous().long(), ut, t.contiguous(), float(eps),
                                   int(n_rays), (_feat(features), mo, mc), features.weight, *params)
