from pathlib import Path

import pytest

from ngel.config import ConfigError, dump_yaml, load_config, load_yaml_tree, parse_override

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


def test_defaults_and_override_types():
    cfg = load_config(None, {"mapper.train.iters_per_keyframe": 7, "replay.rate_hz": "5", "eval.lpips": "false"})
    assert cfg.mapper.train.iters_per_keyframe == 7
    assert cfg.replay.rate_hz == 5.0
    assert cfg.eval.lpips is False


def test_unknown_key_names_closest(tmp_path):
    p = tmp_path / "c.yaml"
    p.write_text("mapper:\n  octre:\n    voxel_size: 0.1\n")
    with pytest.raises(ConfigError, match=r"unknown config key 'mapper.octre'; did you mean 'mapper.octree'\?"):
        load_config(p)


def test_wrong_type_is_one_line(tmp_path):
    with pytest.raises(ConfigError, match=r"config key 'dataset.frames' must be int, got 'abc'"):
        load_config(None, {"dataset.frames": "abc"})


def test_inherit_from_chain(tmp_path):
    (tmp_path / "a.yaml").write_text("seed: 3\nmapper: {kind: octree, train: {window: 4}}\n")
    (tmp_path / "b.yaml").write_text("inherit_from: a.yaml\nmapper: {train: {window: 2}}\n")
    cfg = load_config(tmp_path / "b.yaml")
    assert (cfg.seed, cfg.mapper.kind, cfg.mapper.train.window) == (3, "octree", 2)
    (tmp_path / "c.yaml").write_text("inherit_from: c.yaml\n")
    with pytest.raises(ConfigError, match="cycle"):
        load_yaml_tree(tmp_path / "c.yaml")


def test_dump_roundtrip(tmp_path):
    cfg = load_config(None, {"mapper.ablations": ["no-ft"], "seed": 5})
    p = tmp_path / "r.yaml"
    p.write_text(dump_yaml(cfg))
    assert load_config(p) == cfg


def test_parse_override():
    assert parse_override("a.b=3") == ("a.b", 3)
    assert parse_override("a=x,y") == ("a", "x,y")
    with pytest.raises(ConfigError):
        parse_override("novalue")


def test_every_shipped_config_loads():
    files = sorted(CONFIGS.rglob("*.yaml"))
    assert files
    for f in files:
        if f.name == "regression.yaml":
            continue
        load_config(f)


def test_eval_exposure_keyframes_needs_the_exposure_model():
    with pytest.raises(ConfigError, match=r"config key 'eval.exposure': keyframes needs the keyframes' exposure model"):
        load_config(None, {"eval.exposure": "keyframes"})
    cfg = load_config(None, {"eval.exposure": "keyframes", "mapper.train.exposure": "affine", "mapper.kind": "octree"})
    assert cfg.eval.exposure == "keyframes" and load_config(None).eval.exposure == "canonical"
    with pytest.raises(ConfigError, match=r"mapper.kind octree or ngel"):
        load_config(None, {"eval.exposure": "keyframes", "mapper.train.exposure": "affine", "mapper.kind": "tsdf"})
