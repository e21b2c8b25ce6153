"""ScanNet ``.sens`` files (what ScanNet's ``download-scannet.py`` gives per scene) -> the NICE-SLAM
``frames/`` layout the ScanNet loader reads.

The format, as ScanNet's ``SensorData`` reader defines it (little-endian): ``uint32`` version (4),
``uint64`` length + sensor name, four 4x4 ``float32`` matrices (colour intrinsics, colour extrinsics,
depth intrinsics, depth extrinsics), ``int32`` colour and depth compression types, ``uint32`` colour
width, height, depth width, height, ``float32`` depth shift (1000: millimetres), ``uint64`` frame
count; per frame a 4x4 ``float32`` camera-to-world pose, ``uint64`` colour and depth timestamps,
``uint64`` colour and depth byte counts, then the colour bytes (JPEG) and the depth bytes
(zlib-compressed ``uint16``). Written: ``frames/color/<i>.jpg`` (the JPEG bytes as stored),
``frames/depth/<i>.png`` (16-bit, the stored units), ``frames/pose/<i>.txt`` (4x4; ``-inf`` rows kept:
the loader reads them as "no pose"), ``frames/intrinsic/intrinsic_{color,depth}.txt``.
"""
from __future__ import annotations

import struct
import zlib
from pathlib import Path

import numpy as np

from bench.errors import BenchError

COMPRESSION_JPEG = 2
COMPRESSION_ZLIB_USHORT = 1


class _Reader:
    def __init__(self, path: Path) -> None:
        self.path, self.f = path, open(path, "rb")

    def read(self, n: int) -> bytes:
        b = self.f.read(n)
        if len(b) != n:
            raise BenchError(f"{self.path}: truncated .sens file (wanted {n} bytes at offset {self.f.tell() - len(b)})")
        return b

    def unpack(self, fmt: str):
        return struct.unpack("<" + fmt, self.read(struct.calcsize("<" + fmt)))


def _mat_txt(M: np.ndarray) -> str:
    return "\n".join(" ".join(f"{x:.9g}" for x in row) for row in M) + "\n"


def export_sens(sens: str | Path, out: str | Path) -> int:
    """Write ``out/frames/...`` from ``sens``; returns the number of frames. BenchError on a malformed file."""
    import cv2

    sens, out = Path(sens), Path(out)
    r = _Reader(sens)
    try:
        (version,) = r.unpack("I")
        if version != 4:
            raise BenchError(f"{sens}: .sens version {version}, expected 4")
        (n,) = r.unpack("Q")
        r.read(n)  # sensor name
        mats = [np.array(r.unpack("16f"), np.float64).reshape(4, 4) for _ in range(4)]
        c_comp, d_comp = r.unpack("ii")
        _cw, _ch, dw, dh = r.unpack("IIII")
        (_shift,) = r.unpack("f")
        (frames,) = r.unpack("Q")
        if c_comp != COMPRESSION_JPEG or d_comp != COMPRESSION_ZLIB_USHORT:
            raise BenchError(f"{sens}: compression colour {c_comp} / depth {d_comp}; only JPEG (2) / zlib uint16 (1) "
                             f"are supported (ScanNet v2 files use these)")
        base = out / "frames"
        for sub in ("color", "depth", "pose", "intrinsic"):
            (base / sub).mkdir(parents=True, exist_ok=True)
        (base / "intrinsic" / "intrinsic_color.txt").write_text(_mat_txt(mats[0]))
        (base / "intrinsic" / "intrinsic_depth.txt").write_text(_mat_txt(mats[2]))
        for i in range(frames):
            pose = np.array(r.unpack("16f"), np.float64).reshape(4, 4)
            r.unpack("QQ")
            c_size, d_size = r.unpack("QQ")
            color, depth = r.read(c_size), r.read(d_size)
            try:
                d = np.frombuffer(zlib.decompress(depth), np.uint16)
            except zlib.error as e:
                raise BenchError(f"{sens}: frame {i}: corrupt depth ({e})") from None
            if d.size != dw * dh:
                raise BenchError(f"{sens}: frame {i}: depth has {d.size} values, expected {dw}x{dh}")
            ok, png = cv2.imencode(".png", d.reshape(dh, dw))
            if not ok:
                raise BenchError(f"{sens}: frame {i}: depth PNG encoding failed")
            (base / "color" / f"{i}.jpg").write_bytes(color)
            (base / "depth" / f"{i}.png").write_bytes(png.tobytes())
            (base / "pose" / f"{i}.txt").write_text(_mat_txt(pose))
    finally:
        r.f.close()
    return int(frames)


def write_sens(path: str | Path, colors_jpeg: list[bytes], depths_u16: list[np.ndarray], poses: list[np.ndarray],
               K_color: np.ndarray, K_depth: np.ndarray, color_size: tuple[int, int]) -> Path:
    """The inverse of export_sens (test fixtures): a version-4 ``.sens`` file."""
    path = Path(path)
    dh, dw = depths_u16[0].shape

    def m(M: np.ndarray) -> bytes:
        return struct.pack("<16f", *np.asarray(M, np.float32).reshape(-1))

    parts = [struct.pack("<I", 4), struct.pack("<Q", 9), b"StructureSensor"[:9], m(K_color), m(np.eye(4)), m(K_depth),
             m(np.eye(4)), struct.pack("<ii", COMPRESSION_JPEG, COMPRESSION_ZLIB_USHORT),
             struct.pack("<IIII", color_size[0], color_size[1], dw, dh), struct.pack("<f", 1000.0),
             struct.pack("<Q", len(poses))]
    for i, (c, d, T) in enumerate(zip(colors_jpeg, depths_u16, poses)):
        z = zlib.compress(np.ascontiguousarray(d, np.uint16).tobytes())
        parts += [m(T), struct.pack("<QQ", i, i), struct.pack("<QQ", len(c), len(z)), c, z]
    path.write_bytes(b"".join(parts))
    return path
