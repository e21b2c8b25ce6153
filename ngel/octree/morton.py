"""3D Morton (Z-order) codes as pure torch ops.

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


def morton_encode(xyz: torch.Tensor) -> torch.Tensor:
    """Integer coordinates (..., 3) in [0, 2**21) -> int64 Morton codes (...)."""
    # axis-major copy: the bit operations on the strided views xyz[..., k] took the slow,
    # multi-threaded strided path (8 ms for 43k corners on 2 threads, 400 ms under load, vs 1.5 ms)
    x, y, z = xyz.long().movedim(-1, 0).contiguous()
    return _spread3(x) | (_spread3(y) << 1) | (_spread3(z) << 2)


def morton_decode(code: torch.Tensor) -> torch.Tensor:
    """int64 Morton codes (...) -> int64 coordinates (..., 3) (x, y, z)."""
    code = code.long()
    return torch.stack([_compact3(code), _compact3(code >> 1), _compact3(code >> 2)], dim=-1)
