"""Fake run folders -> evaluate_run -> eval.json -> tables / report."""
import json
from pathlib import Path

import cv2
import numpy as np
import open3d as o3d
import pytest
import yaml
from scipy.spatial.transform import Rotation

from bench import tables
from bench.cli import main as cli_main
from bench.eval.evaluate import evaluate_run
from bench.report import build_report


def _write_tum(path: Path, t, xyz, quat):
    path.write_text("".join(f"{a:.6f} {p[0]:.6f} {p[1]:.6f} {p[2]:.6f} {q[0]:.6f} {q[1]:.6f} {q[2]:.6f} {q[3]:.6f}\n"
                            for a, p, q in zip(t, xyz, quat)))


def make_run(root: Path, name: str, dataset: str = "synthetic", ablations=(), metrics=None, full=True,
             noise_m: float = 0.01) -> Path:
    run = root / name
    run.mkdir(parents=True)
    cfg = {"name": name, "device": "cpu", "dataset": {"kind": dataset, "intrinsics": {"fx": 50.0, "fy": 50.0,
           "cx": 31.5, "cy": 23.5, "width": 64, "height": 48}},
           "tracker": {"kind": "gt"}, "mapper": {"kind": "ngel", "ablations": list(ablations)},
           "eval": {"lpips": False, "mesh_samples": 5000}}
    (run / "config.yaml").write_text(yaml.safe_dump(cfg))
    (run / "metrics.json").write_text(json.dumps(metrics or {"n_frames": 20, "mapping_ms_per_iter": 120.0}))
    if not full:
        return run
    n = 20
    t = np.arange(n) * 0.1
    xyz = np.column_stack([np.linspace(0, 1, n), np.zeros(n), np.zeros(n)])
    q = Rotation.identity(n).as_quat()
    _write_tum(run / "traj_gt.tum", t, xyz, q)
    rng = np.random.default_rng(0)
    _write_tum(run / "traj_est.tum", t, xyz + rng.normal(0, noise_m, xyz.shape), q)
    _write_tum(run / "traj_kf_est.tum", t[::5], xyz[::5], q[::5])
    (run / "latency.csv").write_text("frame,scheduled_s,start_s,end_s,state,keyframe,dropped\n" + "".join(
        f"{i},{i * 0.1:.3f},{i * 0.1:.3f},{i * 0.1 + 0.02:.3f},ok,{int(i % 5 == 0)},0\n" for i in range(n)))
    (run / "latency_kf.csv").write_text(
        "kf_id,arrival_s,tracked_s,integrated_s,iters,loss_first,loss_last,loss_settled_iter\n"
        "0,0.0,0.02,0.3,30,1.0,0.1,20\n5,0.5,0.52,0.9,30,1.0,0.1,20\n10,1.0,1.02,1.6,30,1.0,0.1,20\n15,1.5,1.52,,0,,,\n")
    (run / "memory.csv").write_text("kf_index,map_bytes,n_submaps\n0,1000000,1\n1,2000000,1\n2,3000000,2\n")
    # renders: est = gt + small error, one render hole in depth
    gt_dir = run / "renders" / "gt_frames"
    gt_dir.mkdir(parents=True)
    rgb = (rng.random((48, 64, 3)) * 255).astype(np.uint8)
    depth = np.full((48, 64), 10000, np.uint16)  # 2 m
    for proto, frames in (("random100", [0, 5]), ("every5", [0, 5, 10])):
        (run / "renders" / proto).mkdir(parents=True, exist_ok=True)
        (run / "renders" / proto / "frames.txt").write_text("\n".join(map(str, frames)) + "\n")
        for pose in ("est", "gt"):
            d = run / "renders" / proto / pose
            d.mkdir(parents=True)
            for i in frames:
                cv2.imwrite(str(d / f"{i:06d}.rgb.png"), np.clip(rgb.astype(int) + 10, 0, 255).astype(np.uint8)[..., ::-1])
                cv2.imwrite(str(d / f"{i:06d}.depth.png"), depth + 50)  # +1 cm
                np.save(d / f"{i:06d}.unc.npy", np.zeros((48, 64), np.float32))
                cv2.imwrite(str(gt_dir / f"{i:06d}.rgb.png"), rgb[..., ::-1])
                cv2.imwrite(str(gt_dir / f"{i:06d}.depth.png"), depth)
    # meshes: a plane seen by the cameras (z = 2 m in front of them)
    box = o3d.geometry.TriangleMesh.create_box(1.0, 0.5, 0.001).translate([0.0, -0.25, 2.0])
    o3d.io.write_triangle_mesh(str(run / "gt_mesh.ply"), box)
    o3d.io.write_triangle_mesh(str(run / "mesh.ply"), o3d.geometry.TriangleMesh(box).translate([0, 0, 0.02]))
    return run


def test_evaluate_run_full(tmp_path):
    run = make_run(tmp_path, "synthetic_a")
    ev = evaluate_run(run)
    assert json.loads((run / "eval.json").read_text()) == ev
    assert 0.3 < ev["ate_rmse_cm"] < 2.0 and ev["ate_kf_rmse_cm"] == pytest.approx(0, abs=1e-3)
    assert ev["n_tracked"] == 20
    assert ev["render.random100.est.depth_l1_cm"] == pytest.approx(1.0)
    assert ev["render_headline"] == "random100.est" and ev["psnr"] == ev["render.random100.est.psnr"]
    assert ev["render.every5.gt.n_frames"] == 3
    assert ev["psnr"] == pytest.approx(-10 * np.log10((10 / 255) ** 2), abs=0.3)  # +10 with some clipping
    assert ev["lpips"] is None  # disabled in the config
    assert ev["mesh_acc_cm"] == pytest.approx(2.0, abs=0.3) and ev["mesh_culled"] is True
    assert ev["latency_kf_ms_p50"] == pytest.approx(400.0) and ev["track_ms_p50"] == pytest.approx(20.0)
    assert ev["kf_integrated_before_next"] == pytest.approx(0.5)
    assert ev["map_mb"] == pytest.approx(3.0)


def test_evaluate_run_missing_pieces_are_notes(tmp_path):
    run = make_run(tmp_path, "bare", full=False)
    ev = evaluate_run(run)
    assert "ate_rmse_cm" not in ev and any("traj_gt.tum" in n for n in ev["notes"])
    (run / "traj_gt.tum").write_text("garbage\n")
    ev = evaluate_run(run)
    assert any("ate skipped" in n for n in ev["notes"])


def test_tables_from_fake_runs(tmp_path, capsys):
    runs = tmp_path / "runs"
    make_run(runs, "synthetic_a")
    make_run(runs, "synthetic_b", noise_m=0.02)
    make_run(runs, "synthetic_a_noft", ablations=["no-ft"])
    for r in runs.iterdir():
        evaluate_run(r)
    out = tmp_path / "tables"
    for name in tables.TABLES:
        assert cli_main(["table", name, "--runs", str(runs), "--out", str(out), "--synthetic"]) == 0
        for ext in ("md", "csv", "tex"):
            assert (out / f"{name}.{ext}").is_file()
    capsys.readouterr()
    md = (out / "replica.md").read_text()
    assert "NGEL-SLAM (quoted)" in md and "29.53" in md and "measured, CPU" in md
    assert "synthetic_a" in md and "average of 2" in md
    csv_rows = (out / "replica.csv").read_text().splitlines()
    assert csv_rows[0].startswith("method,kind,")
    assert any(",quoted," in r for r in csv_rows) and any(",measured," in r for r in csv_rows)
    abl = (out / "ablation-ft.md").read_text()
    assert "w/o fine-tuning" in abl and "NGEL-SLAM w/o fine-tuning (quoted)" in abl and "28.39" in abl
    assert "average full (measured, 2 runs)" in abl and "average w/o fine-tuning" not in abl
    rt = (out / "runtime.md").read_text()
    assert "448" in rt and "120.0" in rt
    assert "\\begin{tabular}" in (out / "tum.tex").read_text()


def test_table_without_runs_prints_hint(tmp_path, capsys):
    assert cli_main(["table", "tum", "--runs", str(tmp_path / "none"), "--out", str(tmp_path / "t")]) == 0
    out = capsys.readouterr().out
    assert "--synthetic" in out and "tum" in out
    md = (tmp_path / "t" / "tum.md").read_text()
    assert "NGEL-SLAM (quoted)" in md and "0 measured row(s)" in md


def test_report_is_self_contained(tmp_path):
    run = make_run(tmp_path, "synthetic_a")
    evaluate_run(run)
    page = build_report(run)
    assert page.count("data:image/png;base64,") >= 4  # trajectory, renders, latency, memory
    assert "http://" not in page and "https://" not in page
    assert cli_main(["report", str(run)]) == 0 and (run / "report.html").is_file()


def test_tum_table_from_measured_tum_runs(tmp_path, capsys):
    runs = tmp_path / "runs"
    for name in ("tum/fr1_desk", "tum/fr2_xyz", "tum/fr1_desk_snippet"):
        r = make_run(runs, name.replace("/", "_"), dataset="tum")
        cfg = yaml.safe_load((r / "config.yaml").read_text())
        cfg["name"] = name
        (r / "config.yaml").write_text(yaml.safe_dump(cfg))
        (r / "eval.json").write_text(json.dumps({"ate_rmse_cm": {"tum/fr1_desk": 1.25, "tum/fr2_xyz": 0.75}.get(name, 9.0)}))
    assert cli_main(["table", "tum", "--runs", str(runs), "--out", str(tmp_path / "t")]) == 0
    capsys.readouterr()
    rows = list(__import__("csv").DictReader((tmp_path / "t" / "tum.csv").open()))
    meas = [r for r in rows if r["kind"] == "measured"]
    assert len(meas) == 1 and meas[0]["fr1/desk"] == "1.25" and meas[0]["fr2/xyz"] == "0.75"
    assert meas[0]["fr1/desk_snippet"] == "9.00" and meas[0]["fr3/office"] == ""
    assert meas[0]["avg"] == ""  # fr3/office missing: no average over the three sequences
    assert "CPU" in meas[0]["method"]
    quoted = {r["method"]: r for r in rows if r["kind"] == "quoted"}
    assert quoted["NGEL-SLAM (quoted)"]["fr1/desk"] == "1.50"


def test_tum_scene_key():
    k = tables.tum_scene_key
    assert k("rgbd_dataset_freiburg1_desk") == "fr1/desk" == k("tum/fr1_desk")
    assert k("rgbd_dataset_freiburg3_long_office_household") == "fr3/office"
    assert k("tum/fr1_desk_snippet") == "fr1/desk_snippet"


def test_ablation_table_lists_loop_variants_with_stage_columns(tmp_path, capsys):
    runs = tmp_path / "runs"
    loop = {"n_frames": 20, "loop_closing": [{"stage1_ms": 0.042, "stage2_done_at_keyframe": 13, "stage2_at_end": True}]}
    for name, abl in (("full", []), ("noft", ["no-ft"]), ("noadj", ["no-adjust"]), ("single", ["single-map"])):
        make_run(runs, name, ablations=abl, metrics=dict(loop))
        evaluate_run(runs / name)
    assert cli_main(["table", "ablation-ft", "--runs", str(runs), "--out", str(tmp_path / "t"), "--synthetic"]) == 0
    capsys.readouterr()
    md = (tmp_path / "t" / "ablation-ft.md").read_text()
    lines = [ln for ln in md.splitlines() if "(measured" in ln]
    assert [next(k for k in ("no-ft", "no-adjust", "single-map", "full") if k in ln) for ln in lines] == \
        ["full", "no-ft", "no-adjust", "single-map"]
    assert all("0.042" in ln and "| 13 | after the last frame |" in ln for ln in lines)
    hdr = next(ln for ln in md.splitlines() if ln.startswith("| Method"))
    assert "PSNR @GT pose" in hdr and "Stage 1 [ms]" in hdr


def test_ablation_table_every_k_views_and_no_submap_share_beside_random_headline(tmp_path, capsys):
    runs = tmp_path / "runs"
    run = make_run(runs, "full", metrics={"n_frames": 20})
    for proto, frames in (("random100", [0, 5]), ("every5", [0, 5, 10])):
        for i in frames:  # every5: a quarter of each view without a sub-map; random100: none
            idx = np.full((48, 64), 2, np.uint16)
            idx[:, :16 if proto == "every5" else 0] = 0
            cv2.imwrite(str(run / "renders" / proto / "est" / f"{i:06d}.submap.png"), idx)
    res = evaluate_run(run)
    assert res["render_headline"] == "random100.est" and res["render.every5.est.no_submap_pct"] == pytest.approx(25.0)
    assert cli_main(["table", "ablation-ft", "--runs", str(runs), "--out", str(tmp_path / "t"), "--synthetic"]) == 0
    capsys.readouterr()
    rows = list(__import__("csv").DictReader((tmp_path / "t" / "ablation-ft.csv").open()))
    row = next(r for r in rows if r["kind"] == "measured")
    assert row["no_submap_pct"] == "0.00" and row["everyk_no_submap_pct"] == "25.00"
    assert row["everyk_psnr"] == f"{res['render.every5.est.psnr']:.2f}"
    assert row["everyk_depth_l1_cm"] == f"{res['render.every5.est.depth_l1_cm']:.2f}"


def _compare_run(root: Path, name: str, mapper: dict, metrics: dict, eval_cfg=None) -> Path:
    run = root / name
    run.mkdir(parents=True)
    cfg = {"name": "synthetic/default", "device": "cpu", "dataset": {"kind": "synthetic"}, "tracker": {"kind": "gt"},
           "mapper": mapper, "eval": eval_cfg or {"n_random": 20, "every": 0, "seed": 0, "mesh_samples": 1000, "lpips": True}}
    (run / "config.yaml").write_text(yaml.safe_dump(cfg))
    (run / "metrics.json").write_text(json.dumps({"render_headline": "random20.est", **metrics}))
    return run


def test_compare_table_puts_methods_of_one_scene_side_by_side(tmp_path, capsys):
    runs = tmp_path / "runs"
    _compare_run(runs, "tsdf1", {"kind": "tsdf", "tsdf": {"voxel_size": 0.01, "integrate": "every_frame"}},
                 {"psnr": 20.5, "map_mb": 300.0, "mapping_s": 12.0, "n_processed": 100, "n_frames_mapped": 100})
    _compare_run(runs, "tsdf4", {"kind": "tsdf", "tsdf": {"voxel_size": 0.04, "integrate": "keyframes"}},
                 {"psnr": 18.0, "map_mb": 9.0})
    _compare_run(runs, "oct", {"kind": "octree", "octree": {"voxel_size": 0.04}}, {"psnr": 23.2, "map_mb": 4.4})
    other = _compare_run(tmp_path / "other", "x", {"kind": "my.pkg:Mapper"}, {"psnr": 1.0})
    (other.parent / "x" / "config.yaml").write_text((other / "config.yaml").read_text().replace("synthetic/default", "room0"))
    out = tmp_path / "t"
    assert cli_main(["table", "compare", "--runs", str(runs), str(other), "--out", str(out)]) == 0
    md = (out / "compare-synthetic_default.md").read_text()
    rows = [l for l in md.splitlines() if l.startswith("| ours") or l.startswith("| TSDF")]
    assert [r.split("|")[1].split(",")[0].strip() for r in rows] == [
        "ours: one octree sub-map (4 cm)", "TSDF fusion 4 cm (keyframes)", "TSDF fusion 1 cm (every frame)"]
    assert "| 20.50 |" in rows[2] and "| 300.00 | 12.0 | 100 | 100 |" in rows[2]
    assert "same settings" in md and "random20.est" in md
    assert (out / "compare-room0.md").is_file() and (out / "compare-synthetic_default.tex").is_file()
    csv_rows = (out / "compare-synthetic_default.csv").read_text().splitlines()
    assert csv_rows[0].startswith("method,kind,ate_rmse_cm,depth_l1_cm,psnr") and len(csv_rows) == 4


def test_compare_table_warns_when_rows_were_evaluated_differently(tmp_path):
    from bench.tables import build_compare

    a = _compare_run(tmp_path, "a", {"kind": "octree"}, {"psnr": 1.0})
    b = _compare_run(tmp_path, "b", {"kind": "tsdf"}, {"psnr": 2.0}, eval_cfg={"n_random": 100})
    (t,) = build_compare([a, b, a])  # a folder given twice is one row
    assert len(t.rows) == 2 and any(n.startswith("WARNING: rows were evaluated with different settings") for n in t.notes)


def test_bad_input_compare_table_without_runs(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    for p in (tmp_path / "empty", tmp_path / "missing"):
        assert cli_main(["table", "compare", "--runs", str(p), "--out", str(tmp_path / "t")]) == 2
        err = capsys.readouterr().err.strip()
        assert str(p) in err and "\n" not in err


def test_rows_say_when_views_were_seen_through_the_keyframes_exposure(tmp_path):
    runs = tmp_path / "runs"
    a, b = make_run(runs, "synthetic_a"), make_run(runs, "synthetic_b")
    cfg = yaml.safe_load((b / "config.yaml").read_text())
    cfg["eval"]["exposure"] = "keyframes"
    (b / "config.yaml").write_text(yaml.safe_dump(cfg))
    ra, rb = tables.load_run(a), tables.load_run(b)
    assert ra is not None and rb is not None
    assert "exposure" not in ra.setup and rb.setup.endswith("views seen through the keyframes' exposure")
