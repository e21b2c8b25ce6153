"""Sweeps: the cartesian product scenes x ablation sets, one run folder per cell.

A sweep folder holds one run folder per cell (``<scene>__<ablations|none>``, e.g.
``replica_room0__no-ft+no-lms``) plus ``sweep.json`` / ``sweep.csv``, rewritten atomically after
every finished cell. Each cell runs :func:`bench.runner.run` in its own process (a spawned
``ProcessPoolExecutor`` worker that exits after one cell, or a Ray task with ``max_calls=1``), so a
leaking or crashing tracker cannot affect the other cells.

Resume: after a cell's run returns, the worker writes ``cell.json`` (status and a hash of the resolved
config, ``threads`` excluded) into its run folder. A cell whose folder has ``cell.json`` with status
``ok`` and the same hash plus a readable ``metrics.json`` is skipped. ``metrics.json`` alone is not
the completion marker because the runner writes it twice (before and after evaluation).

Threads: each cell gets ``threads = cores // jobs`` (at least 1; the config's own value when it is
smaller and positive), so jobs x threads <= cores.
"""
from __future__ import annotations

import csv
import hashlib
import io as _io
import json
import math
import os
import re
import signal
import threading
import time
import traceback
from concurrent.futures import ProcessPoolExecutor, as_completed
from concurrent.futures.process import BrokenProcessPool
from contextlib import contextmanager
from dataclasses import asdict, dataclass, field
from multiprocessing import get_context
from pathlib import Path
from typing import Any, Callable, Iterable

from bench import io
from bench import runfolder as rf
from bench.errors import BenchError

CELL_MARKER = "cell.json"
RAY_HINT = "install with pip install -e '.[ray]'"
# metric columns listed first in sweep.csv (the rest follow alphabetically)
LEAD_METRICS = ("ate_rmse_cm", "depth_l1_cm", "psnr", "ssim", "lpips", "map_mb", "n_keyframes", "n_submaps",
                "latency_kf_ms_p50", "wall_s")

# An "execute" function runs one cell: (RunConfig, run_dir) -> metrics dict. It must be a top-level
# (picklable) function because it is sent to the worker process.
Execute = Callable[[Any, Path], dict]


# ----------------------------------------------------------------------------- configs and cells

def parse_ablation_sets(items: Iterable[str] | None) -> list[tuple[str, ...]]:
    """``["none", "no-ft", "no-ft,no-lms"]`` -> ``[(), ("no-ft",), ("no-ft", "no-lms")]`` (validated,
    canonical order, duplicates removed). No items = one set without ablations."""
    from bench.ablations import parse_ablations

    out: list[tuple[str, ...]] = []
    for item in items or ["none"]:
        parts = [x.strip() for x in item.split(",") if x.strip()]
        if not parts:
            raise BenchError(f"empty ablation set '{item}' (use 'none' for no ablation)")
        if parts == ["none"]:
            s: tuple[str, ...] = ()
        elif "none" in parts:
            raise BenchError(f"ablation set '{item}': 'none' cannot be combined with other ablations")
        else:
            s = tuple(parse_ablations(parts))
        if s not in out:
            out.append(s)
    return out


def cell_key(scene: str, ablations: tuple[str, ...]) -> str:
    """Run-folder name of a cell: ``synthetic/tiny`` + (no-ft, no-lms) -> ``synthetic_tiny__no-ft+no-lms``."""
    s = re.sub(r"[^A-Za-z0-9_.+-]", "_", scene.removesuffix(".yaml").removesuffix(".yml").strip("/"))
    return f"{s}__{'+'.join(ablations) if ablations else 'none'}"


@dataclass(frozen=True)
class Cell:
    """One run of a sweep. ``config`` is the resolved RunConfig as a plain dict (picklable)."""

    key: str
    scene: str
    ablations: tuple[str, ...]
    config: dict

    @property
    def config_hash(self) -> str:
        return config_hash(self.config)


def config_hash(tree: dict) -> str:
    """Identity of a resolved config for resuming; ``threads`` (a scheduling choice) is excluded."""
    t = {k: v for k, v in tree.items() if k != "threads"}
    return hashlib.sha256(json.dumps(t, sort_keys=True, default=str).encode()).hexdigest()[:16]


def plan(scenes: list[str], ablation_sets: list[tuple[str, ...]],
         config_for: Callable[[str, tuple[str, ...]], Any]) -> list[Cell]:
    """Cells of scenes x ablation sets, scene-major. ``config_for(scene, ablations)`` -> RunConfig."""
    from ngel.config import to_dict

    if not scenes:
        raise BenchError("a sweep needs at least one scene (--scenes)")
    cells, seen = [], set()
    for scene in scenes:
        for abl in ablation_sets:
            key = cell_key(scene, abl)
            if key in seen:
                raise BenchError(f"scene '{scene}' with ablations '{'+'.join(abl) or 'none'}' is listed twice")
            seen.add(key)
            cells.append(Cell(key, scene, tuple(abl), to_dict(config_for(scene, abl))))
    return cells


def cell_threads(jobs: int, cores: int, configured: int = 0) -> int:
    """Threads per cell so that jobs x threads <= cores (the configured value when smaller)."""
    share = max(1, cores // max(1, jobs))
    return min(configured, share) if configured > 0 else share


def available_cores() -> int:
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


# ----------------------------------------------------------------------------- one cell (worker side)

@dataclass
class CellResult:
    key: str
    scene: str
    ablations: tuple[str, ...]
    status: str  # ok | failed | skipped (finished by an earlier sweep) | pending
    run_dir: str
    error: str = ""
    wall_s: float = 0.0
    metrics: dict = field(default_factory=dict)


def one_line_error(e: BaseException) -> str:
    from bench.errors import expected_errors

    try:
        expected = expected_errors()
    except ImportError:  # a loader module missing: still report the error itself
        expected = (BenchError,)
    msg = " ".join(str(e).split()) or type(e).__name__
    return msg if isinstance(e, expected) else f"{type(e).__name__}: {msg}"


def execute_run(cfg, run_dir: Path) -> dict:
    """Default cell body: ``bench.runner.run`` into ``run_dir``, quiet."""
    from bench import runner

    return dict(runner.run(cfg, run_dir, quiet=True, overwrite=True).metrics)  # the sweep owns its cell folders


def run_cell(cell: Cell, run_dir: str, threads: int, execute: Execute = execute_run) -> CellResult:
    """Run one cell (in the worker process). Never raises for a failing run: the error is returned as one
    line and written, with its traceback, to ``error.txt``; ``cell.json`` records the outcome."""
    os.environ["OMP_NUM_THREADS"] = str(threads)
    os.environ["MKL_NUM_THREADS"] = str(threads)
    from ngel.config import config_from_dict

    rd = Path(run_dir)
    rd.mkdir(parents=True, exist_ok=True)
    (rd / CELL_MARKER).unlink(missing_ok=True)
    (rd / "error.txt").unlink(missing_ok=True)
    t0 = time.perf_counter()
    res = CellResult(cell.key, cell.scene, cell.ablations, "ok", str(rd))
    try:
        cfg = config_from_dict(cell.config)
        cfg.threads = threads
        res.metrics = _scalars(execute(cfg, rd) or {})
    except Exception as e:  # noqa: BLE001 - a failed cell is data, the sweep goes on
        res.status, res.error = "failed", one_line_error(e)
        io.write_text(rd / "error.txt", traceback.format_exc())
    res.wall_s = time.perf_counter() - t0
    io.write_json(rd / CELL_MARKER, {"status": res.status, "config_hash": cell.config_hash, "error": res.error,
                                     "wall_s": res.wall_s, "threads": threads})
    return res


def _scalars(metrics: dict) -> dict:
    return {k: v for k, v in metrics.items() if isinstance(v, (int, float, str, bool)) or v is None}


def finished_result(cell: Cell, run_dir: Path) -> CellResult | None:
    """The earlier result of a cell when its run folder is complete with the same config, else None."""
    try:
        marker = json.loads((run_dir / CELL_MARKER).read_text())
    except (OSError, ValueError):
        return None
    if not rf.is_finished_run(run_dir):
        return None
    metrics = {k: v for k, v in rf.read_summary(run_dir).items() if k not in rf.RECORD_FIELDS}
    if not isinstance(marker, dict) or marker.get("status") != "ok" or marker.get("config_hash") != cell.config_hash:
        return None
    return CellResult(cell.key, cell.scene, cell.ablations, "skipped", str(run_dir),
                      wall_s=float(marker.get("wall_s", 0.0)), metrics=_scalars(metrics))


# ----------------------------------------------------------------------------- the sweep (driver side)

@dataclass
class SweepResult:
    out_dir: Path
    cells: list[CellResult]

    @property
    def failed(self) -> list[CellResult]:
        return [c for c in self.cells if c.status == "failed"]


class _Summary:
    """Collects cell results and rewrites sweep.json / sweep.csv after each one."""

    def __init__(self, out_dir: Path, cells: list[Cell], meta: dict) -> None:
        self.out_dir, self.meta = out_dir, meta
        self.results = {c.key: CellResult(c.key, c.scene, c.ablations, "pending", str(out_dir / c.key))
                        for c in cells}

    def add(self, r: CellResult) -> None:
        self.results[r.key] = r
        self.write()

    def write(self) -> None:
        rows = list(self.results.values())
        counts = {s: sum(r.status == s for r in rows) for s in ("ok", "skipped", "failed", "pending")}
        io.write_json(self.out_dir / "sweep.json", {**self.meta, "counts": counts,
                                                    "cells": [_row_json(r, self.out_dir) for r in rows]})
        keys = sorted({k for r in rows for k in r.metrics})
        mkeys = [k for k in LEAD_METRICS if k in keys] + [k for k in keys if k not in LEAD_METRICS]
        buf = _io.StringIO()
        w = csv.writer(buf, lineterminator="\n")
        w.writerow(["scene", "ablations", "status", "error", "run_dir"] + mkeys)
        for r in rows:
            w.writerow([r.scene, "+".join(r.ablations) or "none", r.status, r.error, _rel(r.run_dir, self.out_dir)]
                       + [_fmt(r.metrics.get(k)) for k in mkeys])
        io.write_text(self.out_dir / "sweep.csv", buf.getvalue())


def _rel(p: str, base: Path) -> str:
    try:
        return str(Path(p).relative_to(base))
    except ValueError:
        return str(p)


def _row_json(r: CellResult, base: Path) -> dict:
    d = asdict(r)
    d["ablations"] = list(r.ablations)
    d["run_dir"] = _rel(r.run_dir, base)
    d["metrics"] = {k: (None if isinstance(v, float) and not math.isfinite(v) else v) for k, v in r.metrics.items()}
    return d


def _fmt(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.6g}"
    return str(v)


def sweep(cells: list[Cell], out_dir: str | Path, jobs: int = 1, executor: str = "local",
          address: str | None = None, execute: Execute = execute_run, progress: bool = True,
          cores: int | None = None) -> SweepResult:
    """Run every cell not already finished into ``out_dir/<cell.key>``; returns all cells' results
    (``skipped`` = finished by an earlier sweep). Failed cells do not stop the others."""
    from bench.outdir import check_collection_folder

    out_dir, _ = check_collection_folder(out_dir, ("sweep.json", "sweep.csv"), "sweep")  # an earlier one resumes
    if jobs < 1:
        raise BenchError(f"--jobs must be >= 1, got {jobs}")
    if executor not in ("local", "ray"):
        raise BenchError(f"unknown executor '{executor}' (local, ray)")
    ray = _import_ray() if executor == "ray" else None  # fail before any work when Ray is missing
    out_dir.mkdir(parents=True, exist_ok=True)
    summary = _Summary(out_dir, cells, {"executor": executor, "jobs": jobs})
    todo = []
    for c in cells:
        done = finished_result(c, out_dir / c.key)
        if done is not None:
            summary.results[c.key] = done
        else:
            todo.append(c)
    summary.write()

    from bench import progress as _progress

    bar = _progress.bar(len(cells), "sweep cells", "cell", quiet=not progress or not cells,
                        initial=len(cells) - len(todo), leave=True)

    def finished(r: CellResult) -> None:
        summary.add(r)
        bar.update(1)
        n_failed = sum(x.status == "failed" for x in summary.results.values())
        if n_failed:
            bar.set_postfix(failed=n_failed)
        if r.status == "failed":
            bar.write(f"cell {r.key} failed: {r.error}")

    try:
        if todo:
            if ray is not None:
                _run_ray(ray, todo, out_dir, jobs, address, execute, finished)
            else:
                cores = cores or available_cores()
                if jobs > cores:
                    bar.write(f"sweep: --jobs {jobs} > {cores} cores; running {cores} cells at a time")
                jobs = min(jobs, cores, len(todo))
                _run_local(todo, out_dir, jobs, cores, execute, finished)
    finally:
        bar.close()
    return SweepResult(out_dir, [summary.results[c.key] for c in cells])


def _threads_for(cell: Cell, jobs: int, cores: int) -> int:
    return cell_threads(jobs, cores, int(cell.config.get("threads", 0) or 0))


def _run_local(todo: list[Cell], out_dir: Path, jobs: int, cores: int, execute: Execute,
               finished: Callable[[CellResult], None]) -> None:
    """Spawned process pool, one cell per worker process. When a worker dies (segfault, OOM kill) the
    pool breaks and every unfinished cell with it; those cells are then re-run one per fresh pool, so
    only the cell that really crashes is recorded as failed."""
    ctx = get_context("spawn")
    with _sigterm_as_exit():
        _run_local_pool(todo, out_dir, jobs, cores, execute, finished, ctx)


@contextmanager
def _sigterm_as_exit():
    """Turn SIGTERM into SystemExit in the main thread so that ``kill`` of a sweep also stops its
    worker processes (they would otherwise keep running their cells)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def _raise(signum, frame):  # noqa: ARG001
        raise SystemExit(128 + signum)

    old = signal.signal(signal.SIGTERM, _raise)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, old)


def _run_local_pool(todo: list[Cell], out_dir: Path, jobs: int, cores: int, execute: Execute,
                    finished: Callable[[CellResult], None], ctx) -> None:
    suspects: list[Cell] = []
    pool = ProcessPoolExecutor(max_workers=jobs, mp_context=ctx, max_tasks_per_child=1)
    try:
        futs = {pool.submit(run_cell, c, str(out_dir / c.key), _threads_for(c, jobs, cores), execute): c
                for c in todo}
        for f in as_completed(futs):
            c = futs[f]
            try:
                finished(f.result())
            except BrokenProcessPool:
                suspects.append(c)
            except Exception as e:  # noqa: BLE001 - e.g. the result could not be unpickled
                finished(_failed(c, out_dir, one_line_error(e)))
    except BaseException:  # Ctrl-C / SIGTERM: stop running cells, drop queued ones (they stay 'pending')
        for proc in list((getattr(pool, "_processes", None) or {}).values()):
            proc.terminate()
        pool.shutdown(wait=False, cancel_futures=True)
        raise
    pool.shutdown(wait=True)
    for c in sorted(suspects, key=todo.index):
        with ProcessPoolExecutor(max_workers=1, mp_context=ctx, max_tasks_per_child=1) as pool:
            try:
                finished(pool.submit(run_cell, c, str(out_dir / c.key), _threads_for(c, 1, cores), execute).result())
            except BrokenProcessPool:
                finished(_failed(c, out_dir, "worker process died (crash or out of memory); see run.log"))
            except Exception as e:  # noqa: BLE001
                finished(_failed(c, out_dir, one_line_error(e)))


def _failed(c: Cell, out_dir: Path, error: str) -> CellResult:
    rd = out_dir / c.key
    io.write_json(rd / CELL_MARKER, {"status": "failed", "config_hash": c.config_hash, "error": error})
    return CellResult(c.key, c.scene, c.ablations, "failed", str(rd), error=error)


def _import_ray():
    try:
        import ray
    except ImportError:
        raise BenchError(f"the Ray executor needs Ray, which is not installed; {RAY_HINT}") from None
    return ray


def _run_ray(ray, todo: list[Cell], out_dir: Path, jobs: int, address: str | None, execute: Execute,
             finished: Callable[[CellResult], None]) -> None:
    """Ray tasks running :func:`run_cell`, at most ``jobs`` in flight; each task reserves ``threads``
    CPUs (so Ray keeps jobs x threads within every node's cores) and its worker exits afterwards."""
    started = not ray.is_initialized()
    if started:
        try:
            ray.init(address=address or None, include_dashboard=False, log_to_driver=False,
                     configure_logging=True, logging_level="ERROR")
        except Exception as e:  # noqa: BLE001 - connection errors come in many types
            raise BenchError(f"could not start/connect to Ray (address={address or 'local'}): "
                             f"{' '.join(str(e).split())}") from None
    try:
        _ray_loop(ray, todo, out_dir, jobs, execute, finished)
    finally:
        if started:  # a cluster this sweep connected to / started is released; one the caller opened is not
            ray.shutdown()


def _ray_loop(ray, todo: list[Cell], out_dir: Path, jobs: int, execute: Execute,
              finished: Callable[[CellResult], None]) -> None:
    cpus = int(ray.cluster_resources().get("CPU", 1))
    per_node = max([int(n.get("Resources", {}).get("CPU", 0)) for n in ray.nodes() if n.get("Alive")] or [cpus])
    jobs = min(jobs, cpus, len(todo))
    threads = {c.key: _threads_for(c, jobs, min(per_node, cpus)) for c in todo}
    task = ray.remote(max_calls=1, max_retries=0)(run_cell)
    queue = list(todo)
    inflight: dict[Any, Cell] = {}
    while queue or inflight:
        while queue and len(inflight) < jobs:
            c = queue.pop(0)
            t = threads[c.key]
            inflight[task.options(num_cpus=t).remote(c, str(out_dir / c.key), t, execute)] = c
        ready, _ = ray.wait(list(inflight), num_returns=1)
        for ref in ready:
            c = inflight.pop(ref)
            try:
                finished(ray.get(ref))
            except Exception as e:  # noqa: BLE001 - worker crash (WorkerCrashedError), lost node, ...
                first = (str(e).strip().splitlines() or [""])[0]
                finished(_failed(c, out_dir, f"{type(e).__name__}: {first}"[:300]))


def load_summary(out_dir: str | Path) -> dict:
    """``sweep.json`` of a sweep folder."""
    p = Path(out_dir) / "sweep.json"
    try:
        return json.loads(p.read_text())
    except FileNotFoundError:
        raise BenchError(f"{p}: missing (not a sweep folder)") from None
