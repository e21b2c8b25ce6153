"""Stress sweep: one method on one scene at rising levels of one input perturbation, and the level
at which it breaks.

A level *breaks* the method when its run's ATE RMSE exceeds ``ate_threshold_cm``, when more than
``max_lost`` of the frames it was given (delivered, i.e. not dropped by the perturbation) were
lost, when nothing could be evaluated (no tracked pose matched the reference), or when the run
stopped with an error (e.g. the tracker crashed). The breaking level is the lowest level that
breaks. Each level is an ordinary run folder (``<out>/<kind>_<level>``), evaluated by the same
evaluators; the sweep writes ``stress.json``, ``stress.csv`` and ``stress.png`` next to them. The
perturbation's seed is fixed for the whole sweep, so a rerun delivers bit-identical input
(``perturb_digest`` per level). ``out`` is checked before the first level runs: a folder that holds
something else is refused, and one that holds a stress sweep (its summary or level folders, also of an
interrupted sweep) is replaced only with ``overwrite``, as ``bench run`` treats a run folder.
"""
from __future__ import annotations

import copy
import math
from dataclasses import asdict, dataclass
from pathlib import Path

from bench import io
from bench.errors import BenchError
from ngel.config import PerturbConfig, RunConfig

CSV_HEADER = "level,ate_rmse_cm,n_frames,n_delivered,n_lost,lost_fraction,n_rpe_spikes,broken,reason,perturb_digest,run_dir"


@dataclass(frozen=True)
class LevelResult:
    level: float
    ate_rmse_cm: float | None
    n_frames: int
    n_delivered: int
    n_lost: int
    lost_fraction: float | None
    n_rpe_spikes: int | None
    broken: bool
    reason: str
    perturb_digest: str
    run_dir: str


@dataclass(frozen=True)
class StressResult:
    scene: str
    tracker: str
    kind: str
    seed: int
    ate_threshold_cm: float
    max_lost: float
    levels: tuple[LevelResult, ...]
    breaking_level: float | None

    def as_dict(self) -> dict:
        d = asdict(self)
        d["levels"] = [asdict(lv) for lv in self.levels]
        return d


def judge(metrics: dict, ate_threshold_cm: float, max_lost: float) -> tuple[bool, str, float | None]:
    """(broken, reason, lost fraction) of one run's summary record."""
    n_frames = int(metrics.get("n_frames") or 0)
    delivered = n_frames - int(metrics.get("n_perturb_dropped") or 0) - int(metrics.get("n_dropped") or 0)
    lost_frac = (int(metrics.get("n_lost") or 0) / delivered) if delivered > 0 else None
    ate = metrics.get("ate_rmse_cm")
    reasons = []
    if ate is None or not math.isfinite(float(ate)):
        reasons.append("no ATE (nothing tracked matched the reference)")
    elif float(ate) > ate_threshold_cm:
        reasons.append(f"ATE {float(ate):.2f} cm > {ate_threshold_cm:g} cm")
    if lost_frac is None:
        reasons.append("no frame delivered")
    elif lost_frac > max_lost:
        reasons.append(f"lost {lost_frac:.0%} of delivered frames > {max_lost:.0%}")
    return bool(reasons), "; ".join(reasons), lost_frac


def level_dir(out: Path, kind: str, level: float) -> Path:
    return out / f"{kind}_{level:g}"


SUMMARY_FILES = ("stress.json", "stress.csv", "stress.png")


def check_out(out: str | Path, overwrite: bool) -> Path:
    """``out`` as the sweep's folder, checked before any level runs (OutputError, one line): not a
    path that cannot be a folder; not a non-empty folder holding anything but a stress sweep (its
    summary files, run folders of its levels); a stress sweep only with ``overwrite``."""
    from bench.outdir import check_collection_folder

    out, earlier = check_collection_folder(out, SUMMARY_FILES, "stress sweep")
    if earlier and not overwrite:
        raise io.OutputError(f"{out}: already holds a stress sweep; pass --overwrite to replace its runs")
    return out


def sweep(cfg: RunConfig, kind: str, levels: list[float], out: Path, seed: int = 0, ate_threshold_cm: float = 10.0,
          max_lost: float = 0.1, resample: bool = True, scene: str = "", quiet: bool = True,
          log=print, overwrite: bool = False) -> StressResult:
    """Run ``cfg`` once per level with ``PerturbConfig(kind, level, seed)`` appended to its perturbations
    into ``out`` (:func:`check_out`; ``overwrite`` replaces an earlier sweep's level runs there)."""
    from bench.errors import expected_errors
    from bench.runner import run

    if not levels:
        raise BenchError("bench stress: give at least one level (--levels L1 L2 ...)")
    if not ate_threshold_cm > 0:
        raise BenchError(f"bench stress: --ate-threshold must be > 0 cm, got {ate_threshold_cm}")
    if not 0 <= max_lost <= 1:
        raise BenchError(f"bench stress: --max-lost must be a fraction in [0, 1], got {max_lost}")
    perturbs = [PerturbConfig(kind, float(lv), seed) for lv in sorted(levels)]  # validates kind and every level first
    out = check_out(out, overwrite)
    results: list[LevelResult] = []
    for p in perturbs:
        c = copy.deepcopy(cfg)
        c.replay.perturb = list(c.replay.perturb) + [p]
        d = level_dir(out, kind, p.level)
        try:
            metrics = run(c, d, quiet=quiet, resample=resample, overwrite=overwrite).metrics
        except expected_errors() as e:
            lr = LevelResult(p.level, None, 0, 0, 0, None, None, True, f"run failed: {e}", "", str(d))
        else:
            broken, reason, lost_frac = judge(metrics, ate_threshold_cm, max_lost)
            n_frames = int(metrics.get("n_frames") or 0)
            lr = LevelResult(p.level, metrics.get("ate_rmse_cm"), n_frames,
                             n_frames - int(metrics.get("n_perturb_dropped") or 0) - int(metrics.get("n_dropped") or 0),
                             int(metrics.get("n_lost") or 0), lost_frac, metrics.get("diag_n_rpe_spikes"), broken,
                             reason, str(metrics.get("perturb_digest", "")), str(d))
        results.append(lr)
        ate_s = "n/a" if lr.ate_rmse_cm is None else f"{lr.ate_rmse_cm:.2f} cm"
        counts = "" if lr.reason.startswith("run failed") else f", lost {lr.n_lost}/{lr.n_delivered}"
        log(f"{kind} {p.level:g}: ATE {ate_s}{counts}" + (f" -> broken ({lr.reason})" if lr.broken else ""))
    brk = next((lr.level for lr in results if lr.broken), None)
    res = StressResult(scene, cfg.tracker.kind, kind, seed, ate_threshold_cm, max_lost, tuple(results), brk)
    write_summary(out, res)
    return res


def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, bool):
        return str(int(v))
    s = str(v)
    return f'"{s}"' if ("," in s or '"' in s) else s


def write_summary(out: Path, res: StressResult) -> None:
    io.write_json(out / "stress.json", res.as_dict())
    rows = [CSV_HEADER] + [",".join(_cell(getattr(lv, k)) for k in CSV_HEADER.split(",")) for lv in res.levels]
    io.write_text(out / "stress.csv", "\n".join(rows) + "\n")
    io.write_bytes(out / "stress.png", plot(res))


def plot(res: StressResult) -> bytes:
    """PNG: ATE and lost fraction against the level, threshold and breaking level marked."""
    import io as _io

    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    lv = [r.level for r in res.levels]
    ate = [float("nan") if r.ate_rmse_cm is None else r.ate_rmse_cm for r in res.levels]
    lost = [float("nan") if r.lost_fraction is None else 100 * r.lost_fraction for r in res.levels]
    fig, ax = plt.subplots(figsize=(6.4, 4.0), layout="constrained")
    ax.plot(lv, ate, "o-", color="C0", label="ATE RMSE")
    ax.axhline(res.ate_threshold_cm, color="C0", ls=":", lw=1, label=f"ATE threshold {res.ate_threshold_cm:g} cm")
    for r, a in zip(res.levels, ate):
        if r.broken:
            ax.plot([r.level], [a if math.isfinite(a) else res.ate_threshold_cm], "x", color="red", ms=10)
    ax.set_xlabel(f"{res.kind} level")
    ax.set_ylabel("ATE RMSE [cm]")
    ax.grid(alpha=0.3)
    ax2 = ax.twinx()
    ax2.plot(lv, lost, "s--", color="C1", label="lost frames")
    ax2.axhline(100 * res.max_lost, color="C1", ls=":", lw=1)
    ax2.set_ylabel("lost [% of delivered frames]")
    ax2.set_ylim(0, 105)
    if res.breaking_level is not None:
        ax.axvline(res.breaking_level, color="red", lw=1, alpha=0.6, label=f"breaks at {res.breaking_level:g}")
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, fontsize=8, loc="upper left")
    title = f"{res.tracker} on {res.scene or 'scene'}: {res.kind} (seed {res.seed})"
    ax.set_title(title, fontsize=10)
    buf = _io.BytesIO()
    fig.savefig(buf, format="png", dpi=100)
    plt.close(fig)
    return buf.getvalue()

