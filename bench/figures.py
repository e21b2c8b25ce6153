"""Paper figures from run folders (read-only inputs; one PNG written atomically).

- ``uncertainty``: rendered sigma^2 (``renders/<protocol>/<pose>/%06d.unc.npy``) against the error of the
  same render w.r.t. ``renders/gt_frames`` -- per pixel (binned by sigma^2 quantiles: mean |depth error|
  and the PSNR of the bin's pixels) and per frame (mean sigma^2 vs depth L1 and vs PSNR), with Spearman
  rank correlations. A useful uncertainty has a positive correlation with depth error and a negative
  one with PSNR.
- ``lms-memory``: map size [MB] against keyframe index from ``memory.csv`` of two runs (with local-map
  selection and ``no-lms``), sub-map creations marked.
- ``mesh``: the run's fused mesh (``mesh.ply``) next to the reference mesh (found as the evaluator
  finds it, placed by ``gt_to_est.json``), ray-cast on the CPU with Open3D from a bird's-eye and an oblique camera inside
  the scene's box (up = mean camera up of ``traj_est.tum``), vertex colours with Lambert shading.
- ``loop-closure``: renders of a loop closure, ``renders/loop/<frame>/{before,adjusted,finetuned}/
  %06d.rgb.png``, next to the reference image (``renders/loop/<frame>/gt/`` or ``renders/gt_frames/``).
- ``quality-curve``: PSNR [dB] and depth L1 [cm] against mapping seconds of several runs, one column per
  scene (``config.yaml`` ``name``), one line per code revision (``metrics.json`` ``curve_code``, written by
  ``results/reference/quality_curve/timed_run.py``; runs without it form one series). x: the mapping
  thread's CPU seconds ``curve_mapping_cpu_s`` when every run has them, else wall ``mapping_s``.

Each ``*_figure`` function returns a :class:`FigureResult` (output path, numbers, summary lines); the data
loaders are separate from the plotting so they can be tested without images. Matplotlib is used through
its object API with the Agg canvas (no pyplot state).
"""
from __future__ import annotations

import math
from dataclasses import dataclass, field
from io import BytesIO
from pathlib import Path
from typing import Any

import numpy as np

from bench import io
from bench import runfolder as rf
from bench.errors import BenchError
from bench.eval.evaluate import find_gt_mesh, read_config, read_gt_to_est
from ngel.geometry.camera import pixel_dirs
from ngel.types import Intrinsics

KINDS = ("uncertainty", "lms-memory", "loop-closure", "mesh", "quality-curve")
LOOP_STAGES = ("before", "adjusted", "finetuned")
STAGE_TITLES = {"before": "before loop closure", "adjusted": "after adjustment", "finetuned": "after fine-tuning"}


@dataclass
class FigureResult:
    path: Path
    stats: dict[str, Any] = field(default_factory=dict)
    lines: list[str] = field(default_factory=list)


# ----------------------------------------------------------------------------- helpers

def _need(path: Path, what: str) -> Path:
    if not path.exists():
        raise BenchError(f"{path}: missing (needed by the {what} figure)")
    return path


def _run_dir(p: str | Path) -> Path:
    p = Path(p)
    if not p.is_dir():
        raise BenchError(f"{p}: not a run folder")
    return p


def _save(fig, out: Path) -> Path:
    from matplotlib.backends.backend_agg import FigureCanvasAgg

    FigureCanvasAgg(fig)
    buf = BytesIO()
    fig.savefig(buf, format="png", dpi=110, bbox_inches="tight")
    return io.write_bytes(out, buf.getvalue())


def _figure(w: float, h: float):
    from matplotlib.figure import Figure

    return Figure(figsize=(w, h), layout="constrained")


def spearman(x: np.ndarray, y: np.ndarray) -> float:
    """Spearman rank correlation; NaN when fewer than 3 finite pairs or an input is constant."""
    from scipy.stats import spearmanr

    x, y = np.asarray(x, np.float64).ravel(), np.asarray(y, np.float64).ravel()
    ok = np.isfinite(x) & np.isfinite(y)
    x, y = x[ok], y[ok]
    if len(x) < 3 or np.ptp(x) == 0 or np.ptp(y) == 0:
        return float("nan")
    return float(spearmanr(x, y).statistic)


def _rho(v: float) -> str:
    return "undefined (constant or too few values)" if not math.isfinite(v) else f"{v:+.3f}"


# ----------------------------------------------------------------------------- uncertainty

@dataclass
class UncertaintyData:
    protocol: str
    pose: str
    frames: list[int]
    pix_unc: np.ndarray  # sigma^2 of pixels with GT depth (subsampled)
    pix_depth_err_cm: np.ndarray  # |render - gt| [cm] of the same pixels
    pix_sq_err: np.ndarray  # colour squared error (mean over channels) of the same pixels
    frame_unc: np.ndarray  # mean sigma^2 per frame
    frame_depth_l1_cm: np.ndarray
    frame_psnr: np.ndarray


def _render_dirs(run: Path) -> dict[str, dict[str, Path]]:
    out: dict[str, dict[str, Path]] = {}
    root = run / "renders"
    for proto in sorted(p for p in root.glob("*") if p.is_dir() and p.name not in ("gt_frames", "loop")):
        for pose in ("gt", "est"):
            d = proto / pose
            if d.is_dir() and any(d.glob("*.unc.npy")):
                out.setdefault(proto.name, {})[pose] = d
    return out


def load_uncertainty(run_dir: str | Path, protocol: str | None = None, pose: str | None = None,
                     max_pixels: int = 200_000, seed: int = 0) -> UncertaintyData:
    from bench.eval.image import depth_l1_cm, psnr, read_depth, read_rgb

    run = _run_dir(run_dir)
    dirs = _render_dirs(run)
    if not dirs:
        raise BenchError(f"{run / 'renders'}: no <protocol>/<gt|est>/*.unc.npy renders (needed by the uncertainty "
                         f"figure; runs without a mapper have none)")
    if protocol is None:  # the every-k protocol covers the sequence evenly; else the first one
        protocol = next((p for p in dirs if p.startswith("every")), next(iter(dirs)))
    if protocol not in dirs:
        raise BenchError(f"{run / 'renders' / protocol}: no uncertainty renders (protocols with renders: "
                         f"{', '.join(dirs)})")
    if pose is None:
        pose = "gt" if "gt" in dirs[protocol] else "est"
    if pose not in dirs[protocol]:
        raise BenchError(f"{run / 'renders' / protocol / pose}: no uncertainty renders")
    d = dirs[protocol][pose]
    gt_dir = run / "renders" / "gt_frames"
    rng = np.random.default_rng(seed)
    files = sorted(d.glob("*.unc.npy"))
    per_frame_cap = max(1, max_pixels // len(files))
    frames, pu, pd, pc, fu, fd, fp = [], [], [], [], [], [], []
    for f in files:
        stem = f.name.removesuffix(".unc.npy")
        unc = np.load(f, allow_pickle=False).astype(np.float64)
        depth = read_depth(_need(d / f"{stem}.depth.png", "uncertainty"))
        rgb = read_rgb(_need(d / f"{stem}.rgb.png", "uncertainty"))
        gdepth = read_depth(_need(gt_dir / f"{stem}.depth.png", "uncertainty"))
        grgb = read_rgb(_need(gt_dir / f"{stem}.rgb.png", "uncertainty"))
        if not (unc.shape == depth.shape == gdepth.shape == rgb.shape[:2] == grgb.shape[:2]):
            raise BenchError(f"{f}: shape {unc.shape} does not match its depth {depth.shape} / GT {gdepth.shape}")
        frames.append(int(stem) if stem.isdigit() else len(frames))
        fu.append(float(np.mean(unc)))
        fd.append(depth_l1_cm(depth, gdepth))
        fp.append(psnr(rgb, grgb))
        valid = np.flatnonzero(gdepth.ravel() > 0)
        if len(valid) > per_frame_cap:
            valid = np.sort(rng.choice(valid, per_frame_cap, replace=False))
        pu.append(unc.ravel()[valid])
        pd.append(np.abs(depth.ravel()[valid] - gdepth.ravel()[valid]) * 100.0)
        sq = np.mean((np.clip(rgb, 0, 1) - np.clip(grgb, 0, 1)) ** 2, axis=2)
        pc.append(sq.ravel()[valid])
    return UncertaintyData(protocol, pose, frames, np.concatenate(pu), np.concatenate(pd), np.concatenate(pc),
                           np.array(fu), np.array(fd), np.array(fp))


def binned(x: np.ndarray, y: np.ndarray, n_bins: int = 20) -> dict[str, np.ndarray]:
    """Quantile bins of ``x``: per bin the median x, mean / 25th / 75th percentile of y, and its indices."""
    edges = np.unique(np.quantile(x, np.linspace(0, 1, n_bins + 1))) if len(x) else np.array([])
    if len(edges) < 2:
        edges = np.array([x.min(), x.max()]) if len(x) else np.array([0.0, 0.0])
    idx = np.clip(np.searchsorted(edges, x, side="right") - 1, 0, len(edges) - 2)
    out = {k: [] for k in ("x", "mean", "q25", "q75", "count")}
    groups = []
    for b in range(len(edges) - 1):
        m = idx == b
        if not m.any():
            continue
        yb = y[m]
        out["x"].append(float(np.median(x[m])))
        out["mean"].append(float(np.mean(yb)))
        out["q25"].append(float(np.quantile(yb, 0.25)))
        out["q75"].append(float(np.quantile(yb, 0.75)))
        out["count"].append(int(m.sum()))
        groups.append(np.flatnonzero(m))
    res = {k: np.array(v) for k, v in out.items()}
    res["groups"] = groups  # type: ignore[assignment]
    return res


def uncertainty_figure(run_dir: str | Path, out: str | Path | None = None, protocol: str | None = None,
                       pose: str | None = None) -> FigureResult:
    run = _run_dir(run_dir)
    u = load_uncertainty(run, protocol, pose)
    out = Path(out) if out else run / "figures" / "uncertainty.png"
    stats = {
        "n_frames": len(u.frames), "n_pixels": int(len(u.pix_unc)), "protocol": u.protocol, "pose": u.pose,
        "spearman_pixel_unc_vs_depth_err": spearman(u.pix_unc, u.pix_depth_err_cm),
        "spearman_pixel_unc_vs_color_err": spearman(u.pix_unc, u.pix_sq_err),
        "spearman_frame_unc_vs_depth_l1": spearman(u.frame_unc, u.frame_depth_l1_cm),
        "spearman_frame_unc_vs_psnr": spearman(u.frame_unc, u.frame_psnr),
    }
    fig = _figure(10, 7.5)
    ax = fig.subplots(2, 2)
    logx = bool(len(u.pix_unc)) and float(u.pix_unc.min()) > 0 and float(u.pix_unc.max()) > 10 * float(u.pix_unc.min())
    b = binned(u.pix_unc, u.pix_depth_err_cm)
    a = ax[0, 0]
    a.fill_between(b["x"], b["q25"], b["q75"], alpha=0.25, label="25-75 %")
    a.plot(b["x"], b["mean"], "o-", ms=3, label="mean")
    a.set(xlabel="rendered σ² (bin median)", ylabel="|depth error| [cm]",
          title=f"per pixel: ρ = {_rho(stats['spearman_pixel_unc_vs_depth_err'])}")
    a.legend(fontsize=8)
    a = ax[0, 1]
    bin_psnr = [-10 * math.log10(max(float(np.mean(u.pix_sq_err[g])), 1e-10)) for g in b["groups"]]
    a.plot(b["x"], bin_psnr, "o-", ms=3, color="C1")
    a.set(xlabel="rendered σ² (bin median)", ylabel="PSNR of the bin's pixels [dB]",
          title=f"per pixel: ρ(σ², colour error) = {_rho(stats['spearman_pixel_unc_vs_color_err'])}")
    a = ax[1, 0]
    a.scatter(u.frame_unc, u.frame_depth_l1_cm, s=12)
    a.set(xlabel="mean σ² of the frame", ylabel="depth L1 [cm]",
          title=f"per frame: ρ = {_rho(stats['spearman_frame_unc_vs_depth_l1'])}")
    a = ax[1, 1]
    a.scatter(u.frame_unc, u.frame_psnr, s=12, color="C1")
    a.set(xlabel="mean σ² of the frame", ylabel="PSNR [dB]",
          title=f"per frame: ρ = {_rho(stats['spearman_frame_unc_vs_psnr'])}")
    if logx:
        for a in (ax[0, 0], ax[0, 1]):
            a.set_xscale("log")
    fig.suptitle(f"Uncertainty vs error: {run.name} ({u.protocol}, {u.pose} poses, {len(u.frames)} frames)")
    _save(fig, out)
    lines = [f"{len(u.frames)} frames ({u.protocol}/{u.pose}), {len(u.pix_unc)} pixels",
             f"Spearman per pixel  σ² vs |depth error|: {_rho(stats['spearman_pixel_unc_vs_depth_err'])}",
             f"Spearman per pixel  σ² vs colour error:  {_rho(stats['spearman_pixel_unc_vs_color_err'])}",
             f"Spearman per frame  σ² vs depth L1:      {_rho(stats['spearman_frame_unc_vs_depth_l1'])}",
             f"Spearman per frame  σ² vs PSNR:          {_rho(stats['spearman_frame_unc_vs_psnr'])}"]
    return FigureResult(out, stats, lines)


# ----------------------------------------------------------------------------- LMS memory

@dataclass
class MemoryCurve:
    label: str
    kf_index: np.ndarray
    map_mb: np.ndarray
    n_submaps: np.ndarray


def read_memory(run_dir: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``memory.csv`` -> (kf_index, map MB, n_submaps)."""
    p = _need(_run_dir(run_dir) / rf.MEMORY, "lms-memory")
    m = rf.read_memory(p)
    if not len(m.kf_index):
        raise BenchError(f"{p}: no rows (the run integrated no keyframe, or had no mapper)")
    if m.n_submaps is None:
        raise BenchError(f"{p}: missing column(s) n_submaps")
    arr = np.stack([m.kf_index, m.map_bytes, m.n_submaps], axis=1)
    if np.isnan(arr).any():
        raise BenchError(f"{p}: non-numeric value")
    return arr[:, 0], arr[:, 1] / 1e6, arr[:, 2]


def _lms_label(run: Path) -> str:
    m = (read_config(run).get("mapper") or {})
    if "no-lms" in (m.get("ablations") or []):
        every = (m.get("submaps") or {}).get("new_every")
        return f"no LMS (new sub-map every {every} KF)" if every else "no LMS"
    if "single-map" in (m.get("ablations") or []):
        return "single map"
    return "with LMS"


def lms_memory_figure(run_a: str | Path, run_b: str | Path, out: str | Path | None = None) -> FigureResult:
    runs = [_run_dir(run_a), _run_dir(run_b)]
    curves = []
    for r in runs:
        k, mb, ns = read_memory(r)
        curves.append(MemoryCurve(_lms_label(r), k, mb, ns))
    if curves[0].label == curves[1].label:
        for c, r in zip(curves, runs):
            c.label = f"{c.label}: {r.name}"
    out = Path(out) if out else runs[0] / "figures" / "lms-memory.png"
    fig = _figure(7, 5.5)
    ax_mb, ax_n = fig.subplots(2, 1, sharex=True, height_ratios=[3, 1])
    stats, lines = {}, []
    for i, c in enumerate(curves):
        ax_mb.plot(c.kf_index, c.map_mb, "-", color=f"C{i}", label=c.label)
        new = np.flatnonzero(np.diff(c.n_submaps, prepend=c.n_submaps[0]) > 0)
        if len(new):
            ax_mb.plot(c.kf_index[new], c.map_mb[new], "^", color=f"C{i}", ms=5)
        ax_n.step(c.kf_index, c.n_submaps, where="post", color=f"C{i}")
        stats[c.label] = {"final_mb": float(c.map_mb[-1]), "peak_mb": float(c.map_mb.max()),
                          "n_submaps": int(c.n_submaps[-1]), "n_keyframes": int(len(c.kf_index))}
        lines.append(f"{c.label}: {c.map_mb[-1]:.2f} MB after {len(c.kf_index)} keyframes, "
                     f"{int(c.n_submaps[-1])} sub-maps (peak {c.map_mb.max():.2f} MB)")
    if curves[0].map_mb[-1] > 0:
        lines.append(f"ratio {curves[1].label} / {curves[0].label}: {curves[1].map_mb[-1] / curves[0].map_mb[-1]:.2f}")
    ax_mb.set(ylabel="map size [MB]", title="Map memory vs keyframes (▲ = new sub-map)")
    ax_mb.legend()
    ax_mb.grid(alpha=0.3)
    ax_n.set(xlabel="keyframe index", ylabel="sub-maps")
    ax_n.grid(alpha=0.3)
    _save(fig, out)
    return FigureResult(out, stats, lines)


# ----------------------------------------------------------------------------- loop closure

def loop_events(run_dir: str | Path) -> list[Path]:
    """``renders/loop/<frame>/`` folders that hold at least one stage's ``*.rgb.png``, in frame order."""
    root = Path(run_dir) / "renders" / "loop"
    evs = [d for d in root.glob("*") if d.is_dir() and any(any((d / s).glob("*.rgb.png")) for s in LOOP_STAGES)]
    return sorted(evs, key=lambda d: (0, int(d.name)) if d.name.isdigit() else (1, d.name))


def loop_closure_figure(run_dir: str | Path, out: str | Path | None = None, loop: str | None = None,
                        max_views: int = 4) -> FigureResult:
    from bench.eval.image import psnr, read_rgb

    run = _run_dir(run_dir)
    evs = loop_events(run)
    if not evs:
        raise BenchError(f"{run / 'renders' / 'loop'}: no loop-closure renders (expected renders/loop/<frame>/"
                         f"{{{','.join(LOOP_STAGES)}}}/*.rgb.png; the run had no loop closure, its mapper does "
                         f"not write them, or it took none: eval.loop_figure, off by default in real-time replay)")
    if loop is None:
        ev = evs[-1]
    else:
        match = [d for d in evs if d.name == str(loop) or (d.name.isdigit() and str(loop).isdigit()
                                                            and int(d.name) == int(loop))]
        if not match:
            raise BenchError(f"{run / 'renders' / 'loop' / str(loop)}: no such loop event "
                             f"(have {', '.join(d.name for d in evs)})")
        ev = match[0]
    names = sorted({p.name for s in LOOP_STAGES for p in (ev / s).glob("*.rgb.png")})
    if len(names) > max_views:
        names = [names[int(i)] for i in np.linspace(0, len(names) - 1, max_views).round()]
    cols = [*LOOP_STAGES, "gt"]
    out = Path(out) if out else run / "figures" / f"loop-closure-{ev.name}.png"
    fig = _figure(3.0 * len(cols), 2.4 * len(names) + 0.6)
    axes = np.atleast_2d(fig.subplots(len(names), len(cols), squeeze=False))
    stats: dict[str, Any] = {"loop": ev.name, "views": [n.removesuffix(".rgb.png") for n in names], "psnr": {}}
    absent = [s for s in LOOP_STAGES if not any((ev / s).glob("*.rgb.png"))]
    for i, name in enumerate(names):
        gt_path = next((p for p in (ev / "gt" / name, run / "renders" / "gt_frames" / name) if p.is_file()), None)
        gt = read_rgb(gt_path) if gt_path else None
        for j, col in enumerate(cols):
            a = axes[i, j]
            a.set_xticks([])
            a.set_yticks([])
            p = gt_path if col == "gt" else ev / col / name
            title = "reference (GT)" if col == "gt" else STAGE_TITLES[col]
            if p is None or not p.is_file():
                a.set_facecolor("0.85")
                a.text(0.5, 0.5, "not written", ha="center", va="center", transform=a.transAxes, color="0.3")
            else:
                img = read_rgb(p)
                a.imshow(np.clip(img, 0, 1))
                if col != "gt" and gt is not None and gt.shape == img.shape:
                    v = psnr(img, gt)
                    stats["psnr"].setdefault(col, []).append(v)
                    title += f"\nPSNR {v:.2f} dB"
            if i == 0 or col != "gt":
                a.set_title(title, fontsize=9)
            if j == 0:
                a.set_ylabel(f"frame {name.removesuffix('.rgb.png')}", fontsize=9)
    fig.suptitle(f"Loop closure at frame {ev.name}: {run.name}")
    _save(fig, out)
    lines = [f"loop event {ev.name} ({len(evs)} in run), {len(names)} views"]
    for s in LOOP_STAGES:
        v = stats["psnr"].get(s)
        lines.append(f"{STAGE_TITLES[s]}: " + (f"mean PSNR {np.mean(v):.2f} dB" if v else
                                              ("not written" if s in absent else "no reference image")))
    return FigureResult(out, stats, lines)


# ----------------------------------------------------------------------------- mesh
def _read_ply_mesh(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray | None]:
    from bench.eval.mesh import read_triangle_mesh

    m = read_triangle_mesh(path)
    v, f = np.asarray(m.vertices, np.float64), np.asarray(m.triangles, np.int64)
    if len(f) == 0:
        raise BenchError(f"{path}: mesh has no triangles")
    c = np.asarray(m.vertex_colors, np.float64) if m.has_vertex_colors() else None
    return v, f, c


def _look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    """Camera-to-world 4x4 (OpenCV axes: z forward, y down) at ``eye`` looking at ``target``."""
    z = target - eye
    z = z / np.linalg.norm(z)
    x = np.cross(z, -up)
    if np.linalg.norm(x) < 1e-6:
        x = np.cross(z, np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0]))
    x = x / np.linalg.norm(x)
    T = np.eye(4)
    T[:3, 0], T[:3, 1], T[:3, 2], T[:3, 3] = x, np.cross(z, x), z, eye
    return T


def raycast_mesh(v: np.ndarray, f: np.ndarray, c: np.ndarray | None, c2w: np.ndarray, size: tuple[int, int] = (480, 360),
                 fov_deg: float = 90.0) -> tuple[np.ndarray, float]:
    """Shaded (H, W, 3) image in [0, 1] of a triangle mesh (world metres) from camera-to-world ``c2w``
    and the fraction of pixels that hit it. Colour: barycentric vertex colour (grey without) times
    ``0.25 + 0.75 |n . view|``."""
    import open3d as o3d

    w, h = size
    fx = 0.5 * w / math.tan(math.radians(fov_deg) / 2)
    K = Intrinsics(fx, fx, w / 2 - 0.5, h / 2 - 0.5, w, h)  # principal point at the image centre
    u, vv = np.meshgrid(np.arange(w, dtype=np.float64), np.arange(h, dtype=np.float64))
    d = pixel_dirs(K, u, vv).reshape(-1, 3) @ c2w[:3, :3].T
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    rays = np.concatenate([np.broadcast_to(c2w[:3, 3], d.shape), d], 1).astype(np.float32)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.core.Tensor(v.astype(np.float32)), o3d.core.Tensor(f.astype(np.uint32)))
    ans = scene.cast_rays(o3d.core.Tensor(rays))
    hit = np.isfinite(ans["t_hit"].numpy())
    prim = ans["primitive_ids"].numpy().astype(np.int64)
    uv = ans["primitive_uvs"].numpy()
    nrm = ans["primitive_normals"].numpy()
    img = np.ones((h * w, 3))
    if hit.any():
        tri = f[prim[hit]]
        if c is not None and len(c) == len(v):
            bw = np.stack([1 - uv[hit, 0] - uv[hit, 1], uv[hit, 0], uv[hit, 1]], 1)
            col = np.einsum("nk,nkc->nc", bw, c[tri])
        else:
            col = np.full((int(hit.sum()), 3), 0.7)
        shade = 0.25 + 0.75 * np.abs(np.sum(nrm[hit] * d[hit], 1))
        img[hit] = np.clip(col * shade[:, None], 0, 1)
    return img.reshape(h, w, 3), float(hit.mean())


def _traj_up(run: Path) -> np.ndarray | None:
    """World up direction: the mean camera up (-y, OpenCV axes) over ``traj_est.tum``, None without it."""
    try:
        a = rf.read_tum(run / rf.TRAJ_EST)
    except (OSError, BenchError):
        return None
    if len(a) == 0:
        return None
    from scipy.spatial.transform import Rotation

    up = -Rotation.from_quat(a[:, 4:8]).as_matrix()[:, :, 1].mean(0)  # scipy quats are x, y, z, w
    n = np.linalg.norm(up)
    return up / n if n > 1e-6 else None


def mesh_figure(run_dir: str | Path, out: str | Path | None = None) -> FigureResult:
    """Reconstructed vs reference mesh from two cameras (see module docstring)."""
    run = _run_dir(run_dir)
    v, f, c = _read_ply_mesh(_need(run / rf.MESH, "mesh"))
    meshes = [("reconstruction (mesh.ply)", v, f, c)]
    gp = find_gt_mesh(run, read_config(run), {})
    if gp is not None:
        gv, gf, gc = _read_ply_mesh(gp)
        T = read_gt_to_est(run)
        if T is not None:
            gv = gv @ T[:3, :3].T + T[:3, 3]
        meshes.append((f"reference ({gp.name})", gv, gf, gc))
    ref_v = meshes[-1][1]
    up = _traj_up(run)
    if up is None:
        ext = ref_v.max(0) - ref_v.min(0)
        up = np.eye(3)[int(np.argmin(ext))]
    lo, hi = np.percentile(ref_v, 1, axis=0), np.percentile(ref_v, 99, axis=0)
    centre = (lo + hi) / 2
    h_lo, h_hi = float((ref_v @ up).min()), float(np.percentile(ref_v @ up, 98))
    horiz = centre - (centre @ up) * up
    # bird's eye: just under the top of the scene looking down; oblique: a high box corner -> centre
    eye_top = horiz + (h_hi - 0.08 * (h_hi - h_lo)) * up
    fwd = np.cross(up, np.eye(3)[int(np.argmin(np.abs(np.eye(3) @ up)))])
    cams = {"bird's eye": _look_at(eye_top, eye_top - up + 1e-3 * fwd, fwd),
            "oblique": None}
    corner = lo + 0.85 * (hi - lo)
    corner = corner - (corner @ up) * up + (h_lo + 0.8 * (h_hi - h_lo)) * up
    tgt = horiz + (h_lo + 0.3 * (h_hi - h_lo)) * up
    cams["oblique"] = _look_at(corner, tgt, up)
    fig = _figure(4.2 * len(cams), 3.4 * len(meshes))
    axes = fig.subplots(len(meshes), len(cams), squeeze=False)
    stats: dict[str, Any] = {}
    for i, (name, mv, mf, mc) in enumerate(meshes):
        for j, (cn, T) in enumerate(cams.items()):
            img, frac = raycast_mesh(mv, mf, mc, T)
            axes[i][j].imshow(img)
            axes[i][j].set_axis_off()
            axes[i][j].set_title(f"{name}, {cn}", fontsize=8)
            stats[f"{'rec' if i == 0 else 'gt'}_{cn.split()[0].replace(chr(39), '')}_hit_fraction"] = round(frac, 4)
    stats.update(n_vertices=int(len(v)), n_faces=int(len(f)))
    out = Path(out) if out else run / "figures" / "mesh.png"
    path = _save(fig, out)
    lines = [f"mesh: {len(v)} vertices, {len(f)} faces" + ("" if len(meshes) > 1 else " (no reference mesh)")]
    lines += [f"{k}: {val}" for k, val in stats.items() if k.endswith("hit_fraction")]
    return FigureResult(path, stats, lines)


CURVE_X_KEYS = ("curve_mapping_cpu_s", "mapping_s", "curve_mapping_s")


def _num(v: Any) -> str:
    return f"{v:.2f}" if isinstance(v, (int, float)) else "n/a"


def load_quality_curve(runs: list[str | Path]) -> tuple[str, list[dict[str, Any]]]:
    """The points of the quality-curve figure: (x key, rows of scene / series / x / psnr / depth_l1_cm /
    map_mb / run), rows sorted by scene, series, x. The x key is the first of :data:`CURVE_X_KEYS` that
    every run has."""
    recs = []
    for r in runs:
        run = _run_dir(r)
        m = rf.read_metrics(run)
        cfg = rf.read_config(run) or {}
        recs.append((run, m, str(cfg.get("name") or run.name)))
    x_key = next((k for k in CURVE_X_KEYS if all(isinstance(m.get(k), (int, float)) for _, m, _ in recs)), None)
    if x_key is None:
        raise BenchError(f"quality-curve: not every run has one of {', '.join(CURVE_X_KEYS)} in its metrics")
    rows = [{"scene": scene, "series": str(m.get("curve_code") or "runs"), "x": float(m[x_key]),
             "psnr": m.get("psnr"), "depth_l1_cm": m.get("depth_l1_cm"), "map_mb": m.get("map_mb"), "run": str(run)}
            for run, m, scene in recs]
    return x_key, sorted(rows, key=lambda d: (d["scene"], d["series"], d["x"]))


def quality_curve_figure(runs: list[str | Path], out: str | Path | None = None,
                         labels: dict[str, str] | None = None) -> FigureResult:
    """PSNR and depth L1 against mapping seconds (module docstring); ``labels``: series -> legend name."""
    x_key, rows = load_quality_curve(runs)
    scenes = sorted({d["scene"] for d in rows})
    fig = _figure(4.2 * len(scenes), 6.0)
    axes = fig.subplots(2, len(scenes), squeeze=False)
    lines = []
    for j, scene in enumerate(scenes):
        for series in sorted({d["series"] for d in rows if d["scene"] == scene}):
            pts = [d for d in rows if d["scene"] == scene and d["series"] == series]
            name = (labels or {}).get(series, Path(series).name)
            for i, key in enumerate(("psnr", "depth_l1_cm")):
                ok = [d for d in pts if isinstance(d[key], (int, float))]
                axes[i, j].plot([d["x"] for d in ok], [d[key] for d in ok], "o-", label=name)
            lines += [f"{scene} {name}: x {d['x']:.1f} s, PSNR {_num(d['psnr'])} dB, depth L1 {_num(d['depth_l1_cm'])} cm "
                      f"({d['run']})" for d in pts]
        axes[0, j].set_title(scene)
        axes[0, j].set_ylabel("PSNR [dB]")
        axes[1, j].set_ylabel("depth L1 [cm]")
        axes[1, j].set_xlabel(f"mapping seconds ({x_key})")
        axes[0, j].legend(fontsize=8)
    path = _save(fig, Path(out) if out else _run_dir(runs[0]) / "figures" / "quality-curve.png")
    return FigureResult(path, {"x_key": x_key, "points": rows}, lines)


def make_figure(kind: str, runs: list[str | Path], out: str | Path | None = None, **kw: Any) -> FigureResult:
    """Dispatch by figure name (the CLI's entry point)."""
    if kind == "quality-curve":
        return quality_curve_figure(runs, out, labels=kw.get("labels"))
    if kind == "lms-memory":
        if len(runs) != 2:
            raise BenchError("lms-memory needs two run folders (with LMS and with the no-lms ablation)")
        return lms_memory_figure(runs[0], runs[1], out)
    if kind not in KINDS:
        raise BenchError(f"unknown figure '{kind}' ({', '.join(KINDS)})")
    if len(runs) != 1:
        raise BenchError(f"the {kind} figure takes one run folder, got {len(runs)}")
    if kind == "mesh":
        return mesh_figure(runs[0], out)
    if kind == "uncertainty":
        return uncertainty_figure(runs[0], out, protocol=kw.get("protocol"), pose=kw.get("pose"))
    return loop_closure_figure(runs[0], out, loop=kw.get("loop"))
