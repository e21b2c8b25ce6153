"""``bench regress``: run the metric regression cases of configs/regression.yaml (exit 1 on a regression)."""
from __future__ import annotations

import argparse
from pathlib import Path

from bench.commands._args import out_path


def cmd_regress(args: argparse.Namespace) -> int:
    from bench import regression as rg

    cases = rg.load_cases(args.config)
    results = rg.run_regression(cases, only=args.only, out_root=args.out, quiet=not args.verbose)
    failures = [m for r in results for m in r.failures]
    n = {s: sum(r.status == s for r in results) for s in ("pass", "fail", "error", "skip")}
    print(f"{len(results)} cases: {n['pass']} passed, {n['fail']} regressed, {n['error']} errors, {n['skip']} skipped")
    for m in failures:
        print(f"REGRESSION {m}")
    return 1 if failures else 0


def register(sub) -> None:
    from bench.regression import DEFAULT_CONFIG, DEFAULT_OUT

    p = sub.add_parser("regress", help="metric regression check (CI): run fixed cases, compare with thresholds")
    p.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="cases YAML (default configs/regression.yaml)")
    p.add_argument("--only", action="append", metavar="NAME", help="run only this case (repeatable)")
    p.add_argument("--out", type=out_path, default=DEFAULT_OUT, help="runs go to OUT/<case> (default results/regression)")
    p.add_argument("--verbose", action="store_true", help="show the runs' progress and warnings")
    p.set_defaults(func=cmd_regress)
