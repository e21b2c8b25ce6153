"""Protection of a run's output folder (``bench run --out``), around one run.

``guard_run_folder(out, overwrite=..., resume=...)`` is a context manager:

* refuses an output path that cannot be a folder (empty, an existing file, below a file);
* refuses a folder that already holds a run unless ``overwrite`` (or ``resume``: continue it), and
  any other non-empty folder always (it is not ours to replace);
* takes an exclusive lock (``fcntl.flock`` on ``OUT/.lock``, removed at the end) for the whole
  run, so a second run (or resume) into the same folder is refused instead of interleaving logs;
  the kernel drops the lock when the process ends, even on ``kill -9`` (a stale ``.lock`` file
  left then is harmless);
* with ``overwrite``: moves the old run's files into ``OUT/.replaced/`` before the new run starts
  (so none of them can be mistaken for the new run's), deletes them when the new run has finished,
  and on any failure (an error, Ctrl-C, a full disk) removes the new run's files and moves the old
  ones back. After ``kill -9`` the old files are still in ``OUT/.replaced/``; the next
  ``--overwrite`` run keeps them there until it finishes.

Everything stays inside ``OUT``: nothing is written next to it.

``check_collection_folder(out, own_files, what)`` is the check for commands that write several run
folders and a summary into one folder (``bench sweep``, ``bench stress``), before any of them runs.
"""
from __future__ import annotations

import contextlib
import fcntl
import os
import shutil
from pathlib import Path
from typing import Iterator

from bench.io import OutputError, check_out_path
from bench.runfolder import CHECKPOINT, CONFIG, LOCK, REPLACED, SUMMARY, run_status

_OURS = (LOCK, REPLACED)


def _entries(d: Path) -> list[Path]:
    return sorted(p for p in d.iterdir() if p.name not in _OURS)


def _is_run_folder(d: Path) -> bool:
    return any((d / n).exists() for n in (CONFIG, SUMMARY, CHECKPOINT))


def check_collection_folder(out: str | Path, own_files: tuple[str, ...], what: str) -> tuple[Path, bool]:
    """``(out, holds_earlier)``: ``out`` checked as the folder of a ``what`` (e.g. "stress sweep") that
    writes ``own_files`` and run folders into it. OutputError (one line) for a path that cannot be a
    folder and for a non-empty folder holding anything else (it is not ours to write into);
    ``holds_earlier``: it holds such files or folders already (an earlier, possibly interrupted one).
    A run folder here is one with a run's files or a sweep cell's ``cell.json`` / ``error.txt``, or an
    empty folder (a cell killed before it wrote anything)."""
    out = check_out_path(out, folder=True, what="--out")
    entries = [p for p in out.iterdir() if not p.name.startswith(".")] if out.is_dir() else []

    def ours(p: Path) -> bool:
        return p.name in own_files or (p.is_dir() and (_is_run_folder(p) or not any(p.iterdir()) or any(
            (p / n).exists() for n in ("cell.json", "error.txt"))))

    other = [p.name for p in entries if not ours(p)]
    if other:
        raise OutputError(f"{out}: non-empty folder that is not a {what}'s (holds {other[0]}); "
                          "not writing into it (choose a new or empty --out)")
    return out, bool(entries)


def _lock(out: Path):
    f = open(out / LOCK, "a+")
    try:
        fcntl.flock(f.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
    except BlockingIOError:
        f.seek(0)
        holder = f.read().strip() or "?"
        f.close()
        raise OutputError(f"{out}: another bench run (pid {holder}) is writing this folder; "
                          f"wait for it or choose another --out") from None
    f.seek(0)
    f.truncate()
    f.write(f"{os.getpid()}\n")
    f.flush()
    return f


def _remove(p: Path) -> None:
    if p.is_dir() and not p.is_symlink():
        shutil.rmtree(p)
    else:
        p.unlink(missing_ok=True)


@contextlib.contextmanager
def guard_run_folder(out: str | Path, overwrite: bool = False, resume: bool = False) -> Iterator[Path]:
    """See the module docstring. Yields ``out`` (a Path) with the lock held."""
    out = check_out_path(out, folder=True, what="--out")
    replacing = False
    if out.is_dir() and _entries(out):
        if resume:
            if not _is_run_folder(out):
                raise OutputError(f"{out}: not a run folder (no {CONFIG}); nothing to resume")
        elif not _is_run_folder(out):
            raise OutputError(f"{out}: non-empty folder that is not a run folder; not writing into it "
                              f"(choose a new or empty --out)")
        elif not overwrite:
            status = run_status(out) or "unknown"
            label = {"running": "unfinished: killed or still running"}.get(status, status)
            hint = f" (or --resume {out})" if (out / CHECKPOINT).is_file() and status == "running" else ""
            raise OutputError(f"{out}: already holds a run ({label}); pass --overwrite to replace it{hint}")
        else:
            replacing = True
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise OutputError(f"{out}: could not create the run folder ({e.strerror or e})") from None
    lock = _lock(out)
    try:
        if replacing:
            keep = out / REPLACED
            if keep.is_dir():  # an earlier --overwrite run was killed: keep the older, finished files
                for p in _entries(out):
                    _remove(p)
            else:
                keep.mkdir()
                for p in _entries(out):
                    os.replace(p, keep / p.name)
        try:
            yield out
        except BaseException:
            if replacing:
                for p in _entries(out):
                    _remove(p)
                for p in sorted((out / REPLACED).iterdir()):
                    os.replace(p, out / p.name)
                (out / REPLACED).rmdir()
            raise
        if (out / REPLACED).is_dir():
            shutil.rmtree(out / REPLACED)
    finally:
        (out / LOCK).unlink(missing_ok=True)  # while still held: a waiting run opens a fresh file
        lock.close()
