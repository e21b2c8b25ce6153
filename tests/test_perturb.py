"""Input perturbations: pure, deterministic per (seed, frame, kind), and each has the effect it names."""
import json
from pathlib import Path

import numpy as np
import pytest

from bench import perturb
from ngel.config import PERTURB_KINDS, ConfigError, PerturbConfig, load_config
from ngel.types import Frame, Intrinsics

REPO = Path(__file__).resolve().parent.parent
K = Intrinsics(100, 100, 79.5, 59.5, 160, 120)


def _frame(i=3):
    rng = np.random.default_rng(42)
    yy, xx = np.mgrid[0:120, 0:160]
    rgb = np.stack([(xx * 1.5) % 256, (yy * 2.0) % 256, ((xx + yy) * 4) % 256], -1).astype(np.uint8)
    depth = (1.0 + 2.0 * rng.random((120, 160))).astype(np.float32)
    depth[:5] = 0.0
    return Frame(i, 0.1 * i, rgb, depth, K, np.eye(4))


def _eq(a, b):
    return a is None and b is None or (np.array_equal(a.rgb, b.rgb) and np.array_equal(a.depth, b.depth))


@pytest.mark.parametrize("kind,level", [("color_noise", 10), ("depth_noise", 0.01), ("depth_holes", 0.3),
                                        ("motion_blur", 9), ("exposure", 1.0), ("frame_drop", 0.5)])
def test_deterministic_pure_and_seeded(kind, level):
    f = _frame()
    rgb0, d0 = f.rgb.copy(), f.depth.copy()
    p = PerturbConfig(kind, level, seed=7)
    a, b = perturb.apply(f, [p]), perturb.apply(_frame(), [p])
    assert _eq(a, b)  # same seed, same frame: bit-identical
    assert np.array_equal(f.rgb, rgb0) and np.array_equal(f.depth, d0)  # input untouched
    outs = [perturb.apply(_frame(i), [PerturbConfig(kind, level, seed=s)]) for s in range(8) for i in (3, 4)]
    digests = {perturb.digest(o) for o in outs}
    assert len(digests) > 1  # the stream changes with seed / frame index


def test_color_noise_std_matches_level():
    f = _frame()
    f = Frame(f.index, f.timestamp, np.full_like(f.rgb, 128), f.depth, K)
    out = perturb.apply(f, [PerturbConfig("color_noise", 10.0)])
    assert abs(np.std(out.rgb.astype(float) - 128) - 10.0) < 0.3
    assert np.array_equal(perturb.apply(f, [PerturbConfig("color_noise", 0.0)]).rgb, f.rgb)


def test_depth_noise_grows_with_depth_and_keeps_invalid():
    f = _frame()
    f = Frame(f.index, f.timestamp, f.rgb, np.where(np.arange(160)[None, :] < 80, 1.0, 2.0).astype(np.float32)
              * np.ones((120, 1), np.float32), K)
    out = perturb.apply(f, [PerturbConfig("depth_noise", 0.01)]).depth - f.depth
    s1, s2 = out[:, :80].std(), out[:, 80:].std()
    assert abs(s1 - 0.01) < 0.001 and abs(s2 - 0.04) < 0.004  # std = level * z^2
    g = _frame()
    assert (perturb.apply(g, [PerturbConfig("depth_noise", 0.01)]).depth[:5] == 0).all()


def test_depth_holes_fraction_and_blocks():
    f = _frame()
    out = perturb.apply(f, [PerturbConfig("depth_holes", 0.5, seed=1)]).depth
    holes = (out == 0) & (f.depth > 0)
    frac = holes.sum() / (f.depth > 0).sum()
    assert 0.3 < frac < 0.7
    blk = (out[16:32, 16:32] == 0)
    assert blk.all() or not blk.any()  # whole 16 px blocks
    assert np.array_equal(perturb.apply(f, [PerturbConfig("depth_holes", 0.0)]).depth, f.depth)
    assert (perturb.apply(f, [PerturbConfig("depth_holes", 1.0)]).depth == 0).all()


def test_motion_blur_smooths_colour_only():
    f = _frame()
    noise = np.random.default_rng(0).integers(0, 256, f.rgb.shape, dtype=np.uint8)  # edges in every direction
    f = Frame(f.index, f.timestamp, noise, f.depth, K)
    out = perturb.apply(f, [PerturbConfig("motion_blur", 15)])
    def grad(im):
        return np.abs(np.diff(im.astype(float), axis=0)).mean() + np.abs(np.diff(im.astype(float), axis=1)).mean()

    assert grad(out.rgb) < 0.7 * grad(f.rgb)
    assert np.array_equal(out.depth, f.depth)
    assert np.array_equal(perturb.apply(f, [PerturbConfig("motion_blur", 1)]).rgb, f.rgb)


def test_exposure_changes_brightness_per_frame():
    gains = []
    for i in range(20):
        f = _frame(i)
        f = Frame(i, f.timestamp, np.full_like(f.rgb, 64), f.depth, K)
        gains.append(perturb.apply(f, [PerturbConfig("exposure", 1.0)]).rgb.mean() / 64)
    assert np.std(np.log2(np.clip(gains, 1e-3, None))) > 0.4
    assert perturb.apply(_frame(), [PerturbConfig("exposure", 0.0)]).rgb.tolist() == _frame().rgb.tolist()


def test_frame_drop_rate():
    kept = [perturb.apply(_frame(i), [PerturbConfig("frame_drop", 0.3, seed=2)]) is not None for i in range(400)]
    assert 0.6 < np.mean(kept) < 0.8
    assert all(perturb.apply(_frame(i), [PerturbConfig("frame_drop", 0.0)]) is not None for i in range(20))


def test_kinds_and_bad_config():
    assert tuple(perturb.KINDS) == PERTURB_KINDS
    for bad, key in [([{"kind": "blur", "level": 1}], "kind"), ([{"kind": "frame_drop", "level": 1.5}], "level"),
                     ([{"kind": "motion_blur", "level": 0.5}], "level"), ([{"kind": "exposure", "level": 1, "seed": -1}], "seed")]:
        with pytest.raises(ConfigError, match=f"replay.perturb.{key}"):
            load_config(None, {"replay.perturb": bad})


def test_runner_applies_perturbations_reproducibly(tmp_path):
    from bench.loaders.fixtures import write_synthetic
    from bench.runner import run

    seq = write_synthetic(tmp_path / "seq", frames=12, size=(64, 48)).path
    over = {"dataset.kind": "synthetic", "dataset.path": str(seq), "tracker.kind": "gt", "mapper.kind": "none",
            "eval.lpips": False,
            "replay.perturb": [{"kind": "frame_drop", "level": 0.4, "seed": 3}, {"kind": "color_noise", "level": 5}]}
    ms = []
    for name in ("a", "b"):
        run(load_config(REPO / "configs" / "base.yaml", over), tmp_path / name, quiet=True)
        ms.append(json.loads((tmp_path / name / "metrics.json").read_text()))
    assert ms[0]["perturb_digest"] == ms[1]["perturb_digest"]
    assert 0 < ms[0]["n_perturb_dropped"] < 12
    assert ms[0]["n_tracked"] == 12 - ms[0]["n_perturb_dropped"]
    rows = (tmp_path / "a" / "frames.csv").read_text().splitlines()
    assert rows[0] == "frame,timestamp,state,map_generation,pose_update" and len(rows) == 13
    assert sum(r.split(",")[2] == "dropped" for r in rows[1:]) == ms[0]["n_perturb_dropped"]
    lat = [r.split(",") for r in (tmp_path / "a" / "latency.csv").read_text().splitlines()[1:]]
    ms_seen = [1000 * (float(r[3]) - float(r[2])) for r in lat if r[4] != "dropped"]
    assert ms[0]["track_ms_p50"] == pytest.approx(np.percentile(ms_seen, 50))  # drops are not tracking time
    over["replay.perturb"][0]["seed"] = 4
    run(load_config(REPO / "configs" / "base.yaml", over), tmp_path / "c", quiet=True)
    assert json.loads((tmp_path / "c" / "metrics.json").read_text())["perturb_digest"] != ms[0]["perturb_digest"]
