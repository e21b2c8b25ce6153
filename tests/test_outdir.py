"""bench/outdir.py: refuse, lock, replace only when the new run has finished, roll back on failure."""
import json

import pytest

from bench.io import OutputError
from bench.outdir import guard_run_folder
from bench.runfolder import LOCK, REPLACED


def _old_run(d):
    d.mkdir(parents=True, exist_ok=True)
    (d / "config.yaml").write_text("seed: 1\n")
    (d / "metrics.json").write_text(json.dumps({"status": "finished", "ate_rmse_cm": 1.5}))
    (d / "renders").mkdir(exist_ok=True)
    (d / "renders" / "old.png").write_bytes(b"old")
    return d


def _names(d):
    return sorted(p.name for p in d.iterdir() if p.name != LOCK)


def test_refuses_a_run_without_overwrite(tmp_path):
    d = _old_run(tmp_path / "r")
    with pytest.raises(OutputError, match=r"r: already holds a run \(finished\); pass --overwrite to replace it"):
        with guard_run_folder(d):
            pass
    assert json.loads((d / "metrics.json").read_text())["ate_rmse_cm"] == 1.5


def test_refuses_a_foreign_folder_even_with_overwrite(tmp_path):
    d = tmp_path / "data"
    d.mkdir()
    (d / "precious.txt").write_text("x")
    with pytest.raises(OutputError, match="not a run folder; not writing into it"):
        with guard_run_folder(d, overwrite=True):
            pass
    assert _names(d) == ["precious.txt"]


def test_overwrite_keeps_old_until_new_finishes(tmp_path):
    d = _old_run(tmp_path / "r")
    with guard_run_folder(d, overwrite=True):
        assert _names(d) == [REPLACED]  # the new run starts in an empty folder: nothing old can leak
        (d / "metrics.json").write_text(json.dumps({"status": "finished", "ate_rmse_cm": 0.5}))
    assert _names(d) == ["metrics.json"]
    assert json.loads((d / "metrics.json").read_text())["ate_rmse_cm"] == 0.5


@pytest.mark.parametrize("exc", [OutputError("disk full"), KeyboardInterrupt()])
def test_overwrite_failure_restores_old(tmp_path, exc):
    d = _old_run(tmp_path / "r")
    with pytest.raises(type(exc)):
        with guard_run_folder(d, overwrite=True):
            (d / "config.yaml").write_text("seed: 2\n")
            (d / "latency.csv").write_text("frame\n")
            raise exc
    assert _names(d) == ["config.yaml", "metrics.json", "renders"]
    assert (d / "config.yaml").read_text() == "seed: 1\n"
    assert (d / "renders" / "old.png").read_bytes() == b"old"


def test_second_writer_is_refused(tmp_path):
    d = tmp_path / "r"
    with guard_run_folder(d):
        with pytest.raises(OutputError, match=r"another bench run \(pid \d+\) is writing this folder"):
            with guard_run_folder(d, resume=True):
                pass
    with guard_run_folder(d, resume=True):  # released at exit
        pass


def test_killed_overwrite_keeps_older_files_in_replaced(tmp_path):
    d = _old_run(tmp_path / "r")
    (d / REPLACED).mkdir()
    (d / REPLACED / "metrics.json").write_text("{}")  # what a kill -9 during an --overwrite run leaves
    with guard_run_folder(d, overwrite=True):
        assert _names(d) == [REPLACED]
        (d / "metrics.json").write_text("{}")
    assert _names(d) == ["metrics.json"]
