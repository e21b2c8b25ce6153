"""Hostile input, table-driven: every command that takes user input, every class of issue #13.

Each case runs ``bench.cli.main(argv)`` in-process and asserts the exit code (2 for a refused
request), that stderr has exactly one error line naming the key / file / frame, that no traceback
was printed, and the state of the output folder afterwards (nothing created, old results intact,
nothing written outside it). Classes (the ``cls`` column):

- config:  field domains, closed choice sets, devices (issue class 1)
- text:    metadata files that are not UTF-8 text / not readable (class 2)
- outdir:  output path that is a file, under a file, empty, holding another run, locked (class 3)
- resume:  resume that checks what it finds (class 4)
- finished: evaluators / reports / tables / metric refusing what is not a finished run (class 5)
- nothing: runs that measured nothing fail (class 6)
- flags:   command-line values outside their domain
- data:    dataset metadata that reads as text but holds values outside their domain (NaN intrinsics,
           NaN timestamps)
Signals (class 7), GT warnings in the run log (class 8) and the worker round trip (class 9) have
their own tests below and in tests/test_worker.py.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Callable

import numpy as np
import pytest

from bench.cli import main as bench_main

REPO = Path(__file__).resolve().parent.parent

RANDOM = bytes(range(256)) * 8  # first byte that is not UTF-8: 0x80 at offset 128
UTF16 = "# timestamp filename\n1.0 rgb/1.png\n".encode("utf-16")
LATIN1 = "# Kalibrierung f\u00fcr Kamera \u00e4\n".encode("latin-1")


# ----------------------------------------------------------------------------- fixtures
class Work:
    """Per-case workspace: ``tmp`` (fresh, the case may change anything in it) and the session's
    read-only fixtures, copied into ``tmp`` on demand with ``copy(name)``."""

    def __init__(self, tmp: Path, base: dict[str, Path], monkeypatch) -> None:
        self.tmp = tmp
        self.base = base
        self.mp = monkeypatch

    def copy(self, name: str) -> Path:
        """A private copy of fixture ``name`` (same folder name: layouts read it, e.g. TUM's camera)."""
        src = self.base[name]
        if callable(src):  # built on first use (finished runs), then kept for the session
            src = self.base[name] = src()
        dst = self.tmp / src.name
        if not dst.exists():
            shutil.copytree(src, dst, symlinks=True)
        return dst

    def file(self, rel: str, data: bytes | str) -> Path:
        p = self.tmp / rel
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_bytes(data.encode() if isinstance(data, str) else data)
        return p

    def deny_read(self, path: Path) -> None:
        """Make reading ``path`` fail with EACCES (tests may run as root, where chmod 000 does not)."""
        real = Path.read_bytes
        target = path.resolve()

        def read_bytes(self):
            if self.resolve() == target:
                raise PermissionError(13, "Permission denied", str(self))
            return real(self)

        self.mp.setattr(Path, "read_bytes", read_bytes)


def _png(path: Path, img: np.ndarray) -> Path:
    import cv2

    path.parent.mkdir(parents=True, exist_ok=True)
    assert cv2.imwrite(str(path), img)
    return path


@pytest.fixture(scope="session")
def base(tmp_path_factory) -> dict[str, Path]:
    from bench.loaders import fixtures as fx

    root = tmp_path_factory.mktemp("hostile")
    out = {
        "seq": fx.write_synthetic(root / "s", frames=6).path,
        "tum": fx.write_tum(root / "t", n_color=3, no_depth_at=-1).path,
        "scannet": fx.write_scannet(root / "sn", frames=2).path,
        "7scenes": fx.write_seven_scenes(root / "7s", frames=2).path,
        "apartment": fx.write_apartment(root / "ap", frames=2).path,
        "replica": fx.write_replica(root / "rp", frames=2).path,
    }
    imgs = root / "img"
    rng = np.random.default_rng(0)
    out["img"] = imgs
    _png(imgs / "a.rgb.png", rng.integers(0, 255, (16, 16, 3), dtype=np.uint8))
    _png(imgs / "b.rgb.png", rng.integers(0, 255, (16, 16, 3), dtype=np.uint8))
    _png(imgs / "small.rgb.png", rng.integers(0, 255, (8, 8, 3), dtype=np.uint8))
    _png(imgs / "a.depth.png", rng.integers(1000, 5000, (16, 16), dtype=np.uint16))
    _png(imgs / "zero.depth.png", np.zeros((16, 16), np.uint16))
    (imgs / "junk.png").write_bytes(RANDOM)

    def finished_run() -> Path:
        """A finished run with renders and a mesh (octree mapper, a few iterations)."""
        d = root / "finished"
        argv = ["run", "--dataset", "synthetic", "--path", str(out["seq"]), "--tracker", "gt", "--mapper", "octree",
                "--quiet", "--out", str(d), "--set", "tracker.keyframe_every=3", "--set", "eval.lpips=false",
                "--set", "mapper.train.iters_per_keyframe=2", "--set", "mapper.train.rays_per_iter=256",
                "--set", "eval.n_random=3", "--set", "eval.every=2", "--set", "eval.mesh_samples=2000"]
        assert _call(argv) == 0, "building the finished-run fixture failed"
        return d

    out["finished"] = finished_run  # type: ignore[assignment]
    return out


@pytest.fixture
def work(tmp_path, base, monkeypatch) -> Work:
    monkeypatch.chdir(tmp_path)  # anything written to a relative path lands here and is checked
    return Work(tmp_path, base, monkeypatch)


# ----------------------------------------------------------------------------- the table
@dataclass(frozen=True)
class Case:
    """``argv(w)``: the command line; ``needle(w)``: text the one error line must contain;
    ``setup(w)``: prepares ``w.tmp``; ``after(w)``: asserts the folder state afterwards."""

    id: str
    cls: str
    argv: Callable[[Work], list[str]]
    needle: Callable[[Work], str] | str
    rc: int = 2
    setup: Callable[[Work], None] | None = None
    after: Callable[[Work], None] | None = None
    marks: tuple = field(default_factory=tuple)


def _run(w: Work, *extra: str) -> list[str]:
    """``bench run`` on the tiny synthetic sequence (GT tracker, no mapper) into tmp/out."""
    return ["run", "--dataset", "synthetic", "--path", str(w.copy("seq")), "--tracker", "gt", "--mapper", "none",
            "--quiet", "--out", str(w.tmp / "out"), *extra]


def _set(key_value: str) -> Callable[[Work], list[str]]:
    return lambda w: _run(w, "--set", key_value)


def no_out(w: Work) -> None:
    assert not (w.tmp / "out").exists(), "a refused run created its output folder"


def nothing_written(w: Work) -> None:
    """Only the fixtures the case copied in are in tmp (nothing written to the working folder)."""
    allowed = {p.name if isinstance(p, Path) else k for k, p in w.base.items()} | {"cfg", "out"}
    extra = [p.name for p in w.tmp.iterdir() if p.name not in allowed]
    assert not extra, f"written outside the output folder: {extra}"


def _conf(id_: str, key_value: str, needle: str) -> Case:
    """``bench run --set KEY=VALUE`` refused at config load; no run folder made."""
    return Case(id_, "config", _set(key_value), needle, after=no_out)


CONFIG_CASES = [
    _conf("stride-zero", "dataset.stride=0", "config key 'dataset.stride' must be >= 1"),
    _conf("voxel-negative", "mapper.octree.voxel_size=-0.1", "'mapper.octree.voxel_size' must be > 0"),
    _conf("rate-zero", "replay.rate_hz=0", "'replay.rate_hz' must be > 0"),
    _conf("speed-nan", "replay.speed=.nan", "'replay.speed' must be a finite number"),
    _conf("mode-unknown", "replay.mode=fast", "'replay.mode' must be one of lockstep, realtime"),
    _conf("tracker-typo", "tracker.kind=orbb", "did you mean 'orb'"),
    _conf("mapper-kind-number", "mapper.kind=3", "'mapper.kind': unknown mapper '3' (choose from none, octree, ngel"),
    Case("dataset-kind-unknown", "config", lambda w: _run(w, "--dataset", "kitti"),
         "'dataset.kind' must be one of replica", after=no_out),
    _conf("device-not-torch", "device=tpu", "config key 'device': 'tpu' is not a torch device"),
    _conf("device-absent", "device=cuda:64", "config key 'device': 'cuda:64' is not available"),
    _conf("crop-negative", "dataset.crop_edge=-1", "'dataset.crop_edge' must be >= 0"),
    _conf("resize-tiny", "dataset.resize_width=3", "'dataset.resize_width' must be 0 or >= 8"),
    _conf("rays-zero", "mapper.train.rays_per_iter=0", "'mapper.train.rays_per_iter' must be >= 1"),
    _conf("ablation-unknown", "mapper.ablations=no-fun", "'mapper.ablations[0]' must be one of no-ft"),
    _conf("ablations-contradict", "mapper.ablations=no-lms,single-map", "'no-lms' and 'single-map' contradict"),
    _conf("bad-frame-policy", "dataset.on_bad_frame=ignore", "'dataset.on_bad_frame' must be one of skip, error"),
    _conf("blackout-reversed", "replay.blackout=[5,2]", "'replay.blackout' must be [first, end)"),
    _conf("blackout-negative", "replay.blackout=[-2,3]", "'replay.blackout[0]' must be >= 0"),
    _conf("covis-above-one", "mapper.submaps.covis_threshold=1.5", "'mapper.submaps.covis_threshold' must be >= 0 and <= 1"),
    _conf("mesh-samples-zero", "eval.mesh_samples=0", "'eval.mesh_samples' must be >= 1"),
    _conf("depth-scale-negative", "dataset.depth_scale=-1", "'dataset.depth_scale' must be >= 0"),
    _conf("orb-scale-one", "tracker.orb.scale_factor=1.0", "'tracker.orb.scale_factor' must be > 1"),
    _conf("fast-thresholds", "tracker.orb.min_th_fast=30", "'tracker.orb.min_th_fast' (30) must be <= 'tracker.orb.ini_th_fast' (20)"),
    _conf("threads-negative", "threads=-1", "config key 'threads' must be >= 0"),
    _conf("memory-cap-inf", "memory_cap_mb=.inf", "'memory_cap_mb' must be a finite number"),
    _conf("drift-correct-before-start", "tracker.drift.correct_at=-5", "'tracker.drift.correct_at' must be >= -1"),
    _conf("keyframe-every-zero", "tracker.keyframe_every=0", "'tracker.keyframe_every' must be >= 1"),
    Case("yaml-value-in-file", "config", lambda w: _run(w, "--config", str(w.file("cfg/c.yaml", "replay:\n  mode: 5\n"))),
         "'replay.mode' must be one of", after=no_out),
    _conf("yaml-float-for-int", "dataset.frames=2.5", "'dataset.frames' must be an integer"),
    Case("sweep-bad-cell-config", "config", lambda w: ["sweep", "--scenes", "synthetic/tiny", "--set", "replay.mode=x",
                                                        "--out", str(w.tmp / "out"), "--quiet"],
         "'replay.mode' must be one of", after=no_out),
]


def _text_cases() -> list[Case]:
    """Non-text metadata for each layout and each reader (configs, pose files, trajectories, lists)."""
    kinds = {"seq": "synthetic"}

    def data_check(layout: str, rel: str, payload: bytes, tag: str, what: str) -> Case:
        def setup(w: Work) -> None:
            (w.copy(layout) / rel).write_bytes(payload)
        return Case(f"{layout}-{rel.replace('/', '_')}-{tag}", "text",
                    lambda w: ["data", "check", "--dataset", kinds.get(layout, layout), "--path", str(w.copy(layout))],
                    lambda w: f"{w.copy(layout) / rel}: {what}", setup=setup)

    cases = [
        data_check("tum", "rgb.txt", RANDOM, "random", "metadata file is not UTF-8 text (byte 0x80 at offset 128)"),
        data_check("tum", "depth.txt", UTF16, "utf16", "metadata file is UTF-16"),
        data_check("tum", "groundtruth.txt", LATIN1, "latin1", "metadata file is not UTF-8"),
        data_check("tum", "rgb.txt", b"1.0 rgb/1.png\x00\x00\x00\n", "nul", "metadata file is not text (NUL"),
        data_check("seq", "traj.txt", RANDOM, "random", "trajectory is not UTF-8"),
        data_check("seq", "scene.yaml", RANDOM, "random", "scene file is not UTF-8"),
        data_check("replica", "traj.txt", UTF16, "utf16", "trajectory is UTF-16"),
        data_check("scannet", "frames/pose/0.txt", RANDOM, "random", "pose file is not UTF-8"),
        data_check("7scenes", "frame-000001.pose.txt", UTF16, "utf16", "pose file is UTF-16"),
        data_check("7scenes", "camera-intrinsics.txt", LATIN1, "latin1", "intrinsics file is not UTF-8"),
        data_check("apartment", "scene/trajectory.log", RANDOM, "random", "trajectory is not UTF-8"),
    ]

    def cfg(payload: bytes | None, needle: str, deny: bool = False, folder: bool = False) -> Case:
        def argv(w: Work) -> list[str]:
            p = w.tmp / "cfg" / "c.yaml"
            if folder:
                p.mkdir(parents=True, exist_ok=True)
            else:
                w.file("cfg/c.yaml", payload or b"seed: 1\n")
            if deny:
                w.deny_read(p)
            return _run(w, "--config", str(p))
        return Case(f"run-config-{needle.split()[0]}", "text", argv, lambda w: f"{w.tmp / 'cfg' / 'c.yaml'}: {needle}",
                    after=no_out)

    cases += [
        cfg(RANDOM, "config file is not UTF-8 text"),
        cfg(UTF16, "config file is UTF-16"),
        cfg(None, "no read permission (config file)", deny=True),
        cfg(None, "config file not found", folder=True),
        Case("run-inherit-non-text", "text",
             lambda w: (w.file("cfg/p.yaml", LATIN1), _run(w, "--config", str(w.file("cfg/c.yaml", "inherit_from: p.yaml\n"))))[1],
             lambda w: f"{w.tmp / 'cfg' / 'p.yaml'}: config file is not UTF-8", after=no_out),
        Case("run-tum-groundtruth-no-permission", "text",
             lambda w: (w.deny_read(w.copy("tum") / "groundtruth.txt"),
                        ["run", "--dataset", "tum", "--path", str(w.copy("tum")), "--mapper", "none", "--quiet",
                         "--out", str(w.tmp / "out")])[1],
             lambda w: f"{w.copy('tum') / 'groundtruth.txt'}: no read permission", after=no_out),
        Case("regress-config-non-text", "text", lambda w: ["regress", "--config", str(w.file("cfg/r.yaml", RANDOM))],
             lambda w: f"{w.tmp / 'cfg' / 'r.yaml'}: regression config is not UTF-8"),
        Case("regress-config-missing", "text", lambda w: ["regress", "--config", str(w.tmp / "cfg" / "none.yaml")],
             lambda w: f"{w.tmp / 'cfg' / 'none.yaml'}: regression config not found"),
        Case("vocab-check-binary", "text", lambda w: ["vocab", "check", str(w.file("cfg/v.txt", RANDOM))],
             lambda w: f"{w.tmp / 'cfg' / 'v.txt'}: not a text vocabulary"),
        Case("vocab-check-utf16", "text", lambda w: ["vocab", "check", str(w.file("cfg/v.txt", UTF16))],
             lambda w: f"{w.tmp / 'cfg' / 'v.txt'}: not a text vocabulary"),
    ]
    return cases


def _folder(w: Work, name: str) -> str:
    """A folder named like an image file (``w.tmp/cfg/<name>``)."""
    (w.tmp / "cfg" / name).mkdir(parents=True)
    return str(w.tmp / "cfg" / name)


def _img(w: Work, name: str) -> str:
    return str(w.base["img"] / name)


METRIC_CASES = [
    Case("psnr-colour-vs-depth16", "finished", lambda w: ["metric", "psnr", _img(w, "a.rgb.png"), _img(w, "a.depth.png")],
         lambda w: f"{_img(w, 'a.depth.png')}: 16-bit single-channel image; psnr compares 8-bit colour"),
    Case("ssim-depth-vs-colour", "finished", lambda w: ["metric", "ssim", _img(w, "a.depth.png"), _img(w, "a.rgb.png")],
         lambda w: f"{_img(w, 'a.depth.png')}: 16-bit single-channel image; ssim"),
    Case("lpips-depth", "finished", lambda w: ["metric", "lpips", _img(w, "a.rgb.png"), _img(w, "a.depth.png")],
         lambda w: f"{_img(w, 'a.depth.png')}: 16-bit single-channel image; lpips"),
    Case("depth-l1-all-zero-reference", "finished",
         lambda w: ["metric", "depth-l1", _img(w, "a.depth.png"), _img(w, "zero.depth.png")],
         lambda w: f"{_img(w, 'zero.depth.png')}: reference depth has no valid pixel"),
    Case("depth-l1-colour", "finished", lambda w: ["metric", "depth-l1", _img(w, "a.rgb.png"), _img(w, "a.depth.png")],
         lambda w: f"{_img(w, 'a.rgb.png')}: expected a single-channel 16-bit depth PNG"),
    Case("psnr-size-mismatch", "finished", lambda w: ["metric", "psnr", _img(w, "a.rgb.png"), _img(w, "small.rgb.png")],
         "psnr: shape mismatch"),
    Case("psnr-junk-file", "finished", lambda w: ["metric", "psnr", _img(w, "junk.png"), _img(w, "a.rgb.png")],
         lambda w: f"{_img(w, 'junk.png')}: not a readable image"),
    Case("psnr-missing-file", "finished", lambda w: ["metric", "psnr", str(w.tmp / "nope.png"), _img(w, "a.rgb.png")],
         lambda w: f"{w.tmp / 'nope.png'}: no such image"),
    Case("psnr-folder-named-png", "finished", lambda w: ["metric", "psnr", _folder(w, "x.png"), _img(w, "a.rgb.png")],
         lambda w: f"{w.tmp / 'cfg' / 'x.png'}: a folder, not an image file"),
    Case("depth-l1-folder", "finished", lambda w: ["metric", "depth-l1", _folder(w, "x.depth.png"), _img(w, "a.depth.png")],
         lambda w: f"{w.tmp / 'cfg' / 'x.depth.png'}: a folder, not an image file"),
]


def _flag(id_: str, argv: list[str] | Callable[[Work], list[str]], needle: str, **kw) -> Case:
    return Case(id_, "flags", argv if callable(argv) else (lambda w: list(argv)), needle, **kw)


FLAG_CASES = [
    _flag("run-start-negative", lambda w: _run(w, "--start", "-3"), "argument --start: must be >= 0, got '-3'",
          after=no_out),
    _flag("run-frames-negative", lambda w: _run(w, "--frames", "-1"), "argument --frames: must be >= 0", after=no_out),
    _flag("run-stride-zero", lambda w: _run(w, "--stride", "0"), "argument --stride: must be >= 1", after=no_out),
    _flag("run-speed-zero", lambda w: _run(w, "--speed", "0"), "argument --speed: must be > 0", after=no_out),
    _flag("run-start-past-end", lambda w: _run(w, "--start", "6"), "--start 6 but the sequence has 6 frames",
          after=no_out),
    _flag("run-frames-too-many", lambda w: _run(w, "--frames", "7"), "--frames 7 requested but only 6", after=no_out),
    _flag("run-unknown-scene", lambda w: ["run", "--scene", "room9", "--out", str(w.tmp / "out")], "unknown scene 'room9'",
          after=no_out),
    _flag("run-ablate-unknown", lambda w: _run(w, "--ablate", "no-fun"), "unknown ablation 'no-fun'", after=no_out),
    _flag("data-samples-zero", lambda w: ["data", "check", "--path", str(w.copy("seq")), "--samples", "0"],
          "argument --samples: must be >= 1"),
    _flag("data-kind-unknown", lambda w: ["data", "check", "--dataset", "kitti", "--path", str(w.copy("seq"))],
          "dataset.kind 'kitti' is not one of"),
    _flag("data-path-missing", lambda w: ["data", "check", "--path", str(w.tmp / "nope")], "not a folder of any known"),
    _flag("eval-mesh-samples-zero", lambda w: ["eval", str(w.tmp), "--mesh-samples", "0"],
          "argument --mesh-samples: must be >= 1"),
    _flag("metric-depth-scale-zero", lambda w: ["metric", "depth-l1", _img(w, "a.depth.png"), _img(w, "a.depth.png"),
                                                "--depth-scale", "0"], "argument --depth-scale: must be > 0"),
    _flag("metric-depth-scale-nan", lambda w: ["metric", "depth-l1", _img(w, "a.depth.png"), _img(w, "a.depth.png"),
                                               "--depth-scale", "nan"], "argument --depth-scale: must be > 0"),
    _flag("perf-rays-zero", ["perf", "mapping", "--rays", "0"], "argument --rays: must be >= 1"),
    _flag("perf-iters-zero", ["perf", "mapping", "--iters", "0"], "argument --iters: must be >= 1"),
    _flag("perf-threads-negative", ["perf", "mapping", "--threads", "-2"], "argument --threads: must be >= 0"),
    _flag("perf-frames-text", ["perf", "quality", "--frames", "ten"], "argument --frames: must be an integer"),
    _flag("perf-truncation-negative", ["perf", "mapping", "--truncation", "-0.1"], "argument --truncation: must be >= 0"),
    _flag("perf-scene-unknown", ["perf", "mapping", "--scene", "bogus", "--iters", "1"], "unknown scene 'bogus'"),
    _flag("synth-frames-zero", lambda w: ["synth", "--out", str(w.tmp / "out"), "--frames", "0"],
          "argument --frames: must be >= 1", after=no_out),
    _flag("synth-size-tiny", lambda w: ["synth", "--out", str(w.tmp / "out"), "--size", "4x4"], "at least 8x8",
          after=no_out),
    _flag("synth-fov-wide", lambda w: ["synth", "--out", str(w.tmp / "out"), "--fov", "200"],
          "argument --fov: must be < 180", after=no_out),
    _flag("sweep-jobs-zero", lambda w: ["sweep", "--scenes", "synthetic/tiny", "--jobs", "0", "--out", str(w.tmp / "out")],
          "argument --jobs: must be >= 1", after=no_out),
    _flag("sweep-scene-unknown", lambda w: ["sweep", "--scenes", "bogus", "--out", str(w.tmp / "out")],
          "unknown scene 'bogus'", after=no_out),
    _flag("sweep-ablate-unknown", lambda w: ["sweep", "--scenes", "synthetic/tiny", "--ablate", "no-fun",
                                             "--out", str(w.tmp / "out")], "unknown ablation 'no-fun'", after=no_out),
    _flag("regress-only-unknown", lambda w: ["regress", "--only", "nosuch", "--out", str(w.tmp / "out")],
          "no regression case 'nosuch'", after=no_out),
    _flag("vocab-k-one", lambda w: ["vocab", "build", "--k", "1", "--out", str(w.tmp / "v.txt")],
          "need 2 <= k <= 20"),
    _flag("vocab-levels-eleven", lambda w: ["vocab", "build", "--levels", "11", "--out", str(w.tmp / "v.txt")],
          "1 <= levels <= 10"),
    _flag("vocab-out-suffix", lambda w: ["vocab", "build", "--out", str(w.tmp / "v.bin")], "must end in .txt"),
    _flag("vocab-max-descriptors-zero", lambda w: ["vocab", "build", "--max-descriptors", "0", "--out", str(w.tmp / "v.txt")],
          "argument --max-descriptors: must be >= 1"),
    _flag("vocab-images-missing", lambda w: ["vocab", "build", "--images", str(w.tmp / "nope"), "--out", str(w.tmp / "v.txt")],
          "image folder not found"),
    _flag("calibrate-scene-unknown", ["calibrate", "color", "--scene", "bogus"], "unknown scene 'bogus'"),
    _flag("calibrate-frames-zero", ["calibrate", "color", "--scene", "7scenes/redkitchen", "--frames", "0"],
          "argument --frames: must be >= 1"),
    _flag("calibrate-stride-negative", ["calibrate", "color", "--scene", "7scenes/redkitchen", "--stride", "-4"],
          "argument --stride: must be >= 1"),
]

def _a_file(w: Work) -> Path:
    return w.file("cfg/a_file", "not a folder\n")


def file_intact(w: Work) -> None:
    assert (w.tmp / "cfg" / "a_file").read_text() == "not a folder\n"


OUT_CASES = [
    Case("run-out-empty", "outdir", lambda w: _run(w)[:-1] + [""], "argument --out: is empty", after=no_out),
    Case("run-out-is-file", "outdir", lambda w: _run(w)[:-1] + [str(_a_file(w))],
         lambda w: f"{w.tmp / 'cfg' / 'a_file'}: --out is an existing file, expected a folder", after=file_intact),
    Case("run-out-under-file", "outdir", lambda w: _run(w)[:-1] + [str(_a_file(w) / "run")],
         lambda w: f"{w.tmp / 'cfg' / 'a_file'} is a file, not a folder", after=file_intact),
    Case("synth-out-empty", "outdir", lambda w: ["synth", "--out", "", "--frames", "1"], "argument --out: is empty"),
    Case("synth-out-under-file", "outdir", lambda w: ["synth", "--out", str(_a_file(w) / "seq"), "--frames", "1"],
         lambda w: f"{w.tmp / 'cfg' / 'a_file'} is a file, not a folder", after=file_intact),
    Case("synth-out-is-file", "outdir", lambda w: ["synth", "--out", str(_a_file(w)), "--frames", "1"],
         "--out is an existing file", after=file_intact),
    Case("table-out-under-file", "outdir", lambda w: ["table", "replica", "--runs", str(w.tmp / "runs"),
                                                      "--out", str(_a_file(w) / "t")],
         lambda w: f"{w.tmp / 'cfg' / 'a_file'} is a file, not a folder", after=file_intact),
    Case("perf-out-empty", "outdir", lambda w: ["perf", "mapping", "--out", ""], "argument --out: is empty"),
    Case("report-out-empty", "outdir", lambda w: ["report", str(w.tmp), "--out", ""], "argument --out: is empty"),
    Case("vocab-out-empty", "outdir", lambda w: ["vocab", "build", "--out", ""], "argument --out: is empty"),
    Case("regress-out-empty", "outdir", lambda w: ["regress", "--out", ""], "argument --out: is empty"),
    Case("sweep-out-empty", "outdir", lambda w: ["sweep", "--scenes", "synthetic/tiny", "--out", ""],
         "argument --out: is empty"),
    Case("calibrate-out-empty", "outdir", lambda w: ["calibrate", "color", "--scene", "7scenes/redkitchen", "--out", ""],
         "argument --out: is empty"),
]

# ----------------------------------------------------------------------------- run folders
def _finished(w: Work) -> Path:
    return w.copy("finished")


def _killed(w: Work) -> Path:
    """A run stopped at frame 4 (a bad frame, --on-bad-frame error) after a checkpoint at every
    keyframe: a checkpoint and logs, no finished summary. The frame is then repaired."""
    seq = w.copy("seq")
    img = seq / "results" / "frame000004.jpg"
    good = img.read_bytes()
    img.write_bytes(b"junk")
    rc = _call(_run(w, "--on-bad-frame", "error", "--set", "tracker.keyframe_every=1", "--set", "checkpoint_every=1"))
    assert rc == 2
    img.write_bytes(good)
    assert (w.tmp / "out" / "checkpoint.pt").is_file()
    return w.tmp / "out"


def _without_summary(w: Work) -> Path:
    """What ``kill -9`` leaves: the killed run's folder without any summary record."""
    d = _killed(w)
    (d / "metrics.json").unlink(missing_ok=True)
    return d


WATCHED = ("eval.json", "report.html", "metrics.json")


def _watch(w: Work) -> dict[Path, bytes | None]:
    """The evaluator/report outputs in every folder of ``w.tmp`` (None = absent)."""
    return {d / f: ((d / f).read_bytes() if (d / f).is_file() else None)
            for d in [w.tmp, *[p for p in w.tmp.rglob("*") if p.is_dir()]] for f in WATCHED}


def unchanged(name: str) -> Callable[[Work], None]:
    """Nothing in ``w.tmp/<name>`` was written or changed by the refused command."""
    def check(w: Work) -> None:
        d = w.tmp / name
        now = _watch(w)
        for path, before in w.before.items():
            if path.parent == d:
                assert now.get(path) == before, f"{path.name} written into a refused folder"
    return check


def metrics_kept(w: Work) -> None:
    import json

    m = json.loads((w.tmp / "finished" / "metrics.json").read_text())
    assert m["status"] == "finished" and m["n_frames"] == 6


def status_failed(w: Work) -> None:
    import json

    m = json.loads((w.tmp / "out" / "metrics.json").read_text())
    assert m["status"] == "failed" and "ate_rmse_cm" not in m, m


def _truncate(w: Work) -> list[str]:
    d = _killed(w)
    lat = d / "latency.csv"
    lat.write_bytes(lat.read_bytes()[:40])  # shorter than the checkpoint says (power loss)
    return ["run", "--resume", str(d), "--quiet"]


def _stray_tmp(w: Work) -> list[str]:
    d = _killed(w)
    (d / ".checkpoint.pt.x1y2.tmp").write_bytes(b"half a checkpoint")
    return ["run", "--resume", str(d), "--quiet"]


def tmp_gone(w: Work) -> None:
    d = w.tmp / "out"
    assert not list(d.glob("*.tmp")) and not list(d.glob(".*.tmp")), "stray temp file left"
    assert (d / "metrics.json").is_file()
    assert "removed stray temp file .checkpoint.pt.x1y2.tmp" in (d / "run.log").read_text()


def _all_bad(w: Work) -> list[str]:
    seq = w.copy("seq")
    for img in (seq / "results").glob("frame*.jpg"):
        img.write_bytes(b"junk")
    return _run(w)


def _no_gt_poses(w: Work) -> list[str]:
    """Every GT pose invalid (NaN): the GT tracker has nothing to track."""
    seq = w.copy("seq")
    n = len((seq / "traj.txt").read_text().splitlines())
    (seq / "traj.txt").write_text(" ".join(["nan"] * 16) + "\n" * 1 + (" ".join(["nan"] * 16) + "\n") * (n - 1))
    return _run(w)


def _lock_held(w: Work) -> list[str]:
    from bench.outdir import guard_run_folder

    d = _finished(w)
    g = guard_run_folder(d, resume=True)
    g.__enter__()
    w.mp.setattr(sys.modules[__name__], "_HELD", g, raising=False)  # released when the test ends
    return _run(w)[:-1] + [str(d), "--overwrite"]


def _disk_full(w: Work) -> list[str]:
    """ENOSPC when the new run writes its final trajectory, while replacing a finished run."""
    import errno

    import bench.io as bio

    real = bio.os.replace

    def replace(src, dst, *a, **k):
        if Path(src).name.startswith(".traj_est.tum."):  # the atomic writer's rename of its temp file
            raise OSError(errno.ENOSPC, "No space left on device")
        return real(src, dst, *a, **k)

    _finished(w)
    w.mp.setattr(bio.os, "replace", replace)
    return _run(w)[:-1] + [str(w.tmp / "finished"), "--overwrite"]


def old_run_intact(w: Work) -> None:
    d = w.tmp / "finished"
    metrics_kept(w)
    assert (d / "renders" / "random3").is_dir() and (d / "config.yaml").is_file() and not (d / ".replaced").exists()


def _no_rerun() -> bool:
    import importlib.util

    return importlib.util.find_spec("rerun") is None


def _corrupt_metrics(w: Work) -> Path:
    d = _finished(w)
    (d / "metrics.json").write_text('{"status": "finished", "ate_rmse_cm": ')
    return d


def no_figure(name: str) -> Callable[[Work], None]:
    """The refused ``bench figure`` drew nothing into ``w.tmp/<name>`` (and changed none of its records)."""
    def check(w: Work) -> None:
        unchanged(name)(w)
        assert not (w.tmp / name / "figures").exists(), "a figure was drawn from an unfinished run"
    return check


def _failed_summary(w: Work) -> Path:
    d = _finished(w)
    (d / "metrics.json").write_text('{"status": "failed", "error": "frame 4: bad"}\n')
    return d


def _finished_without(rel: str, w: Work) -> Path:
    """A copy of the finished run with the folder ``rel`` (e.g. one protocol's renders) removed."""
    d = _finished(w)
    shutil.rmtree(d / rel)
    return d


def _runs_root(w: Work, make: Callable[[Work], Path]) -> list[str]:
    d = make(w)
    return ["table", "replica", "--synthetic", "--runs", str(d.parent), "--out", str(w.tmp / "cfg" / "tables")]


RUN_FOLDER_CASES = [
    Case("run-into-finished-run", "outdir", lambda w: _run(w)[:-1] + [str(_finished(w))],
         "already holds a run (finished); pass --overwrite to replace it", after=metrics_kept),
    Case("run-into-killed-run", "outdir", lambda w: _run(w)[:-1] + [str(_without_summary(w))],
         "already holds a run (unfinished: killed or still running); pass --overwrite to replace it (or --resume"),
    Case("run-into-dataset-folder", "outdir", lambda w: _run(w)[:-1] + [str(w.copy("tum")), "--overwrite"],
         "non-empty folder that is not a run folder; not writing into it"),
    Case("run-locked-folder", "outdir", _lock_held, "is writing this folder", after=metrics_kept),
    Case("run-disk-full-keeps-old-run", "outdir", _disk_full, "traj_est.tum: could not write (No space left on device)",
         after=old_run_intact),
    Case("resume-finished", "resume", lambda w: ["run", "--resume", str(_finished(w))], "run already finished",
         after=metrics_kept),
    Case("resume-no-checkpoint", "resume", lambda w: ["run", "--resume", str(_failed_summary(w))],
         "checkpoint.pt: no checkpoint to resume from"),
    Case("resume-not-a-run", "resume", lambda w: ["run", "--resume", str(w.copy("seq"))], "not a run folder"),
    Case("resume-log-shorter-than-checkpoint", "resume", _truncate,
         "latency.csv: 40 bytes, but the checkpoint recorded"),
    Case("resume-stray-temp-file", "resume", _stray_tmp, "results:", rc=0, after=tmp_gone),
    Case("eval-empty-folder", "finished", lambda w: ["eval", str((w.tmp / "cfg").mkdir(parents=True) or w.tmp / "cfg")],
         "not a run folder", after=unchanged("cfg")),
    Case("eval-dataset-folder", "finished", lambda w: ["eval", str(w.copy("seq"))], "not a run folder",
         after=unchanged("synthetic")),
    Case("eval-killed-run", "finished", lambda w: ["eval", str(_without_summary(w))],
         "not a finished run (running or killed", after=unchanged("out")),
    Case("eval-failed-run", "finished", lambda w: ["eval", str(_failed_summary(w))], "run failed (frame 4: bad)",
         after=unchanged("finished")),
    Case("eval-corrupt-metrics", "finished", lambda w: ["eval", str(_corrupt_metrics(w))],
         "metrics.json: not valid JSON", after=unchanged("finished")),
    Case("eval-protocol-renders-missing", "finished", lambda w: ["eval", str(_finished_without("renders/random3", w))],
         "renders/random3: missing", after=unchanged("finished")),
    Case("eval-pose-source-missing", "finished", lambda w: ["eval", str(_finished_without("renders/every2/est", w))],
         "renders/every2/est: missing (frame", after=unchanged("finished")),
    Case("report-empty-folder", "finished", lambda w: ["report", str((w.tmp / "cfg").mkdir(parents=True) or w.tmp / "cfg")],
         "not a run folder", after=unchanged("cfg")),
    Case("report-dataset-folder", "finished", lambda w: ["report", str(w.copy("seq"))], "not a run folder",
         after=unchanged("synthetic")),
    Case("report-killed-run", "finished", lambda w: ["report", str(_without_summary(w))], "not a finished run",
         after=unchanged("out")),
    Case("report-corrupt-metrics", "finished", lambda w: ["report", str(_corrupt_metrics(w))],
         "metrics.json: not valid JSON", after=unchanged("finished")),
    Case("view-empty-folder", "finished", lambda w: ["view", str((w.tmp / "cfg").mkdir(parents=True) or w.tmp / "cfg")],
         "not a run folder", after=unchanged("cfg"), marks=(pytest.mark.skipif(_no_rerun(), reason="rerun-sdk absent"),)),
    Case("view-corrupt-metrics", "finished", lambda w: ["view", str(_corrupt_metrics(w))],
         "metrics.json (not a readable JSON object", rc=0,
         marks=(pytest.mark.skipif(_no_rerun(), reason="rerun-sdk absent"),)),
    Case("figure-killed-run", "finished", lambda w: ["figure", "mesh", str(_without_summary(w))],
         "not a finished run", after=no_figure("out")),
    Case("figure-failed-run", "finished", lambda w: ["figure", "uncertainty", str(_failed_summary(w))], "run failed",
         after=no_figure("finished")),
    Case("table-leaves-out-killed-run", "finished", lambda w: _runs_root(w, _without_summary),
         "left out 1 run folder", rc=0),
    Case("table-names-corrupt-metrics", "finished", lambda w: _runs_root(w, _corrupt_metrics),
         "metrics.json: not valid JSON", rc=0),
    Case("table-leaves-out-failed-run", "finished", lambda w: _runs_root(w, _failed_summary), "failed", rc=0),
    Case("run-all-frames-skipped", "nothing", _all_bad, "no frame was tracked: 6 skipped", after=status_failed),
    Case("run-nothing-tracked", "nothing", _no_gt_poses, "no frame was tracked: 0 skipped, 6 lost",
         after=status_failed),
]

def _edit(layout: str, rel: str, edit: Callable[[str], str]) -> Callable[[Work], None]:
    """Setup: rewrite the text of ``rel`` in the private copy of fixture ``layout``."""
    def setup(w: Work) -> None:
        p = w.copy(layout) / rel
        p.write_text(edit(p.read_text()))
    return setup


def _nth_row(n: int, edit: Callable[[list[str]], list[str]]) -> Callable[[str], str]:
    """Edit the whitespace-separated fields of the ``n``-th non-comment line."""
    def f(text: str) -> str:
        lines = text.splitlines()
        i = [k for k, ln in enumerate(lines) if ln.strip() and not ln.startswith("#")][n]
        lines[i] = " ".join(edit(lines[i].split()))
        return "\n".join(lines) + "\n"
    return f


def _data(id_: str, layout: str, kind: str, rel: str, edit: Callable[[str], str], needle: str) -> Case:
    """``bench data check`` of fixture ``layout`` with ``rel`` edited: refused with ``needle``."""
    return Case(id_, "data", lambda w: ["data", "check", "--dataset", kind, "--path", str(w.copy(layout))], needle,
                setup=_edit(layout, rel, edit))


DATA_CASES = [
    _data("synthetic-fx-nan", "seq", "synthetic", "scene.yaml", lambda t: re.sub(r"fx: [0-9.e+-]+", "fx: .nan", t),
          "invalid intrinsics fx=nan"),
    _data("synthetic-fx-inf", "seq", "synthetic", "scene.yaml", lambda t: re.sub(r"fx: [0-9.e+-]+", "fx: .inf", t),
          "invalid intrinsics fx=inf fy="),
    _data("7scenes-cx-nan", "7scenes", "7scenes", "camera-intrinsics.txt", _nth_row(0, lambda f: f[:2] + ["nan"]),
          "cx=nan cy=240.0 distortion=[] (not finite)"),
    _data("tum-rgb-timestamp-nan", "tum", "tum", "rgb.txt", _nth_row(1, lambda f: ["nan"] + f[1:]),
          "rgb.txt line 5: bad timestamp 'nan' (not a finite number)"),
    _data("tum-depth-timestamp-inf", "tum", "tum", "depth.txt", _nth_row(0, lambda f: ["inf"] + f[1:]),
          "depth.txt line 4: bad timestamp 'inf' (not a finite number)"),
]


def _finished_with(rel: str, data: bytes | str) -> Callable[[Work], Path]:
    """A copy of the finished run with the file ``rel`` replaced by ``data``."""
    def make(w: Work) -> Path:
        d = _finished(w)
        (d / rel).write_bytes(data.encode() if isinstance(data, str) else data)
        return d
    return make


def _report_says(text: str) -> Callable[[Work], None]:
    """The report was written and names the unreadable part (instead of a traceback)."""
    def check(w: Work) -> None:
        assert text in (w.tmp / "finished" / "report.html").read_text()
    return check


def _wrong_types(w: Work) -> Path:
    """A finished run whose summary record has list/dict-valued fields of the wrong type."""
    import json

    d = _finished(w)
    m = json.loads((d / "metrics.json").read_text())
    m.update(loop_events=5, notes=5, n_lost={"a": 1})
    (d / "metrics.json").write_text(json.dumps(m))
    return d


def _truncated_mesh(w: Work) -> Path:
    """A finished run whose mesh.ply was cut to a quarter (a copy interrupted mid-file)."""
    d = _finished(w)
    data = (d / "mesh.ply").read_bytes()
    (d / "mesh.ply").write_bytes(data[:len(data) // 4])
    return d


def _eval_json_says(text: str) -> Callable[[Work], None]:
    def check(w: Work) -> None:
        import json

        assert any(text in n for n in json.loads((w.tmp / "finished" / "eval.json").read_text())["notes"])
    return check


def _nan_in_trajectory(w: Work) -> Path:
    """A finished run whose traj_est.tum has a NaN position on its second line."""
    d = _finished(w)
    lines = (d / "traj_est.tum").read_text().splitlines()
    f = lines[1].split()
    lines[1] = " ".join([f[0], "nan", *f[2:]])
    (d / "traj_est.tum").write_text("\n".join(lines) + "\n")
    return d


def _stress(w: Work, out: Path, *extra: str) -> list[str]:
    """``bench stress`` of the tiny sequence at one colour-noise level into ``out``."""
    return ["stress", *_run(w)[1:-1], str(out), "--perturb", "color_noise", "--levels", "1", *extra]


def _earlier_stress(w: Work) -> None:
    """A folder holding an earlier stress sweep's summary and one level's run folder."""
    d = w.tmp / "out"
    (d / "color_noise_1").mkdir(parents=True)
    (d / "color_noise_1" / "config.yaml").write_text("name: earlier\n")
    (d / "stress.json").write_text('{"earlier": true}\n')


def _stress_kept(w: Work) -> None:
    d = w.tmp / "out"
    assert (d / "stress.json").read_text() == '{"earlier": true}\n', "a refused stress sweep replaced stress.json"
    assert sorted(p.name for p in d.iterdir()) == ["color_noise_1", "stress.json"]


def _not_written_into(name: str, *files: str) -> Callable[[Work], None]:
    """None of ``files`` (a summary, a level's folder) appeared in the refused folder ``w.tmp/<name>``."""
    def check(w: Work) -> None:
        made = [f for f in files if (w.tmp / name / f).exists()]
        assert not made, f"written into a refused folder: {made}"
    return check


RECORD_CASES = [
    _flag("stress-max-lost-above-one", lambda w: ["stress", *_run(w)[1:], "--perturb", "color_noise", "--levels", "1",
                                                  "--max-lost", "2"], "--max-lost must be a fraction in [0, 1], got 2.0",
          after=no_out),
    _flag("stress-level-outside-domain", lambda w: ["stress", *_run(w)[1:], "--perturb", "frame_drop", "--levels", "1.5"],
          "'replay.perturb.level' for frame_drop must be in [0, 1]", after=no_out),
    Case("stress-into-earlier-sweep", "outdir", lambda w: _stress(w, w.tmp / "out"),
         "already holds a stress sweep; pass --overwrite to replace its runs", setup=_earlier_stress, after=_stress_kept),
    Case("stress-into-dataset-folder", "outdir", lambda w: _stress(w, w.copy("tum"), "--overwrite"),
         "non-empty folder that is not a stress sweep's (holds ", after=_not_written_into("tum", "stress.json", "color_noise_1")),
    Case("sweep-into-dataset-folder", "outdir", lambda w: ["sweep", "--scenes", "synthetic/tiny", "--out", str(w.copy("tum"))],
         "non-empty folder that is not a sweep's (holds ", after=_not_written_into("tum", "sweep.json", "sweep.csv")),
    Case("stress-out-is-file", "outdir", lambda w: _stress(w, _a_file(w)), "--out is an existing file, expected a folder"),
    Case("eval-trajectory-nan", "finished", lambda w: ["eval", str(_nan_in_trajectory(w)), "--no-lpips"],
         "traj_est.tum:2: not a finite number", rc=0, after=_eval_json_says("ate skipped: ")),
    Case("eval-truncated-mesh", "finished", lambda w: ["eval", str(_truncated_mesh(w)), "--no-lpips"],
         "mesh metrics skipped: ", rc=0, after=_eval_json_says("mesh.ply: truncated PLY (")),
    Case("figure-truncated-mesh", "finished", lambda w: ["figure", "mesh", str(_truncated_mesh(w))],
         "mesh.ply: truncated PLY (", after=no_figure("finished")),
    Case("report-config-not-text", "text", lambda w: ["report", str(_finished_with("config.yaml", RANDOM)(w))],
         "report.html", rc=0, after=_report_says("config.yaml: config file is not UTF-8 text")),
    Case("report-failures-csv-not-text", "text", lambda w: ["report", str(_finished_with("failures.csv", LATIN1)(w))],
         "report.html", rc=0, after=_report_says("failures.csv unreadable: ")),
    Case("report-record-field-wrong-type", "finished", lambda w: ["report", str(_wrong_types(w))], "report.html", rc=0,
         after=_report_says("unavailable: ")),
    Case("table-names-config-not-text", "text", lambda w: _runs_root(w, _finished_with("config.yaml", RANDOM)),
         "config.yaml: config file is not UTF-8 text", rc=0),
    Case("table-names-config-not-mapping", "finished", lambda w: _runs_root(w, _finished_with("config.yaml", "- 1\n")),
         "config.yaml: not a YAML mapping", rc=0),
    _flag("perf-set-unknown-key", ["perf", "mapping", "--set", "mapper.train.rays_per_iter=10"],
          "unknown bench perf setting 'mapper.train.rays_per_iter' (valid: octree.*"),
    _flag("perf-set-unknown-field", ["perf", "mapping", "--set", "train.rays_per_itr=10"],
          "unknown config key 'train.rays_per_itr'; did you mean 'train.rays_per_iter'"),
    _flag("perf-set-not-a-number", ["perf", "mapping", "--set", "train.rays_per_iter=abc"],
          "config key 'train.rays_per_iter' must be int, got 'abc'"),
    _flag("perf-set-out-of-domain", ["perf", "quality", "--set", "octree.voxel_size=-1"],
          "config key 'octree.voxel_size' must be > 0"),
    _flag("perf-set-keyframes-not-mapping", ["perf", "mapping", "--set", "keyframes.policy=motion"],
          "unknown bench perf setting 'keyframes.policy'"),
]

CASES: list[Case] = (CONFIG_CASES + _text_cases() + METRIC_CASES + FLAG_CASES + OUT_CASES + RUN_FOLDER_CASES
                     + DATA_CASES + RECORD_CASES)


def _call(argv: list[str]) -> int:
    try:
        return bench_main(argv)
    except SystemExit as e:  # argparse
        return int(e.code or 0)


def _check(case: Case, w: Work, capsys) -> None:
    if case.setup is not None:
        case.setup(w)
    argv = case.argv(w)
    capsys.readouterr()  # what building the case's fixtures printed
    w.before = _watch(w)
    rc = _call(argv)
    out, err = capsys.readouterr()
    assert "Traceback" not in err and "Traceback" not in out, err
    assert rc == case.rc, f"exit {rc}, expected {case.rc}; stderr: {err}"
    needle = case.needle(w) if callable(case.needle) else case.needle
    errors = [ln for ln in err.splitlines() if "error:" in ln]
    if case.rc == 0:  # accepted with a note on stdout (tables leaving a folder out, resume cleaning up)
        assert not errors, err
        assert needle in out, f"{needle!r} not in stdout {out!r}"
    else:
        assert len(errors) == 1, f"expected one error line, got: {err!r}"
        assert needle in errors[0], f"{needle!r} not in {errors[0]!r}"
    if case.after is not None:
        case.after(w)
    nothing_written(w)


@pytest.mark.parametrize("case", [pytest.param(c, marks=c.marks, id=f"{c.cls}:{c.id}") for c in CASES])
def test_hostile(case: Case, work: Work, capsys) -> None:
    _check(case, work, capsys)


class _DryWork(Work):
    """A Work that touches nothing: to read each case's command line without running it."""

    def __init__(self) -> None:
        super().__init__(Path("/dry"), {}, None)

    def copy(self, name: str) -> Path:
        return self.tmp / name

    def file(self, rel: str, data: bytes | str) -> Path:
        return self.tmp / rel

    def deny_read(self, path: Path) -> None:
        pass


COMMANDS = ("run", "eval", "report", "view", "figure", "table", "metric", "data", "perf", "synth", "sweep", "regress",
            "vocab", "calibrate", "stress")


def test_table_covers_every_class_and_command():
    dry = _DryWork()
    dry.base = {"img": Path("/dry/img")}
    by_cmd: dict[str, set[str]] = {}
    for c in CASES:
        try:
            cmd = c.argv(dry)[0]
        except (OSError, AttributeError):  # builds its run folder first: the id starts with the command
            cmd = {"resume": "run"}.get(c.id.split("-")[0], c.id.split("-")[0])
        by_cmd.setdefault(cmd, set()).add(c.cls)
    assert len(CASES) >= 80, len(CASES)
    assert {"config", "text", "finished", "flags"} <= {c.cls for c in CASES}
    missing = [cmd for cmd in COMMANDS if cmd not in by_cmd]
    assert not missing, f"commands without a hostile case: {missing}"


# ----------------------------------------------------------------------------- signals (class 7)
def _interrupt_run(out: Path, argv: list[str], rows: int = 3, timeout: float = 240.0) -> subprocess.CompletedProcess:
    """Start ``bench run`` in its own process group, wait for ``rows`` replayed frames, then send
    SIGINT to the whole group (what Ctrl-C in a terminal does) and collect the result."""
    import signal
    import time

    env = {**os.environ, "PYTHONPATH": str(REPO)}
    p = subprocess.Popen([sys.executable, "-m", "bench.cli", "run", *argv, "--mode", "realtime", "--quiet",
                          "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                         env=env, start_new_session=True,
                         # a shell's background job inherits SIGINT ignored, and Python then installs no
                         # KeyboardInterrupt handler: give the run the terminal's default disposition
                         preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    t0 = time.monotonic()
    lat = out / "latency.csv"
    while time.monotonic() - t0 < timeout and p.poll() is None:
        if lat.is_file() and len(lat.read_text().splitlines()) > rows:
            break
        time.sleep(0.1)
    assert p.poll() is None, f"run ended before it could be interrupted: {p.stderr.read()}"
    os.killpg(p.pid, signal.SIGINT)
    o, e = p.communicate(timeout=timeout)
    return subprocess.CompletedProcess(p.args, p.returncode, o, e)


def _assert_clean_interrupt(res: subprocess.CompletedProcess, out: Path) -> None:
    assert res.returncode == 130, (res.returncode, res.stderr[-2000:])
    assert "terminate called" not in res.stderr and "Traceback" not in res.stderr, res.stderr[-2000:]
    assert res.stderr.strip().splitlines()[-1] == "bench run: interrupted"
    assert not (out / "metrics.json").exists()  # an interrupted run is never a finished one


def test_ctrl_c_realtime_with_mapper_thread_exits_130(base, tmp_path):
    seq = shutil.copytree(base["seq"], tmp_path / "seq")
    res = _interrupt_run(tmp_path / "out", ["--dataset", "synthetic", "--path", str(seq), "--tracker", "gt",
                                            "--mapper", "ngel", "--speed", "0.2"], rows=2)
    _assert_clean_interrupt(res, tmp_path / "out")


TUM_SNIPPET = next((r / "shared" / "data" / "tum" / "rgbd_dataset_freiburg1_desk_snippet"
                    for r in (REPO.parent, REPO.parent.parent) if (r / "shared" / "data").is_dir()), REPO / "absent")


@pytest.mark.slow
@pytest.mark.orb
@pytest.mark.shared_data
@pytest.mark.skipif(not TUM_SNIPPET.is_dir(), reason="no TUM snippet under /work/shared/data")
def test_ctrl_c_realtime_orb_worker_exits_130(tmp_path):
    """Before the fix: 'terminate called without an active exception', exit -6 (SIGABRT)."""
    pytest.importorskip("pyorbslam3")
    res = _interrupt_run(tmp_path / "out", ["--dataset", "tum", "--path", str(TUM_SNIPPET), "--tracker", "orb",
                                            "--mapper", "ngel", "--speed", "0.5"], rows=2)
    _assert_clean_interrupt(res, tmp_path / "out")


# ----------------------------------------------------------------------------- GT warnings in the run log (class 8)
def test_invalid_gt_pose_is_warned_in_run_log(work, capsys):
    seq = work.copy("seq")
    rows = (seq / "traj.txt").read_text().splitlines()
    rows[2] = " ".join(["nan"] * 16)
    (seq / "traj.txt").write_text("\n".join(rows) + "\n")
    assert _call(_run(work)) == 0
    log = (work.tmp / "out" / "run.log").read_text()
    assert "no GT pose for frame 2: frame 2" in log
    assert "1 of 6 replayed frames have no valid GT pose" in log
    _call(["data", "check", "--path", str(seq)])
    assert "frame 2" in capsys.readouterr().out  # the same warning as `bench data check` gives
