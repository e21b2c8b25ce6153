"""Progress for long commands (run, sweep, eval, synth, vocab, data fetch): stage, count, rate, ETA.

One bar per stage on stderr (tqdm: ``stage: 40%|####  | 12/30 frame [00:05<00:07, 2.3 frame/s]``),
and one line per stage change. Quiet (nothing printed) with ``--quiet``, with ``NGEL_PROGRESS=0``,
or when stderr is not a terminal (CI logs) unless ``NGEL_PROGRESS=1``.
"""
from __future__ import annotations

import os
import sys


def enabled(quiet: bool = False) -> bool:
    """Whether progress is shown: not ``quiet``; ``NGEL_PROGRESS`` 0/1 forces it; else stderr is a TTY."""
    if quiet:
        return False
    env = os.environ.get("NGEL_PROGRESS", "").strip().lower()
    if env in ("0", "false", "no", "off"):
        return False
    if env in ("1", "true", "yes", "on"):
        return True
    return sys.stderr.isatty()


def bar(total: int | float | None, stage: str, unit: str = "it", quiet: bool = False, initial: int = 0,
        leave: bool = False, unit_scale: bool = False):
    """A tqdm bar for ``stage`` (disabled when progress is off; ``update`` etc. still work)."""
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc=stage, unit=unit, disable=not enabled(quiet), leave=leave,
                unit_scale=unit_scale, dynamic_ncols=True, file=sys.stderr)


def stage(name: str, quiet: bool = False) -> None:
    """One line naming the stage a command enters (when progress is on)."""
    if enabled(quiet):
        print(f"[{name}]", file=sys.stderr, flush=True)


def iterate(items, stage: str, unit: str = "it", quiet: bool = False, total: int | None = None):
    """``items`` wrapped in a bar for ``stage`` (total from ``len(items)`` when it has one)."""
    from tqdm import tqdm

    return tqdm(items, total=total, desc=stage, unit=unit, disable=not enabled(quiet), leave=False,
                dynamic_ncols=True, file=sys.stderr)
