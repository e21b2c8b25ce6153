"""``bench table replica|tum|scannet|runtime|ablation-ft``: paper tables from saved run folders only;
``bench table compare --runs RUN ...``: methods side by side, one table per scene."""
from __future__ import annotations

import argparse
from pathlib import Path

from bench.commands._args import out_path


def register(sub: argparse._SubParsersAction) -> None:
    from bench.tables import TABLES

    p = sub.add_parser("table", help="build a paper table (Markdown, CSV, LaTeX) from saved runs + quoted numbers")
    p.add_argument("name", choices=(*TABLES, "compare"))
    p.add_argument("--runs", type=Path, nargs="+", default=[Path("results/runs")],
                   help="folder holding run folders (compare: any number of run folders or such folders)")
    p.add_argument("--out", type=out_path, default=Path("results/tables"), help="output folder")
    p.add_argument("--synthetic", action="store_true", help="use runs on synthetic scenes (dataset.kind=synthetic)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from bench.errors import BenchError
    from bench.tables import build_compare, build_table, dataset_hint, write_table

    if args.name == "compare":
        paths = []
        for t in build_compare(args.runs):
            paths += write_table(t, args.out)
            print(t.to_markdown(), end="")
        print("wrote " + ", ".join(str(p) for p in paths))
        return 0
    if len(args.runs) != 1:
        raise BenchError(f"bench table {args.name}: --runs takes one folder (several only for 'compare')")
    args.runs = args.runs[0]
    t, runs = build_table(args.name, args.runs, synthetic=args.synthetic)
    paths = write_table(t, args.out)
    print(t.to_markdown(), end="")
    if not runs:
        if args.synthetic:
            print(f"bench table {args.name}: no synthetic runs under {args.runs}: run e.g. "
                  f"`bench run --scene synthetic/default --out {args.runs}/synthetic_default` first")
        else:
            print(f"bench table {args.name}: {dataset_hint(args.name)}")
    print("wrote " + ", ".join(str(p) for p in paths))
    return 0
