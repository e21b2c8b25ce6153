"""``bench eval RUN_DIR``: evaluate a run folder, write ``RUN_DIR/eval.json`` and print it."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from bench.commands._args import positive_int


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("eval", help="evaluate a run folder (ATE, renders, mesh, latency) -> eval.json")
    p.add_argument("run_dir", type=Path)
    p.add_argument("--no-lpips", action="store_true", help="skip LPIPS")
    p.add_argument("--mesh-samples", type=positive_int, default=None, help="surface samples per mesh (default config / 200000)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from bench import runfolder as rf
    from bench.eval.evaluate import evaluate_run

    rf.require_finished(args.run_dir)  # never evaluate (or write eval.json into) what is not a finished run
    res = evaluate_run(args.run_dir, with_lpips=False if args.no_lpips else None, mesh_samples=args.mesh_samples)
    print(json.dumps(res, indent=2, sort_keys=True))
    return 0
