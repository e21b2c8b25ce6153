"""One self-contained HTML page for one or more run folders (inline base64 PNGs, inline CSS, no
script and no external asset: it opens without network).

Order (a reader sees the answer first): a headline card (the paper's metrics -- depth L1, PSNR,
SSIM, LPIPS, mesh accuracy / completion --, ATE, map memory, latency, frames processed / dropped /
lost, the method and its config, failures), then the trajectory, the error over time, renders next
to the ground truth with error maps, uncertainty, the memory curve, loop events, latency
histograms, and last the full metric list grouped by kind. With several runs (``bench report RUN
RUN ...``) the card is one column per run and each section shows the runs side by side.
Reads the run folders only (``metrics.json`` merged with ``eval.json``, ``config.yaml``, the
trajectories, ``per_frame.csv`` when present, ``renders/``, ``memory.csv``, ``latency*.csv``).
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
from ngel.textfile import TextFileError, read_text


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


def _trajectory(run_dir: Path) -> str | None:
    from bench.eval import trajectory as tr

    gt, est = run_dir / rf.TRAJ_GT, run_dir / rf.TRAJ_EST
    if not (gt.is_file() and est.is_file()):
        return None
    try:
        data = tr.plot_trajectories(rf.read_tum(est), rf.read_tum(gt))
    except (BenchError, OSError, ValueError) as e:
        return f"<p>trajectory plot unavailable: {html.escape(str(e))}</p>"
    return _img_tag(base64.b64encode(data).decode("ascii"), "trajectory")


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



# ----------------------------------------------------------------------------- headline card
# (label, key, format); the first group is the paper's table columns
HEADLINE: tuple[tuple[str, tuple[tuple[str, str, str], ...]], ...] = (
    ("Paper metrics", (
        ("Depth L1 [cm]", "depth_l1_cm", "{:.2f}"), ("PSNR [dB]", "psnr", "{:.2f}"), ("SSIM", "ssim", "{:.3f}"),
        ("LPIPS", "lpips", "{:.3f}"), ("renders", "render_headline", "{}"),
        ("Mesh accuracy [cm]", "mesh_acc_cm", "{:.2f}"), ("Mesh completion [cm]", "mesh_comp_cm", "{:.2f}"),
        ("Completion < 5 cm [%]", "mesh_comp_ratio", "{:.1f}"))),
    ("Tracking", (
        ("ATE RMSE [cm]", "ate_rmse_cm", "{:.2f}"), ("ATE alignment", "ate_alignment", "{}"),
        ("poses matched", "ate_n_matched", "{}"), ("ATE online [cm]", "ate_online_rmse_cm", "{:.2f}"))),
    ("Memory", (("Map [MB]", "map_mb", "{:.2f}"), ("Map peak [MB]", "map_mb_peak", "{:.2f}"),
                ("sub-maps", "n_submaps", "{}"))),
    ("Latency", (
        ("tracking p50 / p95 [ms]", ("track_ms_p50", "track_ms_p95"), "{:.1f}"),
        ("keyframe latency p50 / p95 [ms]", ("latency_kf_ms_p50", "latency_kf_ms_p95"), "{:.0f}"),
        ("keyframes integrated before the next", "kf_integrated_before_next", "{:.0%}"),
        ("own iterations per keyframe (time-budgeted)", "sched_iters_per_kf", "{:.1f}"),
        ("backfill iterations (time-budgeted)", "sched_backfill_iters", "{}"),
        ("mapping iteration [ms]", "mapping_ms_per_iter", "{:.1f}"), ("wall [s]", "wall_s", "{:.0f}"))),
)
GROUPS = (  # full metric list: kind -> key prefixes / names
    ("rendering", ("render.", "psnr", "ssim", "lpips", "depth_l1_cm", "render_headline")),
    ("trajectory", ("ate_", "rpe_", "n_tracked")),
    ("mesh", ("mesh_",)),
    ("memory", ("map_", "n_submaps", "n_voxels")),
    ("latency and cost", ("latency_", "track_ms", "kf_", "mapping_", "ft_", "wall_s", "n_kf")),
    ("frames", ("n_",)),
)


def _cfg_get(cfg: dict, dotted: str):
    v: Any = cfg
    for k in dotted.split("."):
        v = v.get(k) if isinstance(v, dict) else None
    return v


def _fmt(v: Any, f: str = "{:.4g}") -> str:
    if v is None:
        return "—"
    if isinstance(v, bool):
        return str(v)
    try:
        return f.format(v)
    except (ValueError, TypeError):
        return str(v)


def _method(cfg: dict, vals: dict) -> str:
    abl = _cfg_get(cfg, "mapper.ablations") or []
    parts = [f"tracker <b>{html.escape(str(_cfg_get(cfg, 'tracker.kind')))}</b>",
             f"mapper <b>{html.escape(str(_cfg_get(cfg, 'mapper.kind')))}</b>",
             "ablations " + html.escape(", ".join(abl) if abl else "none"),
             f"replay {html.escape(str(_cfg_get(cfg, 'replay.mode')))}",
             f"{_fmt(_cfg_get(cfg, 'mapper.train.iters_per_keyframe'), '{}')} iters/KF, "
             f"M = {_fmt(_cfg_get(cfg, 'mapper.train.rays_per_iter'), '{}')} rays"]
    if _cfg_get(cfg, "eval.exposure") == "keyframes":
        parts.append("evaluation views seen through the <b>keyframes' exposure</b> (eval.exposure: keyframes)")
    return "<br>".join(parts)


def _config_text(run_dir: Path) -> str:
    p = run_dir / rf.CONFIG
    if not p.is_file():
        return "<br><span class=fail>no config.yaml</span>"
    try:
        text = read_text(p, "config file")
    except TextFileError as e:
        return f"<br><span class=fail>{html.escape(str(e))}</span>"
    return f"<details><summary>config.yaml</summary><pre class=cfg>{html.escape(text)}</pre></details>"


def _failures(run_dir: Path, vals: dict) -> list[str]:
    out = []
    for k, what in (("n_dropped", "frames dropped"), ("n_lost", "frames lost"), ("n_skipped", "bad frames skipped")):
        if isinstance(vals.get(k), (int, float)) and vals[k] > 0:
            out.append(f"{vals[k]} {what}")
    p = run_dir / rf.FAILURES  # kind,frame,end_frame,value,threshold,detail (per-frame diagnostics)
    if p.is_file():
        import csv

        try:
            rows = list(csv.DictReader(_io.StringIO(read_text(p, "CSV file"), newline="")))
        except (TextFileError, csv.Error) as e:
            out.append(f"{rf.FAILURES} unreadable: {e}")
            rows = []
        for r in rows[:20]:
            span = f"frames {r.get('frame')}-{r.get('end_frame')}" if r.get("end_frame") else f"frame {r.get('frame')}"
            out.append(f"{r.get('kind')} at {span}" + (f": {r['detail']}" if r.get("detail") else ""))
        if len(rows) > 20:
            out.append(f"... {len(rows) - 20} more in failures.csv")
    out += [str(n) for n in vals.get("notes") or [] if "skipped" in str(n) or "error" in str(n)]
    return out


def _headline(runs: list[tuple[Path, dict, dict]]) -> str:
    th = "".join(f"<th>{html.escape(r.name)}<br><span class=sub>{html.escape(str(cfg.get('name') or ''))}</span></th>"
                 for r, cfg, _ in runs)
    rows = [f"<tr><th class=rowh>run</th>{th}</tr>",
            "<tr><td>method and config</td>" + "".join(f"<td>{_method(cfg, v)}{_config_text(r)}</td>" for r, cfg, v in runs)
            + "</tr>"]

    def frames(v: dict) -> str:
        tot = v.get("n_frames")
        return (f"{_fmt(v.get('n_processed'), '{}')} / {_fmt(tot, '{}')} processed, {_fmt(v.get('n_dropped'), '{}')} "
                f"dropped, {_fmt(v.get('n_lost'), '{}')} lost, {_fmt(v.get('n_keyframes', v.get('n_kf')), '{}')} KF")

    for group, items in HEADLINE:
        rows.append(f"<tr class=grp><td colspan={len(runs) + 1}>{group}</td></tr>")
        for label, key, f in items:
            cells = []
            for _, _, v in runs:
                if isinstance(key, tuple):
                    cells.append(" / ".join(_fmt(v.get(k), f) for k in key))
                else:
                    cells.append(_fmt(v.get(key), f))
            if all(c.strip("— /") == "" for c in cells):
                continue
            rows.append(f"<tr><td>{label}</td>" + "".join(f"<td class=num>{html.escape(c)}</td>" for c in cells) + "</tr>")
    rows.append(f"<tr class=grp><td colspan={len(runs) + 1}>Frames and failures</td></tr>")
    rows.append("<tr><td>frames</td>" + "".join(f"<td>{html.escape(frames(v))}</td>" for _, _, v in runs) + "</tr>")
    fails = []
    for r, _, v in runs:
        f = _failures(r, v)
        fails.append("<ul>" + "".join(f"<li>{html.escape(x)}</li>" for x in f) + "</ul>" if f else "none")
    rows.append("<tr><td>failures</td>" + "".join(f"<td class=fail>{x}</td>" for x in fails) + "</tr>")
    return "<table class=card id=headline>" + "".join(rows) + "</table>"


def _grouped_metrics(runs: list[tuple[Path, dict, dict]]) -> str:
    keys = sorted({k for _, _, v in runs for k in v if k not in ("notes", "_mtime")})
    groups: dict[str, list[str]] = {g: [] for g, _ in GROUPS}
    groups["other"] = []
    for k in keys:
        g = next((g for g, pre in GROUPS if any(k == p or (p.endswith(("_", ".")) and k.startswith(p)) for p in pre)),
                 "other")
        groups[g].append(k)
    out = []
    th = "".join(f"<th>{html.escape(r.name)}</th>" for r, _, _ in runs)
    for g, ks in groups.items():
        if not ks:
            continue
        rows = []
        for k in ks:
            cells = []
            for _, _, v in runs:
                x = v.get(k)
                s = json.dumps(x, default=str)[:300] if isinstance(x, (dict, list)) else _fmt(x)
                cells.append(f"<td>{html.escape(s)}</td>")
            rows.append(f"<tr><td>{html.escape(k)}</td>{''.join(cells)}</tr>")
        out.append(f"<h3>{g}</h3><table><tr><th>metric</th>{th}</tr>{''.join(rows)}</table>")
    for r, _, v in runs:
        notes = v.get("notes") or []
        if notes:
            out.append(f"<p class=notes>notes ({html.escape(r.name)}):</p><ul class=notes>"
                       + "".join(f"<li>{html.escape(str(n))}</li>" for n in notes) + "</ul>")
    return "".join(out)


# ----------------------------------------------------------------------------- sections
def _error_over_time(run_dir: Path, vals: dict) -> str | None:
    """per_frame.csv columns when present, else ATE of each pose (SE(3)-aligned as for ATE) over time."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import pandas as pd

    pf = run_dir / rf.PER_FRAME
    cols = [("ate_cm", "ATE [cm]"), ("rpe_trans_cm", "RPE trans [cm]"), ("rpe_rot_deg", "RPE rot [deg]"),
            ("depth_l1_cm", "depth L1 [cm]"), ("psnr_db", "PSNR [dB]")]
    loops = [e.get("frame") for e in vals.get("loop_events") or [] if e.get("frame") is not None]
    if pf.is_file():
        df = pd.read_csv(pf)
        have = [(c, lab) for c, lab in cols if c in df.columns and pd.to_numeric(df[c], errors="coerce").notna().any()]
        if not have:
            return "<p>per_frame.csv holds no error values</p>"
        fig, axes = plt.subplots(len(have), 1, figsize=(9, 1.9 * len(have)), sharex=True, squeeze=False)
        x = pd.to_numeric(df["frame"], errors="coerce")
        for ax, (c, lab) in zip(axes[:, 0], have):
            ax.plot(x, pd.to_numeric(df[c], errors="coerce"), ".-", ms=3, lw=0.8)
            ax.set_ylabel(lab, fontsize=8); ax.grid(alpha=0.3)
            if "state" in df.columns:
                bad = x[df["state"].astype(str) != "ok"]
                for b in bad:
                    ax.axvspan(b - 0.5, b + 0.5, color="tab:red", alpha=0.15, lw=0)
            for lf in loops:
                ax.axvline(lf, color="tab:purple", ls="--", lw=1)
        axes[-1, 0].set_xlabel("frame (red: not tracked; dashed: loop event)")
        return _img_tag(_png_b64(fig), "error over time") + "<p class=sub>from per_frame.csv</p>"
    from bench.eval import trajectory as tr

    gt, est = run_dir / rf.TRAJ_GT, run_dir / rf.TRAJ_EST
    if not (gt.is_file() and est.is_file()):
        return None
    al = tr.align_and_errors(rf.read_tum(est), rf.read_tum(gt))
    fig, ax = plt.subplots(figsize=(9, 2.6))
    ax.plot(al.t - al.t[0], al.errors_cm, ".-", ms=3, lw=0.8)
    ax.set_xlabel("time since first pose [s]"); ax.set_ylabel("ATE [cm]"); ax.grid(alpha=0.3)
    return (_img_tag(_png_b64(fig), "error over time") +
            f"<p class=sub>translation error of each pose of traj_est.tum after the {al.alignment} alignment used "
            f"for ATE (RMSE {np.sqrt(np.mean(al.errors_cm ** 2)):.2f} cm over {len(al.t)} poses); no per_frame.csv</p>")


def _render_dir(run_dir: Path) -> tuple[Path, str] | None:
    root = run_dir / rf.RENDERS
    if not root.is_dir():
        return None
    for proto in ("random100", "every5", *sorted(p.name for p in root.iterdir())):
        for pose in ("est", "gt"):
            d = root / proto / pose
            if proto not in (rf.GT_FRAMES, rf.LOOP_RENDERS) and d.is_dir() and any(d.glob("*.rgb.png")):
                return d, f"{proto}/{pose}"
    return None


def _picks(d: Path, gt_dir: Path, n: int) -> list[int]:
    idx = sorted({int(p.name.split(".")[0]) for p in d.glob("*.rgb.png")})
    idx = [i for i in idx if (gt_dir / f"{i:06d}.rgb.png").is_file()]
    return [idx[int(round(j))] for j in np.linspace(0, len(idx) - 1, min(n, len(idx)))] if idx else []


def _renders(run_dir: Path, n: int = 3) -> str | None:
    """Render | GT | colour error, render depth | GT depth | |depth error| for n evaluation frames."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from bench.eval import image

    found = _render_dir(run_dir)
    if found is None:
        return None
    d, label = found
    gt_dir = run_dir / rf.RENDERS / rf.GT_FRAMES
    pick = _picks(d, gt_dir, n)
    if not pick:
        return None
    fig, axes = plt.subplots(len(pick), 6, figsize=(16, 2.3 * len(pick)), squeeze=False)
    for row, i in zip(axes, pick):
        r, g = image.read_rgb(d / f"{i:06d}.rgb.png"), image.read_rgb(gt_dir / f"{i:06d}.rgb.png")
        row[0].imshow(np.clip(r, 0, 1)); row[0].set_title(f"render {i} (PSNR {image.psnr(r, g):.1f} dB)", fontsize=8)
        row[1].imshow(np.clip(g, 0, 1)); row[1].set_title("ground truth", fontsize=8)
        im = row[2].imshow(np.abs(r - g).mean(-1), cmap="magma", vmin=0, vmax=0.5)
        row[2].set_title("|colour error| (0-0.5)", fontsize=8)
        gd, rd = gt_dir / f"{i:06d}.depth.png", d / f"{i:06d}.depth.png"
        if gd.is_file() and rd.is_file():
            G, R = image.read_depth(gd), image.read_depth(rd)
            vmax = float(G.max()) or None
            row[3].imshow(R, cmap="turbo", vmin=0, vmax=vmax); row[3].set_title(f"render depth (0-{vmax or 0:.1f} m)", fontsize=8)
            row[4].imshow(G, cmap="turbo", vmin=0, vmax=vmax); row[4].set_title("GT depth", fontsize=8)
            err = np.where(G > 0, np.abs(R - G) * 100, np.nan)
            im = row[5].imshow(err, cmap="magma", vmin=0, vmax=10)
            row[5].set_title(f"|depth error| [cm] (0-10; L1 {np.nanmean(err):.2f})", fontsize=8)
            fig.colorbar(im, ax=row[5], fraction=0.04)
        for ax in row:
            ax.axis("off")
    fig.suptitle(f"renders/{label} vs renders/gt_frames", fontsize=10)
    return _img_tag(_png_b64(fig), f"renders {label}")


def _uncertainty(run_dir: Path) -> str | None:
    import tempfile

    from bench import figures

    if _render_dir(run_dir) is None or not any((run_dir / rf.RENDERS).glob("*/*/*.unc.npy")):
        return None
    with tempfile.TemporaryDirectory() as td:
        res = figures.uncertainty_figure(run_dir, Path(td) / "u.png")
        b64 = base64.b64encode(res.path.read_bytes()).decode("ascii")
    return (_uncertainty_images(run_dir) or "") + _img_tag(b64, "uncertainty") + "<pre>" + \
        html.escape("\n".join(res.lines)) + "</pre>"


def _uncertainty_images(run_dir: Path, n: int = 3) -> str | None:
    """Rendered sigma^2 (log10, one scale for all) next to |depth error| for n evaluation frames."""
    import matplotlib.pyplot as plt

    from bench.eval import image

    d, label = _render_dir(run_dir)
    gt_dir = run_dir / rf.RENDERS / rf.GT_FRAMES
    pick = [i for i in _picks(d, gt_dir, n) if (d / f"{i:06d}.unc.npy").is_file()]
    if not pick:
        return None
    fig, axes = plt.subplots(1, 2 * len(pick), figsize=(5.2 * len(pick), 2.2), squeeze=False)
    for k, i in enumerate(pick):
        u = np.log10(np.maximum(np.load(d / f"{i:06d}.unc.npy"), 1e-12))
        a, b = axes[0, 2 * k], axes[0, 2 * k + 1]
        im = a.imshow(u, cmap="magma", vmin=-4, vmax=0)
        a.set_title(f"{i}: log10 σ² (-4..0)", fontsize=8)
        gd, rd = gt_dir / f"{i:06d}.depth.png", d / f"{i:06d}.depth.png"
        if gd.is_file() and rd.is_file():
            G, R = image.read_depth(gd), image.read_depth(rd)
            b.imshow(np.where(G > 0, np.abs(R - G) * 100, np.nan), cmap="magma", vmin=0, vmax=10)
            b.set_title("|depth error| [cm] (0-10)", fontsize=8)
        a.axis("off"); b.axis("off")
    fig.colorbar(im, ax=axes[0, 0], fraction=0.04)
    fig.suptitle(f"renders/{label}", fontsize=9)
    return _img_tag(_png_b64(fig), "uncertainty images")


def _loops(run_dir: Path, vals: dict) -> str | None:
    import tempfile

    from bench import figures

    evs = vals.get("loop_events") or []
    lc = vals.get("loop_closing") or []
    if not evs and not lc:
        return "<p>no loop / pose-graph event in this run</p>"
    out = []
    if evs:
        keys = sorted({k for e in evs for k in e})
        out.append("<table><tr>" + "".join(f"<th>{html.escape(k)}</th>" for k in keys) + "</tr>" + "".join(
            "<tr>" + "".join(f"<td>{html.escape(_fmt(e.get(k)))}</td>" for k in keys) + "</tr>" for e in evs) + "</table>")
    if lc:
        out.append("<p>loop closing (mapper):</p><ul>" + "".join(
            f"<li>{html.escape(json.dumps(e, default=str)[:300])}</li>" for e in lc) + "</ul>")
    if figures.loop_events(run_dir):
        with tempfile.TemporaryDirectory() as td:
            res = figures.loop_closure_figure(run_dir, Path(td) / "l.png")
            out.append(_img_tag(base64.b64encode(res.path.read_bytes()).decode("ascii"), "loop closure"))
            out.append("<pre>" + html.escape("\n".join(res.lines)) + "</pre>")
    return "".join(out)


CSS = ("body{font-family:sans-serif;margin:1.5em;max-width:1600px;color:#222}table{border-collapse:collapse}"
       "td,th{border:1px solid #ccc;padding:2px 8px;font-size:13px;vertical-align:top}img{max-width:100%}"
       ".notes,.sub{color:#666;font-size:12px}.card{font-size:14px;margin-bottom:1em}.card td.num{text-align:right;"
       "font-variant-numeric:tabular-nums}.card tr.grp td{background:#eef;font-weight:bold}.rowh{text-align:left}"
       ".fail ul{margin:0;padding-left:1.2em;color:#a00}.cols{display:flex;gap:1em}.cols>div{flex:1;min-width:0}"
       "h2{border-bottom:1px solid #ddd;margin-top:1.4em}pre.cfg{font-size:11px;max-height:30em;overflow:auto}")


def build_report(run_dirs: str | Path | list[str | Path]) -> str:
    """HTML text of the report for one run folder or several (side by side)."""
    import matplotlib

    matplotlib.use("Agg")
    dirs = [Path(d) for d in (run_dirs if isinstance(run_dirs, (list, tuple)) else [run_dirs])]
    for d in dirs:
        if not d.is_dir():
            raise FileNotFoundError(f"{d}: no such run folder")
    runs = [(d, rf.read_config(d) or {}, _load(d)) for d in dirs]
    title = " vs ".join(d.name for d in dirs)
    parts = [f"<!doctype html><html><head><meta charset='utf-8'><title>{html.escape(title)}</title>"
             f"<style>{CSS}</style></head><body><h1>{'Runs' if len(dirs) > 1 else 'Run'} {html.escape(title)}</h1>",
             "<p class=sub>" + "<br>".join(html.escape(str(d.resolve())) for d in dirs) + "</p>",
             _headline(runs)]
    sections = (("Trajectory", lambda d, v: _trajectory(d)), ("Error over time", _error_over_time),
                ("Renders vs ground truth", lambda d, v: _renders(d)), ("Uncertainty", lambda d, v: _uncertainty(d)),
                ("Memory", lambda d, v: _memory(d)), ("Loop events", _loops), ("Latency", lambda d, v: _latency(d)))
    for title_, fn in sections:
        cells = []
        for d, _, v in runs:
            try:
                sec = fn(d, v)
            except (BenchError, OSError, ValueError, KeyError, TypeError, AttributeError) as e:  # TypeError: a
                sec = f"<p>{html.escape(title_)} unavailable: {html.escape(str(e))}</p>"  # record field of the wrong type
            cells.append(sec)
        if not any(cells):
            continue
        if len(runs) == 1:
            parts += [f"<h2>{title_}</h2>", cells[0] or ""]
        else:
            parts += [f"<h2>{title_}</h2><div class=cols>"] + [
                f"<div><h4>{html.escape(d.name)}</h4>{c or '<p>not in this run folder</p>'}</div>"
                for (d, _, _), c in zip(runs, cells)] + ["</div>"]
    parts += ["<h2>All metrics, by kind</h2>", _grouped_metrics(runs), "</body></html>\n"]
    return "\n".join(parts)


def write_report(run_dirs: str | Path | list[str | Path], out: str | Path | None = None) -> Path:
    """Write the report; default ``RUN_DIR/report.html`` for one run, ``RUN_DIR_1/compare.html`` for several."""
    dirs = [Path(d) for d in (run_dirs if isinstance(run_dirs, (list, tuple)) else [run_dirs])]
    if out is None:
        out = dirs[0] / (rf.REPORT_HTML if len(dirs) == 1 else "compare.html")
    return io.write_text(Path(out), build_report(dirs))
