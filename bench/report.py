"""One self-contained HTML page per run folder (inline base64 PNGs; no external assets).

Sections: metrics table (``metrics.json`` merged with ``eval.json``), trajectory plot, a few renders
next to their ground truth (colour and depth), latency histograms, memory curve (when present).
Reads the run folder only.
"""
from __future__ import annotations

import base64
import html
import io as _io
import json
from pathlib import Path
from typing import Any

import numpy as np

from bench import io
from bench import runfolder as rf
from bench.errors import BenchError


def _png_b64(fig) -> str:
    import matplotlib.pyplot as plt

    buf = _io.BytesIO()
    fig.savefig(buf, format="png", dpi=90, bbox_inches="tight")
    plt.close(fig)
    return base64.b64encode(buf.getvalue()).decode("ascii")


def _img_tag(b64: str, alt: str) -> str:
    return f'<img alt="{html.escape(alt)}" src="data:image/png;base64,{b64}">'


def _load(run_dir: Path) -> dict[str, Any]:
    return rf.read_metrics(run_dir)


def _metrics_table(vals: dict[str, Any]) -> str:
    rows = []
    for k in sorted(vals):
        if k in ("notes", "_mtime"):
            continue
        v = vals[k]
        if isinstance(v, float):
            s = f"{v:.4g}"
        elif isinstance(v, (dict, list)):
            s = json.dumps(v)[:200]
        else:
            s = str(v)
        rows.append(f"<tr><td>{html.escape(k)}</td><td>{html.escape(s)}</td></tr>")
    notes = vals.get("notes") or []
    out = "<table><tr><th>metric</th><th>value</th></tr>" + "".join(rows) + "</table>"
    if notes:
        out += "<ul class=notes>" + "".join(f"<li>{html.escape(str(n))}</li>" for n in notes) + "</ul>"
    return out


def _trajectory(run_dir: Path) -> str | None:
    from bench.eval import trajectory as tr

    gt, est = run_dir / rf.TRAJ_GT, run_dir / rf.TRAJ_EST
    if not (gt.is_file() and est.is_file()):
        return None
    try:
        data = tr.plot_trajectories(tr.read_tum(est), tr.read_tum(gt))
    except (BenchError, OSError, ValueError) as e:
        return f"<p>trajectory plot unavailable: {html.escape(str(e))}</p>"
    return _img_tag(base64.b64encode(data).decode("ascii"), "trajectory")


def _renders(run_dir: Path, n: int = 3) -> str | None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from bench.eval import image

    root = run_dir / "renders"
    gt_dir = root / "gt_frames"
    for proto in ("random100", "every5"):
        for pose in ("est", "gt"):
            d = root / proto / pose
            if not d.is_dir():
                continue
            idx = sorted({int(p.name.split(".")[0]) for p in d.glob("*.rgb.png")})
            idx = [i for i in idx if (gt_dir / f"{i:06d}.rgb.png").is_file()]
            if not idx:
                continue
            pick = [idx[int(round(j))] for j in np.linspace(0, len(idx) - 1, min(n, len(idx)))]
            fig, axes = plt.subplots(len(pick), 4, figsize=(12, 2.6 * len(pick)), squeeze=False)
            for row, i in zip(axes, pick):
                r, g = image.read_rgb(d / f"{i:06d}.rgb.png"), image.read_rgb(gt_dir / f"{i:06d}.rgb.png")
                row[0].imshow(np.clip(r, 0, 1)); row[0].set_title(f"render {i} (PSNR {image.psnr(r, g):.1f})", fontsize=8)
                row[1].imshow(np.clip(g, 0, 1)); row[1].set_title("ground truth", fontsize=8)
                gd = gt_dir / f"{i:06d}.depth.png"
                vmax = float(image.read_depth(gd).max()) if gd.is_file() else None
                for k, (p, t) in enumerate([(d / f"{i:06d}.depth.png", "render depth"), (gd, "GT depth")]):
                    if p.is_file():  # same colour scale for both, 0 (no depth) is black
                        row[2 + k].imshow(image.read_depth(p), cmap="turbo", vmin=0.0, vmax=vmax or None)
                    row[2 + k].set_title(t + (f" (0-{vmax:.1f} m)" if vmax else ""), fontsize=8)
                for ax in row:
                    ax.axis("off")
            fig.suptitle(f"renders/{proto}/{pose}")
            return _img_tag(_png_b64(fig), f"renders {proto} {pose}")
    return None


def _latency(run_dir: Path) -> str | None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from bench.eval.cost import latency_arrays

    try:
        arrs = latency_arrays(run_dir)
    except (BenchError, OSError, ValueError) as e:
        return f"<p>latency unavailable: {html.escape(str(e))}</p>"
    arrs = {k: v for k, v in arrs.items() if len(v)}
    if not arrs:
        return None
    fig, axes = plt.subplots(1, len(arrs), figsize=(5 * len(arrs), 3.2), squeeze=False)
    for ax, (k, v) in zip(axes[0], arrs.items()):
        ax.hist(v, bins=min(40, max(5, len(v) // 3)), color="tab:blue", alpha=0.8)
        ax.axvline(np.percentile(v, 50), color="k", ls="--", lw=1, label="p50")
        ax.axvline(np.percentile(v, 95), color="r", ls="--", lw=1, label="p95")
        ax.set_xlabel(k.replace("_ms", " [ms]")); ax.set_ylabel("count"); ax.legend(fontsize=8)
    return _img_tag(_png_b64(fig), "latency")


def _memory(run_dir: Path) -> str | None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    p = run_dir / rf.MEMORY
    if not p.is_file():
        return None
    try:
        mem = rf.read_memory(p)
    except Exception as e:  # malformed CSV: say so in the page
        return f"<p>{rf.MEMORY} unreadable: {html.escape(str(e))}</p>"
    x, y = mem.kf_index, mem.map_bytes / 1e6
    fig, ax = plt.subplots(figsize=(6, 3.2))
    ax.plot(x, y, "-o", ms=2)
    ax.set_xlabel("keyframe index"); ax.set_ylabel("map [MB]"); ax.grid(alpha=0.3)
    if mem.n_submaps is not None:
        ax2 = ax.twinx()
        ax2.step(x, mem.n_submaps, color="tab:orange", where="post")
        ax2.set_ylabel("sub-maps", color="tab:orange")
    return _img_tag(_png_b64(fig), "memory")


CSS = ("body{font-family:sans-serif;margin:2em;max-width:1200px}table{border-collapse:collapse}"
       "td,th{border:1px solid #ccc;padding:2px 8px;font-size:13px}img{max-width:100%}.notes{color:#666;font-size:12px}")


def build_report(run_dir: str | Path) -> str:
    """HTML text of the report for ``run_dir``."""
    import matplotlib

    matplotlib.use("Agg")
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise FileNotFoundError(f"{run_dir}: no such run folder")
    vals = _load(run_dir)
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(run_dir.name)}</title>"
             f"<style>{CSS}</style></head><body><h1>Run {html.escape(run_dir.name)}</h1>",
             f"<p>{html.escape(str(run_dir.resolve()))}</p>", "<h2>Metrics</h2>",
             _metrics_table(vals) if vals else "<p>no metrics.json / eval.json</p>"]
    for title, fn in (("Trajectory", _trajectory), ("Renders vs ground truth", _renders), ("Latency", _latency),
                      ("Memory", _memory)):
        try:
            sec = fn(run_dir)
        except (BenchError, OSError, ValueError, KeyError) as e:
            sec = f"<p>{html.escape(title)} unavailable: {html.escape(str(e))}</p>"
        if sec:
            parts += [f"<h2>{title}</h2>", sec]
    parts.append("</body></html>\n")
    return "\n".join(parts)


def write_report(run_dir: str | Path, out: str | Path | None = None) -> Path:
    run_dir = Path(run_dir)
    out = Path(out) if out is not None else run_dir / "report.html"
    return io.write_text(out, build_report(run_dir))
