"""``evaluate_run(run_dir)``: every metric the run folder allows, written to ``eval.json``.

Reads only the run folder (format in ``bench/runfolder.py``); never imports mapping internals. Each
missing or broken piece is skipped with a line in ``notes`` instead of failing the whole evaluation.

Keys (all optional): ``ate_rmse_cm`` (+ ``ate_mean_cm``, ``ate_median_cm``, ``ate_max_cm``,
``ate_n_matched``, ``ate_alignment``), ``ate_kf_rmse_cm``, ``ate_online_rmse_cm``, ``n_tracked``;
``ate_online_before_loop_cm`` / ``ate_before_loop_cm`` (online / final estimate on the frames before the first
LOOP pose update in ``frames.csv``, + ``loop_timestamp``, ``ate_before_loop_n``); ``render.<protocol>.<pose>.{depth_l1_cm,psnr,ssim,
lpips,n_frames,no_submap_pct}`` (``no_submap_pct``: percent of pixels no sub-map rendered, NaN -> null without
``.submap.png`` files); headline ``depth_l1_cm``/``psnr``/``ssim``/``lpips`` (= random100 at the est pose if
present, else gt pose; ``render_headline`` says which); ``mesh_acc_cm``, ``mesh_comp_cm``,
``mesh_comp_ratio`` (percent of GT samples within 5 cm), ``mesh_culled``; ``latency_kf_ms_p50/p95/max``,
``kf_integrated_before_next``, ``track_ms_p50/p95``; ``sched_*`` (time-budgeted mapping: ``cost.schedule``); ``map_mb``; ``diag_*`` and ``failures`` (per-frame
diagnostics, also written as ``per_frame.csv`` / ``failures.csv``: ``bench/eval/diagnostics.py``);
``notes`` (list of strings).
"""
from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np

from bench import runfolder as rf
from bench.errors import BenchError

PROTOCOLS = ("random100", "every5")
POSES = ("est", "gt")
_EXPECTED = (BenchError, OSError, ValueError, KeyError)


def read_config(run_dir: Path) -> dict:
    """The resolved ``config.yaml`` as a plain dict (safe YAML), {} when absent/unreadable."""
    return rf.read_config(run_dir) or {}


read_gt_to_est = rf.read_gt_to_est
read_metrics = rf.read_summary


def _finite(d: dict) -> dict:
    """NaN/inf -> None so eval.json stays strict JSON."""
    out = {}
    for k, v in d.items():
        if isinstance(v, float) and not math.isfinite(v):
            out[k] = None
        else:
            out[k] = v
    return out


def find_gt_mesh(run_dir: Path, cfg: dict, metrics: dict) -> Path | None:
    cands: list[Path] = [run_dir / rf.GT_MESH]
    txt = run_dir / rf.GT_MESH_REF
    if txt.is_file():
        s = txt.read_text().strip()
        if s:
            cands.append(Path(s))
    for src in (metrics, cfg, cfg.get("eval", {}) if isinstance(cfg.get("eval"), dict) else {}):
        v = src.get("gt_mesh") if isinstance(src, dict) else None
        if isinstance(v, str) and v:
            cands.append(Path(v) if Path(v).is_absolute() else run_dir / v)
    return next((c for c in cands if c.is_file()), None)


def _intrinsics(cfg: dict) -> tuple[np.ndarray, int, int] | None:
    intr = (cfg.get("dataset") or {}).get("intrinsics") or {}
    try:
        fx, fy, cx, cy = (float(intr.get(k, 0)) for k in ("fx", "fy", "cx", "cy"))
        w, h = int(intr.get("width", 0)), int(intr.get("height", 0))
    except (TypeError, ValueError):
        return None
    if fx <= 0 or fy <= 0 or w <= 0 or h <= 0:
        return None
    return np.array([[fx, 0, cx], [0, fy, cy], [0, 0, 1.0]]), w, h


def _tum_poses(arr: np.ndarray, every: int = 10) -> list[np.ndarray]:
    from scipy.spatial.transform import Rotation

    out = []
    for row in arr[::every]:
        T = np.eye(4)
        T[:3, :3] = Rotation.from_quat(row[4:8]).as_matrix()  # scipy quats are x, y, z, w
        T[:3, 3] = row[1:4]
        out.append(T)
    return out


def first_loop_timestamp(run_dir: Path) -> float | None:
    """Timestamp [s] of the first frame whose tracking result carried a LOOP pose update
    (``frames.csv``), None when there was none."""
    df = rf.read_table(run_dir / rf.FRAMES, ("timestamp", "pose_update"))
    at = [t for t, u in zip(df.num("timestamp"), df.text("pose_update")) if u == "loop"]
    return float(at[0]) if at else None


def _ate_before_loop(run_dir: Path, gt: np.ndarray, res: dict, notes: list[str]) -> None:
    """``ate_online_before_loop_cm`` / ``ate_before_loop_cm``: ATE of the online and of the final
    estimate on the frames before the first loop closure (what the loop corrected), with
    ``loop_timestamp``; nothing when the run had no loop."""
    from bench.eval import trajectory as tr

    on_p, est_p = run_dir / rf.TRAJ_ONLINE, run_dir / rf.TRAJ_EST
    if not ((run_dir / rf.FRAMES).is_file() and on_p.is_file() and est_p.is_file()):
        return
    try:
        t_loop = first_loop_timestamp(run_dir)
        if t_loop is None:
            return
        before = lambda a: a[a[:, 0] < t_loop - 1e-6]  # noqa: E731
        on, est = before(rf.read_tum(on_p)), before(rf.read_tum(est_p))
        res.update({"loop_timestamp": t_loop, "ate_online_before_loop_cm": tr.ate(on, gt).rmse_cm,
                    "ate_before_loop_cm": tr.ate(est, gt).rmse_cm, "ate_before_loop_n": int(len(est))})
    except _EXPECTED as e:
        notes.append(f"ate_before_loop skipped: {e}")


def _trajectory(run_dir: Path, res: dict, notes: list[str]) -> None:
    from bench.eval import trajectory as tr

    gt_p, est_p, kf_p = run_dir / rf.TRAJ_GT, run_dir / rf.TRAJ_EST, run_dir / rf.TRAJ_KF_EST
    if not gt_p.is_file():
        notes.append(f"ate skipped: {rf.TRAJ_GT} missing")
        return
    try:
        gt = rf.read_tum(gt_p)
    except _EXPECTED as e:
        notes.append(f"ate skipped: {e}")
        return
    if est_p.is_file():
        try:
            est = rf.read_tum(est_p)
            res["n_tracked"] = int(len(est))
            a = tr.ate(est, gt)
            res.update({"ate_rmse_cm": a.rmse_cm, "ate_mean_cm": a.mean_cm, "ate_median_cm": a.median_cm,
                        "ate_max_cm": a.max_cm, "ate_n_matched": a.n_matched, "ate_n_gt": a.n_gt,
                        "ate_alignment": a.alignment})
        except _EXPECTED as e:
            notes.append(f"ate skipped: {e}")
    else:
        notes.append(f"ate skipped: {rf.TRAJ_EST} missing")
    on_p = run_dir / rf.TRAJ_ONLINE
    if on_p.is_file():  # poses as known at each frame's own time (before later loop corrections)
        try:
            a = tr.ate(rf.read_tum(on_p), gt)
            res.update({"ate_online_rmse_cm": a.rmse_cm, "ate_online_n_matched": a.n_matched})
        except _EXPECTED as e:
            notes.append(f"ate_online skipped: {e}")
    _ate_before_loop(run_dir, gt, res, notes)
    if kf_p.is_file():
        try:
            a = tr.ate(rf.read_tum(kf_p), gt)
            res.update({"ate_kf_rmse_cm": a.rmse_cm, "ate_kf_n_matched": a.n_matched})
        except _EXPECTED as e:
            notes.append(f"ate_kf skipped: {e}")


def _check_protocols(run_dir: Path, ev_cfg: dict) -> None:
    """Every render protocol the config asked for is there, with the same pose sources as the
    others: a missing one is an error naming it, not a silent switch of the headline protocol."""
    from bench.eval import image

    root = run_dir / rf.RENDERS
    if not root.is_dir():
        return
    want = []
    n_random, every = int(ev_cfg.get("n_random", 0) or 0), int(ev_cfg.get("every", 0) or 0)
    if n_random > 0:
        want.append((f"random{n_random}", f"eval.n_random={n_random}"))
    if every > 0:
        want.append((f"every{every}", f"eval.every={every}"))
    poses = {p.parent.name: {q for q in POSES if (p.parent / q).is_dir()} for p in root.glob(f"*/{rf.FRAMES_TXT}")}
    seen = set().union(*poses.values()) if poses else set()
    for proto, why in want:
        if proto not in poses:
            raise BenchError(f"{root / proto}: missing ({why} in {rf.CONFIG}); the headline metrics would silently "
                             f"come from another protocol")
        for q in sorted(seen - poses[proto]):
            # a source no frame of this protocol has (every one lost by the tracker: no estimate to
            # render at) is absent legitimately; one that another protocol rendered for the same frame is not
            mine = image.read_frames_txt(root / proto / rf.FRAMES_TXT)
            others = [root / o / q for o in poses if o != proto and q in poses[o]]
            hit = next((d / rf.render_name(p, ".rgb.png") for d in others for p in mine
                        if (d / rf.render_name(p, ".rgb.png")).is_file()), None)
            if hit is not None:
                raise BenchError(f"{root / proto / q}: missing (frame {hit.name.split('.')[0]} has '{q}' renders in "
                                 f"{hit.parent.parent.name})")


def _renders(run_dir: Path, res: dict, notes: list[str], depth_scale: float, with_lpips: bool,
             lpips_weights: str | Path | None) -> None:
    from bench.eval import image

    root = run_dir / rf.RENDERS
    gt_dir = root / rf.GT_FRAMES
    if not root.is_dir():
        notes.append("render metrics skipped: renders/ missing")
        return
    if not gt_dir.is_dir():
        notes.append("render metrics skipped: renders/gt_frames missing")
        return
    # protocol folders are named by the run (random<N>, every<K>): take every one that lists frames
    found = sorted(p.parent.name for p in root.glob(f"*/{rf.FRAMES_TXT}"))
    protos = [p for p in PROTOCOLS if p in found] + [p for p in found if p not in PROTOCOLS]
    cache: image.ColourCache = {}  # protocols share frames; GT-pose runs render the same image twice
    for proto in protos:
        frames_txt = root / proto / rf.FRAMES_TXT
        frames = None
        if frames_txt.is_file():
            try:
                frames = image.read_frames_txt(frames_txt)
            except BenchError as e:
                notes.append(str(e))
        for pose in POSES:
            d = root / proto / pose
            if not d.is_dir():
                continue
            try:
                r = image.evaluate_renders(d, gt_dir, frames, depth_scale=depth_scale, with_lpips=with_lpips,
                                           lpips_weights=lpips_weights, cache=cache)
            except _EXPECTED as e:
                notes.append(f"render.{proto}.{pose} skipped: {e}")
                continue
            for k in ("depth_l1_cm", "psnr", "ssim", "lpips", "n_frames", "no_submap_pct"):
                res[f"render.{proto}.{pose}.{k}"] = getattr(r, k)
            notes.extend(f"render.{proto}.{pose}: {n}" for n in r.notes)
    # headline: the paper protocol (random frames) at the estimated pose, else at the GT pose
    head = [p for p in protos if p.startswith("random")] + [p for p in protos if not p.startswith("random")]
    for proto, pose in ((pr, po) for pr in head for po in POSES):
        if f"render.{proto}.{pose}.psnr" in res or f"render.{proto}.{pose}.depth_l1_cm" in res:
            for k in ("depth_l1_cm", "psnr", "ssim", "lpips"):
                res[k] = res.get(f"render.{proto}.{pose}.{k}")
            res["render_headline"] = f"{proto}.{pose}"
            break


def _mesh(run_dir: Path, cfg: dict, metrics: dict, res: dict, notes: list[str], n_samples: int) -> None:
    from bench.eval import mesh as me

    rec = run_dir / rf.MESH
    if not rec.is_file():
        notes.append(f"mesh metrics skipped: {rf.MESH} missing")
        return
    gt_mesh = find_gt_mesh(run_dir, cfg, metrics)
    if gt_mesh is None:
        notes.append("mesh metrics skipped: no ground-truth mesh (gt_mesh.ply / gt_mesh.txt)")
        return
    kw: dict[str, Any] = {}
    intr = _intrinsics(cfg)
    if intr is not None and (run_dir / rf.TRAJ_GT).is_file():
        try:
            kw = {"poses_c2w": _tum_poses(rf.read_tum(run_dir / rf.TRAJ_GT)), "K": intr[0],
                  "width": intr[1], "height": intr[2]}
        except _EXPECTED as e:
            notes.append(f"mesh frustum culling off: {e}")
    else:
        notes.append("mesh frustum culling off: no intrinsics in config.yaml or no traj_gt.tum")
    try:
        A = read_gt_to_est(run_dir)
    except BenchError as e:
        notes.append(f"mesh metrics skipped: {e}")
        return
    if A is not None:
        kw["gt_to_rec"] = A
    try:
        m = me.evaluate_mesh(rec, gt_mesh, n_samples=n_samples, **kw)
    except _EXPECTED as e:
        notes.append(f"mesh metrics skipped: {e}")
        return
    res.update({"mesh_acc_cm": m.acc_cm, "mesh_comp_cm": m.comp_cm, "mesh_comp_ratio": m.comp_ratio_pct,
                "mesh_culled": m.culled})


def _cost(run_dir: Path, res: dict, notes: list[str]) -> None:
    from bench.eval import cost

    for name, fn in ((rf.LATENCY_KF, cost.kf_latency), (rf.LATENCY, cost.tracking_time),
                     (rf.MEMORY, cost.memory)):
        p = run_dir / name
        if not p.is_file():
            notes.append(f"{name} missing")
            continue
        try:
            out = fn(p)
        except _EXPECTED as e:
            notes.append(f"{name} skipped: {e}")
            continue
        if name == rf.LATENCY:
            out = {k: v for k, v in out.items() if k.startswith("track_")}
        res.update(out)
    p = run_dir / rf.SCHEDULE  # time-budgeted mapping only
    if p.is_file():
        try:
            res.update(cost.schedule(p))
        except _EXPECTED as e:
            notes.append(f"{rf.SCHEDULE} skipped: {e}")


def _diagnostics(run_dir: Path, cfg: dict, res: dict, notes: list[str]) -> None:
    from bench.eval.diagnostics import run_diagnostics

    try:
        run_diagnostics(run_dir, cfg, res, notes)
    except _EXPECTED as e:
        notes.append(f"diagnostics skipped: {e}")
        for name in (rf.PER_FRAME, rf.FAILURES):  # no stale table from an earlier evaluation
            (run_dir / name).unlink(missing_ok=True)


def evaluate_run(run_dir: str | Path, write: bool = True, with_lpips: bool | None = None,
                 lpips_weights: str | Path | None = None, mesh_samples: int | None = None) -> dict:
    """All available metrics of ``run_dir`` as a flat dict (also written to ``run_dir/eval.json``)."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"{run_dir}: no such run folder")
    cfg = read_config(run_dir)
    metrics = read_metrics(run_dir)
    ev_cfg = cfg.get("eval") if isinstance(cfg.get("eval"), dict) else {}
    if with_lpips is None:
        with_lpips = bool(ev_cfg.get("lpips", True))
    if mesh_samples is None:
        mesh_samples = int(ev_cfg.get("mesh_samples", 200_000) or 200_000)
    ds = cfg.get("dataset") if isinstance(cfg.get("dataset"), dict) else {}
    depth_scale = rf.DEPTH_PNG_SCALE  # the run-folder encoding, whatever the dataset's own scale
    res: dict[str, Any] = {}
    notes: list[str] = []
    steps = (
        lambda: _trajectory(run_dir, res, notes),
        lambda: _renders(run_dir, res, notes, depth_scale, with_lpips, lpips_weights),
        lambda: _mesh(run_dir, cfg, metrics, res, notes, mesh_samples),
        lambda: _cost(run_dir, res, notes),
        lambda: _diagnostics(run_dir, cfg, res, notes),
    )
    _check_protocols(run_dir, ev_cfg)
    for step in steps:
        try:
            step()
        except Exception as e:  # an evaluator bug must not lose the other metrics
            notes.append(f"evaluator error: {type(e).__name__}: {e}")
    if ds.get("kind"):
        res["dataset"] = ds.get("kind")
    res["notes"] = notes
    res = _finite(res)
    if write:
        rf.write_evaluation(run_dir, res)
    return res
