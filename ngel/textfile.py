"""Read a metadata text file (config, pose list, trajectory, association list, calibration).

Metadata files must be UTF-8 (plain ASCII is UTF-8; a UTF-8 byte-order mark is accepted). Random
bytes, another encoding (UTF-16, Latin-1), a folder, a missing file or one without read
permission raise ``TextFileError`` with one line naming the file and the problem, never a
``UnicodeDecodeError`` / ``PermissionError`` traceback.
"""
from __future__ import annotations

import os
from pathlib import Path


class TextFileError(ValueError):
    """A metadata file cannot be read as text; the message is one line naming the file."""


def read_text(path: str | os.PathLike, what: str = "text file") -> str:
    """Contents of ``path`` decoded as UTF-8 (``what`` names the file's role in messages)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except FileNotFoundError:
        raise TextFileError(f"{p}: {what} not found") from None
    except IsADirectoryError:
        raise TextFileError(f"{p}: is a folder, expected a {what}") from None
    except PermissionError:
        raise TextFileError(f"{p}: no read permission ({what})") from None
    except OSError as e:
        raise TextFileError(f"{p}: cannot read {what} ({e.strerror or e})") from None
    if data[:2] in (b"\xff\xfe", b"\xfe\xff"):
        raise TextFileError(f"{p}: {what} is UTF-16; save it as UTF-8")
    try:
        text = data.decode("utf-8-sig")
    except UnicodeDecodeError as e:
        raise TextFileError(f"{p}: {what} is not UTF-8 text (byte 0x{data[e.start]:02x} at offset {e.start})") from None
    if "\x00" in text:
        raise TextFileError(f"{p}: {what} is not text (NUL byte at offset {text.index(chr(0))})")
    return text
