"""``bench data check``: parse a dataset folder and print a JSON summary (exit 2 if malformed).
``bench data stats PATH``: frame statistics of its colour images (``bench.framestats``), JSON.
``bench data fetch KIND [NAME]``: download, verify, unpack and check a dataset (``bench.fetch``)."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from bench.commands._args import positive_int
from bench.loaders.check import check  # noqa: F401 - the library behind `bench data check`


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("data", help="dataset utilities", description=__doc__)
    sub = p.add_subparsers(dest="data_command", required=True, metavar="ACTION")
    c = sub.add_parser("check", help="validate a dataset folder and summarise it as JSON")
    c.add_argument("--dataset", default=None,
                   help="replica|scannet|tum|apartment|7scenes|synthetic (default: detect from the layout)")
    c.add_argument("--path", type=Path, required=True, help="dataset folder (relative to the current directory)")
    c.add_argument("--samples", type=positive_int, default=10, help="frames read for the depth statistics (evenly spaced)")
    c.set_defaults(func=run_check)
    s = sub.add_parser("stats", help="frame statistics (gradient fraction, power-spectrum slope) as JSON")
    s.add_argument("path", type=Path, help="dataset folder")
    s.add_argument("--dataset", default=None, help="dataset kind (default: detect from the layout)")
    s.add_argument("--samples", type=positive_int, default=20, help="frames read (evenly spaced)")
    s.set_defaults(func=run_stats)

    f = sub.add_parser("fetch", help="download, verify (SHA-256), unpack and check a dataset",
                       description="bench data fetch replica | tum SEQ | scannet SCENE | 7scenes SCENE | apartment")
    f.add_argument("dataset", choices=["replica", "tum", "scannet", "7scenes", "apartment"])
    f.add_argument("name", nargs="?", default=None, help="TUM sequence (fr1_desk), ScanNet or 7-Scenes scene")
    f.add_argument("--url", default=None, help="mirror URL (http(s):// or file://) instead of the official source")
    f.add_argument("--out", type=Path, default=None, help="data root (default datasets/data/)")
    f.add_argument("--sha256", default=None, help="expected SHA-256 of the archive (overrides datasets/checksums.sha256)")
    f.add_argument("--quiet", action="store_true", help="no progress output")
    f.set_defaults(func=run_fetch)


def run_check(args: argparse.Namespace) -> int:
    print(json.dumps(check(args.dataset, args.path, args.samples), indent=2))
    return 0


def run_stats(args: argparse.Namespace) -> int:
    from bench.framestats import dataset_stats

    print(json.dumps(dataset_stats(args.path, args.dataset, args.samples).to_json(), indent=2))
    return 0


def run_fetch(args: argparse.Namespace) -> int:
    from bench.fetch import DEFAULT_OUT, fetch

    res = fetch(args.dataset, args.name, args.out or DEFAULT_OUT, url=args.url, sha256=args.sha256, quiet=args.quiet)
    for c in res.checks:
        print(f"data check {c['path']}: {c['kind']}, {c['frames']} frames, {c['image_size'][0]}x{c['image_size'][1]}, "
              f"{c['gt_poses']} GT poses, {c['n_warnings']} warnings")
    print(f"{res.target} (sha256 {res.sha256}, {'verified' if res.verified else 'no checksum known: unverified'})")
    print(f"run it: bench run --dataset {res.checks[0]['kind']} --path {res.sequences[0]} (or --scene with the "
          f"matching configs/ file)")
    return 0
