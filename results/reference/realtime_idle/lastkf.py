"""Throw-away diagnosis (README "Real-time replay: group i4", the f2 rows): does a keyframe's integration (3 iterations
on its rays alone, M = 1000) shift the colour of the whole map? A 7-Scenes sub-map on GT poses from the keyframes of the
real-time run f2/k_def2 before its last one, each given 3 integration + 27 window iterations (M = 1000), then the last
keyframe (294) inserted and integrated, then window iterations; after each step PSNR (every 4th pixel) and the mean
colour error (B, G, R, grey levels) of 5 views.

Usage: PYTHONPATH=. python results/reference/realtime_idle/lastkf.py [all|features]
(features: the decoders' learning rate 0 in the last keyframe's integration iterations). Needs ../shared/data."""
import sys

import numpy as np
import torch

from bench import perf
from ngel.config import config_from_dict
from ngel.mapping.submap import SubMap
from ngel.mapping.training import optimizer

KEYFRAMES = [0, 18, 21, 30, 39, 51, 57, 63, 69, 78, 87, 96, 102, 111, 126, 141, 168, 195, 219, 270]  # f2/k_def2
LAST = 294
VIEWS = [12, 78, 147, 183, 240]


def evaluate(scene, sm, tag: str) -> None:
    out = []
    for v in VIEWS:
        fr = scene.load(v)
        r = sm.render(fr.gt_pose, scene.intrinsics, stride=4)
        gt = np.asarray(fr.rgb, dtype=np.float64)[::4, ::4] / 255.0
        d = np.asarray(r.rgb, dtype=np.float64).reshape(gt.shape) - gt
        out.append(f"{v}: {10 * np.log10(1 / np.mean(d ** 2)):.2f} dB {np.round(d.reshape(-1, 3).mean(0) * 255, 1)}")
    print(f"{tag:34s} mean {np.mean([float(o.split()[1]) for o in out]):.2f} dB | " + " | ".join(out))


def main(mode: str) -> None:
    torch.set_num_threads(2)
    scene = perf.open_scene("7scenes/redkitchen", ["dataset.path=../shared/data/7scenes-redkitchen"])
    cfg = config_from_dict({}).mapper
    sm = None
    for i in KEYFRAMES:
        fr = scene.load(i)
        if sm is None:
            sm = SubMap(fr.gt_pose, cfg.octree, cfg.decoder, cfg.train)
        sm.add_keyframe(i, fr, fr.gt_pose)
        sm.train(3, window_ids=[i], n_rays=1000)
        sm.train(27, n_rays=1000)
    assert sm is not None
    evaluate(scene, sm, "before the last keyframe")
    fr = scene.load(LAST)
    sm.add_keyframe(LAST, fr, fr.gt_pose)
    groups = optimizer(sm).param_groups
    dec = {id(p) for p in sm.decoders.parameters()}
    lrs = [g["lr"] for g in groups]
    for k in range(3):
        if mode == "features":
            for g in groups:
                if any(id(p) in dec for p in g["params"]):
                    g["lr"] = 0.0
        sm.train(1, window_ids=[LAST], n_rays=1000)
        for g, lr in zip(groups, lrs):
            g["lr"] = lr
        evaluate(scene, sm, f"after integration iteration {k + 1}")
    sm.train(3, n_rays=1000)
    evaluate(scene, sm, "after 3 window iterations")
    sm.train(30, n_rays=1000)
    evaluate(scene, sm, "after 30 more window iterations")


if __name__ == "__main__":
    main(sys.argv[1] if len(sys.argv) > 1 else "all")
