"""Named ablations are typed mapper.variant patches applied before the mapper is built."""
import pytest

from bench.ablations import ABLATIONS, apply_ablations, parse_ablations
from bench.errors import BenchError
from ngel.config import ConfigError, load_config


def test_each_ablation_sets_its_typed_field_and_is_idempotent():
    expect = {"no-ft": ("finetune", False), "no-adjust": ("adjust", False), "no-lms": ("selection", "every_n"),
              "single-map": ("selection", "single"), "no-uncertainty": ("fusion", "nearest_anchor")}
    assert set(expect) == set(ABLATIONS)
    base = load_config(None, {"mapper.kind": "ngel"}).mapper.variant
    for name, (field, value) in expect.items():
        cfg = apply_ablations(load_config(None, {"mapper.kind": "ngel", "mapper.ablations": [name]}))
        assert getattr(cfg.mapper.variant, field) == value
        assert getattr(base, field) != value  # the default is the full system
        assert apply_ablations(cfg) == cfg


def test_no_ablation_leaves_the_config_unchanged():
    cfg = load_config(None, {"mapper.kind": "ngel"})
    assert apply_ablations(cfg) is cfg


def test_bad_input_ablation_names():
    with pytest.raises(ConfigError, match="mapper.ablations.*no-fx.*did you mean 'no-ft'"):
        load_config(None, {"mapper.ablations": ["no-fx"]})  # the config's closed set refuses it first
    with pytest.raises(BenchError, match="unknown ablation 'no-fx'"):
        parse_ablations("no-ft,no-fx")
    with pytest.raises(BenchError, match="contradict"):
        parse_ablations("no-lms,single-map")
