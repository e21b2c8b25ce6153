"""Issue #14 (helper ins): per keyframe ``add_keyframe`` [ms], then its 3 integration iterations (rays from that
keyframe alone, M = 1000) timed one by one (wall of ``train(1)``); medians over keyframes 4..30 (the iterations: and
the anchor's) of a 7-Scenes sub-map (every 5th frame of 0..150, ground-truth poses, 5 window iterations after each;
one torch thread)."""
import json
import time

import numpy as np
import torch

from bench.perf import open_dataset, scene_dataset
from ngel.config import DecoderConfig, OctreeConfig, TrainConfig
from ngel.mapping.submap import SubMap

DATA = "/work/shared/data/7scenes-redkitchen"


def main() -> None:
    torch.set_num_threads(1)
    sc = open_dataset(scene_dataset("7scenes/redkitchen", [f"dataset.path={DATA}"]))
    frames = [sc.load(i) for i in range(0, 150, 5)]
    T = time.perf_counter
    sm = None
    ins: list[float] = []
    its: list[list[float]] = [[], [], []]
    for i, fr in enumerate(frames):
        if sm is None:
            sm = SubMap(fr.gt_pose, OctreeConfig(), DecoderConfig(), TrainConfig())
        t0 = T()
        sm.add_keyframe(i, fr, fr.gt_pose)
        t1 = T()
        ms = []
        for _ in range(3):
            t2 = T()
            sm.train(1, window_ids=[i], n_rays=1000)
            ms.append((T() - t2) * 1e3)
        sm.train(5, n_rays=1000)
        if i >= 3:
            ins.append((t1 - t0) * 1e3)
        if i >= 3 or i == 0:  # as the measured run did: the anchor's iterations are kept, keyframes 1 and 2 not
            for j in range(3):
                its[j].append(ms[j])
    print(json.dumps({"insert": round(float(np.median(ins)), 2),
                      **{f"iter{j + 1}": round(float(np.median(its[j])), 2) for j in range(3)}}))


if __name__ == "__main__":
    main()
