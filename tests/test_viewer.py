"""bench.viewer: recordings written from run folders, re-opened with the Rerun SDK."""
import numpy as np
import pytest

pytest.importorskip("rerun", reason="rerun-sdk not installed")

from bench import viewer  # noqa: E402
from bench.cli import main  # noqa: E402
from tests.runfolders import write_diagnostics, write_run  # noqa: E402


def test_recording_holds_the_run(tmp_path, capsys):
    run = write_run(tmp_path)
    assert main(["view", str(run)]) == 0
    out = capsys.readouterr().out
    assert "per-sub-map meshes and anchors" in out and "keyframe images" in out  # missing things are named
    ents = viewer.recording_entities(run / "view.rrd")
    for e in ("world/trajectory/gt", "world/trajectory/est", "world/trajectory/online", "world/camera",
              "world/keyframes/000000", "world/keyframes/000016", "world/mesh", "eval/render/rgb",
              "eval/render/depth", "eval/gt/rgb", "eval/gt/depth", "eval/uncertainty", "eval/depth_error",
              "errors/ate_cm", "errors/render_psnr_db", "stats/map_mb", "stats/track_ms", "events/loop"):
        assert e in ents, e
    assert not list(run.glob(".view.rrd*"))  # no temporary file left


def test_per_frame_csv_is_preferred(tmp_path):
    run = write_run(tmp_path, loop=False)
    write_diagnostics(run)
    s = viewer.write_recording(run, tmp_path / "v.rrd")
    ents = viewer.recording_entities(s.path)
    assert {"errors/ate_cm", "errors/rpe_trans_cm", "events/frame", "events/failure"} <= ents
    assert "errors/rpe_rot_deg" not in ents  # empty column: n/a, not zero
    assert not any(m.startswith("per_frame.csv") for m in s.missing)
    assert any(m.startswith("loop events") for m in s.missing)


def test_missing_run_folder_is_one_line(tmp_path, capsys):
    assert main(["view", str(tmp_path / "nope")]) == 2
    assert "no such run folder" in capsys.readouterr().err
    (tmp_path / "other").mkdir()
    assert main(["view", str(tmp_path / "other")]) == 2  # a folder that is no run folder: nothing written into it
    err = capsys.readouterr().err
    assert "not a run folder" in err and len(err.strip().splitlines()) == 1 and not list((tmp_path / "other").iterdir())


def test_malformed_files_are_named_and_skipped(tmp_path, capsys):
    """A bad number in a CSV row or in the loop records skips that series and names the file; an unreadable
    metrics.json or config.yaml is named as such (not as absent); the recording is still written."""
    import json

    run = write_run(tmp_path)
    m = json.loads((run / "metrics.json").read_text())
    m["loop_events"] = [{"frame": "x"}]
    (run / "metrics.json").write_text(json.dumps(m))
    with open(run / "latency.csv") as f:
        head = f.readline()
    (run / "latency.csv").write_text(head + ",".join(["x"] * len(head.split(","))) + "\n")
    assert main(["view", str(run)]) == 0
    out = capsys.readouterr().out
    assert "metrics.json (loop events from the first bad one on skipped: ValueError" in out
    assert "latency.csv (tracking times from the first bad row on skipped: ValueError" in out
    assert (run / "view.rrd").is_file()
    (run / "metrics.json").write_text("{bad")
    (run / "config.yaml").write_text(": :")
    s = viewer.write_recording(run, tmp_path / "v.rrd")
    assert any(x.startswith("metrics.json (not a readable JSON object") for x in s.missing)
    assert any(x.startswith("config.yaml (not a readable YAML mapping") for x in s.missing)
    assert not any(x.startswith("loop events (none") for x in s.missing)  # unknown, not "none"


def test_live_viewer_logs_frames(tmp_path):
    from ngel.types import Frame, Intrinsics, Keyframe, TrackingState, TrackResult

    K = Intrinsics(30.0, 30.0, 16.0, 12.0, 32, 24)
    lv = viewer.LiveViewer(tmp_path, K, spawn=False)
    for i in range(3):
        T = np.eye(4)
        T[0, 3] = 0.1 * i
        f = Frame(i, i / 10, np.zeros((24, 32, 3), np.uint8), np.ones((24, 32), np.float32), K, T)
        kfs = (Keyframe(i, f, T),) if i == 0 else ()
        lv.frame(f, TrackResult(i, i / 10, TrackingState.OK, T, kfs))
    path = lv.close()
    ents = viewer.recording_entities(path)
    assert {"world/camera", "world/trajectory/online", "world/keyframes/000000/rgb",
            "world/keyframes/000000/depth"} <= ents


@pytest.mark.slow
def test_real_run_view_and_report(tmp_path):
    """A short real run (octree mapper on GT poses, as `make bench` but 12 frames) -> view + report."""
    import json

    from bench import report

    run = tmp_path / "run"
    assert main(["run", "--scene", "synthetic/tiny", "--tracker", "gt", "--mapper", "octree", "--frames", "12",
                 "--set", "mapper.train.iters_per_keyframe=2", "--set", "mapper.train.rays_per_iter=300",
                 "--set", "eval.n_random=3", "--set", "eval.every=0", "--viewer", "rerun", "--out", str(run),
                 "--quiet"]) == 0
    live = viewer.recording_entities(run / "live.rrd")
    assert {"world/camera", "world/keyframes/000000/rgb", "stats/map_mb"} <= live
    s = viewer.write_recording(run)
    ents = viewer.recording_entities(s.path)
    assert {"world/trajectory/gt", "world/trajectory/est", "world/keyframes/000000/rgb",
            "eval/render/rgb", "eval/gt/rgb", "eval/uncertainty", "errors/ate_cm", "stats/map_mb"} <= ents
    # 2 iterations per keyframe may leave no surface to mesh: then the viewer says so
    assert ("world/mesh" in ents) == (run / "mesh.ply").is_file() != any(x.startswith("mesh.ply") for x in s.missing)
    m = json.loads((run / "metrics.json").read_text())
    page = report.build_report(run)
    card = page[page.index("id=headline"):page.index("</table>")]
    assert f"{m['psnr']:.2f}" in card and f"{m['depth_l1_cm']:.2f}" in card and f"{m['map_mb']:.2f}" in card


def test_ground_truth_is_drawn_in_the_map_world(tmp_path):
    from bench import io
    from bench.eval.trajectory import read_tum
    from ngel.geometry import se3

    run = write_run(tmp_path, drift=0.01)
    gt, est = read_tum(run / "traj_gt.tum"), read_tum(run / "traj_est.tum")
    A = viewer._gt_to_map(viewer._Run(run), gt, est)  # no gt_to_est.json: anchored at the first frame
    assert np.allclose(A @ se3.tum_to_pose(gt[0, 1:]), se3.tum_to_pose(est[0, 1:]), atol=1e-6)
    B = np.eye(4)
    B[:3, 3] = [1.0, 2.0, 3.0]
    io.write_json(run / "gt_to_est.json", {"T": B.tolist()})  # the render step's transform wins
    assert np.allclose(viewer._gt_to_map(viewer._Run(run), gt, est), B)
