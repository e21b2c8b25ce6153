"""Component registry: built-ins by name, package.module:Class, entry points of an installed example
plugin package run through `bench run`, typed plugin options, one-line errors."""
import json
import os
import shutil
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

from ngel import registry
from ngel.config import ConfigError, MapperConfig, TrackerConfig, load_config
from ngel.mapping.base import MapperContext
from ngel.tracking.base import TrackerContext
from ngel.types import Intrinsics

REPO = Path(__file__).resolve().parent.parent
K = Intrinsics(50.0, 50.0, 31.5, 23.5, 64, 48)


def _tctx(tmp_path):
    return TrackerContext(K, tmp_path)


def test_builtins_build_by_name(tmp_path):
    from ngel.mapping.octree_mapper import OctreeMapper
    from ngel.mapping.tsdf import TsdfMapper
    from ngel.tracking.drift import DriftTracker
    from ngel.tracking.gt import GTTracker
    from ngel.tracking.o3d_odometry import O3dOdometryTracker

    assert registry.TRACKERS.builtin_names() == ["gt", "drift", "orb", "o3d", "replay"]
    assert {"none", "octree", "ngel", "tsdf"} <= set(registry.MAPPERS.builtin_names())
    assert isinstance(registry.TRACKERS.build(TrackerConfig(kind="gt", keyframe_every=4), _tctx(tmp_path)), GTTracker)
    assert isinstance(registry.TRACKERS.build(TrackerConfig(kind="drift"), _tctx(tmp_path)), DriftTracker)
    assert isinstance(registry.TRACKERS.build(TrackerConfig(kind="o3d"), _tctx(tmp_path)), O3dOdometryTracker)
    assert registry.MAPPERS.build(MapperConfig(kind="none"), MapperContext()) is None
    octree = registry.MAPPERS.build(MapperConfig(kind="octree"), MapperContext(memory_cap_bytes=123))
    assert isinstance(octree, OctreeMapper) and octree.memory_cap_bytes == 123 and octree.variant.selection == "single"
    tsdf = registry.MAPPERS.build(MapperConfig(kind="tsdf"), MapperContext())
    assert isinstance(tsdf, TsdfMapper) and tsdf.cfg.voxel_size == MapperConfig().tsdf.voxel_size


def test_orb_keyframe_signal_auto_follows_the_replay_mode(tmp_path, monkeypatch):
    """tracker.orb.keyframe_signal: auto is track in real-time replay (TrackerContext.realtime), export
    in lock-step; an explicit value is kept."""
    import ngel.tracking.orbslam3 as orb

    seen = []
    monkeypatch.setattr(orb, "make_tracker", lambda vocab, intr, cfg, **kw: seen.append(cfg.keyframe_signal))
    for realtime, value in [(True, "auto"), (False, "auto"), (False, "track"), (True, "export")]:
        cfg = TrackerConfig(kind="orb")
        cfg.orb.keyframe_signal = value
        registry.TRACKERS.build(cfg, TrackerContext(K, tmp_path, realtime=realtime))
    assert seen == ["track", "export", "track", "export"]


def test_registering_a_builtin_is_one_line_and_names_are_unique():
    r = registry.Registry("tracker", "ngel.test-none")
    r.add("g", "ngel.registry:_gt")  # lazy module:function reference
    assert r.resolve("g") is registry._gt
    with pytest.raises(ValueError, match="registered twice"):
        r.add("g", registry._gt)


PLUGIN = textwrap.dedent('''
    from dataclasses import dataclass
    from ngel.tracking.gt import GTTracker

    class Every:
        @dataclass
        class Config:
            every: int = 2

        def __init__(self, config, ctx):
            self.inner = GTTracker(config.every)
            self.track, self.final_trajectory, self.close = self.inner.track, self.inner.final_trajectory, self.inner.close

    class Broken:
        def __init__(self, config, ctx):
            pass
''')


@pytest.fixture
def plugin_module(tmp_path, monkeypatch):
    (tmp_path / "my_plugin_mod.py").write_text(PLUGIN)
    monkeypatch.syspath_prepend(str(tmp_path))
    yield "my_plugin_mod"
    sys.modules.pop("my_plugin_mod", None)


def test_module_class_with_typed_options(plugin_module, tmp_path):
    t = registry.TRACKERS.build(TrackerConfig(kind=f"{plugin_module}:Every", options={"every": "3"}), _tctx(tmp_path))
    assert t.inner.keyframe_every == 3  # coerced from the string like any config value


def test_bad_input_plugin_errors_are_one_line(plugin_module, tmp_path):
    cases = [
        (TrackerConfig(kind=f"{plugin_module}:Every", options={"evry": 3}), "unknown config key 'tracker.options.evry'; did you mean 'tracker.options.every'"),
        (TrackerConfig(kind=f"{plugin_module}:Every", options={"every": "x"}), "'tracker.options.every' must be int"),
        (TrackerConfig(kind=f"{plugin_module}:Broken"), "missing track, final_trajectory, close"),
        (TrackerConfig(kind=f"{plugin_module}:Broken", options={"a": 1}), "takes no options"),
        (TrackerConfig(kind=f"{plugin_module}:Nope"), "has no attribute 'Nope'"),
        (TrackerConfig(kind="no_such_pkg_xyz:T"), "cannot import module 'no_such_pkg_xyz'"),
        (TrackerConfig(kind="nope"), "unknown tracker 'nope' (choose from gt, drift, orb"),
        (TrackerConfig(kind="gt", options={"a": 1}), "has typed sections instead"),
    ]
    for section, msg in cases:
        with pytest.raises(ConfigError) as e:
            registry.TRACKERS.build(section, _tctx(tmp_path))
        assert msg in str(e.value) and "\n" not in str(e.value), str(e.value)


def test_bad_input_unknown_mapper_on_the_cli_writes_no_run_folder(tmp_path, capsys):
    from bench.cli import main

    out = tmp_path / "run"
    assert main(["run", "--scene", "synthetic/tiny", "--mapper", "tsdf2", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.startswith("bench run: error: config key 'mapper.kind': unknown mapper 'tsdf2'") and "\n" not in err
    assert not out.exists()


def _install_example(target: Path) -> None:
    src = target.parent / "src"
    shutil.copytree(REPO / "examples" / "ngel_example_plugin", src)  # build files stay out of the repo
    res = subprocess.run([sys.executable, "-m", "pip", "install", "-q", "--no-deps", "--no-build-isolation",
                          "--no-index", "--target", str(target), str(src)], capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr


@pytest.mark.slow  # pip install + three short runs: 200-465 s measured at load average 14-20
def test_example_plugin_package_installs_and_runs_through_bench_run(tmp_path):
    from bench.loaders.fixtures import write_synthetic

    seq = write_synthetic(tmp_path / "seq", frames=8, size=(64, 48)).path
    target = tmp_path / "site"
    _install_example(target)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(target), str(REPO)]))
    base = [sys.executable, "-m", "bench.cli", "run", "--dataset", "synthetic", "--path", str(seq), "--quiet",
            "--set", "eval.n_random=2", "--set", "eval.every=0", "--set", "eval.lpips=false",
            "--set", "eval.mesh_samples=2000", "--set", "threads=1"]
    # entry-point names, with typed options
    a = subprocess.run(base + ["--tracker", "example-jitter", "--mapper", "example-tsdf",
                               "--set", "tracker.options.jitter_cm=2.0", "--set", "tracker.options.keyframe_every=3",
                               "--set", "mapper.options.voxel_size=0.05", "--out", str(tmp_path / "a")],
                       env=env, capture_output=True, text=True, timeout=600)
    assert a.returncode == 0, a.stderr
    m = json.loads((tmp_path / "a" / "metrics.json").read_text())
    assert m["n_keyframes"] == 3 and m["n_frames_mapped"] == 3  # keyframes 0, 3, 6 integrated, nothing else
    assert 0.5 < m["ate_rmse_cm"] < 8.0  # 2 cm per-axis jitter: RMSE ~ 2*sqrt(3) before alignment
    assert m["map_mb"] > 0 and (tmp_path / "a" / "mesh.ply").is_file()
    cfg = load_config(tmp_path / "a" / "config.yaml")
    assert cfg.tracker.kind == "example-jitter" and cfg.mapper.options == {"voxel_size": 0.05}
    # the same classes as package.module:Class; a typo in an option is one line, no run folder
    b = subprocess.run(base + ["--tracker", "ngel_example_plugin:JitterTracker", "--mapper", "none",
                               "--out", str(tmp_path / "b")], env=env, capture_output=True, text=True, timeout=600)
    assert b.returncode == 0, b.stderr
    c = subprocess.run(base + ["--tracker", "example-jitter", "--set", "tracker.options.jiter_cm=1",
                               "--out", str(tmp_path / "c")], env=env, capture_output=True, text=True, timeout=600)
    assert c.returncode == 2 and "did you mean 'tracker.options.jitter_cm'" in c.stderr and "Traceback" not in c.stderr
    assert not (tmp_path / "c").exists()
