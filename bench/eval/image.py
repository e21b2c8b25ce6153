"""Image metrics on rendered vs ground-truth frames (pure numpy core + file readers).

Conventions:
- colour: float arrays (H, W, 3) in [0, 1] (8-bit files are divided by 255);
- depth: float metres (H, W), 0 = no depth (16-bit PNG / ``depth_scale``, default 5000).

Depth L1 [cm] is the mean of ``|render - gt|`` over pixels with valid GT depth (``gt > 0``).
Pixels where the render has *no* depth (0) still count, as ``|0 - gt|``: a hole in the map is an
error, not a pixel to skip. This follows the Co-SLAM / Vox-Fusion ``not_counting_missing_depth``
evaluation (mask on the ground truth only); NICE-SLAM's original mesh-render variant averages over all
pixels including GT holes, and some forks mask on the render instead (which hides holes) — neither is
done here. Per-frame values are averaged over frames.

PSNR: per frame ``-10 log10(MSE)`` with MSE over all pixels and channels on [0, 1] (clipped), then
the mean over frames. SSIM: ``skimage.metrics.structural_similarity(data_range=1, channel_axis=-1)``.
LPIPS: AlexNet v0.1 (:mod:`bench.eval.lpips`), inputs mapped to [-1, 1].
"""
from __future__ import annotations

import hashlib
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

from bench.errors import BenchError
from bench.runfolder import DEPTH_PNG_SCALE
from ngel.textfile import read_text

DEPTH_SCALE = DEPTH_PNG_SCALE  # the run folder's depth encoding (bench.runfolder)
PSNR_CAP_DB = 100.0  # identical images: report a finite cap instead of +inf


# ----------------------------------------------------------------------------- core metrics
def _pair(a: np.ndarray, b: np.ndarray, what: str) -> tuple[np.ndarray, np.ndarray]:
    a = np.asarray(a, dtype=np.float64)
    b = np.asarray(b, dtype=np.float64)
    if a.shape != b.shape:
        raise BenchError(f"{what}: shape mismatch {a.shape} vs {b.shape}")
    return a, b


def psnr(pred: np.ndarray, gt: np.ndarray) -> float:
    """PSNR [dB] of images in [0, 1] (values are clipped to [0, 1]); MSE over all pixels and channels."""
    a, b = _pair(pred, gt, "psnr")
    mse = float(np.mean((np.clip(a, 0, 1) - np.clip(b, 0, 1)) ** 2))
    if mse <= 10 ** (-PSNR_CAP_DB / 10):
        return PSNR_CAP_DB
    return float(-10.0 * np.log10(mse))


def ssim(pred: np.ndarray, gt: np.ndarray) -> float:
    """SSIM of (H, W, 3) or (H, W) images in [0, 1] (skimage, data_range=1, 7x7 uniform window)."""
    from skimage.metrics import structural_similarity

    a, b = _pair(pred, gt, "ssim")
    a, b = np.clip(a, 0, 1), np.clip(b, 0, 1)
    kw = {"channel_axis": -1} if a.ndim == 3 else {}
    return float(structural_similarity(a, b, data_range=1.0, **kw))


def lpips(pred: np.ndarray, gt: np.ndarray, weights: str | Path | None = None) -> float:
    """LPIPS-Alex v0.1 of (H, W, 3) images in [0, 1]."""
    from bench.eval import lpips as _lp

    a, b = _pair(pred, gt, "lpips")
    if a.ndim != 3 or a.shape[-1] != 3:
        raise BenchError(f"lpips: need (H, W, 3) colour images, got {a.shape}")
    return _lp.lpips_distance(np.clip(a, 0, 1), np.clip(b, 0, 1), _lp.load_model(weights))


def depth_l1_cm(pred_m: np.ndarray, gt_m: np.ndarray) -> float:
    """Mean |pred - gt| in cm over pixels with gt > 0 (pred 0 = hole, counted as |0 - gt|). NaN if none."""
    a, b = _pair(pred_m, gt_m, "depth-l1")
    valid = np.isfinite(b) & (b > 0)
    if not valid.any():
        return float("nan")
    p = np.where(np.isfinite(a), a, 0.0)
    return float(np.mean(np.abs(p[valid] - b[valid])) * 100.0)


# ----------------------------------------------------------------------------- readers
def _require_file(path: Path, what: str = "image") -> None:
    """FileNotFoundError naming ``path`` unless it is a file (a folder is said to be one)."""
    if not path.is_file():
        raise FileNotFoundError(f"{path}: {'a folder, not an image file' if path.is_dir() else f'no such {what}'}")


def read_rgb(path: str | Path) -> np.ndarray:
    """8-bit (or 16-bit) colour image -> float64 RGB (H, W, 3) in [0, 1]."""
    import cv2

    path = Path(path)
    _require_file(path)
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise BenchError(f"{path}: not a readable image")
    scale = 65535.0 if img.dtype == np.uint16 else 255.0
    if img.ndim == 2:
        img = np.repeat(img[..., None], 3, axis=2)
    elif img.shape[2] == 4:
        img = cv2.cvtColor(img, cv2.COLOR_BGRA2RGB)
    else:
        img = img[..., ::-1]
    return img.astype(np.float64) / scale


def read_depth(path: str | Path, depth_scale: float = DEPTH_SCALE) -> np.ndarray:
    """16-bit depth PNG -> float64 metres (value / depth_scale, 0 = no depth); ``.npy`` read as metres."""
    import cv2

    path = Path(path)
    _require_file(path, "depth image")
    if path.suffix == ".npy":
        return np.load(path, allow_pickle=False).astype(np.float64)
    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise BenchError(f"{path}: not a readable image")
    if img.ndim != 2 or img.dtype != np.uint16:
        raise BenchError(f"{path}: expected a single-channel 16-bit depth PNG, got {img.dtype} {img.shape}")
    if not (0 < depth_scale < float("inf")):
        raise BenchError(f"depth scale must be a finite number > 0, got {depth_scale}")
    return img.astype(np.float64) / float(depth_scale)


METRICS = ("psnr", "ssim", "lpips", "depth-l1")


def _image_kind(path: Path) -> str:
    """``"8-bit colour"`` / ``"16-bit single-channel"`` ... of an image file (header only)."""
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None:
        raise BenchError(f"{path}: not a readable image")
    bits = {np.dtype(np.uint8): "8-bit", np.dtype(np.uint16): "16-bit"}.get(img.dtype, str(img.dtype))
    return f"{bits} {'single-channel' if img.ndim == 2 else 'colour'}"


def compare_files(metric: str, a: str | Path, b: str | Path, depth_scale: float = DEPTH_SCALE,
                  lpips_weights: str | Path | None = None) -> float:
    """The value of ``metric`` between image files ``a`` (prediction) and ``b`` (ground truth).

    Colour metrics need two 8-bit colour images (a 16-bit depth image is refused, not rescaled
    into [0, 1]); ``depth-l1`` needs two 16-bit depth images (or ``.npy`` metres) and a reference
    with at least one valid pixel."""
    a, b = Path(a), Path(b)
    if metric == "depth-l1":
        ref = read_depth(b, depth_scale)
        if not (np.isfinite(ref) & (ref > 0)).any():
            raise BenchError(f"{b}: reference depth has no valid pixel (all zero): depth-l1 is undefined")
        return depth_l1_cm(read_depth(a, depth_scale), ref)
    fn = {"psnr": psnr, "ssim": ssim, "lpips": lpips}.get(metric)
    if fn is None:
        raise BenchError(f"unknown metric {metric!r} (choose from {', '.join(METRICS)})")
    for p in (a, b):
        _require_file(p)
    ka, kb = _image_kind(a), _image_kind(b)
    for p, k in ((a, ka), (b, kb)):
        if k != "8-bit colour":
            raise BenchError(f"{p}: {k} image; {metric} compares 8-bit colour images "
                             f"(use depth-l1 for 16-bit depth)")
    if metric == "lpips":
        return lpips(read_rgb(a), read_rgb(b), weights=lpips_weights)
    return fn(read_rgb(a), read_rgb(b))


def no_submap_pct(path: str | Path) -> float:
    """Percentage of the pixels of a ``.submap.png`` (16-bit, chosen sub-map + 1) that are 0: no sub-map."""
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if img is None or img.ndim != 2 or img.dtype != np.uint16:
        raise BenchError(f"{path}: expected a single-channel 16-bit sub-map index PNG")
    return float(np.mean(img == 0) * 100.0)


# ----------------------------------------------------------------------------- render folders
@dataclass(frozen=True)
class RenderResult:
    """Means over ``n_frames`` evaluated frames (NaN where a metric had no input). ``no_submap_pct``:
    mean over the frames with a ``%06d.submap.png`` of the percentage of its pixels that are 0 there
    (sub-map index -1: no sub-map observed the pixel, a hole in the map)."""

    depth_l1_cm: float
    psnr: float
    ssim: float
    lpips: float
    n_frames: int
    n_depth: int
    n_rgb: int
    notes: tuple[str, ...] = ()
    no_submap_pct: float = float("nan")  # percent of pixels no sub-map rendered (fused views with a .submap.png)

    def as_dict(self) -> dict:
        d = asdict(self)
        d["notes"] = list(self.notes)
        return d


def read_frames_txt(path: Path) -> list[int]:
    out = []
    for tok in read_text(path, "frame list").replace(",", " ").split():
        try:
            out.append(int(tok))
        except ValueError:
            raise BenchError(f"{path}: not a frame index: {tok!r}") from None
    return out


# per-view colour metrics (PSNR, SSIM, LPIPS or None) keyed by the two images' bytes: the protocols
# share frames, and a run on GT poses writes the same render for both pose sources
ColourCache = dict[tuple[bytes, bytes], tuple[float, float, float | None]]


def _digest(path: Path) -> bytes:
    return hashlib.blake2b(path.read_bytes(), digest_size=16).digest()


def evaluate_renders(render_dir: str | Path, gt_dir: str | Path, frames: list[int] | None = None,
                     depth_scale: float = DEPTH_SCALE, with_lpips: bool = True,
                     lpips_weights: str | Path | None = None, cache: ColourCache | None = None) -> RenderResult:
    """Metrics over ``render_dir/%06d.{rgb,depth}.png`` vs ``gt_dir/%06d.{rgb,depth}.png``.

    ``frames`` defaults to every index with a render. Frames whose files are missing are skipped
    (and noted); LPIPS is skipped with a note when its weights are absent. ``cache``: colour metrics
    of image pairs already evaluated (same bytes, same numbers), shared across calls by the caller.
    """
    render_dir, gt_dir = Path(render_dir), Path(gt_dir)
    if frames is None:
        frames = sorted({int(p.name.split(".")[0]) for p in render_dir.glob("*.rgb.png")}
                        | {int(p.name.split(".")[0]) for p in render_dir.glob("*.depth.png")})
    notes: list[str] = []
    d_l1, ps, ss, lp, holes = [], [], [], [], []
    model = None
    if with_lpips:
        from bench.eval import lpips as _lp

        try:
            model = _lp.load_model(lpips_weights)
        except BenchError as e:
            notes.append(f"lpips skipped: {e}")
    missing = 0
    from bench import progress

    for i in progress.iterate(frames, f"eval {render_dir.parent.name}/{render_dir.name}", "frame"):
        r_rgb, g_rgb = render_dir / f"{i:06d}.rgb.png", gt_dir / f"{i:06d}.rgb.png"
        r_d, g_d = render_dir / f"{i:06d}.depth.png", gt_dir / f"{i:06d}.depth.png"
        if r_rgb.is_file() and g_rgb.is_file():
            key = (_digest(r_rgb), _digest(g_rgb)) if cache is not None else None
            hit = cache.get(key) if cache is not None and key is not None else None
            if hit is None or (model is not None and hit[2] is None):
                a, b = read_rgb(r_rgb), read_rgb(g_rgb)
                if a.shape != b.shape:
                    raise BenchError(f"{r_rgb}: size {a.shape[1]}x{a.shape[0]} differs from ground truth {g_rgb} "
                                     f"({b.shape[1]}x{b.shape[0]})")
                lp_v = None
                if model is not None:
                    from bench.eval import lpips as _lp

                    try:
                        lp_v = _lp.lpips_distance(np.clip(a, 0, 1), np.clip(b, 0, 1), model)
                    except BenchError as e:
                        notes.append(f"lpips skipped: {e}")
                        model = None
                hit = (psnr(a, b), ssim(a, b), lp_v)
                if cache is not None and key is not None:
                    cache[key] = hit
            ps.append(hit[0])
            ss.append(hit[1])
            if model is not None and hit[2] is not None:
                lp.append(hit[2])
        else:
            missing += 1
        if r_d.is_file() and g_d.is_file():
            v = depth_l1_cm(read_depth(r_d, depth_scale), read_depth(g_d, depth_scale))
            if np.isfinite(v):
                d_l1.append(v)
        r_s = render_dir / f"{i:06d}.submap.png"
        if r_s.is_file():
            holes.append(no_submap_pct(r_s))
    if missing:
        notes.append(f"{missing} of {len(frames)} frames lack a colour render or GT image")

    def m(x: list[float]) -> float:
        return float(np.mean(x)) if x else float("nan")

    return RenderResult(depth_l1_cm=m(d_l1), psnr=m(ps), ssim=m(ss), lpips=m(lp), n_frames=len(frames),
                        n_depth=len(d_l1), n_rgb=len(ps), notes=tuple(notes), no_submap_pct=m(holes))
