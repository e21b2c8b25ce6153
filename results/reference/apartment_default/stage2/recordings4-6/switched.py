"""Throw-away (ninth session): where two runs' fused renders of the same views pick different sub-maps, and how much of
the PSNR difference those pixels carry. Usage: python switched.py RUN_A RUN_B FRAME [FRAME ...]
(every-10 views at the estimated pose; RUN_A is the reference, e.g. no-ft; depth PNGs in metres x 5000)."""
import sys
from pathlib import Path

import imageio.v2 as iio
import numpy as np

a, b = Path(sys.argv[1]), Path(sys.argv[2])
for f in map(int, sys.argv[3:]):
    gt = iio.imread(a / f"renders/gt_frames/{f:06d}.rgb.png").astype(float) / 255
    gd = iio.imread(a / f"renders/gt_frames/{f:06d}.depth.png").astype(float) / 5000
    r = {k: a / f"renders/every10/est/{f:06d}" if k == "a" else b / f"renders/every10/est/{f:06d}" for k in "ab"}
    S = {k: iio.imread(f"{p}.submap.png").astype(int) - 1 for k, p in r.items()}  # chosen sub-map, -1 none
    C = {k: iio.imread(f"{p}.rgb.png").astype(float) / 255 for k, p in r.items()}
    D = {k: iio.imread(f"{p}.depth.png").astype(float) / 5000 for k, p in r.items()}
    se = {k: ((C[k] - gt) ** 2).sum(-1) for k in "ab"}
    m = S["a"] != S["b"]
    pairs, n = np.unique(np.stack([S["a"][m], S["b"][m]], 1), axis=0, return_counts=True)
    top = ", ".join(f"{p[0]}->{p[1]}: {c}" for c, p in sorted(zip(n, map(tuple, pairs)), reverse=True)[:3])
    extra = se["b"].sum() - se["a"].sum()
    share = (se["b"][m].sum() - se["a"][m].sum()) / extra if extra else float("nan")
    psnr = {k: -10 * np.log10(((C[k] - gt) ** 2).mean()) for k in "ab"}
    print(f"{f}: PSNR {psnr['a']:.2f} / {psnr['b']:.2f} dB; sub-map differs on {m.mean():.3f} of the pixels ({top}); "
          f"they carry {share:.2f} of B's extra squared error; there B's depth - A's median {100 * np.median(D['b'][m] - D['a'][m]):.1f} cm, "
          f"|error| A {100 * np.mean(np.abs(D['a'][m] - gd[m])):.1f} / B {100 * np.mean(np.abs(D['b'][m] - gd[m])):.1f} cm")
