"""``bench calibrate color``: estimate the colour camera of an unregistered RGB-D layout (7-Scenes)."""
from __future__ import annotations

import argparse
import json

from bench.commands._args import out_path, positive_int


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("calibrate", help="estimate colour-camera intrinsics / offset by photo-consistency")
    p.add_argument("what", choices=["color"], help="color: colour focal + depth-to-colour translation")
    p.add_argument("--scene", required=True, help="scene name (configs/<dataset>/<scene>.yaml), e.g. 7scenes/redkitchen")
    p.add_argument("--frames", type=positive_int, default=300, help="use the first N frames")
    p.add_argument("--stride", type=positive_int, default=4, help="every n-th depth pixel")
    p.add_argument("--out", type=out_path, default=None, help="JSON output (default results/calibration/<scene>.json)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    import dataclasses

    from bench import io
    from bench.calibrate import calibrate_color
    from bench.errors import BenchError
    from bench.loaders import open_sequence
    from bench.runner import REPO
    from bench.scenes import resolve_scene
    from ngel.config import load_config

    cfg = load_config(resolve_scene(args.scene))
    # calibrate on the raw colour, never on colour already resampled by a previous calibration
    ds = dataclasses.replace(cfg.dataset, color_registration=dataclasses.replace(cfg.dataset.color_registration, enabled=False))
    seq = open_sequence(ds)
    n = min(args.frames, len(seq))
    try:
        res = calibrate_color(seq.load, n, stride=args.stride, log=print)
    except ValueError as e:
        raise BenchError(f"{args.scene}: {e}") from None
    res = {"scene": args.scene, "frames": n, **res}
    out = args.out or REPO / "results" / "calibration" / f"{args.scene.replace('/', '_')}.json"
    io.write_json(out, res)
    print(json.dumps({k: v for k, v in res.items() if not k.startswith("grid")}))
    print(f"wrote {out}")
    return 0
