"""Native (C++) kernels for the octree sub-map, with the pure-torch code as fallback and reference.

The sources (``traverse.cpp``, ``kernels.cpp``) are compiled with the system ``g++`` into a shared
library cached under ``$NGEL_CACHE/native/`` (keyed by a hash of the sources, flags and compiler),
at ``make setup`` (``python -m ngel.native``) or on first use, and called through ``ctypes`` (which
releases the GIL: rays are split over ``torch.get_num_threads()`` Python threads). When the
compiler is missing or the build fails, :func:`lib` returns None once with a warning and every
caller uses the torch implementation; ``NGEL_NATIVE=0`` forces that. Only CPU float32 tensors are
handled natively.

Kernels (float32, metres, sub-map frame; see :mod:`ngel.native.ops` for the tensor-level API):
``ngel_traverse`` (the hits of :func:`ngel.render.sampling.traverse_torch`, bit-identical),
``ngel_occupancy`` (trilinear multi-level interpolation + occupancy MLP per sample, no grad),
``ngel_render`` (whole-ray rendering with early termination, no grad), ``ngel_decode_fwd/bwd``
(interpolation + both MLPs per sample, with gradients) and ``ngel_train_fwd/bwd`` (the whole
training render with weight-based sample skipping, forward and backward, fused per ray) and
``ngel_morton_encode/decode`` (the codes of :mod:`ngel.octree.morton`, integer-exact).
"""
from __future__ import annotations

import ctypes
import hashlib
import os
import shutil
import subprocess
import sys
import tempfile
import warnings
from pathlib import Path

HERE = Path(__file__).resolve().parent
SOURCES = ("traverse.cpp", "kernels.cpp")
HEADERS = ("native.h",)
BASE_FLAGS = ["-O3", "-std=c++17", "-fPIC", "-march=native"]
# traversal: no FMA contraction, so its slab arithmetic matches the torch reference bit for bit
FILE_FLAGS = {"traverse.cpp": ["-ffp-contract=off"]}
ABI_VERSION = 3

_lib: ctypes.CDLL | None = None
_tried = False


def cache_dir() -> Path:
    base = os.environ.get("NGEL_CACHE") or str(HERE.parent.parent / ".cache")
    return Path(base) / "native"


def _compiler() -> str | None:
    return os.environ.get("CXX") or shutil.which("g++") or shutil.which("c++")


def _key(cxx: str) -> str:
    h = hashlib.sha256()
    for name in SOURCES + HEADERS:
        h.update((HERE / name).read_bytes())
    h.update(repr((BASE_FLAGS, FILE_FLAGS, ABI_VERSION)).encode())
    try:
        h.update(subprocess.run([cxx, "--version"], capture_output=True, text=True, timeout=30).stdout.encode())
    except (OSError, subprocess.SubprocessError):
        pass
    return h.hexdigest()[:16]


def build() -> Path:
    """Compile the library into the cache (no-op when present). Raises RuntimeError on failure."""
    cxx = _compiler()
    if cxx is None:
        raise RuntimeError("no C++ compiler (g++) found")
    out = cache_dir() / f"libngel_native_{_key(cxx)}.so"
    if out.exists():
        return out
    out.parent.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=out.parent) as tmp:
        objs = []
        for name in SOURCES:
            obj = Path(tmp) / (name + ".o")
            cmd = [cxx, *BASE_FLAGS, *FILE_FLAGS.get(name, []), "-c", str(HERE / name), "-o", str(obj)]
            r = subprocess.run(cmd, capture_output=True, text=True)
            if r.returncode != 0:
                raise RuntimeError(f"{' '.join(cmd)} failed: {r.stderr.strip()[-2000:]}")
            objs.append(str(obj))
        so = Path(tmp) / out.name
        r = subprocess.run([cxx, "-shared", *objs, "-o", str(so)], capture_output=True, text=True)
        if r.returncode != 0:
            raise RuntimeError(f"linking {out.name} failed: {r.stderr.strip()[-2000:]}")
        os.replace(so, out)  # atomic: concurrent builders end with one complete file
    return out


def lib() -> ctypes.CDLL | None:
    """The loaded library, or None (disabled by ``NGEL_NATIVE=0``, or the build failed: warned once)."""
    global _lib, _tried
    if _tried:
        return _lib
    _tried = True
    if os.environ.get("NGEL_NATIVE", "1") == "0":
        return None
    try:
        cdll = ctypes.CDLL(str(build()))
        if cdll.ngel_abi_version() != ABI_VERSION:
            raise RuntimeError("stale library (ABI version)")
        _declare(cdll)
        _lib = cdll
    except (RuntimeError, OSError) as e:
        warnings.warn(f"ngel.native unavailable, using the torch implementation: {e}", RuntimeWarning, stacklevel=2)
        _lib = None
    return _lib


def available() -> bool:
    return lib() is not None


def _declare(cdll: ctypes.CDLL) -> None:
    vp, i64, f32 = ctypes.c_void_p, ctypes.c_int64, ctypes.c_float
    cdll.ngel_traverse.restype = i64
    cdll.ngel_traverse.argtypes = [vp, i64, vp, vp, vp, vp, i64, vp, vp, vp, vp]
    cdll.ngel_occupancy.restype = None
    cdll.ngel_occupancy.argtypes = [vp, vp, i64, i64, vp, vp, vp]
    cdll.ngel_occupancy_stop.restype = None
    cdll.ngel_occupancy_stop.argtypes = [vp, vp, i64, i64, vp, vp, vp, f32, vp]
    cdll.ngel_render.restype = None
    cdll.ngel_render.argtypes = [vp, vp, vp, vp, i64, vp, vp, f32, f32, i64, f32, f32, f32, vp, vp, vp, vp, vp]
    cdll.ngel_decode_fwd.restype = None
    cdll.ngel_decode_fwd.argtypes = [vp, vp, vp, i64, vp, vp, vp, vp, vp]
    cdll.ngel_decode_bwd.restype = None
    cdll.ngel_decode_bwd.argtypes = [vp, vp, vp, i64, vp, vp, vp, vp, vp, vp, vp, vp, vp, vp]
    cdll.ngel_train_fwd.restype = i64
    cdll.ngel_train_fwd.argtypes = [vp, vp, vp, i64, i64, vp, vp, vp, vp, f32, i64] + [vp] * 13
    cdll.ngel_train_bwd.restype = None
    cdll.ngel_train_bwd.argtypes = [vp, vp, vp, i64, i64, vp, vp, vp, vp, vp, vp, i64, i64] + [vp] * 12
    cdll.ngel_set_reference.restype = None
    cdll.ngel_set_reference.argtypes = [i64]
    cdll.ngel_sigmoid.restype = None
    cdll.ngel_sigmoid.argtypes = [i64, vp, vp]
    for name in ("ngel_morton_encode", "ngel_morton_decode"):
        getattr(cdll, name).restype = None
        getattr(cdll, name).argtypes = [i64, vp, vp]


def main() -> int:
    """``python -m ngel.native`` (run by ``make setup``): build the library; a failure is reported on
    stderr, not fatal (exit 0: the torch implementation is used)."""
    try:
        print(f"ngel.native: {build()}")
    except RuntimeError as e:
        print(f"ngel.native: build failed, the torch implementation will be used ({e})", file=sys.stderr)
    return 0
