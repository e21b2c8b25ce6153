"""Held-out check of the frame store (issue #15): does the refinement on every tracked frame help on
frames the system never saw? Re-runs a run folder's resolved config in-process (lock-step, GT poses),
with ``mapper.train.final_from=frames`` for the online phase (which the store leaves bit-identical:
tests/test_manager.py), then refines two copies of the online mapper: keyframes only (the store dropped)
and keyframes + stored frames. Renders both at the GT pose of
- the run's evaluation views (replayed frames: must reproduce the run folders' renders), and
- the recorded frame after each of them (p + 1: not replayed at 10 Hz from 30 Hz, never seen).

Usage: python heldout.py RUN_DIR [KEYFRAMES_RUN_DIR FRAMES_RUN_DIR]   (RUN_DIR: its config.yaml;
the optional run folders' renders/random20/gt/*.rgb.png are compared pixel for pixel with ours)
Prints per view PSNR [dB] / depth L1 [cm] of both maps, and the means.
"""
import copy
import sys
import tempfile
from pathlib import Path

import numpy as np
from PIL import Image

from bench import runner
from bench import runfolder as rf
from bench.eval.image import depth_l1_cm, psnr
from ngel.config import load_config
from ngel.slam import Slam


def main(run_dir: str, ref_runs: list[str]) -> None:
    cfg = load_config(Path(run_dir) / "config.yaml", {"mapper.train.final_from": "frames"})
    rp = runner._plan_replay(cfg, True)
    runner._seed_everything(cfg)
    seq = rp.seq
    with tempfile.TemporaryDirectory() as tmp:
        tracker = runner.build_tracker(cfg, seq.intrinsics, Path(tmp), rp.fps)
        mapper = runner.build_mapper(cfg)
        slam = Slam(tracker, mapper)
        for pos, _ in rp.plan:
            slam.step(seq.load(pos))
    print(f"online: {mapper.stats().mapping_iters} iterations, {len(mapper.frames)} stored frames "
          f"({mapper.frames.nbytes() / 1e6:.1f} MB)", flush=True)
    kf_only = copy.deepcopy(mapper)
    kf_only.frames = None  # the keyframes-only refinement (the default)
    kf_only.finish()
    mapper.finish()
    views = [int(x) for x in (Path(run_dir) / "renders/random20/frames.txt").read_text().split()]
    replayed = {p for p, _ in rp.plan}
    rows = {"seen": [], "held-out": []}
    for p in views:
        for kind, q in (("seen", p), ("held-out", p + 1)):
            if q >= len(seq) or (kind == "held-out" and q in replayed):
                continue
            f = seq.load(q)
            cells = []
            for name, m in (("keyframes", kf_only), ("frames", mapper)):
                r = m.render(f.gt_pose, f.intrinsics)
                rgb = rf.rgb8(r.rgb)
                if kind == "seen" and ref_runs:
                    ref = ref_runs[0] if name == "keyframes" else ref_runs[1]
                    saved = np.asarray(Image.open(f"{ref}/renders/random20/gt/{q:06d}.rgb.png"))[..., :3]
                    assert np.array_equal(saved, rgb), f"{name} view {q}: not the run folder's render"
                cells.append((psnr(rgb / 255.0, f.rgb / 255.0), depth_l1_cm(r.depth, f.depth)))
            rows[kind].append(cells)
            print(f"{kind:8s} {q:4d}  keyframes {cells[0][0]:6.2f} dB {cells[0][1]:5.2f} cm   "
                  f"frames {cells[1][0]:6.2f} dB {cells[1][1]:5.2f} cm", flush=True)
    for kind, cs in rows.items():
        a = np.asarray(cs)  # (views, 2 maps, 2 metrics)
        if a.size:
            print(f"{kind}: {len(cs)} views; keyframes {a[:, 0, 0].mean():.2f} dB / {a[:, 0, 1].mean():.2f} cm, "
                  f"frames {a[:, 1, 0].mean():.2f} dB / {a[:, 1, 1].mean():.2f} cm")


if __name__ == "__main__":
    main(sys.argv[1], sys.argv[2:])
