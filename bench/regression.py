"""Metric regression checks (CI): run fixed small cases, compare metrics with thresholds.

``configs/regression.yaml``::

    cases:
      - name: tiny-gt-octree
        run: {scene: synthetic/tiny, tracker: gt, mapper: octree, frames: 40, set: [mapper.train.window=3]}
        requires: []            # or [shared_data]: skipped when ../shared/data is absent
        checks:
          - {metric: psnr, min: 20.0, measured: 24.1, margin: 4.1}
          - {metric: depth_l1_cm, max: 3.0, measured: null, margin: null}

``run`` takes the options of ``bench run`` (``scene`` | ``config`` | ``dataset`` + ``path``, ``tracker``,
``mapper``, ``frames``, ``start``, ``stride``, ``mode``, ``seed``, ``ablate``, ``set`` as a list of
``key=value``); ``{shared_data}`` in a value stands for :func:`shared_data_dir`. Each check has ``min`` and/or ``max``; ``measured`` is the value seen when the threshold
was set (``null`` = not measured yet) and ``margin`` the distance between them, recorded for people.
Each case runs in-process into ``results/regression/<name>``.
"""
from __future__ import annotations

import math
import os
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import yaml

from bench.errors import BenchError
from ngel.textfile import TextFileError, read_text

REPO = Path(__file__).resolve().parent.parent
DEFAULT_CONFIG = REPO / "configs" / "regression.yaml"
DEFAULT_OUT = REPO / "results" / "regression"
REQUIREMENTS = ("shared_data",)
_RUN_KEYS = ("scene", "config", "dataset", "path", "tracker", "mapper", "start", "frames", "stride", "mode",
             "speed", "seed", "vocab", "on_bad_frame", "ablate", "set", "no_resample")
_CHECK_KEYS = ("metric", "min", "max", "measured", "margin")


def shared_data_dir() -> Path:
    """``../shared/data`` next to the repository (``NGEL_SHARED_DATA`` overrides)."""
    return Path(os.environ.get("NGEL_SHARED_DATA") or REPO.parent / "shared" / "data")


@dataclass(frozen=True)
class Check:
    metric: str
    min: float | None = None
    max: float | None = None
    measured: float | None = None
    margin: float | None = None

    def describe(self) -> str:
        parts = ([f"min {self.min:g}"] if self.min is not None else []) + \
                ([f"max {self.max:g}"] if self.max is not None else [])
        return ", ".join(parts)


@dataclass(frozen=True)
class Case:
    name: str
    run: dict
    checks: tuple[Check, ...]
    requires: tuple[str, ...] = ()


@dataclass(frozen=True)
class CheckResult:
    case: str
    check: Check
    value: float | None
    ok: bool
    message: str  # one line, e.g. "tiny: psnr = 12.3 is below the minimum 20 (measured 24.1)"


@dataclass
class CaseResult:
    name: str
    status: str  # pass | fail | skip | error
    checks: list[CheckResult] = field(default_factory=list)
    reason: str = ""  # skip / error reason
    run_dir: Path | None = None

    @property
    def failures(self) -> list[str]:
        if self.status == "error":
            return [f"case '{self.name}': run failed: {self.reason}"]
        return [c.message for c in self.checks if not c.ok]


# ----------------------------------------------------------------------------- loading

def _num(v: Any, where: str) -> float | None:
    if v is None:
        return None
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise BenchError(f"{where} must be a number or null, got {v!r}")
    return float(v)


def load_cases(path: str | Path = DEFAULT_CONFIG) -> list[Case]:
    path = Path(path)
    try:
        data = yaml.safe_load(read_text(path, "regression config"))
    except TextFileError as e:
        raise BenchError(str(e)) from None
    except yaml.YAMLError as e:
        raise BenchError(f"{path}: invalid YAML ({str(e).splitlines()[0]})") from None
    if not isinstance(data, dict) or not isinstance(data.get("cases"), list):
        raise BenchError(f"{path}: expected a top-level 'cases:' list")
    cases, names = [], set()
    for i, c in enumerate(data["cases"]):
        where = f"{path}: cases[{i}]"
        if not isinstance(c, dict) or not c.get("name"):
            raise BenchError(f"{where}: each case needs a 'name'")
        name = str(c["name"])
        where = f"{path}: case '{name}'"
        if name in names:
            raise BenchError(f"{where}: duplicate name")
        names.add(name)
        extra = set(c) - {"name", "run", "checks", "requires"}
        if extra:
            raise BenchError(f"{where}: unknown key(s) {', '.join(sorted(extra))} (name, run, checks, requires)")
        run = c.get("run") or {}
        if not isinstance(run, dict) or not ({"scene", "config", "dataset"} & set(run)):
            raise BenchError(f"{where}: 'run' needs scene, config or dataset (+ path)")
        bad = set(run) - set(_RUN_KEYS)
        if bad:
            raise BenchError(f"{where}: unknown run option(s) {', '.join(sorted(bad))} ({', '.join(_RUN_KEYS)})")
        req = c.get("requires") or []
        req = [req] if isinstance(req, str) else list(req)
        for r in req:
            if r not in REQUIREMENTS:
                raise BenchError(f"{where}: unknown requirement '{r}' ({', '.join(REQUIREMENTS)})")
        checks = []
        for j, ch in enumerate(c.get("checks") or []):
            cw = f"{where}: checks[{j}]"
            if not isinstance(ch, dict) or not ch.get("metric"):
                raise BenchError(f"{cw}: each check needs a 'metric'")
            bad = set(ch) - set(_CHECK_KEYS)
            if bad:
                raise BenchError(f"{cw}: unknown key(s) {', '.join(sorted(bad))} ({', '.join(_CHECK_KEYS)})")
            chk = Check(str(ch["metric"]), _num(ch.get("min"), f"{cw}.min"), _num(ch.get("max"), f"{cw}.max"),
                        _num(ch.get("measured"), f"{cw}.measured"), _num(ch.get("margin"), f"{cw}.margin"))
            if chk.min is None and chk.max is None:
                raise BenchError(f"{cw}: metric '{chk.metric}' needs 'min' and/or 'max'")
            checks.append(chk)
        if not checks:
            raise BenchError(f"{where}: no checks")
        cases.append(Case(name, dict(run), tuple(checks), tuple(req)))
    return cases


def run_options(spec: dict) -> dict:
    """A case's ``run`` mapping with ``{shared_data}`` in a string value replaced by
    :func:`shared_data_dir` (options of :func:`bench.runspec.run_config`)."""
    return {k: v.replace("{shared_data}", str(shared_data_dir())) if isinstance(v, str) else v
            for k, v in spec.items()}


# ----------------------------------------------------------------------------- checking

def check_metrics(case: Case, metrics: dict) -> list[CheckResult]:
    out = []
    for ch in case.checks:
        v = metrics.get(ch.metric)
        rec = f" (measured {ch.measured:g})" if ch.measured is not None else " (threshold not yet measured)"
        if v is None or isinstance(v, bool) or not isinstance(v, (int, float)):
            out.append(CheckResult(case.name, ch, None, False,
                                   f"case '{case.name}': metric {ch.metric} missing from metrics.json "
                                   f"(threshold {ch.describe()})"))
            continue
        v = float(v)
        if not math.isfinite(v):
            out.append(CheckResult(case.name, ch, v, False, f"case '{case.name}': {ch.metric} = {v} is not finite "
                                                            f"(threshold {ch.describe()})"))
        elif ch.min is not None and v < ch.min:
            out.append(CheckResult(case.name, ch, v, False, f"case '{case.name}': {ch.metric} = {v:.4g} is below "
                                                            f"the minimum {ch.min:g}{rec}"))
        elif ch.max is not None and v > ch.max:
            out.append(CheckResult(case.name, ch, v, False, f"case '{case.name}': {ch.metric} = {v:.4g} is above "
                                                            f"the maximum {ch.max:g}{rec}"))
        else:
            out.append(CheckResult(case.name, ch, v, True, f"case '{case.name}': {ch.metric} = {v:.4g} "
                                                           f"({ch.describe()}){rec}"))
    return out


def skip_reason(case: Case) -> str:
    if "shared_data" in case.requires and not shared_data_dir().is_dir():
        return f"needs shared data ({shared_data_dir()} is absent)"
    return ""


def run_case(case: Case, out_root: str | Path = DEFAULT_OUT, quiet: bool = True) -> CaseResult:
    """Run one case into ``out_root/<name>`` and check its metrics (in-process, via bench.runner.run)."""
    from bench import runner
    from bench.runspec import run_config
    from bench.sweep import one_line_error

    reason = skip_reason(case)
    if reason:
        return CaseResult(case.name, "skip", reason=reason)
    out = Path(out_root) / case.name
    (out / "error.txt").unlink(missing_ok=True)  # the last attempt's; the run folder guard sees our own files only
    try:
        cfg = run_config(run_options(case.run))
        res = runner.run(cfg, out, quiet=quiet, resample=not case.run.get("no_resample", False),
                         overwrite=True)  # the regression owns OUT/<case>
    except Exception as e:  # noqa: BLE001 - reported as the case's error, the other cases still run
        from bench import io

        io.write_text(out / "error.txt", traceback.format_exc())
        return CaseResult(case.name, "error", reason=f"{one_line_error(e)} (traceback: {out / 'error.txt'})",
                          run_dir=out)
    checks = check_metrics(case, dict(res.metrics))
    return CaseResult(case.name, "pass" if all(c.ok for c in checks) else "fail", checks, run_dir=Path(res.run_dir))


def select(cases: list[Case], only: list[str] | None) -> list[Case]:
    if not only:
        return cases
    names = [c.name for c in cases]
    for n in only:
        if n not in names:
            raise BenchError(f"no regression case '{n}' (cases: {', '.join(names)})")
    return [c for c in cases if c.name in only]


def run_regression(cases: list[Case], only: list[str] | None = None, out_root: str | Path = DEFAULT_OUT,
                   report: Callable[[str], None] = print, quiet: bool = True) -> list[CaseResult]:
    """Run the selected cases; ``report`` gets one line per check (PASS/FAIL), skip or error."""
    results = []
    for case in select(cases, only):
        r = run_case(case, out_root, quiet=quiet)
        if r.status == "skip":
            report(f"SKIP  {case.name}: {r.reason}")
        elif r.status == "error":
            report(f"ERROR {case.name}: {r.reason}")
        for c in r.checks:
            report(f"{'PASS' if c.ok else 'FAIL'}  {c.message}")
        results.append(r)
    return results
