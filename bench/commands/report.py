"""``bench report RUN_DIR [RUN_DIR ...]``: a self-contained HTML page (inline images, no network),
headline card first; several runs side by side."""
from __future__ import annotations

import argparse
from pathlib import Path

from bench.commands._args import out_path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("report", help="write RUN_DIR/report.html (headline card, trajectory, errors, renders, "
                                      "uncertainty, memory, loops, all metrics); several runs side by side")
    p.add_argument("run_dir", type=Path, nargs="+")
    p.add_argument("--out", type=out_path, default=None,
                   help="HTML file (default RUN_DIR/report.html; with several runs FIRST_RUN/compare.html)")
    p.add_argument("--screenshot", type=out_path, default=None, metavar="PNG",
                   help="also load the page in headless Chromium, save a screenshot and fail on any console message")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from bench import runfolder as rf
    from bench.report import write_report

    for d in args.run_dir:
        rf.require_finished(d)
    path = write_report(args.run_dir, args.out)
    print(path)
    if args.screenshot is not None:
        from bench.browser import check_page
        from bench.errors import BenchError

        res = check_page(path, args.screenshot)
        if res.console:
            raise BenchError(f"{path}: {len(res.console)} console message(s) in Chromium, first: {res.console[0]}")
        print(f"screenshot: {res.screenshot} (Chromium, no console messages)")
    return 0
