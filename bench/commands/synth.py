"""``bench synth``: render a procedural room sequence (Replica layout + mesh.ply + scene.yaml)."""
from __future__ import annotations

import argparse
import time

from bench.commands._args import out_path, positive_float, positive_int


def _size(text: str) -> tuple[int, int]:
    try:
        w, h = (int(x) for x in text.lower().split("x"))
    except ValueError:
        raise argparse.ArgumentTypeError(f"--size must look like 640x480, got '{text}'") from None
    if w < 8 or h < 8:
        raise argparse.ArgumentTypeError(f"--size {text}: at least 8x8")
    return w, h


def _fov(text: str) -> float:
    v = positive_float(text)
    if v >= 180:
        raise argparse.ArgumentTypeError(f"must be < 180 degrees, got '{text}'")
    return v


def register(subparsers: argparse._SubParsersAction) -> None:
    p = subparsers.add_parser("synth", help="render a synthetic RGB-D sequence of a procedural room",
                              description=__doc__)
    p.add_argument("--out", type=out_path, required=True, help="output folder (replaced if it is a synthetic sequence)")
    p.add_argument("--frames", type=positive_int, default=300)
    p.add_argument("--size", type=_size, default=(640, 480), help="WxH (default 640x480)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--loop", action="store_true", help="end at the start pose (revisit)")
    p.add_argument("--fov", type=_fov, default=70.0, help="horizontal field of view [deg]")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from bench.synth import generate

    from bench.io import check_out_path

    check_out_path(args.out, folder=True, what="--out")
    t0 = time.perf_counter()
    out = generate(args.out, frames=args.frames, size=args.size, seed=args.seed, loop=args.loop, fov_deg=args.fov)
    print(f"wrote {args.frames} frames {args.size[0]}x{args.size[1]} to {out.resolve()} "
          f"({time.perf_counter() - t0:.1f} s)")
    return 0
