"""Per-frame diagnostics from a hand-made run folder with known errors, events and failures."""
import csv
import json

import numpy as np
import pytest

from bench.errors import BenchError
from bench.eval import diagnostics as dg
from bench.eval import trajectory as tr
from bench.eval.evaluate import evaluate_run
from ngel.geometry import se3

N = 40
SPIKE_AT = 25  # the estimate jumps 10 cm at this frame (and stays offset)


def _gt(i):
    return se3.make(se3.exp_so3(np.array([0.0, 0.01 * i, 0.0])), np.array([0.02 * i, 0.0, 0.005 * i]))


def _write(d, frames_rows, est_frames, kf_frames, config="eval: {diagnostics: {spike_k: 4.0}}\n"):
    d.mkdir()
    rng = np.random.default_rng(0)
    gt = "".join(se3.pose_to_tum(0.1 * i, _gt(i)) + "\n" for i in range(N))
    est = []
    for i in est_frames:
        T = _gt(i).copy()
        T[:3, 3] += rng.normal(0, 0.002, 3) + (np.array([0.1, 0, 0]) if i >= SPIKE_AT else 0)
        est.append(se3.pose_to_tum(0.1 * i, T) + "\n")
    (d / "traj_gt.tum").write_text(gt)
    (d / "traj_est.tum").write_text("".join(est))
    (d / "traj_kf_est.tum").write_text("".join(se3.pose_to_tum(0.1 * i, _gt(i)) + "\n" for i in kf_frames))
    (d / "frames.csv").write_text("frame,timestamp,state,map_generation,pose_update\n" + "".join(frames_rows))
    (d / "config.yaml").write_text(config)


def _rows():
    rows = []
    for i in range(N):
        state, gen, upd = "ok", 0 if i < 30 else 1, ""
        if 10 <= i < 14:
            state = "lost"
        if i == 20:
            state = "initializing"
        if i == 35:
            upd = "loop"
        rows.append((i, state, gen, upd))
    return rows


@pytest.fixture()
def run_dir(tmp_path):
    rows = _rows()
    lines = [f"{i},{0.1 * i:.6f},{s},{g},{u}\n" for i, s, g, u in rows]
    lines[5] = "5,0.500000,dropped,,\n"
    est = [i for i, s, _, _ in rows if s == "ok" and i != 5]
    _write(tmp_path / "r", lines, est, kf_frames=[0, 15, 30])
    return tmp_path / "r"


def _read(path):
    with open(path) as f:
        return list(csv.DictReader(f))


def test_per_frame_table_events_and_failures(run_dir):
    res = evaluate_run(run_dir)
    rows = _read(run_dir / "per_frame.csv")
    assert list(rows[0]) == dg.PER_FRAME_HEADER.split(",")
    assert len(rows) == N
    by = {int(r["frame"]): r for r in rows}
    assert by[5]["state"] == "dropped" and by[5]["ate_cm"] == ""
    assert [k for k, r in by.items() if r["is_keyframe"] == "1"] == [0, 15, 30]
    assert by[10]["event"] == "lost" and by[14]["event"] == "recovered" and by[11]["event"] == ""
    assert "reinit" in by[20]["event"] and "new_map" in by[30]["event"] and "loop" in by[35]["event"]
    assert "rpe_spike" in by[SPIKE_AT]["event"]
    # per-frame ATE is the ATE's own per-pose error (same association and alignment)
    al = tr.align_and_errors(tr.read_tum(run_dir / "traj_est.tum"), tr.read_tum(run_dir / "traj_gt.tum"))
    got = np.array([float(by[int(round(t * 10))]["ate_cm"]) for t in al.t])
    np.testing.assert_allclose(got, al.errors_cm, rtol=1e-5)
    assert np.sqrt(np.mean(got**2)) == pytest.approx(res["ate_rmse_cm"], rel=1e-5)
    # RPE across the jump is ~10 cm; elsewhere noise-level
    assert float(by[SPIKE_AT]["rpe_trans_cm"]) > 8.0
    assert float(by[SPIKE_AT + 1]["rpe_trans_cm"]) < 2.0
    fails = _read(run_dir / "failures.csv")
    kinds = [(f["kind"], int(f["frame"])) for f in fails]
    assert ("lost", 10) in kinds and ("reinit", 20) in kinds and ("new_map", 30) in kinds
    assert ("rpe_spike", SPIKE_AT) in kinds
    lost = next(f for f in fails if f["kind"] == "lost")
    assert int(lost["end_frame"]) == 13 and float(lost["value"]) == 4
    assert res["diag_n_lost_frames"] == 4 and res["diag_n_lost_stretches"] == 1
    assert res["diag_n_rpe_spikes"] == 1 and res["diag_first_failure_frame"] == 10
    assert res["diag_spike_k"] == 4.0
    assert json.loads((run_dir / "eval.json").read_text())["diag_n_reinit"] == 1


def test_exact_run_has_no_spikes(tmp_path):
    lines = [f"{i},{0.1 * i:.6f},ok,0,\n" for i in range(N)]
    d = tmp_path / "r"
    _write(d, lines, [], kf_frames=[0])
    (d / "traj_est.tum").write_text((d / "traj_gt.tum").read_text())
    rows, fails, _ = dg.diagnose(d)
    assert fails == [] and all(r.rpe_trans_cm is None or r.rpe_trans_cm < 1e-6 for r in rows)


def test_bad_diagnostics_config_is_a_note(run_dir):
    (run_dir / "config.yaml").write_text("eval: {diagnostics: {spike_k: 0.5}}\n")
    with pytest.raises(BenchError, match="eval.diagnostics.spike_k"):
        dg.run_diagnostics(run_dir, {"eval": {"diagnostics": {"spike_k": 0.5}}}, {}, [])
    res = evaluate_run(run_dir)
    assert any("diagnostics skipped" in n and "spike_k" in n for n in res["notes"])


def test_old_run_without_frames_csv_uses_latency(tmp_path):
    d = tmp_path / "r"
    d.mkdir()
    (d / "latency.csv").write_text("frame,scheduled_s,start_s,end_s,state,keyframe,dropped\n0,0,0,0.01,ok,1,0\n"
                                   "1,0.1,0.1,0.11,lost,0,0\n")
    rows, fails, notes = dg.diagnose(d)
    assert [r.state for r in rows] == ["ok", "lost"] and fails[0].kind == "lost"
    assert any("no frame timestamps" in n for n in notes)


def test_render_metrics_per_evaluated_frame(run_dir):
    from bench import io
    from bench.eval import image

    rng = np.random.default_rng(1)
    root = run_dir / "renders"
    for i in (4, 8):
        gt_rgb = rng.integers(0, 256, (12, 16, 3), dtype=np.uint8)
        gt_d = np.full((12, 16), 2.0)
        io.write_image(root / "gt_frames" / f"{i:06d}.rgb.png", gt_rgb)
        io.write_image(root / "gt_frames" / f"{i:06d}.depth.png", (gt_d * 5000).astype(np.uint16))
        for pose, off in (("est", 0.01 * i), ("gt", 0.5)):
            io.write_image(root / "every4" / pose / f"{i:06d}.rgb.png", np.clip(gt_rgb.astype(int) + i, 0, 255).astype(np.uint8))
            io.write_image(root / "every4" / pose / f"{i:06d}.depth.png", ((gt_d + off) * 5000).astype(np.uint16))
    (root / "every4" / "frames.txt").write_text("4 8\n")
    dg.run_diagnostics(run_dir, {}, {}, [])
    by = {int(r["frame"]): r for r in _read(run_dir / "per_frame.csv")}
    for i in (4, 8):  # the estimated-pose render, as the headline metrics use
        assert float(by[i]["depth_l1_cm"]) == pytest.approx(i, rel=1e-3)
        exp = image.psnr(image.read_rgb(root / "every4" / "est" / f"{i:06d}.rgb.png"),
                         image.read_rgb(root / "gt_frames" / f"{i:06d}.rgb.png"))
        assert float(by[i]["psnr_db"]) == pytest.approx(exp, rel=1e-5)
    assert by[3]["depth_l1_cm"] == "" and by[3]["psnr_db"] == ""


def test_malformed_frames_csv_is_a_note_and_leaves_no_table(run_dir):
    evaluate_run(run_dir)
    assert (run_dir / "per_frame.csv").is_file()
    (run_dir / "frames.csv").write_text("frame,timestamp,state\nx,y,ok\n")
    res = evaluate_run(run_dir)
    assert any("diagnostics skipped" in n and "frames.csv:2" in n for n in res["notes"])
    assert not (run_dir / "per_frame.csv").exists() and not (run_dir / "failures.csv").exists()
    assert res["ate_rmse_cm"] is not None  # the other evaluators still ran
