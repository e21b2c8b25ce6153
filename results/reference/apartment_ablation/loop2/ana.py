"""loop2 throw-away (issue #16): on a fuse_dump mapper (/work/runs/fuse/dump/NAME/mapper.pt, read-only).
usage: ana.py RUN VIEWS STRIDE diag -> diag_*.txt: why sub-map 4 (the far observer) beats sub-map 0 (near) on sigma^2:
         per-ray sigma^2 forms, samples, surface thickness, depth error, nearest observing keyframe depth and count
       ana.py RUN VIEWS 1 cmp   -> cmp_*.txt: the paper's fusion (lowest sigma^2 + occlusion test) vs
         mapper.variant.fusion=observation_weight on the same sub-map renders: PSNR / depth L1 / share per view.
       SCENE / DSET (env): another scene and its dataset path (default the apartment's), e.g. SCENE=synthetic/loop
         DSET=datasets/data/synthetic/default on a loopdump.sh mapper."""
import sys, time, numpy as np, torch
from pathlib import Path
import os
SCENE, DSET = os.environ.get("SCENE", "synthetic/apartment"), os.environ.get("DSET", "/work/runs/abl/data/apartment")
exec(open("/work/wt/loop2/results/reference/apartment_ablation/fuse/fuse_ana.py").read().split("def per_ray")[0]
     .replace('"synthetic/apartment"', repr(SCENE)).replace('"dataset.path=/work/runs/abl/data/apartment"', f'"dataset.path={DSET}"'))
from ngel.mapping import views as V
from ngel.mapping.renderer import render_image
MODE = sys.argv[4]
vs_ = V.FREE_MARGIN_VOXELS * 0.04


def view_renders(p):
    f = seq.load(p); T = tum2T(est[round(f.timestamp, 6)]); K = f.intrinsics
    wins = {i: V.submap_window(mp.boxes, i, sm, T, K) for i, sm in enumerate(M)}
    ids = [i for i, w in wins.items() if w is not None]
    return f, T, K, ids, [render_image(M[i], T, K, window=wins[i]) for i in ids]


SUM = {}


def cmp(p):
    t0 = time.time(); f, T, K, ids, renders = view_renders(p); t1 = time.time()
    gt = f.rgb.astype(np.float32) / 255; valid = f.depth > 0
    for name in ("uncertainty", "observation_weight"):
        t2 = time.time(); r = V.fuse_renders(M, ids, renders, T, K, name); t3 = time.time()
        psnr = -10 * np.log10(float(((np.clip(r.rgb, 0, 1) - gt) ** 2).mean()))
        l1 = 100 * float(np.abs(r.depth - f.depth)[valid].mean())
        sh = {i: round(100 * float((r.submap_index == i).mean()), 1) for i in ids}
        print(f"view {p} {name:19s}: PSNR {psnr:.2f} dB depth L1 {l1:.2f} cm share {sh} fuse {t3-t2:.1f} s", flush=True)
        SUM.setdefault(name, []).append((psnr, l1))
    print(f"  render {t1-t0:.1f} s", flush=True)


def per_ray(sm, o, d, chunk=4096):
    keys = ("mean_dec", "n_dec", "n_front0", "var_front0", "mean_near", "mean_w", "mean_wdec", "thick", "depth", "acc")
    res = {k: [] for k in keys}
    for n, rid, t, occ, T in ray_chunks(sm, o, d, chunk):
        w = T * occ
        dec = (T >= 1e-4).float()
        v = occ * (1 - occ)
        Z = lambda x: torch.zeros(n).index_add_(0, rid, x)
        acc = Z(w); dep = Z(w * t) / acc.clamp(min=1e-6)
        cnt = Z(dec)
        front0 = dec * (w < 1e-3).float() * (t < dep[rid] - vs_).float()
        near = dec * ((t - dep[rid]).abs() <= vs_).float()
        c = lambda num, den: torch.where(den > 0, num / den.clamp(min=1e-12), torch.full((n,), 0.25))
        res["mean_dec"].append(c(Z(v * dec), cnt)); res["n_dec"].append(cnt)
        res["n_front0"].append(Z(front0)); res["var_front0"].append(Z(v * front0))
        res["mean_near"].append(c(Z(v * near), Z(near)))
        res["mean_w"].append(c(Z(v * w), acc))
        wd = dec * (w >= 1e-3).float()
        res["mean_wdec"].append(c(Z(v * wd), Z(wd)))
        # thickness: t where T drops below 0.9 -> below 0.1
        t9 = torch.full((n,), np.inf).scatter_reduce_(0, rid, torch.where(T < 0.9, t, torch.full_like(t, np.inf)), "amin")
        t1 = torch.full((n,), np.inf).scatter_reduce_(0, rid, torch.where(T < 0.1, t, torch.full_like(t, np.inf)), "amin")
        res["thick"].append(t1 - t9)
        res["depth"].append(dep); res["acc"].append(acc)
    return {k: torch.cat(v).numpy() for k, v in res.items()}

def obs_dist(sm, pw, margin=0.08):
    """per world point: min camera depth among sm's keyframes that measured it as surface (|d-z|<margin), and count"""
    w2s = se3.inv(sm.pose); p = pw @ w2s[:3, :3].T + w2s[:3, 3]
    best = np.full(len(p), np.inf); cnt = np.zeros(len(p), int)
    for kid in sm.keyframe_ids:
        kf = sm.keyframes[kid]; R, tt = kf.rel[:3, :3], kf.rel[:3, 3]
        cam = (p - tt) @ R; zc = cam[:, 2]; front = zc > 0.1
        u = np.rint(kf.K.fx * cam[:, 0] / np.where(front, zc, 1) + kf.K.cx).astype(int)
        v = np.rint(kf.K.fy * cam[:, 1] / np.where(front, zc, 1) + kf.K.cy).astype(int)
        ins = front & (u >= 0) & (u < kf.K.width) & (v >= 0) & (v < kf.K.height)
        d = np.zeros(len(p), np.float32)
        d[ins] = kf.depth[torch.from_numpy(v[ins] * kf.K.width + u[ins])].cpu().numpy()
        hit = ins & (d > 0) & (np.abs(d - zc) < margin)
        best[hit] = np.minimum(best[hit], zc[hit]); cnt += hit
    return best, cnt

def diag(p):
    f, T, K, ids, renders = view_renders(p)
    fused = V.fuse_renders(M, ids, renders, T, K)
    vs, us = np.meshgrid(np.arange(0, K.height, STRIDE), np.arange(0, K.width, STRIDE), indexing="ij")
    win = fused.submap_index[vs, us].reshape(-1)
    gtd = f.depth[vs, us].reshape(-1)
    dirs_c = pixel_dirs(K, torch.from_numpy(us.reshape(-1)).float(), torch.from_numpy(vs.reshape(-1)).float())
    Tg = gt_to_est @ f.gt_pose
    pw = (dirs_c.numpy() * gtd[:, None]) @ Tg[:3, :3].T + Tg[:3, 3]
    R = {}
    for i in (0, 4):
        sm = M[i]; Ts = torch.from_numpy(sm.to_submap(T)).float()
        d = dirs_c @ Ts[:3, :3].T; o = Ts[:3, 3].expand_as(d).contiguous()
        R[i] = per_ray(sm, o, d)
        R[i]["od"], R[i]["oc"] = obs_dist(sm, pw)
    m = (win == 4) & (gtd > 0)
    both = (R[0]["n_dec"] > 0) & (R[4]["n_dec"] > 0) & (gtd > 0)
    print(f"\n== view {p}: stride {STRIDE}; sm4 wins {m.sum()} px of {(gtd>0).sum()}; both observed {both.sum()}")
    for name, mask in (("sm4-wins", m), ("both-observed", both)):
        for i in (0, 4):
            r = R[i]; e = np.abs(r["depth"] - gtd)
            q = lambda k: np.median(r[k][mask])
            print(f"  [{name}] sm{i}: sigma2(as rendered) {q('mean_dec'):.4f} n_dec {q('n_dec'):.0f} | no-weight front samples {q('n_front0'):.0f}"
                  f" (share {np.median((r['n_front0']/np.maximum(r['n_dec'],1))[mask]):.2f}) | sigma2 near surface (+-8cm) {q('mean_near'):.4f}"
                  f" | w-weighted {q('mean_w'):.4f} | over samples w>=1e-3 {q('mean_wdec'):.4f} | thickness T.9->.1 {100*np.median(np.where(np.isfinite(r['thick']), r['thick'], np.nan)[mask][np.isfinite(r['thick'][mask])]):.1f} cm"
                  f" | depth err {100*np.median(e[mask]):.1f} cm | obs depth min {np.median(r['od'][mask & np.isfinite(r['od'])]) if (mask & np.isfinite(r['od'])).any() else np.nan:.2f} m, seen-as-surface by {np.median(r['oc'][mask]):.0f} kf")
    for crit in ("mean_dec", "mean_near", "mean_w", "mean_wdec"):
        pick4 = R[4][crit] < R[0][crit]
        e0 = np.abs(R[0]["depth"] - gtd); e4 = np.abs(R[4]["depth"] - gtd)
        better4 = e4 < e0
        print(f"  crit {crit:10s}: on both-observed px sm4 picked {pick4[both].mean():.3f}; where picked, sm4 depth better {better4[both & pick4].mean() if (both&pick4).any() else np.nan:.2f}")
    sys.stdout.flush()


for p in views:
    (cmp if MODE == "cmp" else diag)(p)
for name, rows in SUM.items():
    a = np.array(rows)
    print(f"mean over {len(a)} views {name:19s}: PSNR {a[:, 0].mean():.2f} dB depth L1 {a[:, 1].mean():.2f} cm")
