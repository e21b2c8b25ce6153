"""Throw-away (ninth session): PSNR of the lowest-sigma^2 and the observation-weight fusion of a dumped mapper at after-loop views (stride 4).
Usage (venv active, PYTHONPATH at the checkout): python fuse_cmp.py DUMP_DIR 560,570,...  where DUMP_DIR/mapper.pt was written by
results/reference/apartment_ablation/fuse/fuse_dump.py (the run command of ../../run.sh after its two arguments)."""
import sys
import numpy as np
import torch
from pathlib import Path
from scipy.spatial.transform import Rotation
from bench.runspec import run_config
from bench.loaders import open_sequence
from bench import runfolder as rf
from ngel.mapping.renderer import render_image
from ngel.mapping.views import submap_window, fuse_renders
torch.set_num_threads(1)
run = Path(sys.argv[1]); views = [int(x) for x in sys.argv[2].split(",")]; S = 4
cfg = run_config({"scene": "synthetic/apartment", "set": ["dataset.path=/work/runs/s7/data/apartment"]})
seq = open_sequence(cfg.dataset)
mp = torch.load(run / "mapper.pt", weights_only=False)
M = mp.submaps
est = {round(float(r[0]), 6): r for r in rf.read_tum(run / "traj_est.tum")}
def T_of(r):
    T = np.eye(4); T[:3, 3] = r[1:4]; T[:3, :3] = Rotation.from_quat(r[4:8]).as_matrix(); return T
acc = {"uncertainty": [], "observation_weight": []}
for p in views:
    f = seq.load(p); c2w = T_of(est[round(f.timestamp, 6)]); K = f.intrinsics
    ids = [i for i, sm in enumerate(M) if submap_window(mp.boxes, i, sm, c2w, K) is not None]
    R = [render_image(M[i], c2w, K, stride=S, window=submap_window(mp.boxes, i, M[i], c2w, K)) for i in ids]
    Ks = K.scaled(1 / S)  # the fusion projects strided pixel indices
    gt = f.rgb[::S, ::S].astype(np.float64) / 255
    row = [p]
    for fu in acc:
        out = fuse_renders(M, ids, R, c2w, Ks, fu)
        mse = ((out.rgb - gt) ** 2).mean(); acc[fu].append(mse); row.append(round(-10 * np.log10(mse), 2))
    print(row, flush=True)
print({k: round(-10 * np.log10(np.mean(v)), 2) for k, v in acc.items()}, "(PSNR of the mean MSE)")
