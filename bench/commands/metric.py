"""``bench metric psnr|ssim|lpips|depth-l1 A B``: one metric between two image files.

Same code path as the evaluators (``bench.eval.image``). A = prediction, B = ground truth (for
depth-l1 only B's zeros are masked). 8-bit colour -> [0, 1]; 16-bit depth / --depth-scale -> metres.
"""
from __future__ import annotations

import argparse
from pathlib import Path

from bench.commands._args import positive_float


def register(sub: argparse._SubParsersAction) -> None:
    from bench.eval.image import DEPTH_SCALE, METRICS

    p = sub.add_parser("metric", help="compare two image files (psnr, ssim, lpips, depth-l1 [cm])",
                       description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("metric", choices=METRICS)
    p.add_argument("a", type=Path, help="rendered / predicted image")
    p.add_argument("b", type=Path, help="ground-truth image")
    p.add_argument("--depth-scale", type=positive_float, default=DEPTH_SCALE, help="depth PNG units per metre (default 5000)")
    p.add_argument("--lpips-weights", type=Path, default=None, help="converted LPIPS weights (default: cache)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from bench.eval import image

    v = image.compare_files(args.metric, args.a, args.b, depth_scale=args.depth_scale, lpips_weights=args.lpips_weights)
    print(f"{v:.6f}")
    return 0
