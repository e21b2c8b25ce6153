"""The run-folder contract: records and their precedence, status, typed readers, encodings."""
import json

import numpy as np
import pytest

from bench import runfolder as rf
from bench.errors import BenchError
from ngel.geometry import se3


def test_status_of_a_folder(tmp_path):
    assert rf.run_status(tmp_path / "nope") is None
    rf.write_text(tmp_path / rf.CONFIG, "seed: 0\n")
    assert rf.run_status(tmp_path) == rf.RUNNING and not rf.is_finished_run(tmp_path)
    rf.write_summary(tmp_path, {}, status=rf.FAILED, error="frame 4: missing")
    assert rf.run_status(tmp_path) == rf.FAILED
    assert json.loads((tmp_path / rf.SUMMARY).read_text()) == {"status": "failed", "error": "frame 4: missing"}
    rf.write_summary(tmp_path, {"psnr": 20.0})
    assert rf.is_finished_run(tmp_path) and rf.read_summary(tmp_path) == {"psnr": 20.0, "status": "finished"}
    (tmp_path / rf.SUMMARY).write_text(json.dumps({"psnr": 1.0}))  # written before the status field
    assert rf.is_finished_run(tmp_path)
    (tmp_path / rf.SUMMARY).write_text("{trunc")
    assert rf.run_status(tmp_path) == rf.FAILED


def test_one_precedence_rule(tmp_path):
    rf.write_summary(tmp_path, {"map_mb": 2.0, "psnr": 20.0, "lpips": 0.3, "n_frames": 40})
    rf.write_evaluation(tmp_path, {"map_mb": 1.9, "psnr": None, "lpips": 0.2, "ssim": None})
    m = rf.read_metrics(tmp_path)
    # evaluation's non-null values win; a null one only fills a key the summary lacks
    assert m == {"map_mb": 1.9, "psnr": 20.0, "lpips": 0.2, "n_frames": 40, "ssim": None, "status": "finished"}
    assert rf.summary_of({"map_mb": 1.9, "psnr": 20.0}, {"map_mb": 2.0}) == {"map_mb": 2.0, "psnr": 20.0}


def test_tum_round_trip_and_errors(tmp_path):
    T = se3.make(se3.exp_so3(np.array([0.01, 0.02, -0.03])), np.array([1.0, 2.0, 3.0]))
    rf.write_tum(tmp_path / rf.TRAJ_EST, [(0.5, T), (1.0, np.eye(4))])
    a = rf.read_tum(tmp_path / rf.TRAJ_EST)
    assert a.shape == (2, 8) and a[0, 0] == 0.5 and np.allclose(a[0, 1:4], [1, 2, 3])
    (tmp_path / "bad.tum").write_text("# c\n1 2 3\n")
    with pytest.raises(BenchError, match=r"bad\.tum:2: expected 8 numbers"):
        rf.read_tum(tmp_path / "bad.tum")


def test_memory_reader(tmp_path):
    p = tmp_path / rf.MEMORY
    p.write_text(rf.MEMORY_HEADER + "\n1,1000,1\n2,x,2\n")
    m = rf.read_memory(p)
    assert m.kf_index.tolist() == [1, 2] and m.map_bytes[0] == 1000 and np.isnan(m.map_bytes[1])
    assert m.n_submaps.tolist() == [1, 2]
    p.write_text("kf_index,other\n1,2\n")
    with pytest.raises(BenchError, match="missing column\\(s\\) map_bytes"):
        rf.read_memory(p)


def test_table_reader_matches_pandas_and_names_the_file(tmp_path):
    """``read_table`` (the evaluation's pandas-free reader) gives the numbers and labels that
    ``pd.read_csv`` + ``pd.to_numeric(errors="coerce")`` give; its errors name the file."""
    import pandas as pd

    p = tmp_path / rf.FRAMES
    p.write_text(rf.FRAMES_HEADER + "\n0,0.100000,ok,0,\n1,,skipped,,\n2,0.300000,lost,1,loop\n3,1e-3,ok\n")
    t, df = rf.read_table(p, ("frame", "timestamp")), pd.read_csv(p)
    assert len(t) == 4 and t.columns == tuple(rf.FRAMES_HEADER.split(","))
    for c in ("frame", "timestamp", "map_generation"):
        assert np.array_equal(t.num(c), pd.to_numeric(df[c], errors="coerce").to_numpy(float), equal_nan=True)
    assert t.text("state") == ["ok", "skipped", "lost", "ok"] and t.text("pose_update") == ["", "", "loop", ""]
    assert not t.has("dropped") and np.isnan(t.num("dropped")).all() and t.text("dropped") == [""] * 4
    with pytest.raises(BenchError, match="missing column\\(s\\) dropped"):
        rf.read_table(p, ("frame", "dropped"))
    p.write_text("a,b\n1,2,3\n")
    with pytest.raises(BenchError, match=r"frames\.csv:2: unreadable CSV"):
        rf.read_table(p, ())
    p.write_text("")
    with pytest.raises(BenchError, match=r"frames\.csv: unreadable CSV"):
        rf.read_table(p, ())
    with pytest.raises(FileNotFoundError, match="nope.csv"):
        rf.read_table(tmp_path / "nope.csv", ())


def test_depth_png_scale_and_config_reader(tmp_path):
    d = np.array([[0.0, 1.0, np.nan, 20.0]])
    assert rf.depth_png(d).tolist() == [[0, 5000, 0, 65535]]
    assert rf.read_config(tmp_path) is None
    (tmp_path / rf.CONFIG).write_text("[1, 2]\n")
    assert rf.read_config(tmp_path) is None
    (tmp_path / rf.CONFIG).write_text("")
    assert rf.read_config(tmp_path) == {}


def test_ply_bytes_header_and_colours(tmp_path):
    v = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0]], np.float32)
    f = np.array([[0, 1, 2]])
    rf.write_mesh_ply(tmp_path / rf.MESH, v, f, np.array([[0.5, 1.0, 0.0]] * 3))
    data = (tmp_path / rf.MESH).read_bytes()
    head, body = data.split(b"end_header\n")
    assert b"element vertex 3" in head and b"property uchar red" in head
    assert len(body) == 3 * (12 + 3) + 1 * 13
    assert body[12:15] == bytes([128, 255, 0])  # round(0.5 * 255) = 128 (half to even of 127.5)
