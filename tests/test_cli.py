"""``bench`` entry point: exit codes; the collector thresholds only for the program's own process."""
from __future__ import annotations

import gc
import sys

import numpy as np

from bench import cli


def _png(tmp_path):
    import cv2

    cv2.imwrite(str(tmp_path / "a.png"), np.full((8, 8, 3), 100, np.uint8))
    return str(tmp_path / "a.png")


def test_collector_thresholds_only_when_run_as_the_program(tmp_path, monkeypatch, capsys):
    a = _png(tmp_path)
    thresholds = gc.get_threshold()
    try:
        assert cli.main(["metric", "ssim", a, a]) == 0  # an in-process caller keeps its collector settings
        assert gc.get_threshold() == thresholds
        monkeypatch.setattr(sys, "argv", ["bench", "metric", "ssim", a, a])
        assert cli.main() == 0  # the program: fewer young collections
        assert gc.get_threshold() == cli.GC_THRESHOLDS
        monkeypatch.setattr(sys, "argv", ["bench", "metric", "ssim", a, str(tmp_path / "nope.png")])
        assert cli.main() == 2
    finally:
        gc.set_threshold(*thresholds)
    assert "error" in capsys.readouterr().err


def test_run_path_is_relative_to_the_current_folder(tmp_path, monkeypatch):
    """``bench run --path`` names a folder from where the command runs (as ``bench data --path`` does); a
    config file's ``dataset.path`` stays relative to the repository root."""
    from bench.commands.run import config_from_args
    from bench.loaders.common import REPO_ROOT, resolve_path

    monkeypatch.chdir(tmp_path)
    args = cli.build_parser().parse_args(["run", "--dataset", "tum", "--path", "seq/fr1", "--tracker", "gt"])
    assert args.path == str(tmp_path / "seq" / "fr1")
    assert resolve_path(config_from_args(args).dataset.path) == tmp_path / "seq" / "fr1"
    assert resolve_path("datasets/data/x") == REPO_ROOT / "datasets" / "data" / "x"
