"""Atomic, incremental file output for run folders.

Every whole-file write goes to a temporary file in the same folder and is renamed into place, so a
crash (or ``kill -9``) never leaves a half-written result. Logs are appended line by line and
flushed.
"""
from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path
from typing import Any, Callable

import numpy as np


_UMASK = os.umask(0)
os.umask(_UMASK)


class OutputError(OSError):
    """Writing a result failed (disk full, permissions); the previous file, if any, is intact."""


def check_out_path(path: str | Path, folder: bool, what: str = "output") -> Path:
    """Refuse an output path that cannot be one: the empty string (it would mean the current
    folder), a path below an existing file, a file where a folder is wanted or a folder where a
    file is wanted. OutputError with one line naming the path; nothing is created."""
    if str(path).strip() == "":
        raise OutputError(f"{what} path is empty (give a {'folder' if folder else 'file'} name)")
    p = Path(path)
    if not folder and p.name in ("", ".", ".."):
        raise OutputError(f"{p}: {what} must be a file name, not a folder")
    for parent in p.absolute().parents:
        if parent.exists():
            if not parent.is_dir():
                raise OutputError(f"{p}: {parent} is a file, not a folder ({what})")
            break
    if p.exists() and p.is_dir() != folder:
        raise OutputError(f"{p}: {what} is an existing {'folder' if p.is_dir() else 'file'}, "
                          f"expected a {'folder' if folder else 'file'}")
    return p


def _atomic(path: str | Path, write: Callable[[Path], None]) -> Path:
    path = check_out_path(path, folder=False)
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"{path}: could not create its folder ({e.strerror or e})") from None
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    os.close(fd)
    os.chmod(tmp, 0o666 & ~_UMASK)  # mkstemp creates 0600; results are ordinary files
    tmp_p = Path(tmp)
    try:
        write(tmp_p)
        with open(tmp_p, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp_p, path)
    except OSError as e:
        tmp_p.unlink(missing_ok=True)
        raise OutputError(f"{path}: could not write ({e.strerror or e})") from None
    except BaseException:
        tmp_p.unlink(missing_ok=True)
        raise
    return path


def write_text(path: str | Path, text: str) -> Path:
    return _atomic(path, lambda p: p.write_text(text))


def write_bytes(path: str | Path, data: bytes) -> Path:
    return _atomic(path, lambda p: p.write_bytes(data))


def _json_default(o: Any) -> Any:
    if isinstance(o, (np.integer,)):
        return int(o)
    if isinstance(o, (np.floating,)):
        return float(o)
    if isinstance(o, np.ndarray):
        return o.tolist()
    if isinstance(o, Path):
        return str(o)
    raise TypeError(f"not JSON serialisable: {type(o).__name__}")


def write_json(path: str | Path, obj: Any) -> Path:
    return write_text(path, json.dumps(obj, indent=2, sort_keys=True, default=_json_default) + "\n")


def write_npy(path: str | Path, arr: np.ndarray) -> Path:
    def w(p: Path) -> None:
        with open(p, "wb") as f:
            np.save(f, arr)
    return _atomic(path, w)


def write_image(path: str | Path, img: np.ndarray) -> Path:
    """PNG/JPG via OpenCV. ``img``: uint8 RGB (H, W, 3), uint8/uint16 grey (H, W)."""
    import cv2

    path = Path(path)
    arr = img[..., ::-1] if img.ndim == 3 else img
    ok, buf = cv2.imencode(path.suffix or ".png", np.ascontiguousarray(arr))
    if not ok:
        raise OutputError(f"{path}: image encoding failed")
    return write_bytes(path, buf.tobytes())


class AppendLog:
    """Line-oriented log (CSV, TUM trajectory, text) appended and flushed per line."""

    def __init__(self, path: str | Path, header: str | None = None) -> None:
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        new = not self.path.exists() or self.path.stat().st_size == 0
        self._f = open(self.path, "a", buffering=1)
        if new and header is not None:
            self.write(header)

    def write(self, line: str) -> None:
        self._f.write(line.rstrip("\n") + "\n")
        self._f.flush()

    def close(self) -> None:
        if not self._f.closed:
            self._f.close()

    def __enter__(self) -> "AppendLog":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
