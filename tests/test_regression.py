"""bench.regression: threshold checks with a fake runner, plus the real tiny cases (slow)."""
import importlib.util
from pathlib import Path

import numpy as np
import pytest

import bench.runner
from bench import regression as rg
from bench.errors import BenchError
from bench.runner import RunResult

REPO = Path(__file__).resolve().parent.parent


@pytest.fixture
def scene_cfg(tmp_path):
    p = tmp_path / "scene.yaml"
    p.write_text("name: fake\ndataset: {kind: synthetic}\n")
    return p


@pytest.fixture
def fake_runner(monkeypatch):
    """Replace bench.runner.run: returns the metrics set in ``fake_runner.metrics``, records configs."""
    state = {"metrics": {}, "configs": []}

    def run(cfg, out, quiet=False, resample=True, overwrite=False):
        state["configs"].append(cfg)
        Path(out).mkdir(parents=True, exist_ok=True)
        return RunResult(Path(out), dict(state["metrics"]))

    monkeypatch.setattr(bench.runner, "run", run)
    return state


def _write(tmp_path, text):
    p = tmp_path / "regression.yaml"
    p.write_text(text)
    return p


def _cases(tmp_path, scene_cfg, extra=""):
    return rg.load_cases(_write(tmp_path, f"""
cases:
  - name: c1
    run: {{config: {scene_cfg}, tracker: gt, mapper: none, frames: 7, set: [mapper.train.window=3]}}
    checks:
      - {{metric: psnr, min: 20.0, measured: 24.0, margin: 4.0}}
      - {{metric: depth_l1_cm, max: 3.0, measured: null, margin: null}}
{extra}"""))


def test_passing_case(tmp_path, scene_cfg, fake_runner):
    fake_runner["metrics"] = {"psnr": 25.5, "depth_l1_cm": 1.2}
    lines = []
    (r,) = rg.run_regression(_cases(tmp_path, scene_cfg), out_root=tmp_path / "out", report=lines.append)
    assert r.status == "pass" and not r.failures
    assert r.run_dir == tmp_path / "out" / "c1"
    cfg = fake_runner["configs"][0]  # the run spec went through the `bench run` flags
    assert (cfg.tracker.kind, cfg.mapper.kind, cfg.dataset.frames, cfg.mapper.train.window) == ("gt", "none", 7, 3)
    assert lines == ["PASS  case 'c1': psnr = 25.5 (min 20) (measured 24)",
                     "PASS  case 'c1': depth_l1_cm = 1.2 (max 3) (threshold not yet measured)"]


def test_failing_case_names_metric_value_threshold(tmp_path, scene_cfg, fake_runner):
    fake_runner["metrics"] = {"psnr": 12.25, "depth_l1_cm": 7.5}
    lines = []
    (r,) = rg.run_regression(_cases(tmp_path, scene_cfg), out_root=tmp_path / "out", report=lines.append)
    assert r.status == "fail"
    assert r.failures == ["case 'c1': psnr = 12.25 is below the minimum 20 (measured 24)",
                          "case 'c1': depth_l1_cm = 7.5 is above the maximum 3 (threshold not yet measured)"]
    assert all(line.startswith("FAIL  ") for line in lines)


def test_missing_or_nan_metric_fails(tmp_path, scene_cfg, fake_runner):
    fake_runner["metrics"] = {"psnr": float("nan")}
    (r,) = rg.run_regression(_cases(tmp_path, scene_cfg), out_root=tmp_path, report=lambda s: None)
    assert r.status == "fail"
    assert "psnr = nan is not finite" in r.failures[0]
    assert "metric depth_l1_cm missing from metrics.json" in r.failures[1]


def test_skipped_shared_data_case(tmp_path, scene_cfg, fake_runner, monkeypatch):
    monkeypatch.setenv("NGEL_SHARED_DATA", str(tmp_path / "absent"))
    cases = _cases(tmp_path, scene_cfg, extra="""
  - name: real
    requires: [shared_data]
    run: {dataset: 7scenes, path: "{shared_data}/7scenes-redkitchen", tracker: gt}
    checks: [{metric: psnr, min: 18.0, measured: null, margin: null}]
""")
    fake_runner["metrics"] = {"psnr": 30.0, "depth_l1_cm": 1.0}
    lines = []
    res = rg.run_regression(cases, only=["real"], out_root=tmp_path / "out", report=lines.append)
    assert [r.status for r in res] == ["skip"] and not res[0].failures
    assert lines == [f"SKIP  real: needs shared data ({tmp_path / 'absent'} is absent)"]
    assert fake_runner["configs"] == []  # nothing was run
    assert rg.run_options(cases[1].run)["path"] == str(tmp_path / "absent" / "7scenes-redkitchen")


def test_run_error_is_reported_and_others_run(tmp_path, scene_cfg, monkeypatch):
    def boom(cfg, out, quiet=False, resample=True, overwrite=False):
        raise BenchError("frames.txt: missing")

    monkeypatch.setattr(bench.runner, "run", boom)
    (r,) = rg.run_regression(_cases(tmp_path, scene_cfg), out_root=tmp_path, report=lambda s: None)
    assert r.status == "error"
    assert r.failures == [f"case 'c1': run failed: frames.txt: missing (traceback: {tmp_path / 'c1' / 'error.txt'})"]
    assert "BenchError: frames.txt: missing" in (tmp_path / "c1" / "error.txt").read_text()


def test_config_errors_are_one_line(tmp_path, scene_cfg):
    with pytest.raises(BenchError, match="case 'x': checks\\[0\\]: metric 'psnr' needs 'min' and/or 'max'"):
        rg.load_cases(_write(tmp_path, "cases:\n  - name: x\n    run: {scene: a}\n    checks: [{metric: psnr}]\n"))
    with pytest.raises(BenchError, match="unknown run option\\(s\\) trackr"):
        rg.load_cases(_write(tmp_path, "cases:\n  - name: x\n    run: {scene: a, trackr: gt}\n"
                                       "    checks: [{metric: psnr, min: 1}]\n"))
    with pytest.raises(BenchError, match="no regression case 'nope'"):
        rg.select(_cases(tmp_path, scene_cfg), ["nope"])


def test_shipped_config_loads():
    cases = rg.load_cases(rg.DEFAULT_CONFIG)
    assert {"tiny-gt-none", "tiny-gt-octree"} <= {c.name for c in cases}
    for c in cases:  # a recorded measurement must satisfy its own threshold
        for ch in c.checks:
            if ch.measured is not None:
                assert (ch.min is None or ch.measured >= ch.min) and (ch.max is None or ch.measured <= ch.max), c.name


def test_cli_exit_code(tmp_path, scene_cfg, fake_runner, capsys):
    from bench.cli import main

    cfg = _write(tmp_path, f"""
cases:
  - name: c1
    run: {{config: {scene_cfg}}}
    checks: [{{metric: psnr, min: 20.0, measured: null, margin: null}}]
""")
    fake_runner["metrics"] = {"psnr": 21.0}
    assert main(["regress", "--config", str(cfg), "--out", str(tmp_path / "o")]) == 0
    fake_runner["metrics"] = {"psnr": 19.0}
    assert main(["regress", "--config", str(cfg), "--out", str(tmp_path / "o")]) == 1
    out = capsys.readouterr().out
    assert "REGRESSION case 'c1': psnr = 19 is below the minimum 20" in out


# ----------------------------------------------------------------------------- real runs (CI)

def _tiny_cases(mapper: str | None = None) -> list[rg.Case]:
    from bench.scenes import all_scenes

    if "synthetic/tiny" not in all_scenes():
        pytest.skip("configs/synthetic/tiny.yaml does not exist yet")
    cases = [c for c in rg.load_cases(rg.DEFAULT_CONFIG) if c.run.get("scene") == "synthetic/tiny"
             and (mapper is None or c.run.get("mapper") == mapper)]
    assert cases, "configs/regression.yaml has no synthetic/tiny case"
    return cases


@pytest.mark.slow
def test_regression_cases_pass(tmp_path):
    """What `make test` runs in CI: every case of configs/regression.yaml, for real (cases that need
    ../shared/data are skipped when it is absent)."""
    cases = rg.load_cases(rg.DEFAULT_CONFIG)
    lines: list[str] = []
    results = rg.run_regression(cases, out_root=tmp_path, report=lines.append)
    failures = [m for r in results for m in r.failures]
    assert not failures, "\n".join(lines)


@pytest.fixture
def broken_octree_render(monkeypatch):
    """The octree mapper with a render that returns an empty image (zeros everywhere)."""
    if importlib.util.find_spec("ngel.mapping.octree_mapper") is None:
        pytest.skip("ngel/mapping/octree_mapper.py does not exist yet")
    from ngel.mapping.octree_mapper import OctreeMapper
    from ngel.types import RenderOutput

    def render(self, c2w, K):
        h, w = int(K.height), int(K.width)
        z = np.zeros((h, w), np.float32)
        return RenderOutput(depth=z, rgb=np.zeros((h, w, 3), np.float32), acc=z.copy(),
                            uncertainty=np.full((h, w), 0.25, np.float32))

    monkeypatch.setattr(OctreeMapper, "render", render)


@pytest.mark.slow
def test_broken_mapper_is_caught(tmp_path, broken_octree_render):
    (case,) = _tiny_cases("octree")
    (r,) = rg.run_regression([case], out_root=tmp_path, report=lambda s: None)
    assert r.status == "fail", r.reason
    failed = {c.check.metric for c in r.checks if not c.ok}
    assert {"psnr", "depth_l1_cm"} <= failed
