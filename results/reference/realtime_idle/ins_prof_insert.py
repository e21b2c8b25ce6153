"""Issue #14 (helper ins): insertion phases and ``sample_rays`` [ms, medians] on a 7-Scenes sub-map (keyframes every
5th frame of 0..150 at their ground-truth poses, 3 iterations after each; one torch thread). Run from the checkout to
measure: ``PYTHONPATH=. python results/reference/realtime_idle/ins_prof_insert.py`` (dataset path below)."""
import json
import time

import numpy as np
import torch

from bench.perf import open_dataset, scene_dataset
from ngel.config import DecoderConfig, OctreeConfig, TrainConfig
from ngel.mapping.keyframes import frame_points
from ngel.mapping.submap import SubMap

DATA = "/work/shared/data/7scenes-redkitchen"


def main() -> None:
    torch.set_num_threads(1)
    sc = open_dataset(scene_dataset("7scenes/redkitchen", [f"dataset.path={DATA}"]))
    frames = [sc.load(i) for i in range(0, 150, 5)]
    ph: dict[str, list[float]] = {k: [] for k in ("kf_add", "points", "octree", "grow", "total", "sample")}
    T = time.perf_counter
    sm = None
    for i, fr in enumerate(frames):
        if sm is None:
            sm = SubMap(fr.gt_pose, OctreeConfig(), DecoderConfig(), TrainConfig())
        t0 = T()
        rel = sm.to_submap(fr.gt_pose)
        sm.keyframes.add(i, fr, rel)
        if sm.exposure is not None:
            sm.exposure.add(i, sm.opt)
        t1 = T()
        pts = frame_points(fr, rel, sm.octree_cfg.max_points_per_frame)
        t2 = T()
        sm.octree.insert(torch.from_numpy(np.ascontiguousarray(pts, dtype=np.float32)))
        t3 = T()
        sm.features.grow(sm.octree, sm.opt)
        t4 = T()
        if i >= 3:
            for k, v in zip(("kf_add", "points", "octree", "grow", "total"), (t1 - t0, t2 - t1, t3 - t2, t4 - t3, t4 - t0)):
                ph[k].append(v * 1e3)
        sm.train(3)
        win = sm.keyframes.ids[-10:]
        for _ in range(5):
            t0 = T()
            sm.keyframes.sample_rays(win, 1000, sm.gen, sm.train_cfg.error_rays)
            ph["sample"].append((T() - t0) * 1e3)
    print(json.dumps({k: round(float(np.median(v)), 3) for k, v in ph.items()}), "corners", sm.features.n_corners,
          "vox", sm.octree.n_voxels)


if __name__ == "__main__":
    main()
