"""``bench`` entry point: exit codes; the collector settings (thresholds, end-of-process freeze) only for
the program's own process."""
from __future__ import annotations

import gc
import sys

import numpy as np

from bench import cli


def _png(tmp_path):
    import cv2

    cv2.imwrite(str(tmp_path / "a.png"), np.full((8, 8, 3), 100, np.uint8))
    return str(tmp_path / "a.png")


def test_freeze_only_when_run_as_the_program(tmp_path, monkeypatch, capsys):
    a = _png(tmp_path)
    gc.unfreeze()
    thresholds = gc.get_threshold()
    try:
        assert cli.main(["metric", "ssim", a, a]) == 0  # an in-process caller: its garbage stays collectable
        assert gc.get_freeze_count() == 0 and gc.get_threshold() == thresholds
        monkeypatch.setattr(sys, "argv", ["bench", "metric", "ssim", a, a])
        assert cli.main() == 0  # the program: what is left is frozen for the shutdown
        assert gc.get_freeze_count() > 0 and gc.get_threshold() == cli.GC_THRESHOLDS
        monkeypatch.setattr(sys, "argv", ["bench", "metric", "ssim", a, str(tmp_path / "nope.png")])
        gc.unfreeze()
        assert cli.main() == 2  # an error returns before the freeze
        assert gc.get_freeze_count() == 0
    finally:
        gc.unfreeze()
        gc.set_threshold(*thresholds)
    assert "error" in capsys.readouterr().err
