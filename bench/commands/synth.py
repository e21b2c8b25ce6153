"""``bench synth``: render a procedural room sequence (Replica layout + mesh.ply + scene.yaml).

``--preset room`` (default) is the hard-texture room of ``bench.synth``; ``--preset apartment`` the
multi-room apartment walk of ``bench.apartment`` (its length fixes the frame count; ``--frames``
truncates it) with the sensor model options below."""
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
    p.add_argument("--frames", type=positive_int, default=None, help="frames (room default 300; apartment: the whole walk)")
    p.add_argument("--size", type=_size, default=(640, 480), help="WxH (default 640x480)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--loop", action="store_true", help="end at the start pose (revisit)")
    p.add_argument("--fov", type=_fov, default=70.0, help="horizontal field of view [deg]")
    p.add_argument("--preset", choices=("room", "apartment"), default="room",
                   help="room: hard-texture single room; apartment: realistic multi-room walk with a loop")
    a = p.add_argument_group("apartment sensor model")
    a.add_argument("--ideal-sensor", action="store_true", help="no noise, no holes, no blur")
    a.add_argument("--color-noise", type=float, default=None, help="colour noise std [8-bit levels] (default 2.5)")
    a.add_argument("--motion-blur", type=positive_int, default=1, metavar="N", help="renders averaged over the exposure (1 = off)")
    a.add_argument("--step", type=positive_float, default=None, help="walk per frame [m] (default 0.045: 0.45 m/s at 10 Hz)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from bench.synth import generate

    from bench.io import check_out_path

    check_out_path(args.out, folder=True, what="--out")
    t0 = time.perf_counter()
    if args.preset == "apartment":
        import dataclasses

        from bench.apartment import IDEAL_SENSOR, WALK_M_PER_FRAME, SensorModel, generate_apartment

        sensor = IDEAL_SENSOR if args.ideal_sensor else SensorModel()
        if args.color_noise is not None:
            sensor = dataclasses.replace(sensor, color_noise_std=args.color_noise)
        sensor = dataclasses.replace(sensor, blur_samples=args.motion_blur)
        step = args.step if args.step is not None else WALK_M_PER_FRAME
        out = generate_apartment(args.out, size=args.size, seed=args.seed, fov_deg=args.fov, sensor=sensor,
                                 step_m=step, max_frames=args.frames)
        n = len(list((out / "results").glob("frame*.jpg")))
    else:
        args.frames = args.frames or 300
        out = generate(args.out, frames=args.frames, size=args.size, seed=args.seed, loop=args.loop, fov_deg=args.fov)
        n = args.frames
    print(f"wrote {n} frames {args.size[0]}x{args.size[1]} to {out.resolve()} "
          f"({time.perf_counter() - t0:.1f} s)")
    return 0
