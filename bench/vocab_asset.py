"""Default ORB vocabulary asset: ``<cache>/orbvoc_ngel_k10L6.txt``, trained at set-up.

The usual ``ORBvoc.txt`` cannot be downloaded here, so we train a DBoW2 vocabulary (see
``ngel.tracking.vocab``) from images that exist on any machine and are disjoint from every
benchmark sequence (nothing under the shared data folder or the datasets is read):

- procedurally generated images (multi-octave value noise, random polygons, rectangles, ellipses,
  lines, chequer patches and text, blurred and noised), seeded;
- renders of ``bench.synth``'s synthetic room with a seed (``SYNTH_SEED``) that no benchmark
  scene uses, when that module is installed;
- the images bundled with scikit-image (``skimage/data/*.png|jpg``, nothing that needs a download)
  and matplotlib's ``sample_data``, each also seen through random perspective warps.

A JSON sidecar (``.json`` next to the vocabulary) records the sources, counts, seed and timings.
"""
from __future__ import annotations

import json
import os
import sys
import tempfile
import time
from pathlib import Path
from typing import Iterator

import numpy as np

from ngel.tracking import vocab as V

DEFAULT_NAME = "orbvoc_ngel_k10L6.txt"
DEFAULT_K = 10
DEFAULT_LEVELS = 6
SEED = 20261213
SYNTH_SEED = 987_654  # must differ from every benchmark scene's seed
IMAGE_SIZE = (640, 480)  # w, h
N_PROCEDURAL = 240
N_WARPS_PER_BUNDLED = 6
N_SYNTH_FRAMES = 30
MAX_DESCRIPTORS = 400_000


class VocabMissing(FileNotFoundError):
    pass


# ----------------------------------------------------------------------------- images

def _value_noise(rng: np.random.Generator, h: int, w: int) -> np.ndarray:
    import cv2

    out = np.zeros((h, w), np.float32)
    amp = 1.0
    for cells in (4, 8, 16, 32, 64, 128):
        g = rng.random((max(2, cells * h // w), cells)).astype(np.float32)
        out += amp * cv2.resize(g, (w, h), interpolation=cv2.INTER_CUBIC)
        amp *= rng.uniform(0.45, 0.75)
    out -= out.min()
    return out / max(float(out.max()), 1e-6)


def procedural_image(rng: np.random.Generator, size: tuple[int, int] = IMAGE_SIZE) -> np.ndarray:
    """A cluttered, man-made-looking RGB uint8 image (edges, corners, texture, text)."""
    import cv2

    w, h = size
    base = _value_noise(rng, h, w)
    c0, c1 = rng.integers(0, 256, 3), rng.integers(0, 256, 3)
    img = (c0[None, None] * (1 - base[..., None]) + c1[None, None] * base[..., None]).astype(np.uint8)
    img = np.ascontiguousarray(img)
    for _ in range(int(rng.integers(15, 60))):
        col = tuple(int(c) for c in rng.integers(0, 256, 3))
        kind = rng.integers(0, 7)
        x, y = int(rng.integers(0, w)), int(rng.integers(0, h))
        s = int(rng.integers(8, max(9, w // 3)))
        if kind == 0:
            cv2.rectangle(img, (x, y), (x + s, y + int(rng.integers(8, s + 9))), col, -1 if rng.random() < 0.7 else 2)
        elif kind == 1:
            cv2.ellipse(img, (x, y), (s // 2, int(rng.integers(4, s // 2 + 5))), float(rng.uniform(0, 180)), 0, 360, col, -1)
        elif kind == 2:
            pts = (np.array([x, y]) + rng.integers(-s, s, (int(rng.integers(3, 7)), 2))).astype(np.int32)
            cv2.fillPoly(img, [pts], col)
        elif kind == 3:
            cv2.line(img, (x, y), (x + int(rng.integers(-s, s)), y + int(rng.integers(-s, s))), col, int(rng.integers(1, 5)))
        elif kind == 4:
            cv2.putText(img, "".join(chr(int(c)) for c in rng.integers(33, 126, int(rng.integers(3, 12)))),
                        (x, y), int(rng.integers(0, 8)), float(rng.uniform(0.4, 2.0)), col, int(rng.integers(1, 4)))
        elif kind == 5:  # chequer / stripes patch
            cell = int(rng.integers(3, 16))
            n = max(1, s // cell)
            pat = (np.indices((n, n)).sum(0) % 2).astype(np.uint8) if rng.random() < 0.6 else \
                (np.arange(n)[None, :].repeat(n, 0) % 2).astype(np.uint8)
            patch = cv2.resize(pat * 255, (n * cell, n * cell), interpolation=cv2.INTER_NEAREST)
            y1, x1 = min(h, y + patch.shape[0]), min(w, x + patch.shape[1])
            region = img[y:y1, x:x1]
            m = patch[: y1 - y, : x1 - x] > 0
            region[m] = col
        else:  # textured blob from another noise field
            tex = (_value_noise(rng, 64, 64) * 255).astype(np.uint8)
            tex = cv2.resize(tex, (s, s))
            y1, x1 = min(h, y + s), min(w, x + s)
            img[y:y1, x:x1] = tex[: y1 - y, : x1 - x, None]
    if rng.random() < 0.5:
        k = int(rng.choice([3, 5]))
        img = cv2.GaussianBlur(img, (k, k), 0)
    img = np.clip(img.astype(np.int16) + rng.normal(0, rng.uniform(1, 6), img.shape), 0, 255).astype(np.uint8)
    return img


def bundled_image_paths() -> list[Path]:
    """Images shipped inside installed packages (no download)."""
    paths: list[Path] = []
    try:
        import skimage

        d = Path(skimage.__file__).parent / "data"
        paths += sorted(p for p in d.iterdir() if p.suffix.lower() in (".png", ".jpg", ".jpeg"))
    except ImportError:
        pass
    try:
        import matplotlib

        d = Path(matplotlib.get_data_path()) / "sample_data"
        if d.is_dir():
            paths += sorted(p for p in d.iterdir() if p.suffix.lower() in (".png", ".jpg", ".jpeg"))
    except ImportError:
        pass
    return paths


def _read_rgb(path: Path) -> np.ndarray | None:
    import cv2

    img = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if img is None or min(img.shape[:2]) < 64:
        return None
    return cv2.cvtColor(img, cv2.COLOR_BGR2RGB)


def random_warp(img: np.ndarray, rng: np.random.Generator, size: tuple[int, int] = IMAGE_SIZE) -> np.ndarray:
    """A random perspective view of ``img`` filling a ``size`` image (viewpoint/scale change)."""
    import cv2

    h, w = img.shape[:2]
    W, H = size
    scale = max(W / w, H / h) * rng.uniform(1.0, 2.2)
    src = np.float32([[0, 0], [W, 0], [W, H], [0, H]])
    jitter = rng.uniform(-0.12, 0.12, (4, 2)) * np.float32([W, H])
    dst = (src + jitter).astype(np.float32)
    Hm = cv2.getPerspectiveTransform(dst, src)
    S = np.diag([scale, scale, 1.0])
    ang = np.radians(rng.uniform(-25, 25))
    c, s = np.cos(ang), np.sin(ang)
    R = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])
    # place a random window of the scaled image in view
    tx = -rng.uniform(0, max(1.0, w * scale - W))
    ty = -rng.uniform(0, max(1.0, h * scale - H))
    T = np.array([[1, 0, tx], [0, 1, ty], [0, 0, 1.0]])
    C = np.array([[1, 0, W / 2], [0, 1, H / 2], [0, 0, 1.0]]) @ R @ np.array([[1, 0, -W / 2], [0, 1, -H / 2], [0, 0, 1.0]])
    M = Hm @ C @ T @ S
    out = cv2.warpPerspective(img, M, (W, H), borderMode=cv2.BORDER_REFLECT)
    gain = rng.uniform(0.7, 1.3)
    return np.clip(out.astype(np.float32) * gain + rng.uniform(-20, 20), 0, 255).astype(np.uint8)


def synth_images(n_frames: int = N_SYNTH_FRAMES, seed: int = SYNTH_SEED) -> Iterator[np.ndarray]:
    """Colour renders of bench.synth's room (a seed no benchmark scene uses); nothing if absent."""
    try:
        from bench import synth  # type: ignore[attr-defined]
    except ImportError:
        return
    gen = getattr(synth, "generate", None)
    if gen is None:
        return
    with tempfile.TemporaryDirectory(prefix="ngel_vocab_synth_") as tmp:
        try:
            gen(Path(tmp) / "room", frames=n_frames, size=IMAGE_SIZE, seed=seed, loop=False)
        except Exception as e:  # the asset must still build without it
            print(f"vocab: bench.synth.generate failed ({e}); continuing without synthetic renders", file=sys.stderr)
            return
        for p in sorted(Path(tmp).rglob("*")):
            if p.suffix.lower() in (".png", ".jpg") and "depth" not in p.as_posix().lower():
                img = _read_rgb(p)
                if img is not None and img.ndim == 3:
                    yield img


def default_images(seed: int = SEED, n_procedural: int = N_PROCEDURAL,
                   warps_per_bundled: int = N_WARPS_PER_BUNDLED, use_synth: bool = True,
                   sources: dict[str, int] | None = None) -> Iterator[np.ndarray]:
    """The default training images (see module docstring); counts per source go to ``sources``."""
    rng = np.random.default_rng(seed)
    src = sources if sources is not None else {}
    for _ in range(n_procedural):
        src["procedural"] = src.get("procedural", 0) + 1
        yield procedural_image(rng)
    for p in bundled_image_paths():
        img = _read_rgb(p)
        if img is None:
            continue
        key = f"bundled:{p.parent.parent.name}/{p.name}"
        src[key] = src.get(key, 0) + 1 + warps_per_bundled
        yield img
        for _ in range(warps_per_bundled):
            yield random_warp(img, rng)
    if use_synth:
        for img in synth_images():
            src["bench.synth"] = src.get("bench.synth", 0) + 1
            yield img


def images_from_dirs(dirs: list[Path]) -> Iterator[np.ndarray]:
    exts = (".png", ".jpg", ".jpeg", ".bmp", ".ppm")
    for d in dirs:
        if not d.is_dir():
            raise FileNotFoundError(f"{d}: image folder not found")
        files = sorted(p for p in d.rglob("*") if p.suffix.lower() in exts and "depth" not in p.name.lower())
        if not files:
            raise FileNotFoundError(f"{d}: no colour images (*.png, *.jpg) found")
        for p in files:
            img = _read_rgb(p)
            if img is not None:
                yield img


# ----------------------------------------------------------------------------- build

def build(out: Path, images: Iterator[np.ndarray], k: int = DEFAULT_K, levels: int = DEFAULT_LEVELS,
          max_descriptors: int = MAX_DESCRIPTORS, seed: int = SEED, n_features: int = 1000,
          verbose: bool = True, meta: dict | None = None) -> tuple[Path, dict]:
    """Extract ORB from ``images``, train, write ``out`` (atomic) and a ``.json`` sidecar."""
    t0 = time.perf_counter()
    per_image: list[np.ndarray] = []
    from bench import progress

    for img in progress.iterate(images, "vocab: ORB extraction", "image", quiet=not verbose):
        per_image += V.extract_orb([img], n_features=n_features)
    per_image = [d for d in per_image if len(d)]
    total = sum(len(d) for d in per_image)
    if total == 0:
        raise ValueError(f"{out}: no ORB descriptors found in the training images")
    t_extract = time.perf_counter() - t0
    desc = np.concatenate(per_image)
    ids = np.concatenate([np.full(len(d), i, np.int64) for i, d in enumerate(per_image)])
    if total > max_descriptors:
        keep = np.sort(np.random.default_rng(seed).choice(total, max_descriptors, replace=False))
        desc, ids = desc[keep], ids[keep]
    if verbose:
        print(f"vocab: {len(per_image)} images, {total} descriptors ({len(desc)} used), "
              f"extraction {t_extract:.1f}s", flush=True)
    t1 = time.perf_counter()
    voc = V.train_vocabulary(desc, k=k, levels=levels, seed=seed, image_ids=ids, verbose=verbose)
    t_train = time.perf_counter() - t1
    t2 = time.perf_counter()
    V.write_text(voc, out)
    t_write = time.perf_counter() - t2
    info = V.validate_vocab_file(out)
    info_d = {
        "file": str(out), "k": k, "levels": levels, "seed": seed, "n_images": len(per_image),
        "n_descriptors_extracted": int(total), "n_descriptors_used": int(len(desc)),
        "n_nodes": info.n_nodes, "n_words": info.n_words, "size_bytes": info.size_bytes,
        "extract_s": round(t_extract, 2), "train_s": round(t_train, 2), "write_s": round(t_write, 2),
        "total_s": round(time.perf_counter() - t0, 2),
    }
    if meta:
        info_d.update(meta)
    side = out.with_suffix(".json")
    tmp = side.with_name(f".{side.name}.tmp")
    tmp.write_text(json.dumps(info_d, indent=1))
    os.replace(tmp, side)
    if verbose:
        print(f"vocab: wrote {out} ({info.n_nodes} nodes, {info.n_words} words, "
              f"{info.size_bytes / 1e6:.1f} MB) in {info_d['total_s']:.1f}s", flush=True)
    return out, info_d


def prepare(cache: Path, force: bool = False) -> Path:
    """Build the default vocabulary into ``cache`` unless a valid one is already there."""
    cache = Path(cache)
    out = cache / DEFAULT_NAME
    if out.is_file() and not force:
        try:
            V.validate_vocab_file(out, min_levels=5)
            return out
        except ValueError as e:
            print(f"vocab: {e}; rebuilding", file=sys.stderr)
    sources: dict[str, int] = {}
    build(out, default_images(sources=sources), meta={"sources": sources})
    return out


def resolve_vocab(cfg_path: str = "") -> Path:
    """Vocabulary to use: the config's path, else ``$NGEL_ORB_VOCAB``, else the cached default."""
    if cfg_path:
        p = Path(cfg_path).expanduser()
        if not p.is_file():
            raise FileNotFoundError(f"{p}: vocabulary file (tracker.orb.vocab) not found")
        return p
    env = os.environ.get("NGEL_ORB_VOCAB", "")
    if env:
        p = Path(env).expanduser()
        if not p.is_file():
            raise FileNotFoundError(f"{p}: vocabulary file (NGEL_ORB_VOCAB) not found")
        return p
    from bench.assets import cache_dir

    p = cache_dir() / DEFAULT_NAME
    if not p.is_file():
        raise VocabMissing(f"{p}: default ORB vocabulary not built; run `make setup` "
                           f"(or `bench vocab build`), or set tracker.orb.vocab / NGEL_ORB_VOCAB")
    return p
