"""Cost metrics from the runner's CSV logs: keyframe latency, tracking time, schedule, memory."""
from __future__ import annotations

import numpy as np
import pytest

from bench import runfolder as rf
from bench.errors import BenchError
from bench.eval import cost


def test_keyframe_latency_and_tracking_time(tmp_path):
    kf = tmp_path / rf.LATENCY_KF
    # arrivals 0.0, 0.5, 1.0 s; the second integrated after the third arrived, the third never
    kf.write_text(rf.KF_HEADER + "\n0,0.0,0.0,0.2,30,1,0.5,3\n1,0.5,0.5,1.5,30,1,0.5,3\n2,1.0,1.0,,x,,,\n")
    k = cost.kf_latency(kf)
    assert k["latency_kf_ms_p50"] == pytest.approx(600.0) and k["latency_kf_ms_max"] == pytest.approx(1000.0)
    assert (k["n_kf"], k["n_kf_integrated"]) == (3, 2)
    assert k["kf_integrated_before_next"] == pytest.approx(1 / 3) and k["kf_iters_mean"] == 30.0
    lat = tmp_path / rf.LATENCY
    lat.write_text(rf.LATENCY_HEADER + "\n0,0.0,0.0,0.010,ok,1,0\n1,0.1,0.1,0.130,lost,0,0\n"
                   "2,0.2,0.2,0.900,ok,0,1\n3,0.3,,,skipped,0,0\n")
    t = cost.tracking_time(lat)
    assert t["track_ms_p50"] == pytest.approx(20.0) and (t["n_frames"], t["n_dropped"], t["n_lost"]) == (4, 1, 1)
    arr = cost.latency_arrays(tmp_path)
    assert np.allclose(arr["latency_kf_ms"], [200.0, 1000.0]) and np.allclose(arr["track_ms"], [10.0, 30.0, 700.0])


def test_schedule_memory_and_bad_files(tmp_path):
    s = tmp_path / rf.SCHEDULE
    s.write_text(rf.SCHEDULE_HEADER + "\n0,0,0.0,0.0,0.4,1.0,10,20,30,0\n1,0,1.0,1.0,,,5,,5,0\n")
    out = cost.schedule(s)
    assert out["sched_iters_before_next_mean"] == 20.0 and out["sched_first_block_mean"] == 7.5
    assert out["sched_kf_never_integrated"] == 1
    m = tmp_path / rf.MEMORY
    m.write_text(rf.MEMORY_HEADER + "\n0,1000000,1\n1,3000000,2\n2,2000000,2\n")
    assert cost.memory(m) == {"map_mb": 2.0, "map_mb_peak": 3.0, "n_submaps": 2}
    (tmp_path / "short.csv").write_text("kf_id,arrival_s\n0,0.0\n")
    with pytest.raises(BenchError, match=r"short\.csv: missing column\(s\) integrated_s"):
        cost.kf_latency(tmp_path / "short.csv")
