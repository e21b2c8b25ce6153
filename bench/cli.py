"""``bench`` command line. Each sub-command lives in ``bench/commands/<name>.py`` and exposes
``register(subparsers)``; this module only wires them together and turns expected errors into one
line on stderr with exit code 2 (never a bare traceback)."""
from __future__ import annotations

import argparse
import importlib
import pkgutil
import sys

import bench.commands
from bench.errors import expected_errors


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="bench", description="NGEL-SLAM benchmarking harness")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for mod in sorted(pkgutil.iter_modules(bench.commands.__path__), key=lambda m: m.name):
        if mod.name.startswith("_"):
            continue
        importlib.import_module(f"bench.commands.{mod.name}").register(sub)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Run the command of ``argv`` (default ``sys.argv[1:]``) -> exit code. Called as the program
    (``argv`` None), the garbage collector runs less often (:func:`_collect_less`)."""
    if argv is None:
        _collect_less()
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        rc = args.func(args)
    except expected_errors() as e:
        print(f"bench {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"bench {args.command}: interrupted", file=sys.stderr)
        _exit_now_if_threads_busy(130)
        return 130
    return int(rc or 0)


GC_THRESHOLDS = (50_000, 20, 10)  # Python's default: (700, 10, 10)


def _collect_less() -> None:
    """The program's collector thresholds (:data:`GC_THRESHOLDS`): a young collection every 50k
    allocations instead of 700. Importing torch, its compiler stack (then still imported by torch.optim's
    first optimiser) and the evaluators allocates ~350k long-lived objects, and at the default each import wave set off
    full collections over all of them: 0.55 s of a small 7-Scenes run (callback-timed, load ~3.5),
    0.1 s with these thresholds. Only the program's own process (not an in-process caller)."""
    import gc

    gc.set_threshold(*GC_THRESHOLDS)


def _exit_now_if_threads_busy(code: int) -> None:
    """After Ctrl-C, a worker thread may still be inside native torch code (the mapper finishing a
    keyframe): letting the interpreter finalise around it aborts the process with "terminate
    called without an active exception" (exit 134). Everything the run wrote is already on disk
    (atomic files, flushed logs), so leave at once with ``code`` instead."""
    import os
    import threading

    if any(t.is_alive() and t.daemon for t in threading.enumerate() if t is not threading.main_thread()):
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(code)


if __name__ == "__main__":
    sys.exit(main())
