"""``bench figure uncertainty|lms-memory|loop-closure|mesh|quality-curve RUN_DIR [RUN_DIR ...]``: a figure as PNG."""
from __future__ import annotations

import argparse
from pathlib import Path

from bench.commands._args import out_path

KINDS = ("uncertainty", "lms-memory", "loop-closure", "mesh", "quality-curve")


def cmd_figure(args: argparse.Namespace) -> int:
    from bench import runfolder as rf
    from bench.errors import BenchError
    from bench.figures import make_figure

    for d in args.runs:  # a killed, failed or corrupt run is never drawn as if it were a result
        rf.require_finished(d)
    labels = {}
    for item in args.label:
        key, sep, name = item.rpartition("=")
        if not sep or not key:
            raise BenchError(f"--label {item!r}: expected SERIES=NAME")
        labels[key] = name
    res = make_figure(args.kind, args.runs, args.out, protocol=args.protocol, pose=args.pose, loop=args.loop,
                      labels=labels)
    for line in res.lines:
        print(line)
    print(f"figure: {res.path}")
    return 0


def register(sub) -> None:
    p = sub.add_parser("figure", help="paper figures from run folders (uncertainty, LMS memory, loop closure, mesh, quality curve)")
    p.add_argument("kind", choices=KINDS)
    p.add_argument("runs", nargs="+", type=Path, metavar="RUN_DIR",
                   help="run folder (lms-memory: the run with LMS, then the no-lms run)")
    p.add_argument("--out", type=out_path, help="PNG path (default RUN_DIR/figures/<kind>.png)")
    p.add_argument("--protocol", help="uncertainty: render protocol (default every<k>, else the first)")
    p.add_argument("--pose", choices=["gt", "est"], help="uncertainty: renders at GT or estimated poses (default gt)")
    p.add_argument("--loop", help="loop-closure: frame of the loop event (default the last)")
    p.add_argument("--label", action="append", default=[], metavar="SERIES=NAME",
                   help="quality-curve: legend name of a series (its metrics.json curve_code)")
    p.set_defaults(func=cmd_figure)
