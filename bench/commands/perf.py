"""``bench perf mapping|render|quality``: mapping-iteration time, render time per view, quality of
one sub-map; ``--against REV`` runs mapping/render for REV too, interleaved, and prints the ratio."""
from __future__ import annotations

import argparse
import json

from bench.commands._args import nonneg_float, nonneg_int, out_path, positive_int


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("perf", help="micro-benchmarks (mapping iteration time, render time, map size)")
    p.add_argument("what", choices=["mapping", "render", "quality"],
                   help="mapping: iteration time; render: ms per full view of one trained sub-map; quality: depth L1 / PSNR")
    p.add_argument("--rays", type=positive_int, default=None, help="rays per iteration M (mapping default 1000, quality default TrainConfig)")
    p.add_argument("--scene", default=None, help="scene name (e.g. 7scenes/redkitchen, the default; its config applies) or a dataset folder")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                   help="dataset.* override of the scene config (e.g. dataset.path=/data/7scenes-redkitchen); "
                        "train.*/octree.*/decoder.* fields and mapper.precision of the benchmarked sub-map (e.g. train.skip_weight=0)")
    p.add_argument("--iters", type=positive_int, default=20, help="mapping: timed iterations; render: timed views (default 3)")
    p.add_argument("--warmup", type=nonneg_int, default=3)
    p.add_argument("--threads", type=nonneg_int, default=0, help="torch threads (0 = torch default)")
    p.add_argument("--compile", action="store_true", help="torch.compile the per-sample network part")
    p.add_argument("--frames", type=positive_int, default=300, help="frames to build the map from (every 10th a keyframe)")
    p.add_argument("--build-iters", type=nonneg_int, default=10, help="mapping/render: training iterations (M = 1000) after each keyframe of the build")
    p.add_argument("--truncation", type=nonneg_float, default=None, help="override OctreeConfig.truncation [m]")
    p.add_argument("--far-margin", type=nonneg_float, default=None, help="override OctreeConfig.train_far_margin [m]")
    p.add_argument("--no-flush-denormal", action="store_true")
    p.add_argument("--profile", default=None, help="mapping: write a torch.profiler table to this file")
    p.add_argument("--against", default=None, metavar="REV",
                   help="mapping/render: also run REV (git archive to a temp folder), interleaved; print both and the ratio")
    p.add_argument("--rounds", type=positive_int, default=3, help="--against: interleaved blocks per checkout")
    p.add_argument("--iters-per-kf", type=nonneg_int, default=None, help="quality: iterations per keyframe")
    p.add_argument("--kf-every", type=positive_int, default=10, help="quality: every n-th frame a keyframe (rate policy; "
                   "the motion policy's longest gap, --set keyframes.policy=motion)")
    p.add_argument("--final-iters", type=nonneg_int, default=0, help="quality: extra iterations on all keyframes")
    p.add_argument("--stride", type=positive_int, default=2, help="quality: render every n-th pixel")
    p.add_argument("--seed", type=nonneg_int, default=0, help="quality: seed of the sub-map (feature init, ray picks)")
    p.add_argument("--held-out", default="5,55,105,155,205,255", help="quality: comma-separated frames rendered for the metrics")
    p.add_argument("--out", type=out_path, default=None, help="also save the JSON here (default results/perf/<what>_rays<M>.json)")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from bench import perf

    data_sets = [s for s in args.set if s.split("=", 1)[0].startswith("dataset.")]
    settings = {}
    for s in args.set:
        if s not in data_sets:
            from ngel.config import parse_override

            k, v = parse_override(s)
            settings[k] = v
    perf.check_settings(settings, quality=args.what == "quality")
    if args.what == "quality":
        res = perf.quality(scene=args.scene, frames=args.frames, kf_every=args.kf_every, iters_per_kf=args.iters_per_kf, rays=args.rays,
                           final_iters=args.final_iters, stride=args.stride, threads=args.threads, truncation=args.truncation,
                           settings=settings, dataset_overrides=tuple(data_sets), held_out=_frame_list(args.held_out),
                           seed=args.seed)
        print(json.dumps(res))
        _save(args, res)
        return 0
    kw = {"dataset": perf.scene_dataset(args.scene, data_sets), "threads": args.threads, "frames": args.frames,
          "build_iters": args.build_iters, "settings": settings, "flush_denormal": not args.no_flush_denormal,
          "truncation": args.truncation, "far_margin": args.far_margin, "compile": args.compile}
    if args.what == "mapping":
        kw["rays"] = args.rays or 1000
    if args.against:
        iters = args.iters if args.what == "mapping" else min(args.iters, 3)
        res = perf.against(args.what, args.against, kw, rounds=args.rounds, iters=iters, warmup=min(args.warmup, 1 if args.what == "render" else args.warmup),
                           log=lambda m: print(m, flush=True))
        print(json.dumps(res["new"]))
        print(json.dumps(res["old"]))
        print(json.dumps({k: v for k, v in res.items() if k not in ("new", "old")}))
        _save(args, {**res, "rays": kw.get("rays", "na")}, suffix=f"_against_{res['against'][:7]}")
        return 0
    if args.what == "render":
        res = perf.perf_render(views=min(args.iters, 3), warmup=min(args.warmup, 1), **kw)
    else:
        res = perf.perf_mapping(iters=args.iters, warmup=args.warmup, profile=args.profile, **kw)
    print(json.dumps(res))
    _save(args, res)
    return 0


def _frame_list(text: str) -> tuple[int, ...]:
    from bench.errors import BenchError

    try:
        out = tuple(int(x) for x in text.split(",") if x.strip())
    except ValueError:
        raise BenchError(f"--held-out must be comma-separated frame indices, got {text!r}") from None
    if not out or min(out) < 0:
        raise BenchError(f"--held-out must name frames >= 0, got {text!r}")
    return out


def _save(args: argparse.Namespace, res: dict, suffix: str = "") -> None:
    """Keep the measurement for ``bench table runtime`` (tables are built only from saved results)."""
    import datetime
    import platform
    from pathlib import Path

    from bench import io
    from bench.runner import REPO

    name = f"{args.what}_rays{res.get('rays', 'na')}{suffix}.json" if args.what != "render" else f"render{suffix}.json"
    out = Path(args.out) if args.out else REPO / "results" / "perf" / name
    io.write_json(out, {**res, "command": "bench perf " + args.what, "machine": f"{platform.machine()} CPU, "
                        f"{__import__('os').cpu_count()} cores", "date": datetime.datetime.now().isoformat(timespec="seconds")})
