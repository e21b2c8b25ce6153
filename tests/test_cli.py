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
