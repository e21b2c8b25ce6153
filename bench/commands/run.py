"""``bench run``: one run of the system on one sequence -> run folder."""
from __future__ import annotations

import argparse
import json
from pathlib import Path

from bench.commands._args import cwd_path, nonneg_int, out_path, positive_float, positive_int
from bench.io import check_out_path
from bench.runner import run
from bench.runspec import CHOICES, CONFIG_OPTIONS, default_out, run_config


def add_run_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scene", help="scene name (configs/<dataset>/<scene>.yaml), e.g. room0, synthetic/default")
    p.add_argument("--config", type=Path, help="explicit YAML config instead of --scene")
    p.add_argument("--dataset", help="dataset kind: replica|scannet|tum|apartment|7scenes|synthetic")
    p.add_argument("--path", type=cwd_path, help="dataset folder (relative to the current folder)")
    p.add_argument("--tracker", help="registered tracker (gt, drift, orb, o3d, an installed 'ngel.trackers' entry point) "
                                     "or package.module:Class (docs/plugins.md)")
    p.add_argument("--mapper", help="registered mapper (none, octree, ngel, tsdf, an installed 'ngel.mappers' entry "
                                    "point) or package.module:Class")
    p.add_argument("--ablate", action="append", help="comma-separated ablations: no-ft,no-adjust,no-lms,single-map,no-uncertainty")
    p.add_argument("--start", type=nonneg_int)
    p.add_argument("--frames", type=nonneg_int, help="0 = all")
    p.add_argument("--stride", type=positive_int)
    p.add_argument("--mode", choices=CHOICES["mode"])
    p.add_argument("--speed", type=positive_float)
    p.add_argument("--no-resample", action="store_true", help="release every frame at 1/rate instead of resampling to the 10 Hz grid")
    p.add_argument("--seed", type=int)
    p.add_argument("--vocab", help="ORB vocabulary (ORBvoc.txt format)")
    p.add_argument("--on-bad-frame", choices=CHOICES["on_bad_frame"])
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="override any config field, e.g. mapper.train.iters_per_keyframe=20")
    p.add_argument("--out", type=out_path, help="run folder (default results/runs/<name>)")
    p.add_argument("--quiet", action="store_true")
    p.add_argument("--viewer", choices=["rerun"], help="log the run live to RUN_DIR/live.rrd (and a spawned Rerun viewer when a display exists)")
    p.add_argument("--if-present", action="store_true", help="skip (exit 0 with one line) when the dataset folder is absent")
    p.add_argument("--resume", type=Path, metavar="RUN_DIR", help="continue an interrupted run from its last checkpoint")
    p.add_argument("--overwrite", action="store_true",
                   help="replace the run already in --out (kept until this run has finished)")


def config_from_args(args: argparse.Namespace):
    """The run's config from the parsed flags (:func:`bench.runspec.run_config`)."""
    return run_config({k: v for k, v in vars(args).items() if k in CONFIG_OPTIONS})


def cmd_run(args: argparse.Namespace) -> int:
    if args.resume is not None:
        from bench.runner import resume

        res = resume(args.resume, quiet=args.quiet)
    else:
        cfg = config_from_args(args)
        out = args.out or default_out(cfg)
        check_out_path(out, folder=True, what="--out")
        if args.if_present and cfg.dataset.kind != "synthetic":
            from bench.loaders.common import resolve_path

            if not resolve_path(cfg.dataset.path).is_dir():
                from bench.sources import fetch_command

                cmd = fetch_command(cfg.dataset.kind, cfg.dataset.path)
                print(f"skipping {cfg.name}: no dataset at {cfg.dataset.path} "
                      f"({'get it with: ' + cmd if cmd else 'see datasets/README.md'})")
                return 0
        res = run(cfg, out, quiet=args.quiet, resample=not args.no_resample, overwrite=args.overwrite,
                  viewer=args.viewer)
    keys = ["ate_rmse_cm", "n_frames", "n_tracked", "n_lost", "n_keyframes", "depth_l1_cm", "psnr", "ssim",
            "lpips", "map_mb", "n_submaps", "mapping_ms_per_iter", "latency_kf_ms_p50", "latency_kf_ms_p95", "wall_s"]
    summary = {k: res.metrics[k] for k in keys if k in res.metrics}
    print(json.dumps(summary, indent=2, default=float))
    print(f"results: {res.run_dir}")
    return 0


def register(sub) -> None:
    p = sub.add_parser("run", help="run the system on one sequence and write a run folder")
    add_run_args(p)
    p.set_defaults(func=cmd_run)
