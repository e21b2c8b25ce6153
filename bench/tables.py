"""Paper tables built only from saved run folders (``metrics.json`` / ``eval.json`` / ``config.yaml``).

Each table mixes *measured* rows (runs found under ``--runs``; they say on which device they ran) with
*quoted* rows (published numbers, labelled "(quoted)" with their source). Nothing is recomputed from
raw data here: re-run ``bench eval`` to refresh a run's numbers. Outputs are written atomically as
``<out>/<table>.md``, ``.csv`` and ``.tex``.

Quoted numbers are only those we could confirm; a blank cell means "not quoted", never zero.
"""
from __future__ import annotations

import csv
import io as _io
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from bench import io
from bench import runfolder as rf
from bench.errors import BenchError

REPO = Path(__file__).resolve().parent.parent
TABLES = ("replica", "tum", "scannet", "runtime", "ablation-ft")  # `compare` (build_compare) takes run folders
DATASET_OF = {"replica": "replica", "tum": "tum", "scannet": "scannet", "runtime": None, "ablation-ft": None}

SRC_NGEL = "NGEL-SLAM paper (Mao et al. 2023)"
SRC_NGEL_RT = "NGEL-SLAM paper, RTX 3090, M=1000 rays"
SRC_POINTSLAM = "Point-SLAM re-evaluation, as quoted in MonoGS / SGS-SLAM"
SRC_ESLAM_TUM = "ESLAM paper, as quoted in MonoGS"

# Published numbers. Only numbers confirmed from a source are listed; ESLAM's Replica rendering numbers
# (sources disagree), NICE-SLAM/ESLAM ScanNet numbers and ESLAM fr3/office were left out on purpose.
QUOTED: dict[str, list[dict[str, Any]]] = {
    "replica": [
        {"method": "NICE-SLAM", "source": SRC_POINTSLAM, "psnr": 24.42, "ssim": 0.809, "lpips": 0.233},
        {"method": "NGEL-SLAM", "source": SRC_NGEL, "depth_l1_cm": 1.28, "psnr": 29.53, "ssim": 0.864, "lpips": 0.156},
    ],
    "tum": [
        {"method": "ESLAM", "source": SRC_ESLAM_TUM, "fr1/desk": 2.47, "fr2/xyz": 1.11},
        {"method": "NGEL-SLAM", "source": SRC_NGEL, "fr1/desk": 1.5, "fr2/xyz": 0.5, "fr3/office": 1.0},
    ],
    "scannet": [
        {"method": "NGEL-SLAM", "source": SRC_NGEL, "avg": 7.44},
    ],
    "runtime": [
        {"method": "iMAP", "source": SRC_NGEL_RT, "mapping_ms_per_iter": 448, "map_mb": 1.04},
        {"method": "NICE-SLAM", "source": SRC_NGEL_RT, "mapping_ms_per_iter": 130, "map_mb": 12.02},
        {"method": "ESLAM", "source": SRC_NGEL_RT, "mapping_ms_per_iter": 19, "map_mb": 6.79},
        {"method": "NGEL-SLAM", "source": SRC_NGEL_RT, "mapping_ms_per_iter": 14, "map_mb": 5.32},
    ],
    "ablation-ft": [
        {"method": "NGEL-SLAM w/o fine-tuning", "source": SRC_NGEL, "depth_l1_cm": 1.34, "psnr": 28.39, "ssim": 0.837, "lpips": 0.203},
        {"method": "NGEL-SLAM (full)", "source": SRC_NGEL, "depth_l1_cm": 1.28, "psnr": 29.53, "ssim": 0.864, "lpips": 0.156},
    ],
}

TUM_SCENES = ("fr1/desk", "fr2/xyz", "fr3/office")

QUOTED_NOTES: dict[str, list[str]] = {
    "replica": ["Left out: ESLAM's Replica rendering numbers (third-party re-evaluations disagree) and NICE-SLAM / "
                "ESLAM depth L1 (protocols differ: mesh renders at random views vs. renders at input views)."],
    "tum": ["Left out: ESLAM fr3/office (sources disagree) and NICE-SLAM's TUM numbers (unconfirmed here)."],
    "scannet": ["Only the NGEL-SLAM average is quoted; per-scene and baseline numbers were not confirmed."],
}


# ----------------------------------------------------------------------------- run discovery
@dataclass
class RunInfo:
    path: Path
    dataset: str
    scene: str
    tracker: str
    mapper: str
    ablations: tuple[str, ...]
    device: str
    values: dict[str, Any] = field(default_factory=dict)
    eval_exposure: str = "canonical"  # eval.exposure of the run: colour metrics through the keyframes' exposure when "keyframes"

    @property
    def setup(self) -> str:
        return f"tracker={self.tracker}, mapper={self.mapper}" + (
            "; views seen through the keyframes' exposure" if self.eval_exposure == "keyframes" else "")


_load_json = rf.read_json_dict


def load_run(run_dir: Path) -> RunInfo | None:
    """A run folder's identity (from config.yaml) and its saved metrics (``bench.runfolder.read_metrics``:
    the summary record, overridden by the evaluation record's values); None for a failed run."""
    cfg = rf.read_config(run_dir)
    if cfg is None or rf.run_status(run_dir) == rf.FAILED:
        return None
    values = rf.read_metrics(run_dir)
    if not values:
        return None
    ds = cfg.get("dataset") or {}
    mp = cfg.get("mapper") or {}
    tr = cfg.get("tracker") or {}
    abl = mp.get("ablations") or []
    if isinstance(abl, str):
        abl = [a for a in abl.split(",") if a]
    return RunInfo(path=run_dir, dataset=str(ds.get("kind", "") or ""), scene=str(cfg.get("name") or run_dir.name),
                   tracker=str(tr.get("kind", "?")), mapper=str(mp.get("kind", "?")), ablations=tuple(sorted(abl)),
                   device=str(values.get("machine") or cfg.get("device") or "cpu"), values=values,
                   eval_exposure=str((cfg.get("eval") or {}).get("exposure") or "canonical"))


def discover_runs(root: Path, left_out: list[str] | None = None) -> list[RunInfo]:
    """Finished runs under ``root`` (up to 3 folders deep). Every other folder holding a
    ``config.yaml`` (killed, failed, a corrupt ``metrics.json``) is never a row: why it was left out
    goes to ``left_out`` (:func:`bench.runfolder.unfinished_reason`)."""
    root = Path(root)
    if not root.is_dir():
        return []
    runs = []
    for cfg in sorted(root.rglob(rf.CONFIG)):
        rel = cfg.relative_to(root).parts
        if len(rel) > 4 or any(p.startswith(".") for p in rel[:-1]):  # hidden: e.g. a run being replaced
            continue
        why = rf.unfinished_reason(cfg.parent)
        r = load_run(cfg.parent) if why is None else None
        if r is not None:
            runs.append(r)
        elif left_out is not None:
            left_out.append(why or rf.config_problem(cfg.parent) or f"{cfg.parent}: no metrics")
    return runs


def _latest_per(runs: list[RunInfo], key) -> list[RunInfo]:
    best: dict[Any, RunInfo] = {}
    for r in runs:
        k = key(r)
        t = max((p.stat().st_mtime for p in (r.path / rf.SUMMARY, r.path / rf.EVALUATION) if p.is_file()), default=0)
        if k not in best or t >= best[k].values.get("_mtime", 0):
            r.values["_mtime"] = t
            best[k] = r
    return list(best.values())


def tum_scene_key(name: str) -> str:
    """'rgbd_dataset_freiburg1_desk', 'tum/fr1_desk', 'fr1-desk' -> 'fr1/desk' (others: last path part)."""
    m = re.search(r"(?:freiburg|fr)(\d)[_\-/ ]*([a-z0-9]+(?:_[a-z0-9]+)*)", name.lower())
    if not m:
        return name.split("/")[-1]
    rest = m.group(2)
    if rest.startswith("long_office_household"):  # fr3/office is freiburg3_long_office_household
        rest = "office" + rest[len("long_office_household"):]
    return f"fr{m.group(1)}/{rest}"  # suffixes (e.g. fr1/desk_snippet) stay distinct from the full sequence


# ----------------------------------------------------------------------------- table model
@dataclass
class Column:
    key: str
    header: str
    fmt: str = "{:.2f}"


@dataclass
class Table:
    name: str
    title: str
    columns: list[Column]
    rows: list[dict[str, Any]]  # each: label, kind (measured|quoted), source, plus column keys
    notes: list[str] = field(default_factory=list)

    def cell(self, row: dict, col: Column) -> str:
        v = row.get(col.key)
        if v is None or (isinstance(v, float) and not math.isfinite(v)):
            return ""
        if isinstance(v, (int, float)) and not isinstance(v, bool):
            return col.fmt.format(v)
        return str(v)

    def to_markdown(self) -> str:
        hdr = ["Method", *(c.header for c in self.columns), "Source"]
        lines = [f"## {self.title}", "", "| " + " | ".join(hdr) + " |", "|" + "---|" * len(hdr)]
        for r in self.rows:
            lines.append("| " + " | ".join([r["label"], *(self.cell(r, c) for c in self.columns), r.get("source", "")]) + " |")
        lines.append("")
        lines.extend(f"- {n}" for n in self.notes)
        return "\n".join(lines) + "\n"

    def to_csv(self) -> str:
        buf = _io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["method", "kind", *(c.key for c in self.columns), "source"])
        for r in self.rows:
            w.writerow([r["label"], r["kind"], *(self.cell(r, c) for c in self.columns), r.get("source", "")])
        return buf.getvalue()

    def to_latex(self) -> str:
        def esc(s: str) -> str:
            for a, b in (("\\", r"\textbackslash{}"), ("&", r"\&"), ("%", r"\%"), ("_", r"\_"), ("#", r"\#"),
                         ("$", r"\$"), ("{", r"\{"), ("}", r"\}"), ("~", r"\textasciitilde{}"), ("^", r"\^{}")):
                s = s.replace(a, b) if a != "\\" else s.replace(a, "\x00")
            return s.replace("\x00", r"\textbackslash{}")

        cols = "l" + "r" * len(self.columns)
        out = [r"\begin{table}[t]", r"\centering", r"\small", rf"\caption{{{esc(self.title)}}}",
               rf"\label{{tab:{self.name}}}", rf"\begin{{tabular}}{{{cols}}}", r"\toprule",
               " & ".join(["Method", *(esc(c.header) for c in self.columns)]) + r" \\", r"\midrule"]
        prev = None
        for r in self.rows:
            if prev is not None and r["kind"] != prev:
                out.append(r"\midrule")
            prev = r["kind"]
            out.append(" & ".join([esc(r["label"]), *(esc(self.cell(r, c)) for c in self.columns)]) + r" \\")
        out += [r"\bottomrule", r"\end{tabular}"]
        if self.notes:
            out.append(r"\\[2pt]\footnotesize " + esc(" ".join(self.notes)))
        out.append(r"\end{table}")
        return "\n".join(out) + "\n"


def _quoted_rows(name: str) -> list[dict[str, Any]]:
    rows = []
    for q in QUOTED.get(name, []):
        r = {k: v for k, v in q.items() if k not in ("method", "source")}
        r.update(label=f"{q['method']} (quoted)", kind="quoted", source=q["source"])
        rows.append(r)
    return rows


def _mean(vals: list[Any]) -> float | None:
    v = [float(x) for x in vals if isinstance(x, (int, float)) and not isinstance(x, bool) and math.isfinite(float(x))]
    return sum(v) / len(v) if v else None


def _measured_label(r: RunInfo | None, setup: str, device: str, what: str = "") -> str:
    d = "CPU" if device.lower().startswith("cpu") else device
    return f"ours {what}(measured, {d}; {setup})".replace("  ", " ")


# ----------------------------------------------------------------------------- builders
RENDER_COLS = [Column("depth_l1_cm", "Depth L1 [cm]"), Column("psnr", "PSNR [dB]"), Column("ssim", "SSIM", "{:.3f}"),
               Column("lpips", "LPIPS", "{:.3f}")]
MESH_COLS = [Column("mesh_acc_cm", "Acc. [cm]"), Column("mesh_comp_cm", "Comp. [cm]"),
             Column("mesh_comp_ratio", "Comp. ratio [%]"), Column("ate_rmse_cm", "ATE [cm]")]


def _group(runs: list[RunInfo]) -> dict[tuple[str, str], list[RunInfo]]:
    g: dict[tuple[str, str], list[RunInfo]] = {}
    for r in runs:
        g.setdefault((r.setup, r.device), []).append(r)
    return g


def build_replica(runs: list[RunInfo], synthetic: bool) -> Table:
    cols = RENDER_COLS + MESH_COLS
    rows: list[dict[str, Any]] = []
    main = _latest_per([r for r in runs if not r.ablations], lambda r: (r.setup, r.device, r.scene))
    for (setup, dev), rs in sorted(_group(main).items()):
        rs.sort(key=lambda r: r.scene)
        for r in rs:
            rows.append({"label": f"{r.scene} " + _measured_label(r, setup, dev), "kind": "measured",
                         "source": str(r.path), **{c.key: r.values.get(c.key) for c in cols}})
        if len(rs) > 1:
            rows.append({"label": f"average of {len(rs)} " + _measured_label(None, setup, dev), "kind": "measured",
                         "source": "mean of the rows above", **{c.key: _mean([r.values.get(c.key) for r in rs]) for c in cols}})
    rows += _quoted_rows("replica")
    what = "synthetic scenes" if synthetic else "Replica"
    return Table("replica", f"Reconstruction and rendering on {what}", cols, rows)


def _ate_row(setup: str, dev: str, rs: list[RunInfo], column_of) -> dict[str, Any]:
    """One measured row of a per-scene ATE table: ``column_of(scene)`` -> ATE RMSE [cm] of that run."""
    row: dict[str, Any] = {"label": _measured_label(None, setup, dev), "kind": "measured",
                           "source": "; ".join(sorted(str(r.path) for r in rs))}
    for r in rs:
        row[column_of(r.scene)] = r.values.get("ate_rmse_cm")
    return row


def build_tum(runs: list[RunInfo], synthetic: bool) -> Table:
    main = _latest_per([r for r in runs if not r.ablations], lambda r: (r.setup, r.device, tum_scene_key(r.scene)))
    scenes = list(TUM_SCENES) if not synthetic else []
    for r in main:
        k = tum_scene_key(r.scene) if not synthetic else r.scene
        if k not in scenes:
            scenes.append(k)
    cols = [Column(s, s) for s in scenes] + [Column("avg", "Avg.")]
    rows: list[dict[str, Any]] = []
    for (setup, dev), rs in sorted(_group(main).items()):
        row = _ate_row(setup, dev, rs, (lambda sc: sc) if synthetic else tum_scene_key)
        avg_over = scenes if synthetic else list(TUM_SCENES)  # the paper's average: the three sequences
        if all(isinstance(row.get(s), (int, float)) for s in avg_over):
            row["avg"] = _mean([row.get(s) for s in avg_over])
        rows.append(row)
    for q in _quoted_rows("tum"):
        if all(q.get(s) is not None for s in TUM_SCENES):
            q["avg"] = _mean([q[s] for s in TUM_SCENES])
        rows.append(q)
    what = "synthetic scenes" if synthetic else "TUM RGB-D"
    return Table("tum", f"ATE RMSE [cm] on {what}", cols, rows,
                 ["Avg. is over fr1/desk, fr2/xyz, fr3/office, and only given when all three are present (measured or quoted)."])


def build_scannet(runs: list[RunInfo], synthetic: bool) -> Table:
    main = _latest_per([r for r in runs if not r.ablations], lambda r: (r.setup, r.device, r.scene))
    scenes = sorted({r.scene for r in main})
    cols = [Column(s, s) for s in scenes] + [Column("avg", "Avg.")]
    rows: list[dict[str, Any]] = []
    for (setup, dev), rs in sorted(_group(main).items()):
        row = _ate_row(setup, dev, rs, lambda sc: sc)
        row["avg"] = _mean([row.get(s) for s in scenes])
        rows.append(row)
    rows += _quoted_rows("scannet")
    what = "synthetic scenes" if synthetic else "ScanNet"
    return Table("scannet", f"ATE RMSE [cm] on {what}", cols, rows)


def build_runtime(runs: list[RunInfo], synthetic: bool) -> Table:
    cols = [Column("mapping_ms_per_iter", "Mapping [ms/iter]", "{:.1f}"), Column("map_mb", "Map [MB]"),
            Column("latency_kf_ms_p50", "KF latency p50 [ms]", "{:.0f}"),
            Column("latency_kf_ms_p95", "KF latency p95 [ms]", "{:.0f}"),
            Column("track_ms_p50", "Tracking p50 [ms]", "{:.1f}"),
            Column("kf_integrated_before_next", "KF done before next [%]", "{:.0f}"),
            Column("sched_iters_per_kf", "iters/KF", "{:.1f}"),
            Column("sched_backfill_iters", "backfill iters", "{}"),
            Column("n_dropped", "frames dropped", "{}")]
    rows: list[dict[str, Any]] = []
    # one row per run folder: runs of one scene and setup may differ in budget (rays, iterations, mode)
    main = [r for r in runs if not r.ablations]
    for r in sorted(main, key=lambda r: (r.setup, r.dataset, r.scene, r.path.name)):
        vals = {c.key: r.values.get(c.key) for c in cols}
        if isinstance(vals["kf_integrated_before_next"], (int, float)):
            vals["kf_integrated_before_next"] = 100.0 * vals["kf_integrated_before_next"]
        scene = r.scene if r.scene.startswith(f"{r.dataset}/") else f"{r.dataset}/{r.scene}"
        rows.append({"label": f"{scene} " + _measured_label(r, r.setup, r.device), "kind": "measured",
                     "source": str(r.path), **vals})
    for pf in sorted((REPO / "results" / "perf").glob("mapping_rays*.json")):
        d = _load_json(pf)
        if "ms_per_iter_p50" not in d:
            continue
        rows.append({"label": f"bench perf mapping, M={d.get('rays')} (measured, {d.get('machine', 'CPU')}, "
                              f"{d.get('torch_threads', '?')} threads, load {d.get('load_avg_1min', '?')})",
                     "kind": "measured", "source": str(pf), "mapping_ms_per_iter": d["ms_per_iter_p50"],
                     "map_mb": d.get("map_mb")})
    rows += _quoted_rows("runtime")
    return Table("runtime", "Runtime and memory", cols, rows,
                 ["Measured latencies are in simulated seconds of the 10 Hz replay clock; quoted numbers are GPU "
                  "(RTX 3090) per mapping iteration with M=1000 rays and are not comparable to CPU runs.",
                  "A keyframe is integrated once inserted into its sub-map and trained on by "
                  "mapper.schedule.integrate_iters iterations of its own (time-budgeted: mapper.schedule.rays_per_iter "
                  "rays of that keyframe alone each; README); iters/KF and backfill iters: "
                  "time-budgeted (real-time) runs only."])


ABLATION_LABELS = {(): "full", ("no-ft",): "w/o fine-tuning (no-ft)", ("no-adjust",): "w/o sub-map adjustment (no-adjust)",
                   ("single-map",): "single map, retrained on loop (single-map)", ("no-lms",): "w/o local map selection (no-lms)",
                   ("no-uncertainty",): "fusion by nearest anchor (no-uncertainty)"}


def _loop_values(r: RunInfo) -> dict[str, Any]:
    """Loop-closing columns from metrics.json: stage 1 time, keyframe at which stage 2 finished and
    whether it finished during the run or in the end-of-run drain (after the last frame),
    PSNR at the GT-aligned pose and the share of pixels without a sub-map for the headline protocol,
    and, beside a random headline, the every-k protocol's depth L1 / PSNR / no-sub-map share."""
    v: dict[str, Any] = {}
    lc = r.values.get("loop_closing") or []
    if isinstance(lc, list) and lc:
        v["stage1_ms"] = max(float(e.get("stage1_ms", 0.0)) for e in lc if isinstance(e, dict))
        done = [e for e in lc if isinstance(e, dict) and e.get("stage2_done_at_keyframe") is not None]
        v["stage2_done_kf"] = done[-1]["stage2_done_at_keyframe"] if done else None
        at_end = done[-1].get("stage2_at_end") if done else None  # absent in runs before 2026-12-22
        v["stage2_at_end"] = None if at_end is None else ("after the last frame" if at_end else "during the run")
    head = str(r.values.get("render_headline") or "")
    if "." in head:
        proto, pose = head.split(".", 1)
        v["psnr_gt_pose"] = r.values.get(f"render.{proto}.gt.psnr")
        v["no_submap_pct"] = r.values.get(f"render.{head}.no_submap_pct")
        # the every-k views beside a random headline (e.g. eval.first_frame after the loop with
        # eval.random_from_start: the views after the loop beside views over the whole sequence)
        every = sorted({k.split(".")[1] for k in r.values if k.startswith("render.every") and k.count(".") == 3})
        if not proto.startswith("every") and every:
            e = f"render.{every[0]}.{pose}"
            v.update({"everyk_psnr": r.values.get(f"{e}.psnr"), "everyk_depth_l1_cm": r.values.get(f"{e}.depth_l1_cm"),
                      "everyk_no_submap_pct": r.values.get(f"{e}.no_submap_pct")})
    return v


def build_ablation_ft(runs: list[RunInfo], synthetic: bool) -> Table:
    """Loop-closing ablations (paper Sec. V-D): full vs no-ft / no-adjust / single-map (and any
    other ablation found), per scene, with the paper's fine-tuning ablation quoted."""
    cols = RENDER_COLS + [Column("psnr_gt_pose", "PSNR @GT pose [dB]"), Column("no_submap_pct", "No sub-map [% px]"),
                          Column("everyk_depth_l1_cm", "every-k: Depth L1 [cm]"), Column("everyk_psnr", "every-k: PSNR [dB]"),
                          Column("everyk_no_submap_pct", "every-k: no sub-map [% px]"), Column("ate_rmse_cm", "ATE [cm]"),
                          Column("n_submaps", "#sub-maps", "{:.0f}"), Column("map_mb", "Map [MB]"),
                          Column("stage1_ms", "Stage 1 [ms]", "{:.3f}"), Column("stage2_done_kf", "Stage 2 done at KF", "{:.0f}"),
                          Column("stage2_at_end", "Stage 2 finished"),
                          Column("n_kf", "#KF", "{:.0f}"), Column("mapping_iters", "Mapping iters", "{:.0f}"),
                          Column("ft_iters", "of which fine-tuning", "{:.0f}")]
    sel = _latest_per([r for r in runs if r.mapper == "ngel"], lambda r: (r.setup, r.device, r.scene, r.ablations))
    order = list(ABLATION_LABELS) + sorted({r.ablations for r in sel} - set(ABLATION_LABELS))
    rows: list[dict[str, Any]] = []
    for variant in order:
        lab = ABLATION_LABELS.get(variant, "+".join(variant))
        rs = sorted([r for r in sel if r.ablations == variant], key=lambda r: r.scene)
        per_run = [{**r.values, **_loop_values(r)} for r in rs]
        for r, vals in zip(rs, per_run):
            rows.append({"label": f"{r.scene} {lab} " + _measured_label(r, r.setup, r.device), "kind": "measured",
                         "source": str(r.path), **{c.key: vals.get(c.key) for c in cols}})
        if len(rs) > 1:  # the paper reports the ablation averaged over scenes
            rows.append({"label": f"average {lab} (measured, {len(rs)} runs)", "kind": "measured",
                         "source": "mean of the rows above", **{c.key: _mean([v.get(c.key) for v in per_run]) for c in cols}})
    rows += _quoted_rows("ablation-ft")
    return Table("ablation-ft", "Ablation: loop closing (sub-map adjustment, fine-tuning, single map)", cols, rows)


BUILDERS = {"replica": build_replica, "tum": build_tum, "scannet": build_scannet, "runtime": build_runtime,
            "ablation-ft": build_ablation_ft}


def select_runs(name: str, runs: list[RunInfo], synthetic: bool) -> list[RunInfo]:
    if synthetic:
        return [r for r in runs if r.dataset == "synthetic"]
    ds = DATASET_OF[name]
    if ds is None:  # runtime / ablation: every real-dataset run (synthetic only with --synthetic)
        return [r for r in runs if r.dataset != "synthetic"]
    return [r for r in runs if r.dataset == ds]


def dataset_hint(name: str, configs: Path = REPO / "configs") -> str:
    """One line: where the dataset goes and how to get the table on synthetic scenes instead."""
    import yaml

    ds = DATASET_OF.get(name) or "replica"
    pretty = {"replica": "Replica", "tum": "TUM RGB-D", "scannet": "ScanNet"}.get(ds, ds)
    where = f"the folder that dataset.path names in configs/{ds}/<scene>.yaml"
    scene = f"{ds}/<scene>"
    files = sorted((configs / ds).glob("*.yaml")) if (configs / ds).is_dir() else []
    for f in files:
        try:
            d = yaml.safe_load(f.read_text()) or {}
        except yaml.YAMLError:
            continue
        p = (d.get("dataset") or {}).get("path") if isinstance(d, dict) else None
        if p:
            where = f"{Path(p).parent}/ (e.g. {p}, as configs/{ds}/{f.name} expects)"
            scene = str(d.get("name") or f"{ds}/{f.stem}")
            break
    readme = " (layout: datasets/README.md)" if (configs.parent / "datasets" / "README.md").is_file() else ""
    return (f"no measured {pretty} runs (dataset.kind={ds}) found: put {pretty} under {where}{readme} and run "
            f"`bench run --scene {scene}`; or get the same table on synthetic scenes: "
            f"`bench run --scene synthetic/default` then `bench table {name} --synthetic`")


def machine_note(rows: list[dict[str, Any]]) -> str:
    meas = [r for r in rows if r["kind"] == "measured"]
    n_q = sum(r["kind"] == "quoted" for r in rows)
    return (f"{len(meas)} measured row(s) (this harness, device named in the row; CPU unless stated) and "
            f"{n_q} quoted row(s) (published numbers, labelled '(quoted)', source in the last column).")


def build_table(name: str, runs_root: Path, synthetic: bool = False) -> tuple[Table, list[RunInfo]]:
    if name not in BUILDERS:
        raise BenchError(f"unknown table {name!r} (choose from {', '.join(TABLES)})")
    left_out: list[str] = []
    runs = select_runs(name, discover_runs(runs_root, left_out), synthetic)
    t = BUILDERS[name](runs, synthetic)
    t.notes.insert(0, machine_note(t.rows))
    t.notes.extend(QUOTED_NOTES.get(name, []))
    if left_out:
        t.notes.append(f"left out {len(left_out)} run folder(s) that are not finished runs: " + "; ".join(left_out))
    return t, runs


# ----------------------------------------------------------------------------- method comparison
COMPARE_COLS = [Column("ate_rmse_cm", "ATE [cm]"), *RENDER_COLS, Column("mesh_acc_cm", "Acc. [cm]"),
                Column("mesh_comp_cm", "Comp. [cm]"), Column("mesh_comp_ratio", "Comp. ratio [%]"),
                Column("map_mb", "Map [MB]"), Column("mapping_s", "Mapping [s]", "{:.1f}"),
                Column("n_processed", "Frames processed", "{:.0f}"), Column("n_frames_mapped", "Frames mapped", "{:.0f}")]
EVAL_KEYS = ("n_random", "every", "seed", "mesh_samples", "lpips")


def method_label(cfg: dict) -> tuple[str, tuple]:
    """A run's method in words, from its config.yaml, and a sort key (ours first, then baselines by
    decreasing voxel size)."""
    tr = str((cfg.get("tracker") or {}).get("kind", "?"))
    mp = cfg.get("mapper") or {}
    kind = str(mp.get("kind", "?"))
    abl = mp.get("ablations") or []
    suffix = f" [{'+'.join(abl)}]" if abl else ""
    if kind in ("octree", "ngel"):
        vs = float((mp.get("octree") or {}).get("voxel_size", 0.0))
        name = {"octree": "ours: one octree sub-map", "ngel": "ours: NGEL-SLAM sub-maps"}[kind]
        return f"{name} ({vs * 100:g} cm){suffix}, tracker {tr}", (0, kind, -vs, tr)
    if kind == "tsdf":
        t = mp.get("tsdf") or {}
        vs = float(t.get("voxel_size", 0.0))
        how = "every frame" if t.get("integrate") == "every_frame" else str(t.get("integrate", "?"))
        return f"TSDF fusion {vs * 100:g} cm ({how}), tracker {tr}", (1, kind, -vs, tr)
    return f"{kind}{suffix}, tracker {tr}", (2, kind, 0.0, tr)


def build_compare(paths: list[Path]) -> list[Table]:
    """One table per scene putting methods side by side. ``paths``: run folders, or folders holding
    run folders. Rows come only from saved run folders; the evaluation settings of the rows are
    compared and any difference is stated in the notes."""
    runs: list[RunInfo] = []
    for p in paths:
        p = Path(p)
        if not p.is_dir():
            raise BenchError(f"{p}: not a folder (give run folders or folders holding them)")
        one = load_run(p) if (p / rf.CONFIG).is_file() else None
        found = [one] if one is not None else discover_runs(p)
        if not found:
            raise BenchError(f"{p}: no finished run folder (config.yaml + metrics.json) found")
        runs += found
    seen: set[Path] = set()
    by_scene: dict[str, list[RunInfo]] = {}
    for r in runs:
        if r.path.resolve() not in seen:
            seen.add(r.path.resolve())
            by_scene.setdefault(r.scene, []).append(r)
    tables = []
    for scene, rs in sorted(by_scene.items()):
        rows, evals, heads = [], {}, {}
        for r in rs:
            cfg = rf.read_config(r.path) or {}
            label, key = method_label(cfg)
            d = "CPU" if r.device.lower().startswith("cpu") else r.device
            rows.append((key, {"label": f"{label} (measured, {d})", "kind": "measured", "source": str(r.path),
                               **{c.key: r.values.get(c.key) for c in COMPARE_COLS}}))
            e = cfg.get("eval") or {}
            evals[str(r.path)] = tuple((k, e.get(k)) for k in EVAL_KEYS)
            heads[str(r.path)] = r.values.get("render_headline")
        rows.sort(key=lambda kr: (kr[0], kr[1]["label"]))
        notes = ["Depth L1 / PSNR / SSIM / LPIPS: the run's headline protocol ("
                 + ", ".join(sorted({str(h) for h in heads.values()})) + "); mesh accuracy/completion against the "
                 "scene's reference mesh; Map [MB]: the final map as the mapper accounts it; Mapping [s]: wall time "
                 "inside mapper calls (integration/training, pose updates, finish), rendering and evaluation excluded."]
        if len(set(evals.values())) > 1:
            notes.append("WARNING: rows were evaluated with different settings: "
                         + "; ".join(f"{Path(k).name}: {dict(v)}" for k, v in evals.items()))
        else:
            notes.append(f"All rows evaluated with the same settings: eval {dict(next(iter(evals.values())))}.")
        if len(set(heads.values())) > 1:
            notes.append("WARNING: rows use different headline render protocols; compare the render.* keys instead.")
        safe = re.sub(r"[^A-Za-z0-9_.+-]", "_", scene)
        tables.append(Table(f"compare-{safe}", f"Methods compared on {scene}", COMPARE_COLS,
                            [r for _, r in rows], notes))
    return tables


def write_table(t: Table, out_dir: Path) -> list[Path]:
    out_dir = Path(out_dir)
    return [io.write_text(out_dir / f"{t.name}.md", t.to_markdown()),
            io.write_text(out_dir / f"{t.name}.csv", t.to_csv()),
            io.write_text(out_dir / f"{t.name}.tex", t.to_latex())]
