"""``bench view RUN_DIR``: a Rerun recording (.rrd) of a run folder (finished, or still running or killed)."""
from __future__ import annotations

import argparse
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser("view", help="write RUN_DIR/view.rrd (Rerun): trajectories, keyframes, mesh, renders, errors, events")
    p.add_argument("run_dir", type=Path)
    p.add_argument("--out", type=Path, default=None, help=".rrd file (default RUN_DIR/view.rrd)")
    p.add_argument("--max-keyframe-images", type=int, default=60,
                   help="keyframes whose image and depth are logged (evenly spaced; all keyframe poses are)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from bench.viewer import write_recording

    s = write_recording(args.run_dir, args.out, args.max_keyframe_images)
    print(f"{len(s.entities)} entities; not in the run folder: " + ("; ".join(s.missing) if s.missing else "nothing"))
    print(f"recording: {s.path}  (open with: rerun {s.path})")
    return 0
