"""Per-sub-map, per-pixel diagnosis of the fused render of a dumped mapper (throw-away)."""
import sys, numpy as np, torch
from pathlib import Path
from bench.runspec import run_config
from bench.loaders import open_sequence
from bench import runfolder as rf
from ngel.geometry import se3
from ngel.geometry.camera import pixel_dirs
from ngel.mapping import field
from ngel.mapping.renderer import trace
from ngel.mapping.views import submap_window
from ngel.render.volume import exclusive_transmittance
torch.set_num_threads(1)
run = Path(sys.argv[1]); views = [int(x) for x in sys.argv[2].split(",")]; STRIDE = int(sys.argv[3]) if len(sys.argv) > 3 else 4
cfg = run_config({"scene": "synthetic/apartment", "set": ["dataset.path=/work/runs/abl/data/apartment"]})
seq = open_sequence(cfg.dataset)
mp = torch.load(run / "mapper.pt", weights_only=False)
mp = getattr(mp, "mapper", mp)
M = getattr(mp, "submaps", None)
if M is None:
    print(type(mp), [a for a in dir(mp) if not a.startswith("__")]); raise SystemExit
traj = rf.read_tum(run / "traj_est.tum")
est = {round(float(r[0]), 6): r for r in traj}
def tum2T(r):
    from scipy.spatial.transform import Rotation
    T = np.eye(4); T[:3, 3] = r[1:4]; T[:3, :3] = Rotation.from_quat(r[4:8]).as_matrix(); return T
f0 = seq.load(0); T0 = tum2T(est[round(f0.timestamp, 6)]); gt_to_est = T0 @ se3.inv(f0.gt_pose)
print("submaps", len(M), "anchors", mp.anchors, "kf per submap", [len(s.keyframes) for s in M])

def ray_chunks(sm, o, d, chunk=4096):
    """per chunk of rays (no early stop, no grad): n, sample ray ids, sample depths t, occupancy, T (shared with loop2/)."""
    for s in range(0, o.shape[0], chunk):
        oo, dd = o[s:s+chunk], d[s:s+chunk]; n = oo.shape[0]
        with torch.no_grad():
            smp = trace(sm, oo, dd, None, jitter=False)
            rid = smp.sample_ray_id(); t = smp.t.reshape(-1)
            z = field.features_at(sm, smp.hits.voxel, smp.u); occ = field.occupancy(sm, z).float()
            yield n, rid, t, occ, exclusive_transmittance(occ, rid, n)

def per_ray(sm, o, d, chunk=4096):
    """per ray: stats over samples (no early stop): mean_es (current: samples with T>1e-4), sum_all, acc, depth, nS, T-weighted."""
    res = {k: [] for k in ("mean_es", "sum_es", "sum_all", "acc", "depth", "n_es", "tw", "first_t")}
    for n, rid, t, occ, T in ray_chunks(sm, o, d, chunk):
        w = T * occ
        es = (T > 1e-4).float()
        v = occ * (1 - occ)
        Z = lambda x: torch.zeros(n).index_add_(0, rid, x)
        cnt = Z(es)
        res["mean_es"].append(torch.where(cnt > 0, Z(v * es) / cnt.clamp(min=1), torch.full((n,), 0.25)))
        res["sum_es"].append(Z(v * es)); res["sum_all"].append(Z(v)); acc = Z(w)
        res["acc"].append(acc); res["depth"].append(Z(w * t) / acc.clamp(min=1e-6)); res["n_es"].append(cnt)
        res["tw"].append(Z(T * v))
        ft = torch.full((n,), np.inf); ft.scatter_reduce_(0, rid, t, "amin"); res["first_t"].append(ft)
    return {k: torch.cat(v).numpy() for k, v in res.items()}

out = {}
for p in views:
    f = seq.load(p); T = tum2T(est[round(f.timestamp, 6)]); K = f.intrinsics
    vs, us = np.meshgrid(np.arange(0, K.height, STRIDE), np.arange(0, K.width, STRIDE), indexing="ij")
    gtd = f.depth[vs, us]
    dirs_c = pixel_dirs(K, torch.from_numpy(us.reshape(-1)).float(), torch.from_numpy(vs.reshape(-1)).float())
    # GT surface points in world (estimate frame)
    Tg = gt_to_est @ f.gt_pose
    pc = dirs_c.numpy() * gtd.reshape(-1, 1)
    pw = pc @ Tg[:3, :3].T + Tg[:3, 3]
    R = {}
    for i, sm in enumerate(M):
        if submap_window(mp.boxes, i, sm, T, K) is None:
            continue
        Ts = torch.from_numpy(sm.to_submap(T)).float()
        d = dirs_c @ Ts[:3, :3].T; o = Ts[:3, 3].expand_as(d).contiguous()
        r = per_ray(sm, o, d)
        ps = se3.inv(sm.pose); q = torch.from_numpy((pw @ ps[:3, :3].T + ps[:3, 3]).astype(np.float32))
        r["has_gt_vox"] = (sm.octree.lookup_points(q) >= 0).numpy()
        R[i] = r
    out[p] = (gtd.reshape(-1), R)
    valid = gtd.reshape(-1) > 0
    print(f"\n== view {p}: {valid.sum()} valid px (stride {STRIDE}); sub-maps in view {list(R)}")
    ids = list(R)
    for name in ("mean_es", "sum_es", "sum_all", "tw"):
        U = np.stack([np.where(R[i]["n_es"] > 0, R[i][name], np.inf) for i in ids])
        if name != "mean_es":
            U = U + np.stack([1 - R[i]["acc"] for i in ids])  # + (1 - acc), the reference's term
        best = np.argmin(U, 0)
        dep = np.stack([R[i]["depth"] for i in ids])[best, np.arange(len(best))]
        err = np.abs(dep - gtd.reshape(-1))[valid]
        share = {ids[j]: round(100 * float(((best == j) & valid).sum()) / valid.sum(), 1) for j in range(len(ids))}
        print(f"  fusion {name:8s}(+1-acc if not mean_es): depth L1 {100*err.mean():6.1f} cm  med {100*np.median(err):5.1f} cm  share {share}")
    # per sub-map: pixels where it wins under current rule
    U = np.stack([np.where(R[i]["n_es"] > 0, R[i]["mean_es"], np.inf) for i in ids]); best = np.argmin(U, 0)
    for j, i in enumerate(ids):
        m = (best == j) & valid
        if m.sum() == 0: continue
        r = R[i]; e = np.abs(r["depth"] - gtd.reshape(-1))
        bad = m & (e > 0.5)
        line = f"  sm{i} wins {m.sum():5d} px: depth err med {100*np.median(e[m]):6.1f} cm; bad(>0.5m) {bad.sum():4d}"
        if bad.sum():
            line += (f" | bad px: mean_es {np.median(r['mean_es'][bad]):.4f} n_es {np.median(r['n_es'][bad]):.0f} acc {np.median(r['acc'][bad]):.3f}"
                     f" has_gt_vox {r['has_gt_vox'][bad].mean():.2f} depth {np.median(r['depth'][bad]):.2f} gt {np.median(gtd.reshape(-1)[bad]):.2f} first_t {np.median(r['first_t'][bad]):.2f}")
            for k in ids:
                if k == i: continue
                rk = R[k]; obs = bad & (rk["n_es"] > 0)
                if obs.sum():
                    ek = np.abs(rk["depth"] - gtd.reshape(-1))
                    line += (f"\n      vs sm{k} on {obs.sum()} of them: mean_es {np.median(rk['mean_es'][obs]):.4f} n_es {np.median(rk['n_es'][obs]):.0f}"
                             f" acc {np.median(rk['acc'][obs]):.3f} err med {100*np.median(ek[obs]):.1f} cm has_gt_vox {rk['has_gt_vox'][obs].mean():.2f}")
        print(line)
np.save(run / "ana.npy", np.array([out], dtype=object), allow_pickle=True)
