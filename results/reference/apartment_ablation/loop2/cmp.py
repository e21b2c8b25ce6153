"""loop2 throw-away: paper fusion (uncertainty, with the occlusion test) vs nearest_observation on a dumped mapper.
usage: cmp.py RUN VIEWS"""
import sys, time, numpy as np, torch
from pathlib import Path
exec(open("/work/wt/loop2/results/reference/apartment_ablation/fuse/fuse_ana.py").read().split("def per_ray")[0])
from ngel.mapping import views as V
from ngel.mapping.renderer import render_image
for p in views:
    f = seq.load(p); T = tum2T(est[round(f.timestamp, 6)]); K = f.intrinsics
    wins = {i: V.submap_window(mp.boxes, i, sm, T, K) for i, sm in enumerate(M)}
    ids = [i for i, w in wins.items() if w is not None]
    t0 = time.time(); renders = [render_image(M[i], T, K, window=wins[i]) for i in ids]; t1 = time.time()
    gt = f.rgb.astype(np.float32) / 255; valid = f.depth > 0
    for name in ("uncertainty", "observation_weight"):
        t2 = time.time(); r = V.fuse_renders(M, ids, renders, T, K, name); t3 = time.time()
        mse = float(((np.clip(r.rgb, 0, 1) - gt) ** 2).mean()); psnr = -10 * np.log10(mse)
        l1 = 100 * float(np.abs(r.depth - f.depth)[valid].mean())
        sh = {i: round(100 * float((r.submap_index == i).mean()), 1) for i in ids}
        print(f"view {p} {name:19s}: PSNR {psnr:.2f} dB depth L1 {l1:.2f} cm share {sh} fuse {t3-t2:.1f} s", flush=True)
    print(f"  render {t1-t0:.1f} s", flush=True)
