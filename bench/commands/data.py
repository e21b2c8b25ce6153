"""``bench data check``: parse a dataset folder and print a JSON summary (exit 2 if malformed)."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

import numpy as np

MAX_WARNINGS = 20


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("data", help="dataset utilities", description=__doc__)
    sub = p.add_subparsers(dest="data_command", required=True, metavar="ACTION")
    c = sub.add_parser("check", help="validate a dataset folder and summarise it as JSON")
    c.add_argument("--dataset", default=None,
                   help="replica|scannet|tum|apartment|7scenes|synthetic (default: detect from the layout)")
    c.add_argument("--path", type=Path, required=True, help="dataset folder (relative to the current directory)")
    c.add_argument("--samples", type=int, default=10, help="frames read for the depth statistics (evenly spaced)")
    c.set_defaults(func=run_check)
    f = sub.add_parser("fetch", help="download, verify (SHA-256), unpack and check a dataset",
                       description="bench data fetch replica | tum SEQ | scannet SCENE | 7scenes SCENE | apartment")
    f.add_argument("dataset", choices=["replica", "tum", "scannet", "7scenes", "apartment"])
    f.add_argument("name", nargs="?", default=None, help="TUM sequence (fr1_desk), ScanNet or 7-Scenes scene")
    f.add_argument("--url", default=None, help="mirror URL (http(s):// or file://) instead of the official source")
    f.add_argument("--out", type=Path, default=None, help="data root (default datasets/data/)")
    f.add_argument("--sha256", default=None, help="expected SHA-256 of the archive (overrides datasets/checksums.sha256)")
    f.add_argument("--quiet", action="store_true", help="no progress output")
    f.set_defaults(func=run_fetch)


def check(kind: str | None, path: Path, samples: int = 10) -> dict:
    """Summary dict of the sequence at ``path`` (see ``bench data check``). Raises DataError."""
    from bench.loaders import DataError, detect_kind, open_sequence
    from bench.loaders.base import BadFrameError
    from ngel.config import DatasetConfig

    path = path.expanduser().absolute()
    if kind is None:
        kind = detect_kind(path)
        if kind is None:
            raise DataError(f"{path}: not a folder of any known dataset layout; pass --dataset")
    seq = open_sequence(DatasetConfig(kind=kind, path=str(path)))
    n = len(seq)
    picks = sorted(set(np.linspace(0, n - 1, min(samples, n)).round().astype(int).tolist()))
    lo, hi, fracs, bad = np.inf, -np.inf, [], []
    for i in picks:
        try:
            f = seq.load(i)
        except BadFrameError as e:
            bad.append(str(e))
            continue
        v = f.depth[f.depth > 0]
        fracs.append(v.size / f.depth.size)
        if v.size:
            lo, hi = min(lo, float(v.min())), max(hi, float(v.max()))
    K = seq.intrinsics
    warnings = list(getattr(seq, "warnings", []))
    mesh = seq.gt_mesh()
    return {
        "kind": seq.kind,
        "path": str(seq.path),
        "frames": n,
        "image_size": [K.width, K.height],
        "intrinsics": {"fx": K.fx, "fy": K.fy, "cx": K.cx, "cy": K.cy, "width": K.width, "height": K.height},
        "raw_distortion": list(getattr(seq, "raw_intrinsics", K).distortion),
        "depth_scale": getattr(seq, "depth_scale", None),
        "sampled_frames": picks,
        "depth_min_m": round(lo, 4) if fracs and np.isfinite(lo) else None,
        "depth_max_m": round(hi, 4) if fracs and np.isfinite(hi) else None,
        "depth_valid_fraction": round(float(np.mean(fracs)), 4) if fracs else None,
        "gt_poses": int(getattr(seq, "gt_count", lambda: sum(seq.load(i).gt_pose is not None for i in range(n)))()),
        "gt_mesh": str(mesh) if mesh else None,
        "time_span_s": round(seq.timestamp(n - 1) - seq.timestamp(0), 4),
        "bad_sampled_frames": bad,
        "n_warnings": len(warnings),
        "warnings": warnings[:MAX_WARNINGS],
    }


def run_check(args: argparse.Namespace) -> int:
    print(json.dumps(check(args.dataset, args.path, args.samples), indent=2))
    return 0


def run_fetch(args: argparse.Namespace) -> int:
    from bench.fetch import DEFAULT_OUT, fetch

    res = fetch(args.dataset, args.name, args.out or DEFAULT_OUT, url=args.url, sha256=args.sha256, quiet=args.quiet)
    for c in res.checks:
        print(f"data check {c['path']}: {c['kind']}, {c['frames']} frames, {c['image_size'][0]}x{c['image_size'][1]}, "
              f"{c['gt_poses']} GT poses, {c['n_warnings']} warnings")
    print(f"{res.target} (sha256 {res.sha256}, {'verified' if res.verified else 'no checksum known: unverified'})")
    return 0
