"""``bench sweep``: scenes x ablation sets -> one run folder per cell + sweep.csv / sweep.json."""
from __future__ import annotations

import argparse
from pathlib import Path

from bench.runner import REPO


def add_sweep_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--scenes", nargs="+", required=True, metavar="SCENE", help="scene names, e.g. room0 synthetic/tiny")
    p.add_argument("--ablate", nargs="+", default=["none"], metavar="SET",
                   help="ablation sets; each may be comma-combined (no-ft,no-lms); 'none' = no ablation")
    p.add_argument("--tracker", choices=["gt", "drift", "orb", "o3d"])
    p.add_argument("--mapper", choices=["none", "octree", "ngel"])
    p.add_argument("--start", type=int)
    p.add_argument("--frames", type=int)
    p.add_argument("--stride", type=int)
    p.add_argument("--mode", choices=["lockstep", "realtime"])
    p.add_argument("--seed", type=int)
    p.add_argument("--vocab", help="ORB vocabulary (ORBvoc.txt format)")
    p.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override for every cell")
    p.add_argument("--out", type=Path, help="sweep folder (default results/sweeps/<scenes>-<tracker>-<mapper>)")
    p.add_argument("--jobs", type=int, default=1, help="cells run at once (threads per cell = cores // jobs)")
    p.add_argument("--executor", choices=["local", "ray"], default="local")
    p.add_argument("--address", help="Ray cluster address (default: start a local Ray)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")


def run_options(args: argparse.Namespace, scene: str, ablations: tuple[str, ...]) -> dict:
    """The run options (:func:`bench.runspec.run_config`) of one cell."""
    opts: dict = {"scene": scene}
    for flag in ("tracker", "mapper", "start", "frames", "stride", "mode", "seed", "vocab"):
        if getattr(args, flag) is not None:
            opts[flag] = getattr(args, flag)
    if ablations:
        opts["ablate"] = ",".join(ablations)
    opts["set"] = list(args.set)
    return opts


def default_out(cells) -> Path:
    """results/sweeps/<scenes>-<tracker>-<mapper>, e.g. results/sweeps/room0+office0-orb-ngel."""
    scenes = "+".join(dict.fromkeys(c.key.rsplit("__", 1)[0] for c in cells))
    c = cells[0].config
    return REPO / "results" / "sweeps" / f"{scenes}-{c['tracker']['kind']}-{c['mapper']['kind']}"


def cmd_sweep(args: argparse.Namespace) -> int:
    from bench import sweep as sw
    from bench.runspec import run_config

    sets = sw.parse_ablation_sets(args.ablate)
    cells = sw.plan(args.scenes, sets, lambda scene, abl: run_config(run_options(args, scene, abl)))
    out = args.out or default_out(cells)
    res = sw.sweep(cells, out, jobs=args.jobs, executor=args.executor, address=args.address,
                   progress=not args.quiet)
    n = {s: sum(c.status == s for c in res.cells) for s in ("ok", "skipped", "failed")}
    for c in res.failed:
        print(f"FAILED {c.key}: {c.error}")
    print(f"{len(res.cells)} cells: {n['ok']} ok, {n['skipped']} already done, {n['failed']} failed")
    print(f"results: {res.out_dir / 'sweep.csv'}")
    return 1 if res.failed else 0


def register(sub) -> None:
    p = sub.add_parser("sweep", help="run scenes x ablation sets, one run folder per cell (resumable)")
    add_sweep_args(p)
    p.set_defaults(func=cmd_sweep)
