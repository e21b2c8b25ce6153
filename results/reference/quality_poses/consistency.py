"""Throw-away: photometric and geometric consistency of frame pairs under the GT and the ORB-SLAM3 relative poses
(7-Scenes redkitchen 0-299, the harness's loader: registered colour, metres, camera-to-world, OpenCV axes)."""
import sys
import numpy as np
from ngel.geometry import se3
from bench.loaders import open_sequence
from ngel.config import DatasetConfig
run = sys.argv[1]
ds = DatasetConfig(kind="7scenes", path="/work/shared/data/7scenes-redkitchen")
seq = open_sequence(ds)


def tum(p):
    return {round(r[0], 6): se3.tum_to_pose(r[1:]) for r in np.loadtxt(p)}


est = tum(run + "/traj_est.tum")
pos = list(range(0, 300, 3))  # replayed positions at 10 Hz
ts = {p: round(seq.timestamp(p) - seq.timestamp(0), 6) for p in pos}


def warp_err(fi, fj, Tij):
    """Back-project frame i's depth, move by Tij (i-camera -> j-camera), project into j; colour L1 [0..1] and depth residual [cm]."""
    K = fi.intrinsics
    H, W = fi.depth.shape
    v, u = np.nonzero(fi.depth > 0)
    z = fi.depth[v, u]
    X = np.stack([(u - K.cx) / K.fx * z, (v - K.cy) / K.fy * z, z, np.ones_like(z)])
    Y = (Tij @ X)[:3]
    ok = Y[2] > 0.1
    uj = np.round(K.fx * Y[0] / Y[2] + K.cx).astype(int)
    vj = np.round(K.fy * Y[1] / Y[2] + K.cy).astype(int)
    ok &= (uj >= 0) & (uj < W) & (vj >= 0) & (vj < H)
    zj = np.zeros_like(z)
    zj[ok] = fj.depth[vj[ok], uj[ok]]
    ok &= (zj > 0) & (np.abs(zj - Y[2]) < 0.05)  # same surface (occlusion test)
    ci = fi.rgb[v[ok], u[ok]].astype(np.float32) / 255
    cj = fj.rgb[vj[ok], uj[ok]].astype(np.float32) / 255
    return float(np.abs(ci - cj).mean()), float(np.abs(zj[ok] - Y[2][ok]).mean() * 100), int(ok.sum())


res = {"gt": [], "orb": []}
for gap in (3, 10):
    for a in range(0, len(pos) - gap, 2):
        i, j = pos[a], pos[a + gap]
        fi, fj = seq.load(i), seq.load(j)
        if fi.gt_pose is None or fj.gt_pose is None or ts[i] not in est or ts[j] not in est:
            continue
        for name, Ti, Tj in (("gt", fi.gt_pose, fj.gt_pose), ("orb", est[ts[i]], est[ts[j]])):
            res[name].append((gap,) + warp_err(fi, fj, se3.inv(Tj) @ Ti))
for gap in (3, 10):
    for name in ("gt", "orb"):
        r = np.array([x[1:] for x in res[name] if x[0] == gap])
        print(f"gap {gap} replayed frames ({gap/10:.1f} s), {name:3s} poses: colour L1 {r[:,0].mean():.4f}, depth residual {r[:,1].mean():.3f} cm, pixels {r[:,2].mean():.0f}, pairs {len(r)}")
