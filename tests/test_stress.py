"""Stress sweep: the judge's rules, and a real sweep that breaks where the input stops being usable."""
import json

import pytest

from bench import runfolder as rf

from bench.cli import main as bench_main
from bench.stress import judge


def test_judge_rules():
    ok = {"n_frames": 100, "n_lost": 5, "ate_rmse_cm": 3.0}
    assert judge(ok, 10.0, 0.1) == (False, "", 0.05)
    broken, reason, _ = judge({**ok, "ate_rmse_cm": 12.0}, 10.0, 0.1)
    assert broken and "ATE 12.00 cm > 10 cm" in reason
    broken, reason, frac = judge({**ok, "n_lost": 20, "n_perturb_dropped": 50}, 10.0, 0.1)
    assert broken and frac == pytest.approx(0.4) and "lost 40%" in reason
    broken, reason, _ = judge({"n_frames": 10, "n_lost": 10, "ate_rmse_cm": None}, 10.0, 0.1)
    assert broken and "no ATE" in reason


@pytest.fixture(scope="module")
def seq(tmp_path_factory):
    from bench.loaders.fixtures import write_synthetic

    return write_synthetic(tmp_path_factory.mktemp("seq"), frames=8, size=(160, 120)).path


def _args(seq, out, *extra):
    return ["stress", "--dataset", "synthetic", "--path", str(seq), "--tracker", "o3d", "--set", "eval.lpips=false",
            "--out", str(out), *extra]


def test_sweep_finds_breaking_level_reproducibly(seq, tmp_path, capsys):
    pytest.importorskip("open3d")
    for name in ("a", "b"):
        assert bench_main(_args(seq, tmp_path / name, "--perturb", "depth_holes", "--levels", "1.0", "0",
                                "--perturb-seed", "3")) == 0
    a, b = (json.loads((tmp_path / n / "stress.json").read_text()) for n in ("a", "b"))
    assert [lv["level"] for lv in a["levels"]] == [0.0, 1.0]  # sorted
    assert a["levels"][0]["broken"] is False and a["levels"][1]["broken"] is True
    assert a["breaking_level"] == 1.0 == b["breaking_level"]
    assert [lv["perturb_digest"] for lv in a["levels"]] == [lv["perturb_digest"] for lv in b["levels"]]
    # Open3D's CPU reductions are multi-threaded: the same input gives ATEs equal to ~0.1 mm, not bitwise
    assert a["levels"][0]["ate_rmse_cm"] == pytest.approx(b["levels"][0]["ate_rmse_cm"], abs=0.05)
    assert (tmp_path / "a" / "stress.png").read_bytes()[:4] == b"\x89PNG"
    assert (tmp_path / "a" / "stress.csv").read_text().startswith("level,ate_rmse_cm")
    assert (tmp_path / "a" / "depth_holes_0" / "per_frame.csv").is_file()
    # every depth pixel a hole: nothing is tracked, so that level's run is a failed run (never "finished")
    assert rf.run_status(tmp_path / "a" / "depth_holes_1") == rf.FAILED
    assert "no frame was tracked" in a["levels"][1]["reason"]


@pytest.mark.parametrize("extra,msg", [(["--perturb", "frame_drop", "--levels", "1.5"], "replay.perturb.level"),
                                       (["--perturb", "exposure", "--levels", "1", "--ate-threshold", "-1"], "--ate-threshold"),
                                       (["--perturb", "exposure", "--levels", "1", "--max-lost", "2"], "--max-lost")])
def test_bad_input_is_one_line(seq, tmp_path, capsys, extra, msg):
    assert bench_main(_args(seq, tmp_path / "x", *extra)) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and msg in err[0]
    assert not (tmp_path / "x").exists()
