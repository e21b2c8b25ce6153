"""Cost metrics from ``latency.csv``, ``latency_kf.csv`` and ``memory.csv`` (simulated seconds).

- per-keyframe latency = ``integrated_s - arrival_s`` (time from keyframe arrival to its integration
  into the map), p50 / p95 / max in ms; keyframes never integrated (empty/NaN) are counted separately;
- tracking time per frame = ``end_s - start_s`` over frames that were not dropped, p50 / p95 in ms;
- ``kf_integrated_before_next``: share of keyframes integrated before the next keyframe arrived
  (the last keyframe counts if it was integrated at all);
- ``map_mb``: last ``map_bytes`` in memory.csv / 1e6 (the paper's MB), plus the peak;
- time-budgeted mapping (``schedule.csv``): mean own iterations a keyframe received before the next
  keyframe reached the mapper, mean planned first block, keyframes never integrated.
"""
from __future__ import annotations

from pathlib import Path

import numpy as np

from bench import runfolder as rf
from bench.errors import BenchError

LATENCY_COLS = rf.LATENCY_COLS
KF_COLS = rf.KF_COLS


def _pct(x: np.ndarray, q: float) -> float:
    return float(np.percentile(x, q)) if len(x) else float("nan")


def kf_latency(path: str | Path) -> dict:
    df = rf.read_table(Path(path), ("kf_id", "arrival_s", "integrated_s"))
    arr = df.num("arrival_s")
    integ = df.num("integrated_s")
    order = np.argsort(arr, kind="stable")
    arr, integ = arr[order], integ[order]
    done = np.isfinite(integ) & np.isfinite(arr)
    lat_ms = (integ[done] - arr[done]) * 1000.0
    before_next = np.zeros(len(arr), dtype=bool)
    if len(arr):
        nxt = np.append(arr[1:], np.inf)
        before_next = np.isfinite(integ) & (integ <= nxt)
    out = {
        "latency_kf_ms_p50": _pct(lat_ms, 50), "latency_kf_ms_p95": _pct(lat_ms, 95),
        "latency_kf_ms_max": float(lat_ms.max()) if len(lat_ms) else float("nan"),
        "n_kf": int(len(arr)), "n_kf_integrated": int(done.sum()),
        "kf_integrated_before_next": float(before_next.mean()) if len(arr) else float("nan"),
    }
    if df.has("iters"):
        it = df.num("iters")
        it = it[np.isfinite(it)]
        out["kf_iters_mean"] = float(it.mean()) if len(it) else float("nan")
    return out


def schedule(path: str | Path) -> dict:
    df = rf.read_table(Path(path), ("kf_id", "integrated_s", "first_block", "iters_before_next"))
    num = df.num
    before, first = num("iters_before_next"), num("first_block")
    return {"sched_iters_before_next_mean": float(np.nanmean(before)) if len(df) else float("nan"),
            "sched_first_block_mean": float(np.nanmean(first)) if len(df) else float("nan"),
            "sched_kf_never_integrated": int((~np.isfinite(num("integrated_s"))).sum())}


def tracking_time(path: str | Path) -> dict:
    df = rf.read_table(Path(path), ("frame", "start_s", "end_s"))
    dropped = np.nan_to_num(df.num("dropped"), nan=0.0) > 0  # no column: none dropped
    dt = df.num("end_s") - df.num("start_s")
    ok = ~dropped & np.isfinite(dt)
    state = df.text("state")
    if df.has("state"):  # frames the tracker never saw (perturbation drop, unreadable) have no tracking time
        ok &= ~np.isin(np.asarray(state, dtype=object), ["dropped", "skipped"])
    ms = dt[ok] * 1000.0
    out = {"track_ms_p50": _pct(ms, 50), "track_ms_p95": _pct(ms, 95), "n_frames": int(len(df)),
           "n_dropped": int(dropped.sum())}
    if df.has("state"):
        out["n_lost"] = sum(s == "lost" for s in state)
    return out


def memory(path: str | Path) -> dict:
    m = rf.read_memory(path)
    b = m.map_bytes[~np.isnan(m.map_bytes)]
    if not len(b):
        raise BenchError(f"{path}: no map_bytes values")
    out = {"map_mb": float(b[-1] / 1e6), "map_mb_peak": float(b.max() / 1e6)}
    if m.n_submaps is not None:
        n = m.n_submaps[~np.isnan(m.n_submaps)]
        if len(n):
            out["n_submaps"] = int(n[-1])
    return out


def latency_arrays(run_dir: str | Path) -> dict[str, np.ndarray]:
    """Raw per-keyframe latency [ms] and per-frame tracking time [ms] (for histograms)."""
    run_dir = Path(run_dir)
    out: dict[str, np.ndarray] = {}
    p = run_dir / rf.LATENCY_KF
    if p.is_file():
        df = rf.read_table(p, ("arrival_s", "integrated_s"))
        lat = df.num("integrated_s") - df.num("arrival_s")
        out["latency_kf_ms"] = lat[~np.isnan(lat)] * 1000.0
    p = run_dir / rf.LATENCY
    if p.is_file():
        df = rf.read_table(p, ("start_s", "end_s"))
        dt = df.num("end_s") - df.num("start_s")
        out["track_ms"] = dt[~np.isnan(dt)] * 1000.0
    return out
