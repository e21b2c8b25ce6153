"""``bench data check``'s library: parse a dataset folder and summarise it (also run by ``bench data fetch``)."""
from __future__ import annotations

from pathlib import Path

import numpy as np

MAX_WARNINGS = 20


def check(kind: str | None, path: Path, samples: int = 10) -> dict:
    """Summary dict of the sequence at ``path`` (see ``bench data check``). Raises DataError."""
    from bench.loaders.base import BadFrameError
    from bench.loaders.folder import evenly_spaced, open_folder

    seq = open_folder(path, kind)
    n = len(seq)
    picks = evenly_spaced(n, samples)
    lo, hi, fracs, bad = np.inf, -np.inf, [], []
    for i in picks:
        try:
            f = seq.load(i)
        except BadFrameError as e:
            bad.append(str(e))
            continue
        v = f.depth[f.depth > 0]
        fracs.append(v.size / f.depth.size)
        if v.size:
            lo, hi = min(lo, float(v.min())), max(hi, float(v.max()))
    K = seq.intrinsics
    missing = missing_files(seq)
    warnings = list(getattr(seq, "warnings", []))
    mesh = seq.gt_mesh()
    return {
        "kind": seq.kind,
        "path": str(seq.path),
        "frames": n,
        "image_size": [K.width, K.height],
        "intrinsics": {"fx": K.fx, "fy": K.fy, "cx": K.cx, "cy": K.cy, "width": K.width, "height": K.height},
        "raw_distortion": list(getattr(seq, "raw_intrinsics", K).distortion),
        "depth_scale": getattr(seq, "depth_scale", None),
        "sampled_frames": picks,
        "depth_min_m": round(lo, 4) if fracs and np.isfinite(lo) else None,
        "depth_max_m": round(hi, 4) if fracs and np.isfinite(hi) else None,
        "depth_valid_fraction": round(float(np.mean(fracs)), 4) if fracs else None,
        "gt_poses": int(getattr(seq, "gt_count", lambda: sum(seq.load(i).gt_pose is not None for i in range(n)))()),
        "gt_mesh": str(mesh) if mesh else None,
        "time_span_s": round(seq.timestamp(n - 1) - seq.timestamp(0), 4),
        "bad_sampled_frames": bad,
        "n_missing_files": len(missing),
        "missing_files": missing[:MAX_WARNINGS],
        "n_warnings": len(warnings),
        "warnings": warnings[:MAX_WARNINGS],
    }


def missing_files(seq) -> list[str]:
    """One line per listed colour or depth file that is absent, over every frame of a file-based sequence
    (``frame N: depth/NAME: missing``; a ``stat`` each, no image decoded); [] for other sequences."""
    out = []
    for i, fs in enumerate(getattr(seq, "frames", None) or []):
        for p in (getattr(fs, "color", None), getattr(fs, "depth", None)):
            if isinstance(p, Path) and not p.is_file():
                out.append(f"frame {i}: {p.relative_to(seq.path) if p.is_relative_to(seq.path) else p}: missing")
    return out
