"""``bench stress``: run one method at rising levels of one input perturbation; report where it breaks."""
from __future__ import annotations

import argparse
import json
import sys

from bench.commands.run import add_run_args, config_from_args
from bench.errors import BenchError
from bench.runner import REPO
from ngel.config import PERTURB_KINDS


def cmd_stress(args: argparse.Namespace) -> int:
    from bench.stress import sweep

    if args.resume is not None or args.if_present:
        raise BenchError("bench stress: --resume / --if-present are bench run options")
    if args.mapper is None:
        args.mapper = "none"  # a stress sweep measures tracking unless a mapper is asked for
    cfg = config_from_args(args)
    out = args.out or REPO / "results" / "stress" / f"{cfg.name.replace('/', '_')}-{cfg.tracker.kind}-{args.perturb}"
    res = sweep(cfg, args.perturb, args.levels, out, seed=args.perturb_seed, ate_threshold_cm=args.ate_threshold,
                max_lost=args.max_lost, resample=not args.no_resample, scene=args.scene or cfg.name,
                quiet=args.quiet, log=lambda s: print(s, file=sys.stderr), overwrite=args.overwrite)
    print(json.dumps({"kind": res.kind, "tracker": res.tracker, "seed": res.seed,
                      "breaking_level": res.breaking_level,
                      "levels": {f"{lv.level:g}": lv.ate_rmse_cm for lv in res.levels}}, indent=2))
    print(f"results: {out} (stress.json, stress.csv, stress.png)")
    return 0


def register(sub) -> None:
    p = sub.add_parser("stress", help="run a method at rising perturbation levels and report where it breaks")
    add_run_args(p)
    p.add_argument("--perturb", required=True, choices=PERTURB_KINDS, help="perturbation kind (bench/perturb.py)")
    p.add_argument("--levels", required=True, nargs="+", type=float, metavar="L", help="levels to run (sorted ascending)")
    p.add_argument("--perturb-seed", type=int, default=0, help="seed of the perturbation (same seed = same input)")
    p.add_argument("--ate-threshold", type=float, default=10.0, metavar="CM", help="ATE RMSE above this breaks (default 10)")
    p.add_argument("--max-lost", type=float, default=0.1, metavar="FRAC",
                   help="more lost frames than this fraction of the delivered ones breaks (default 0.1)")
    p.set_defaults(func=cmd_stress, quiet=True)
