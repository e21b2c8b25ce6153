"""argparse value types with stated domains: a bad flag value is refused by argparse with one line
naming the flag (``argument --frames: must be >= 1, got '-3'``) and exit code 2."""
from __future__ import annotations

import argparse
import math
from pathlib import Path
from typing import Callable


def _number(kind: type, lo: float | None = None, hi: float | None = None, lo_open: bool = False,
            hi_open: bool = False) -> Callable[[str], float]:
    parts = ([f"{'>' if lo_open else '>='} {lo:g}"] if lo is not None else []) + \
            ([f"{'<' if hi_open else '<='} {hi:g}"] if hi is not None else [])
    domain = " and ".join(parts) or "finite"

    def parse(text: str):
        try:
            v = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"must be {'an integer' if kind is int else 'a number'}, "
                                             f"got '{text}'") from None
        bad = not math.isfinite(v) or (lo is not None and (v <= lo if lo_open else v < lo)) or \
            (hi is not None and (v >= hi if hi_open else v > hi))
        if bad:
            raise argparse.ArgumentTypeError(f"must be {domain}, got '{text}'")
        return v

    parse.__name__ = f"{kind.__name__} {domain}"
    return parse


positive_int = _number(int, 1)
nonneg_int = _number(int, 0)
positive_float = _number(float, 0, lo_open=True)
nonneg_float = _number(float, 0)


def out_path(text: str) -> Path:
    """An output path; the empty string is refused (``Path("")`` would silently mean the current folder)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("is empty (an empty path would mean the current folder)")
    return Path(text)


def cwd_path(text: str) -> str:
    """A path given on the command line, made absolute against the current folder (a config file's paths
    are relative to the repository root instead: :func:`bench.loaders.common.resolve_path`)."""
    if not text.strip():
        raise argparse.ArgumentTypeError("is empty (an empty path would mean the current folder)")
    return str(Path(text).expanduser().absolute())
