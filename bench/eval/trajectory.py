"""Absolute trajectory error (ATE) with evo used as a library.

Trajectories are TUM text files (``t tx ty tz qx qy qz qw``, camera-to-world, metres). Estimated
and ground-truth poses are associated by timestamp (nearest, ``max_diff`` 0.02 s), the estimate is
aligned to the ground truth with Umeyama SE(3) (no scale), and the translation part of the APE is
summarised in centimetres. Inputs are never modified: association and alignment work on copies.
"""
from __future__ import annotations

import copy
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from bench import runfolder as rf
from bench.errors import BenchError

MAX_DIFF_S = 0.02


@dataclass(frozen=True)
class AteResult:
    """ATE statistics in centimetres (except counts). ``n_matched``: associated pose pairs."""

    rmse_cm: float
    mean_cm: float
    median_cm: float
    max_cm: float
    n_matched: int
    n_est: int
    n_gt: int
    alignment: str = "se3"

    def as_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True)
class AlignedTrajectories:
    """Associated, aligned copies (positions in metres) plus per-pose errors (cm), for plotting."""

    t: np.ndarray
    gt_xyz: np.ndarray
    est_xyz: np.ndarray
    errors_cm: np.ndarray
    alignment: str = "se3"  # "translation" when Umeyama was impossible (< 3 or collinear positions)


read_tum = rf.read_tum  # the run folder's TUM reader (kept here for callers of bench.eval.trajectory)


def _to_evo(arr: np.ndarray):
    from evo.core.trajectory import PoseTrajectory3D

    arr = np.array(arr, dtype=np.float64, copy=True)
    q_xyzw = arr[:, 4:8]
    q_wxyz = q_xyzw[:, [3, 0, 1, 2]]
    norms = np.linalg.norm(q_wxyz, axis=1, keepdims=True)
    if np.any(norms < 1e-9):
        raise BenchError("trajectory has a zero quaternion")
    return PoseTrajectory3D(positions_xyz=arr[:, 1:4], orientations_quat_wxyz=q_wxyz / norms, timestamps=arr[:, 0])


def _sorted_unique(arr: np.ndarray) -> np.ndarray:
    order = np.argsort(arr[:, 0], kind="stable")
    a = arr[order]
    keep = np.ones(len(a), dtype=bool)
    keep[1:] = np.diff(a[:, 0]) > 0
    return a[keep]


def associate_and_align(est: np.ndarray, gt: np.ndarray, max_diff: float = MAX_DIFF_S):
    """(ref, est_aligned, alignment): evo ``PoseTrajectory3D`` copies of the associated poses, the
    estimate SE(3)-aligned onto the reference (Umeyama, no scale; centroid shift when < 3 or collinear
    positions). The ATE, per-frame errors and RPE all use this one association and alignment."""
    from evo.core import sync

    est = _sorted_unique(np.asarray(est, dtype=np.float64))
    gt = _sorted_unique(np.asarray(gt, dtype=np.float64))
    if len(est) == 0 or len(gt) == 0:
        raise BenchError(f"empty trajectory (est {len(est)} poses, gt {len(gt)} poses)")
    traj_gt, traj_est = _to_evo(gt), _to_evo(est)
    try:
        ref, est_a = sync.associate_trajectories(traj_gt, traj_est, max_diff=max_diff)
    except Exception as e:  # evo raises SyncException when nothing matches
        raise BenchError(f"no estimated pose within {max_diff} s of a ground-truth pose ({e})") from None
    ref, est_a = copy.deepcopy(ref), copy.deepcopy(est_a)  # never touch anything the caller may hold
    alignment = "translation"
    if est_a.num_poses >= 3:
        try:
            est_a.align(ref, correct_scale=False)
            alignment = "se3"
        except Exception:  # evo GeometryException: degenerate (e.g. collinear) positions
            alignment = "translation"
    if alignment == "translation":  # too few / collinear poses for Umeyama: align centroids only
        T = np.eye(4)
        T[:3, 3] = ref.positions_xyz.mean(0) - est_a.positions_xyz.mean(0)
        est_a.transform(T)
    return ref, est_a, alignment


def align_and_errors(est: np.ndarray, gt: np.ndarray, max_diff: float = MAX_DIFF_S) -> AlignedTrajectories:
    """Associate, SE(3)-align (Umeyama, no scale) copies of ``est`` onto ``gt``; per-pose errors in cm."""
    from evo.core import metrics

    ref, est_a, alignment = associate_and_align(est, gt, max_diff)
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est_a))
    return AlignedTrajectories(
        t=np.array(ref.timestamps), gt_xyz=np.array(ref.positions_xyz), est_xyz=np.array(est_a.positions_xyz),
        errors_cm=np.asarray(ape.error, dtype=np.float64) * 100.0, alignment=alignment,
    )


@dataclass(frozen=True)
class RelativeErrors:
    """Per-pair relative pose error (evo RPE over all pairs (i, i + ``delta``) of associated poses):
    ``t[k]`` is the timestamp of the later pose of pair k, so every pose after the first ``delta`` has one; translation in cm, rotation angle in degrees."""

    t: np.ndarray
    trans_cm: np.ndarray
    rot_deg: np.ndarray
    delta: int


def relative_errors(est: np.ndarray, gt: np.ndarray, delta: int = 1, max_diff: float = MAX_DIFF_S) -> RelativeErrors:
    """RPE of ``est`` against ``gt`` over the same association and alignment as the ATE."""
    from evo.core import metrics

    ref, est_a, _ = associate_and_align(est, gt, max_diff)
    t = np.array(ref.timestamps)
    if len(t) <= delta:
        empty = np.zeros(0)
        return RelativeErrors(empty, empty, empty, delta)
    out = []
    for rel in (metrics.PoseRelation.translation_part, metrics.PoseRelation.rotation_angle_deg):
        rpe = metrics.RPE(rel, delta=delta, delta_unit=metrics.Unit.frames, all_pairs=True)
        rpe.process_data((ref, est_a))
        out.append(np.asarray(rpe.error, dtype=np.float64))
    return RelativeErrors(t[delta:delta + len(out[0])], out[0] * 100.0, out[1], delta)


def ate(est: np.ndarray, gt: np.ndarray, max_diff: float = MAX_DIFF_S) -> AteResult:
    """ATE of ``est`` against ``gt`` ((N, 8) TUM arrays) in cm; the inputs are not modified."""
    n_est, n_gt = int(len(est)), int(len(gt))
    al = align_and_errors(est, gt, max_diff=max_diff)
    e = al.errors_cm
    return AteResult(
        rmse_cm=float(np.sqrt(np.mean(e**2))), mean_cm=float(np.mean(e)), median_cm=float(np.median(e)),
        max_cm=float(np.max(e)), n_matched=int(len(e)), n_est=n_est, n_gt=n_gt, alignment=al.alignment,
    )


def ate_files(est_path: str | Path, gt_path: str | Path, max_diff: float = MAX_DIFF_S) -> AteResult:
    return ate(read_tum(est_path), read_tum(gt_path), max_diff=max_diff)


def plot_trajectories(est: np.ndarray, gt: np.ndarray, out_png: str | Path | None = None,
                      title: str = "trajectory (aligned, x-y / x-z)", max_diff: float = MAX_DIFF_S) -> bytes:
    """PNG (bytes; also written atomically to ``out_png`` if given) of aligned est vs gt, two views."""
    import io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from bench.io import write_bytes

    al = align_and_errors(est, gt, max_diff=max_diff)
    fig, axes = plt.subplots(1, 2, figsize=(10, 4.5), layout="constrained")
    for ax, (i, j, lab) in zip(axes, [(0, 1, ("x [m]", "y [m]")), (0, 2, ("x [m]", "z [m]"))]):
        ax.plot(al.gt_xyz[:, i], al.gt_xyz[:, j], "k--", lw=1.2, label="ground truth")
        sc = ax.scatter(al.est_xyz[:, i], al.est_xyz[:, j], c=al.errors_cm, s=6, cmap="viridis", label="estimate")
        ax.set_xlabel(lab[0]); ax.set_ylabel(lab[1]); ax.set_aspect("equal", adjustable="datalim")
        ax.grid(alpha=0.3)
    fig.colorbar(sc, ax=axes, label="APE [cm]")
    axes[0].legend(loc="best", fontsize=8)
    rmse = float(np.sqrt(np.mean(al.errors_cm**2)))
    fig.suptitle(f"{title} — ATE RMSE {rmse:.2f} cm, {len(al.t)} poses")
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    data = buf.getvalue()
    if out_png is not None:
        write_bytes(out_png, data)
    return data
