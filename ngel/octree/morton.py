"""3D Morton (Z-order) codes as pure torch ops (on the CPU the native kernels of :mod:`ngel.native`
compute the same integers, where the library is available).

Codes are int64 and interleave the bits of non-negative integer coordinates ``(x, y, z)`` as
``... z1 y1 x1 z0 y0 x0`` (x in the lowest bit), 21 bits per axis (coordinates in [0, 2**21)).
With this layout the code of a parent at the next-coarser level is ``code >> 3`` and the child
slot ``code & 7`` has bit 0 = x, bit 1 = y, bit 2 = z.
"""
from __future__ import annotations

import torch

MAX_BITS = 21
MAX_COORD = 1 << MAX_BITS


def _spread3(v: torch.Tensor) -> torch.Tensor:
    """Insert two zero bits between each of the low 21 bits of int64 ``v``."""
    v = v & 0x1FFFFF
    v = (v | (v << 32)) & 0x1F00000000FFFF
    v = (v | (v << 16)) & 0x1F0000FF0000FF
    v = (v | (v << 8)) & 0x100F00F00F00F00F
    v = (v | (v << 4)) & 0x10C30C30C30C30C3
    v = (v | (v << 2)) & 0x1249249249249249
    return v


def _compact3(v: torch.Tensor) -> torch.Tensor:
    """Inverse of :func:`_spread3`: gather every third bit into the low 21 bits."""
    v = v & 0x1249249249249249
    v = (v | (v >> 2)) & 0x10C30C30C30C30C3
    v = (v | (v >> 4)) & 0x100F00F00F00F00F
    v = (v | (v >> 8)) & 0x1F0000FF0000FF
    v = (v | (v >> 16)) & 0x1F00000000FFFF
    v = (v | (v >> 32)) & 0x1FFFFF
    return v


NATIVE_MIN = 1  # fewer codes: the torch ops (the native call ~8 us for 1 to 1000 codes, the torch ops ~140 us)


def _native(t: torch.Tensor, n_codes: int):
    """The native library where it serves ``n_codes`` codes of ``t``'s device (CPU, at least
    ``NATIVE_MIN``: every non-empty call, the small levels of an octree included), else None."""
    if t.device.type != "cpu" or n_codes < NATIVE_MIN:
        return None
    from ngel import native

    return native.lib()


def morton_encode(xyz: torch.Tensor) -> torch.Tensor:
    """Integer coordinates (..., 3) in [0, 2**21) -> int64 Morton codes (...); natively on the CPU
    (``ngel_morton_encode``: the same integers, one pass instead of 33 tensor operations)."""
    xyz = xyz.long()
    lib = _native(xyz, xyz.numel() // 3)
    if lib is not None:
        src = xyz.contiguous()
        out = torch.empty(xyz.shape[:-1], dtype=torch.int64)
        lib.ngel_morton_encode(out.numel(), src.data_ptr(), out.data_ptr())
        return out
    # axis-major copy: the bit operations on the strided views xyz[..., k] took the slow,
    # multi-threaded strided path (8 ms for 43k corners on 2 threads, 400 ms under load, vs 1.5 ms)
    x, y, z = xyz.movedim(-1, 0).contiguous()
    return _spread3(x) | (_spread3(y) << 1) | (_spread3(z) << 2)


def morton_decode(code: torch.Tensor) -> torch.Tensor:
    """int64 Morton codes (...) -> int64 coordinates (..., 3) (x, y, z); natively on the CPU."""
    code = code.long()
    lib = _native(code, code.numel())
    if lib is not None:
        src = code.contiguous()
        out = torch.empty(code.shape + (3,), dtype=torch.int64)
        lib.ngel_morton_decode(src.numel(), src.data_ptr(), out.data_ptr())
        return out
    return torch.stack([_compact3(code), _compact3(code >> 1), _compact3(code >> 2)], dim=-1)
