"""Runner: run-folder contents, bad-input policies at the run level, determinism, kill + resume."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from bench import runfolder
from bench.cli import main as bench_main
from bench.errors import BenchError
from bench.runner import run, takes_loop_snapshots
from ngel.config import load_config

REPO = Path(__file__).resolve().parent.parent
RUN_FILES = ["config.yaml", "run.log", "latency.csv", "latency_kf.csv", "traj_est.tum", "traj_gt.tum",
             "traj_online.tum", "metrics.json"]


@pytest.fixture(scope="module")
def synth_seq(tmp_path_factory):
    from bench.loaders.fixtures import write_synthetic

    return write_synthetic(tmp_path_factory.mktemp("seq"), frames=12, size=(64, 48)).path


def _cfg(path, **over):
    base = {"dataset.kind": "synthetic", "dataset.path": str(path), "tracker.kind": "gt", "mapper.kind": "none",
            "tracker.keyframe_every": 3, "eval.lpips": False}
    base.update(over)
    return load_config(REPO / "configs" / "base.yaml", base)


def _no_temp_files(d: Path):
    return not [p for p in d.rglob("*.tmp")]


def test_run_folder_contents_and_gt_ate(synth_seq, tmp_path):
    res = run(_cfg(synth_seq), tmp_path / "r", quiet=True)
    for f in RUN_FILES:
        assert (tmp_path / "r" / f).is_file(), f
    m = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert m["n_frames"] == 12 and m["n_tracked"] == 12 and m["n_keyframes"] == 4
    assert m["ate_rmse_cm"] < 1e-3
    assert res.metrics["ate_rmse_cm"] == m["ate_rmse_cm"]
    assert _no_temp_files(tmp_path / "r")


def _break_frame(src: Path, dst: Path, i: int) -> Path:
    import shutil

    shutil.copytree(src, dst)
    (dst / "results" / f"frame{i:06d}.jpg").unlink()
    return dst


def test_bad_input_run_skips_missing_frame_and_logs_it(synth_seq, tmp_path):
    seq = _break_frame(synth_seq, tmp_path / "seq", 4)
    run(_cfg(seq), tmp_path / "r", quiet=True)
    m = json.loads((tmp_path / "r" / "metrics.json").read_text())
    assert m["n_skipped"] == 1 and m["n_tracked"] == 11
    log = (tmp_path / "r" / "run.log").read_text()
    assert "skipping frame 4: frame 4: missing colour file results/frame000004.jpg" in log
    lat = (tmp_path / "r" / "latency.csv").read_text().splitlines()
    assert lat[5].startswith("4,") and ",skipped," in lat[5]
    assert _no_temp_files(tmp_path / "r")


def test_bad_input_run_error_policy_stops_with_one_line_and_no_metrics(synth_seq, tmp_path):
    seq = _break_frame(synth_seq, tmp_path / "seq", 4)
    with pytest.raises(BenchError, match=r"^frame 4: missing colour file results/frame000004.jpg$"):
        run(_cfg(seq, **{"dataset.on_bad_frame": "error"}), tmp_path / "r", quiet=True)
    rec = json.loads((tmp_path / "r" / "metrics.json").read_text())  # a failed summary, no metrics
    assert rec == {"status": "failed", "error": "frame 4: missing colour file results/frame000004.jpg"}
    assert runfolder.run_status(tmp_path / "r") == "failed" and not runfolder.is_finished_run(tmp_path / "r")
    assert len((tmp_path / "r" / "latency.csv").read_text().splitlines()) == 1 + 4  # frames 0-3 logged
    assert _no_temp_files(tmp_path / "r")


def test_bad_input_config_key_unknown_names_closest(capsys, synth_seq):
    rc = bench_main(["run", "--dataset", "synthetic", "--path", str(synth_seq), "--set", "mapper.octre.voxel_size=0.1"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and err == ["bench run: error: unknown config key 'mapper.octre'; did you mean 'mapper.octree'?"]


def test_bad_input_more_frames_than_available(synth_seq, tmp_path):
    with pytest.raises(BenchError, match=r"--frames 50 requested but only 12 frames are available"):
        run(_cfg(synth_seq, **{"dataset.frames": 50}), tmp_path / "r", quiet=True)


def test_lockstep_rerun_is_bitwise_identical(synth_seq, tmp_path):
    over = {"tracker.kind": "drift", "tracker.drift.trans_per_m": 0.05, "seed": 3}
    a = run(_cfg(synth_seq, **over), tmp_path / "a", quiet=True).metrics
    b = run(_cfg(synth_seq, **over), tmp_path / "b", quiet=True).metrics
    assert a["ate_rmse_cm"] > 0
    assert a["ate_rmse_cm"] == b["ate_rmse_cm"]
    assert (tmp_path / "a" / "traj_est.tum").read_bytes() == (tmp_path / "b" / "traj_est.tum").read_bytes()


MAP_ARGS = ["--tracker", "gt", "--mapper", "ngel", "--set", "tracker.keyframe_every=2",
            "--set", "mapper.train.iters_per_keyframe=3", "--set", "mapper.train.rays_per_iter=256",
            "--set", "mapper.octree.voxel_size=0.08", "--set", "eval.n_random=3", "--set", "eval.every=6",
            "--set", "eval.lpips=false", "--set", "checkpoint_every=1", "--set", "threads=1",
            "--set", "mapper.train.final_iters=0", "--quiet"]  # no final refinement (test_manager's): the suite's time


@pytest.mark.slow
def test_sigkill_then_resume_matches_uninterrupted_run(synth_seq, tmp_path):
    base = [sys.executable, "-m", "bench.cli", "run", "--dataset", "synthetic", "--path", str(synth_seq)] + MAP_ARGS
    env = dict(os.environ, PYTHONPATH=str(REPO))
    ref = subprocess.run(base + ["--out", str(tmp_path / "ref")], env=env, capture_output=True, text=True, timeout=600)
    assert ref.returncode == 0, ref.stderr
    proc = subprocess.Popen(base + ["--out", str(tmp_path / "k")], env=env, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    lat = tmp_path / "k" / "latency.csv"
    deadline = time.time() + 300
    while time.time() < deadline:  # kill once a few keyframes are checkpointed
        if (tmp_path / "k" / "checkpoint.pt").exists() and lat.exists() and len(lat.read_text().splitlines()) > 6:
            break
        time.sleep(0.05)
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    assert not (tmp_path / "k" / "metrics.json").exists(), "run finished before it could be killed"
    # the folder is consistent after kill -9: every whole file parses; a temp file of an atomic write the kill cut
    # short may be left (nothing can prevent that), and the resume removes it and says so
    stray = not _no_temp_files(tmp_path / "k")
    load_config(tmp_path / "k" / "config.yaml")
    res = subprocess.run([sys.executable, "-m", "bench.cli", "run", "--resume", str(tmp_path / "k"), "--quiet"],
                         env=env, capture_output=True, text=True, timeout=600)
    assert res.returncode == 0, res.stderr
    a = json.loads((tmp_path / "ref" / "metrics.json").read_text())
    b = json.loads((tmp_path / "k" / "metrics.json").read_text())
    assert b["resumed_from_frame"] > 0
    log = (tmp_path / "k" / "run.log").read_text()
    assert "resuming after replayed frame" in log
    assert _no_temp_files(tmp_path / "k") and ("removed stray temp file" in log) is stray
    # lock-step + restored RNG states + the same thread count: identical maps and metrics
    for key in ("ate_rmse_cm", "depth_l1_cm", "psnr", "ssim", "n_keyframes", "map_mb", "n_voxels"):
        assert b[key] == pytest.approx(a[key], rel=1e-6, abs=1e-9), key
    for name in ("latency.csv", "traj_online.tum"):
        assert len((tmp_path / "k" / name).read_text().splitlines()) == len((tmp_path / "ref" / name).read_text().splitlines())


@pytest.mark.parametrize("mode,setting,takes", [("lockstep", "auto", True), ("realtime", "auto", False),
                                                 ("realtime", "on", True), ("lockstep", "off", False)])
def test_loop_figure_snapshots_only_where_they_cost_no_mapping_time(synth_seq, mode, setting, takes):
    cfg = _cfg(synth_seq, **{"replay.mode": mode, "eval.loop_figure": setting})
    assert takes_loop_snapshots(cfg) is takes


@pytest.mark.parametrize("setting", ["auto", "off"])
def test_a_loop_writes_the_figure_snapshots_unless_they_are_off(synth_seq, tmp_path, setting):
    over = {"mapper.kind": "ngel", "tracker.kind": "drift", "tracker.drift.trans_per_m": 0.2,
            "tracker.drift.correct_at": 8, "tracker.keyframe_every": 2, "mapper.train.iters_per_keyframe": 2,
            "mapper.train.rays_per_iter": 128, "mapper.octree.voxel_size": 0.08, "mapper.train.final_iters": 0,
            "eval.n_random": 1, "eval.every": 0, "eval.loop_figure": setting, "threads": 1}
    m = run(_cfg(synth_seq, **over), tmp_path / "r", quiet=True).metrics
    assert [e["frame"] for e in m["loop_closing"]] == [8]
    loop_dir = tmp_path / "r" / runfolder.RENDERS / runfolder.LOOP_RENDERS
    log = (tmp_path / "r" / runfolder.RUN_LOG).read_text()
    if setting == "auto":  # lock-step: taken
        assert sorted(p.name for p in (loop_dir / "000008").iterdir()) == ["adjusted", "before", "finetuned", "gt"]
        assert "no loop-closure figure snapshots" not in log
    else:
        assert not loop_dir.exists()
        assert "no loop-closure figure snapshots (eval.loop_figure: off, lockstep replay" in log


def test_realtime_run_with_the_time_budgeted_mapper_records_its_schedule(synth_seq, tmp_path):
    over = {"mapper.kind": "ngel", "replay.mode": "realtime", "replay.speed": 4.0, "tracker.keyframe_every": 2,
            "mapper.train.iters_per_keyframe": 3, "mapper.train.rays_per_iter": 128, "mapper.octree.voxel_size": 0.08,
            "mapper.schedule.integrate_iters": 2, "mapper.schedule.rays_per_iter": 0,  # 0: train.rays_per_iter
            "mapper.schedule.finish": "drain",  # the owed work runs at the end: the counts below do not depend on load
            "mapper.train.final_iters": 0,  # the final refinement is not the schedule's: the counts below are
            "eval.n_random": 1, "eval.every": 0, "threads": 1}
    m = run(_cfg(synth_seq, **over), tmp_path / "r", quiet=True).metrics
    d = tmp_path / "r"
    rows = runfolder.read_table(d / runfolder.SCHEDULE, runfolder.SCHEDULE_COLS)
    assert rows.columns == tuple(runfolder.SCHEDULE_COLS) and len(rows) == m["n_keyframes"] >= 3
    kf = runfolder.read_table(d / runfolder.LATENCY_KF, runfolder.KF_COLS)
    assert sorted(kf.num("kf_id")) == sorted(rows.num("kf_id"))
    assert m["sched_first_iters"] >= 2 and m["mapping_iters"] == (m["sched_first_iters"] + m["sched_rest_iters"]
                                                                  + m["sched_backfill_iters"] + m["sched_finetune_iters"])
    assert 0.0 <= m["kf_integrated_before_next"] <= 1.0 and "sched_iters_before_next_mean" in m
    assert (rows.num("iters") == 3).all() and m["sched_iters_per_kf"] == 3.0  # drained
    cfg = (d / runfolder.CONFIG).read_text()
    assert "schedule:" in cfg and "kind: auto" in cfg
