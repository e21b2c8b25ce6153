"""``bench report RUN_DIR``: a self-contained HTML page (inline images) for one run folder."""
from __future__ import annotations

import argparse
from pathlib import Path

from bench.commands._args import out_path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="write RUN_DIR/report.html (metrics, trajectory, renders, latency, memory)")
    p.add_argument("run_dir", type=Path)
    p.add_argument("--out", type=out_path, default=None, help="HTML file (default RUN_DIR/report.html)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from bench import runfolder as rf
    from bench.report import write_report

    rf.require_finished(args.run_dir)
    print(write_report(args.run_dir, args.out))
    return 0
