"""``bench vocab build|check``: train / validate ORB-SLAM3 text vocabularies."""
from __future__ import annotations

import argparse
from pathlib import Path

from bench.commands._args import out_path, positive_int


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("vocab", help="build or check an ORB vocabulary (DBoW2 text format)")
    vsub = p.add_subparsers(dest="vocab_command", required=True, metavar="ACTION")
    b = vsub.add_parser("build", help="train a vocabulary (default: the cached default asset)")
    b.add_argument("--images", type=Path, nargs="+", default=None, action="extend", metavar="DIR",
                   help="train on the colour images under these folders instead of the default image set")
    b.add_argument("--k", type=int, default=None, help="branching factor (default 10)")
    b.add_argument("--levels", type=int, default=None, help="tree depth L (default 6; ORB-SLAM3 needs >= 5)")
    b.add_argument("--max-descriptors", type=positive_int, default=None, help="subsample to at most N descriptors")
    b.add_argument("--out", type=out_path, default=None, help="output .txt (default: <cache>/orbvoc_ngel_k10L6.txt)")
    b.add_argument("--seed", type=int, default=None)
    b.add_argument("--force", action="store_true", help="rebuild even if the output exists and validates")
    b.set_defaults(func=_build)
    c = vsub.add_parser("check", help="validate a text vocabulary the way ORB-SLAM3 reads it")
    c.add_argument("path", type=Path)
    c.set_defaults(func=_check)


def _build(args: argparse.Namespace) -> int:
    from bench import vocab_asset as A
    from bench.assets import cache_dir
    from bench.errors import BenchError
    from ngel.tracking import vocab as V

    k = args.k if args.k is not None else A.DEFAULT_K
    levels = args.levels if args.levels is not None else A.DEFAULT_LEVELS
    out = args.out or cache_dir() / (A.DEFAULT_NAME if (k, levels) == (A.DEFAULT_K, A.DEFAULT_LEVELS)
                                     else f"orbvoc_ngel_k{k}L{levels}.txt")
    if out.suffix != ".txt":
        raise BenchError(f"{out}: vocabulary file name must end in .txt (ORB-SLAM3 picks its reader by suffix)")
    if not 2 <= k <= 20 or not 1 <= levels <= 10:
        raise BenchError(f"need 2 <= k <= 20 and 1 <= levels <= 10, got k={k} levels={levels}")
    if levels < 5:
        print(f"bench vocab: warning: levels={levels} < 5; ORB-SLAM3 will refuse this vocabulary")
    if out.is_file() and not args.force:
        try:
            info = V.validate_vocab_file(out)
            print(f"{out}: exists and is valid ({info.n_words} words); use --force to rebuild")
            return 0
        except ValueError:
            pass
    seed = args.seed if args.seed is not None else A.SEED
    maxd = args.max_descriptors or A.MAX_DESCRIPTORS
    sources: dict[str, int] = {}
    if args.images:
        images = A.images_from_dirs(args.images)
        meta = {"sources": {"dirs": [str(d) for d in args.images]}}
    else:
        images = A.default_images(seed=seed, sources=sources)
        meta = {"sources": sources}
    try:
        A.build(out, images, k=k, levels=levels, max_descriptors=maxd, seed=seed, meta=meta)
    except ValueError as e:
        raise BenchError(str(e)) from None
    return 0


def _check(args: argparse.Namespace) -> int:
    from bench.errors import BenchError
    from ngel.tracking import vocab as V

    try:
        info = V.validate_vocab_file(args.path)
    except ValueError as e:
        raise BenchError(str(e)) from None
    ok5 = "" if info.levels >= 5 else " (L < 5: ORB-SLAM3 tracking needs L >= 5)"
    print(f"{info.path}: ok: k={info.k} L={info.levels} scoring={info.scoring} weighting={info.weighting} "
          f"nodes={info.n_nodes} words={info.n_words} depth={info.max_depth} size={info.size_bytes / 1e6:.1f} MB{ok5}")
    return 0
