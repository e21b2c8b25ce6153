"""Run options -> RunConfig without an argv round trip (bench run, sweep and regression share it)."""
import argparse

import pytest

from bench.commands.run import add_run_args, config_from_args
from bench.errors import BenchError
from bench.runspec import run_config
from ngel import registry
from ngel.config import ConfigError


def test_options_match_the_command_line():
    opts = {"scene": "synthetic/tiny", "tracker": "drift", "mapper": "ngel", "frames": 12, "ablate": "no-ft",
            "set": {"mapper.train.iters_per_keyframe": 7, "eval.every": "5"}, "no_resample": True}
    cfg = run_config(opts)
    p = argparse.ArgumentParser()
    add_run_args(p)
    argv = ["--scene", "synthetic/tiny", "--tracker", "drift", "--mapper", "ngel", "--frames", "12", "--ablate",
            "no-ft", "--set", "mapper.train.iters_per_keyframe=7", "--set", "eval.every=5", "--no-resample"]
    assert cfg == config_from_args(p.parse_args(argv))
    assert (cfg.tracker.kind, cfg.dataset.frames, cfg.mapper.ablations) == ("drift", 12, ["no-ft"])
    assert cfg.mapper.train.iters_per_keyframe == 7 and cfg.eval.every == 5


def test_bad_options_are_one_line():
    with pytest.raises(BenchError, match="unknown run option\\(s\\) trackr"):
        run_config({"scene": "synthetic/tiny", "trackr": "gt"})
    with pytest.raises(ConfigError, match="unknown tracker 'foo'"):  # names are the registry's
        registry.check(run_config({"scene": "synthetic/tiny", "tracker": "foo"}))
    with pytest.raises(BenchError, match="option frames: invalid int value: 'ten'"):
        run_config({"scene": "synthetic/tiny", "frames": "ten"})
