"""bench.figures on fake run folders with tiny images."""
from pathlib import Path

import numpy as np
import pytest

from bench import figures, io
from bench.errors import BenchError

H, W = 12, 16


def _rgb(seed):
    return np.random.default_rng(seed).integers(0, 256, (H, W, 3), dtype=np.uint8)


def _depth_png(d):
    return np.round(d * 5000).astype(np.uint16)


def _uncertainty_run(root: Path, frames=(0, 5, 10, 15), constant_unc=False) -> Path:
    """Renders whose depth error and colour noise grow with sigma^2 (so correlations are positive/negative)."""
    run = root / "run_unc"
    rng = np.random.default_rng(0)
    for i, f in enumerate(frames):
        gt_d = 1.0 + rng.random((H, W))
        gt_d[0, :3] = 0  # holes in the GT depth are ignored
        gt_rgb = _rgb(f)
        unc = np.full((H, W), 0.05, np.float32) if constant_unc else \
            (rng.random((H, W)) * 0.2 * (i + 1) + 1e-3).astype(np.float32)
        err = unc * 0.5
        noise = (rng.standard_normal((H, W, 3)) * 400 * unc[..., None]).round()
        io.write_image(run / f"renders/gt_frames/{f:06d}.rgb.png", gt_rgb)
        io.write_image(run / f"renders/gt_frames/{f:06d}.depth.png", _depth_png(gt_d))
        d = run / "renders/every5/gt"
        io.write_image(d / f"{f:06d}.rgb.png", np.clip(gt_rgb + noise, 0, 255).astype(np.uint8))
        io.write_image(d / f"{f:06d}.depth.png", _depth_png(gt_d + err))
        io.write_npy(d / f"{f:06d}.unc.npy", unc)
    io.write_text(run / "renders/every5/frames.txt", "".join(f"{f}\n" for f in frames))
    return run


def test_uncertainty_figure(tmp_path):
    run = _uncertainty_run(tmp_path)
    res = figures.make_figure("uncertainty", [run], tmp_path / "u.png")
    assert res.path.is_file() and res.path.stat().st_size > 1000
    assert res.path.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    s = res.stats
    assert (s["protocol"], s["pose"], s["n_frames"]) == ("every5", "gt", 4)
    assert s["n_pixels"] == 4 * (H * W - 3)
    assert s["spearman_pixel_unc_vs_depth_err"] > 0.9
    assert s["spearman_frame_unc_vs_depth_l1"] > 0.9
    assert s["spearman_frame_unc_vs_psnr"] < -0.5
    assert any("Spearman per frame  σ² vs PSNR" in line for line in res.lines)


def test_uncertainty_constant_sigma_is_reported_not_crashed(tmp_path):
    res = figures.uncertainty_figure(_uncertainty_run(tmp_path, constant_unc=True), tmp_path / "u.png")
    assert res.path.stat().st_size > 0
    assert any("undefined" in line for line in res.lines)


def test_uncertainty_missing_inputs_name_the_file(tmp_path):
    run = _uncertainty_run(tmp_path)
    (run / "renders/gt_frames/000010.depth.png").unlink()
    with pytest.raises(BenchError, match=r"gt_frames/000010\.depth\.png: missing \(needed by the uncertainty figure\)"):
        figures.make_figure("uncertainty", [run])
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(BenchError, match=r"empty/renders: no <protocol>/<gt\|est>/\*\.unc\.npy renders"):
        figures.make_figure("uncertainty", [empty])
    with pytest.raises(BenchError, match="protocols with renders: every5"):
        figures.uncertainty_figure(run, protocol="random100")
    assert not (run / "figures").exists()


def _memory_run(root: Path, name: str, ablations: list[str], per_kf: float, new_every: int) -> Path:
    run = root / name
    rows = ["kf_index,map_bytes,n_submaps"] + [f"{k},{int(1e5 + per_kf * k)},{1 + k // new_every}" for k in range(12)]
    io.write_text(run / "memory.csv", "\n".join(rows) + "\n")
    io.write_text(run / "config.yaml", f"mapper:\n  ablations: {ablations}\n  submaps: {{new_every: {new_every}}}\n")
    return run


def test_lms_memory_figure(tmp_path):
    a = _memory_run(tmp_path, "lms", [], 5e4, 6)
    b = _memory_run(tmp_path, "nolms", ["no-lms"], 2e5, 3)
    res = figures.make_figure("lms-memory", [a, b])
    assert res.path == a / "figures" / "lms-memory.png" and res.path.stat().st_size > 1000
    assert set(res.stats) == {"with LMS", "no LMS (new sub-map every 3 KF)"}
    assert res.stats["no LMS (new sub-map every 3 KF)"]["n_submaps"] == 4
    assert res.stats["with LMS"]["final_mb"] == pytest.approx(0.65)
    assert res.lines[-1].startswith("ratio no LMS")


def test_lms_memory_errors(tmp_path):
    a = _memory_run(tmp_path, "lms", [], 5e4, 6)
    b = tmp_path / "nomem"
    b.mkdir()
    with pytest.raises(BenchError, match=r"nomem/memory\.csv: missing \(needed by the lms-memory figure\)"):
        figures.make_figure("lms-memory", [a, b])
    with pytest.raises(BenchError, match="needs two run folders"):
        figures.make_figure("lms-memory", [a])
    io.write_text(b / "memory.csv", "kf_index,map_bytes,n_submaps\n")
    with pytest.raises(BenchError, match=r"memory\.csv: no rows"):
        figures.make_figure("lms-memory", [a, b])


def _loop_run(root: Path, stages=("before", "adjusted", "finetuned"), views=(30, 60, 90)) -> Path:
    run = root / "run_loop"
    for v in views:
        gt = _rgb(v)
        io.write_image(run / f"renders/gt_frames/{v:06d}.rgb.png", gt)
        for k, s in enumerate(stages):
            io.write_image(run / f"renders/loop/120/{s}/{v:06d}.rgb.png", (gt // (3 - k)).astype(np.uint8))
    return run


def test_loop_closure_figure(tmp_path):
    run = _loop_run(tmp_path)
    res = figures.make_figure("loop-closure", [run])
    assert res.path == run / "figures" / "loop-closure-120.png" and res.path.stat().st_size > 1000
    p = res.stats["psnr"]
    assert np.mean(p["before"]) < np.mean(p["adjusted"]) < np.mean(p["finetuned"])
    assert res.stats["views"] == ["000030", "000060", "000090"]


def test_loop_closure_absent_stage_and_absent_loop(tmp_path):
    run = _loop_run(tmp_path, stages=("before", "adjusted"))  # e.g. the no-ft ablation
    res = figures.loop_closure_figure(run, tmp_path / "l.png", loop="120")
    assert res.path.stat().st_size > 0
    assert "after fine-tuning: not written" in res.lines
    with pytest.raises(BenchError, match="no such loop event"):
        figures.loop_closure_figure(run, loop="7")
    plain = tmp_path / "plain"
    plain.mkdir()
    with pytest.raises(BenchError, match=r"plain/renders/loop: no loop-closure renders"):
        figures.make_figure("loop-closure", [plain])


def test_cli_one_line_error(tmp_path, capsys):
    from bench.cli import main

    assert main(["figure", "lms-memory", str(tmp_path), str(tmp_path)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "not a run folder" in err  # refused before any file is read
    run = _loop_run(tmp_path)
    assert main(["figure", "loop-closure", str(run), "--out", str(tmp_path / "x.png")]) == 2  # no summary: unfinished
    assert "not a run folder" in capsys.readouterr().err
    from bench import runfolder as rf

    (run / rf.CONFIG).write_text("{}\n")
    rf.write_summary(run, {})  # the record a finished run ends with
    assert main(["figure", "loop-closure", str(run), "--out", str(tmp_path / "x.png")]) == 0
    assert (tmp_path / "x.png").stat().st_size > 0


def _box_ply(path: Path, lo, hi, color=(200, 50, 50)) -> None:
    import open3d as o3d

    m = o3d.geometry.TriangleMesh.create_box(*(np.subtract(hi, lo)))
    m.translate(np.asarray(lo, dtype=np.float64))
    m.paint_uniform_color(np.asarray(color) / 255.0)
    path.parent.mkdir(parents=True, exist_ok=True)
    o3d.io.write_triangle_mesh(str(path), m)


def test_raycast_mesh_sees_a_box_in_front_and_nothing_behind():
    import open3d as o3d

    m = o3d.geometry.TriangleMesh.create_box(1.0, 1.0, 1.0)
    v, f = np.asarray(m.vertices), np.asarray(m.triangles)
    c = np.tile([[1.0, 0.0, 0.0]], (len(v), 1))
    cam = figures._look_at(np.array([0.5, 0.5, -3.0]), np.array([0.5, 0.5, 0.5]), np.array([0.0, -1.0, 0.0]))
    img, frac = figures.raycast_mesh(v, f, c, cam, size=(40, 30), fov_deg=60)
    assert 0.05 < frac < 0.9 and img.shape == (30, 40, 3)
    centre = img[15, 20]
    assert centre[0] > 0.2 and centre[1] == 0 and centre[2] == 0  # red, shaded
    away = figures._look_at(np.array([0.5, 0.5, -3.0]), np.array([0.5, 0.5, -6.0]), np.array([0.0, -1.0, 0.0]))
    _, frac_away = figures.raycast_mesh(v, f, c, away, size=(40, 30))
    assert frac_away == 0.0


def test_mesh_figure_with_reference(tmp_path):
    run = tmp_path / "run"
    _box_ply(run / "mesh.ply", (-1, -1, 0), (1, 1, 1))
    _box_ply(tmp_path / "gt.ply", (-1.5, -1.5, 0), (1.5, 1.5, 1.2), (50, 200, 50))
    io.write_text(run / "gt_mesh.txt", str(tmp_path / "gt.ply") + "\n")
    res = figures.make_figure("mesh", [run])
    assert res.path == run / "figures" / "mesh.png" and res.path.stat().st_size > 1000
    assert res.stats["gt_birds_hit_fraction"] > 0.5 and res.stats["rec_oblique_hit_fraction"] > 0
    (tmp_path / "gt_only").mkdir()
    with pytest.raises(BenchError, match="mesh.ply"):
        figures.make_figure("mesh", [tmp_path / "gt_only"])
    io.write_text(run / "gt_to_est.json", '{"T": [[1, 0], [0, 1]]}')
    with pytest.raises(BenchError, match="gt_to_est.json: not a finite 4x4"):
        figures.make_figure("mesh", [run])


def _curve_run(root: Path, name: str, scene: str, code: str | None, x: float, psnr: float, l1: float) -> Path:
    run = root / name
    m = {"status": "finished", "psnr": psnr, "depth_l1_cm": l1, "map_mb": 4.4, "mapping_s": x * 2}
    if code is not None:
        m.update(curve_code=code, curve_mapping_cpu_s=x)
    io.write_json(run / "metrics.json", m)
    io.write_text(run / "config.yaml", f"name: {scene}\n")
    return run


def test_quality_curve_figure(tmp_path):
    runs = [_curve_run(tmp_path, f"{c[1:]}{i}{s[:3]}", s, c, x, p, 1.0)
            for c, pts in (("/new", [(60.0, 23.0), (20.0, 21.0)]), ("/old", [(50.0, 20.0)]))
            for i, (x, p) in enumerate(pts) for s in ("synthetic/default", "7scenes/redkitchen")]
    res = figures.make_figure("quality-curve", runs, tmp_path / "c.png", labels={"/new": "main"})
    assert res.path.stat().st_size > 1000 and res.stats["x_key"] == "curve_mapping_cpu_s"
    syn_new = [d for d in res.stats["points"] if d["scene"] == "synthetic/default" and d["series"] == "/new"]
    assert [(d["x"], d["psnr"]) for d in syn_new] == [(20.0, 21.0), (60.0, 23.0)]  # sorted by x
    assert any(line.startswith("synthetic/default main: x 20.0 s, PSNR 21.00 dB, depth L1 1.00 cm") for line in res.lines)
    assert any(line.startswith("7scenes/redkitchen old: x 50.0 s") for line in res.lines)


def test_quality_curve_x_falls_back_to_wall_seconds_and_errors_without_any(tmp_path):
    a = _curve_run(tmp_path, "a", "s", "/new", 10.0, 20.0, 1.0)
    b = _curve_run(tmp_path, "b", "s", None, 10.0, 21.0, 1.0)  # no CPU seconds: wall mapping_s for all
    x_key, rows = figures.load_quality_curve([a, b])
    assert x_key == "mapping_s" and sorted(d["x"] for d in rows) == [20.0, 20.0]
    io.write_json(b / "metrics.json", {"status": "finished", "psnr": 1.0})
    with pytest.raises(BenchError, match="not every run has one of curve_mapping_cpu_s"):
        figures.load_quality_curve([a, b])
