"""A small finished run folder written file by file in the runner's formats (fast; no mapping).

Trajectory: a circle of 20 frames at 10 Hz; the estimate drifts linearly (1 mm per frame in x);
renders of frames 0, 5, 10, 15 (every5/est) are the reference images plus noise; one loop event at
frame 15; three keyframes (0, 8, 16) with memory rows; a tiny two-triangle mesh.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from bench import io
from ngel.geometry import se3

H, W, N = 24, 32, 20


def _pose(i: int, drift: float = 0.0) -> np.ndarray:
    a = 2 * np.pi * i / N
    T = np.eye(4)
    c, s = np.cos(a), np.sin(a)
    T[:3, :3] = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]])
    T[:3, 3] = [np.cos(a) + drift * i, 0.1 * np.sin(2 * a), np.sin(a)]
    return T


def write_run(root: Path, name: str = "run", drift: float = 0.001, loop: bool = True, psnr_bias: int = 0) -> Path:
    run = Path(root) / name
    rng = np.random.default_rng(0)
    ts = [i / 10 for i in range(N)]
    io.write_text(run / "config.yaml", "name: fake/run\nseed: 0\ndataset: {kind: synthetic, path: /nonexistent/fake, "
                  f"intrinsics: {{fx: 30.0, fy: 30.0, cx: 16.0, cy: 12.0, width: {W}, height: {H}}}}}\n"
                  "tracker: {kind: drift}\nmapper: {kind: ngel}\n")
    io.write_text(run / "traj_gt.tum", "".join(se3.pose_to_tum(t, _pose(i)) + "\n" for i, t in enumerate(ts)))
    est = "".join(se3.pose_to_tum(t, _pose(i, drift)) + "\n" for i, t in enumerate(ts))
    io.write_text(run / "traj_est.tum", est)
    io.write_text(run / "traj_online.tum", est)
    kfs = [0, 8, 16]
    io.write_text(run / "traj_kf_est.tum", "".join(se3.pose_to_tum(ts[k], _pose(k, drift)) + "\n" for k in kfs))
    lat = ["frame,scheduled_s,start_s,end_s,state,keyframe,dropped"]
    for i, t in enumerate(ts):
        lat.append(f"{i},{t:.6f},{t:.6f},{t + 0.03 + 0.001 * i:.6f},ok,{int(i in kfs)},0")
    io.write_text(run / "latency.csv", "\n".join(lat) + "\n")
    io.write_text(run / "latency_kf.csv", "kf_id,arrival_s,tracked_s,integrated_s,iters,loss_first,loss_last,loss_settled_iter\n"
                  + "".join(f"{k},{ts[k]:.6f},{ts[k] + .03:.6f},{ts[k] + 1.5:.6f},30,0.1,0.04,20\n" for k in kfs))
    io.write_text(run / "memory.csv", "kf_index,map_bytes,n_submaps\n1,600000,1\n2,1200000,1\n3,1700000,2\n")
    for f in (0, 5, 10, 15):
        g = rng.integers(0, 256, (H, W, 3), dtype=np.uint8)
        d = 1.0 + rng.random((H, W))
        io.write_image(run / f"renders/gt_frames/{f:06d}.rgb.png", g)
        io.write_image(run / f"renders/gt_frames/{f:06d}.depth.png", np.round(d * 5000).astype(np.uint16))
        r = np.clip(g.astype(int) + rng.integers(-20 + psnr_bias, 21 - psnr_bias, g.shape), 0, 255).astype(np.uint8)
        io.write_image(run / f"renders/every5/est/{f:06d}.rgb.png", r)
        io.write_image(run / f"renders/every5/est/{f:06d}.depth.png", np.round((d + 0.01) * 5000).astype(np.uint16))
        io.write_npy(run / f"renders/every5/est/{f:06d}.unc.npy", (rng.random((H, W)) * 0.01).astype(np.float32))
    io.write_text(run / "renders/every5/frames.txt", "0\n5\n10\n15\n")
    from bench.runfolder import write_mesh_ply

    write_mesh_ply(run / "mesh.ply", np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0]], float),
                   np.array([[0, 1, 2], [1, 3, 2]]), np.full((4, 3), 0.5))
    events = [{"frame": 15, "start_s": 1.5, "end_s": 1.6, "kind": "LOOP"}] if loop else []
    io.write_json(run / "metrics.json", {
        "n_frames": N, "n_processed": N, "n_dropped": 0, "n_tracked": N, "n_lost": 0, "n_skipped": 0,
        "n_keyframes": len(kfs), "loop_events": events, "map_mb": 1.7, "n_submaps": 2, "mapping_ms_per_iter": 40.0,
        "wall_s": 12.0})
    return run


def write_diagnostics(run: Path, lost_at: int = 3, rpe: str = "0.2") -> None:
    """per_frame.csv (ATE 0.1 cm x frame, RPE trans ``rpe``, RPE rot n/a) and failures.csv (one lost frame)."""
    rows = ["frame,timestamp,state,is_keyframe,event,ate_cm,rpe_trans_cm,rpe_rot_deg,depth_l1_cm,psnr_db"]
    rows += [f"{i},{i / 10:.6f},{'lost' if i == lost_at else 'ok'},{int(i % 8 == 0)},{'lost' if i == lost_at else ''},"
             f"{0.1 * i:.3f},{rpe},,," for i in range(N)]
    (run / "per_frame.csv").write_text("\n".join(rows) + "\n")
    (run / "failures.csv").write_text(f"kind,frame,end_frame,value,threshold,detail\nlost,{lost_at},{lost_at},,,tracking lost\n")
