"""Dataset loaders: every layout parses its fixture; bad inputs give exact one-line errors."""
from __future__ import annotations

import shutil
from pathlib import Path

import cv2
import numpy as np
import pytest

from bench.loaders import DataError, detect_kind, iter_frames, open_sequence
from bench.loaders.base import BadFrameError
from bench.loaders.common import read_depth
from bench.loaders.fixtures import renderer, write_all, write_synthetic
from bench.loaders.tum import associate
from ngel.config import DatasetConfig, IntrinsicsConfig

SHARED = Path(__file__).resolve().parents[2] / "shared" / "data"


@pytest.fixture(scope="module")
def fixtures(tmp_path_factory):
    return write_all(tmp_path_factory.mktemp("layouts"))


@pytest.fixture(scope="module")
def synth_base(tmp_path_factory):
    return write_synthetic(tmp_path_factory.mktemp("synth_base"), frames=5, size=(64, 48), name="seq")


@pytest.fixture
def synth_copy(synth_base, tmp_path):
    """A private copy of the 5-frame 64x48 synthetic sequence to break."""
    dst = tmp_path / "seq"
    shutil.copytree(synth_base.path, dst)
    return dst


def _open(kind: str, path: Path, **kw) -> object:
    return open_sequence(DatasetConfig(kind=kind, path=str(path), **kw))


# ----------------------------------------------------------------------------- layouts

@pytest.mark.parametrize("kind", ["replica", "synthetic", "scannet", "tum", "apartment", "7scenes"])
def test_layout_parses_fixture(fixtures, kind):
    fx = fixtures[kind]
    assert detect_kind(fx.path) == kind
    seq = _open(kind, fx.path)
    assert len(seq) == len(fx.poses)
    assert seq.intrinsics == fx.intrinsics
    log: list[str] = []
    frames = list(iter_frames(seq, log=log.append))
    assert [f.index for f in frames] == list(range(len(fx.poses)))
    e = 10 if kind == "scannet" else 0
    for f, T, d, t in zip(frames, fx.poses, fx.depth, fx.timestamps):
        assert f.rgb.dtype == np.uint8 and f.rgb.shape == (fx.intrinsics.height, fx.intrinsics.width, 3)
        assert f.depth.dtype == np.float32 and f.depth.shape == (fx.intrinsics.height, fx.intrinsics.width)
        assert f.timestamp == pytest.approx(t, abs=1e-6)
        if kind == "tum":  # undistorted: compared in test_tum_undistortion
            assert 0.5 < np.median(f.depth[f.depth > 0]) < 3.0
        else:
            ref = d[e:d.shape[0] - e, e:d.shape[1] - e]
            np.testing.assert_allclose(f.depth, ref, atol=1e-6)  # metres, layout scale applied
        if T is None:
            assert f.gt_pose is None
        else:
            np.testing.assert_allclose(f.gt_pose, T, atol=2e-6)
    assert all("skipping" not in m for m in log)


def test_depth_units_are_metres(fixtures):
    # the same pose rendered into layouts with depth scales 6553.5 / 1000 / 1000: the depth along
    # the optical axis (at the principal point) agrees in metres
    meds = {}
    for kind in ("replica", "apartment", "7scenes", "scannet"):
        f = _open(kind, fixtures[kind].path).load(0)
        u, v = int(round(f.intrinsics.cx)), int(round(f.intrinsics.cy))
        meds[kind] = float(np.median(f.depth[v - 1:v + 2, u - 1:u + 2]))
    assert max(meds.values()) - min(meds.values()) < 0.03, meds
    assert 0.5 < meds["replica"] < 3.0


def test_replica_mesh_next_to_scene(fixtures):
    seq = _open("replica", fixtures["replica"].path)
    assert seq.gt_mesh() == fixtures["replica"].path.parent / "room0_mesh.ply"
    assert _open("synthetic", fixtures["synthetic"].path).gt_mesh().name == "mesh.ply"


def test_scannet_inf_pose_is_none_not_error(fixtures):
    seq = _open("scannet", fixtures["scannet"].path)
    assert seq.load(1).gt_pose is None and seq.load(0).gt_pose is not None
    assert seq.warnings == []
    assert seq.load(0).rgb.shape == (460, 620, 3)  # 1296x968 colour resized to 640x480, 10 px cropped


def test_scannet_without_frames_folder(fixtures, tmp_path):
    dst = tmp_path / "scene"
    shutil.copytree(fixtures["scannet"].path / "frames", dst)
    assert detect_kind(dst) == "scannet"
    assert len(_open("scannet", dst)) == 3


def test_tum_association_rule():
    # greedy on sorted |dt|: colour 0.010 takes depth 0.012 (dt 0.002); colour 0.000 is left unmatched
    assert associate(np.array([0.0, 0.010]), np.array([0.012])) == {1: 0}
    # |dt| must be strictly below 0.02 s
    assert associate(np.array([0.0, 1.0]), np.array([0.0199, 1.02])) == {0: 0}
    # one-to-one
    assert associate(np.array([0.0, 0.001, 0.002]), np.array([0.001])) == {1: 0}


def test_tum_fixture_association_and_missing_gt(fixtures):
    fx = fixtures["tum"]
    seq = _open("tum", fx.path)
    assert len(seq) == fx.notes["n_color"] - 1  # the colour frame without depth is not a frame
    assert seq.load(3).gt_pose is None  # ground truth has a gap around it
    assert seq.warnings == [
        f"{fx.path}/rgb.txt: 1 colour frame(s) have no depth within 0.02 s and are skipped",
        "frame 3 (rgb.txt line 8, t=1305031453.142000): no ground truth within 0.02 s",
    ]
    log: list[str] = []
    list(iter_frames(seq, log=log.append))
    assert log == ["frame 3 (rgb.txt line 8, t=1305031453.142000): no ground truth within 0.02 s"]


def test_tum_undistortion(fixtures):
    fx = fixtures["tum"]
    raw_K = fx.notes["raw_intrinsics"]
    assert raw_K.distortion and fx.intrinsics.distortion == ()
    seq = _open("tum", fx.path)
    f = seq.load(0)
    _, ideal = renderer().render(fx.intrinsics, fx.poses[0])  # pinhole render, no distortion
    raw = fx.depth[0]
    sl = (slice(100, 380), slice(120, 520))
    both = (f.depth[sl] > 0) & (ideal[sl] > 0)
    err_und = np.abs(f.depth[sl] - ideal[sl])[both]
    err_raw = np.abs(raw[sl] - ideal[sl])[both]
    assert np.median(err_und) < 0.005
    assert np.median(err_raw) > 3 * np.median(err_und)
    # nearest-neighbour remap: every undistorted depth value exists in the raw image (no blending)
    assert np.isin(np.unique(f.depth[f.depth > 0]), np.unique(raw)).all()


def test_seven_scenes_invalid_depth_and_orthonormalisation(fixtures, tmp_path):
    dst = tmp_path / "seq"
    shutil.copytree(fixtures["7scenes"].path, dst)
    T = np.loadtxt(dst / "frame-000000.pose.txt")
    T[:3, :3] *= 1.0002  # like the real data: orthonormal to ~2e-4
    np.savetxt(dst / "frame-000000.pose.txt", T)
    seq = _open("7scenes", dst)
    f = seq.load(0)
    assert (f.depth[:8, :8] == 0).all()  # 65535 -> invalid
    R = f.gt_pose[:3, :3]
    np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    np.testing.assert_allclose(f.gt_pose[:3, 3], T[:3, 3])


def test_crop_and_resize(synth_base):
    seq = _open("synthetic", synth_base.path, crop_edge=2, resize_width=30)
    K0 = synth_base.intrinsics
    f = seq.load(0)
    assert f.depth.shape == (22, 30) and f.rgb.shape == (22, 30, 3)  # 60x44 after the crop
    assert seq.intrinsics.width == 30 and seq.intrinsics.height == 22
    assert seq.intrinsics.fx == pytest.approx(K0.fx * 30 / 60)
    assert seq.intrinsics.cx == pytest.approx((K0.cx - 2 + 0.5) * 30 / 60 - 0.5)


def test_iter_frames_start_stride_frames(synth_base):
    seq = _open("synthetic", synth_base.path)
    assert [f.index for f in iter_frames(seq, start=1, frames=2, stride=2)] == [1, 3]


def test_config_intrinsics_and_depth_scale_override(synth_base):
    K = synth_base.intrinsics
    ic = IntrinsicsConfig(fx=50.0, fy=51.0, cx=K.cx, cy=K.cy, width=64, height=48)
    seq = _open("synthetic", synth_base.path, intrinsics=ic, depth_scale=6553.5 / 2)
    assert (seq.intrinsics.fx, seq.intrinsics.fy) == (50.0, 51.0)
    np.testing.assert_allclose(seq.load(0).depth, 2 * synth_base.depth[0], rtol=1e-6)


# ----------------------------------------------------------------------------- bad inputs

def test_bad_input_missing_colour_file(synth_copy):
    (synth_copy / "results" / "frame000002.jpg").unlink()
    seq = _open("synthetic", synth_copy)
    with pytest.raises(BadFrameError) as e:
        seq.load(2)
    assert str(e.value) == "frame 2: missing colour file results/frame000002.jpg" and e.value.index == 2
    log: list[str] = []
    assert [f.index for f in iter_frames(seq, log=log.append)] == [0, 1, 3, 4]
    assert log == ["skipping bad frame: frame 2: missing colour file results/frame000002.jpg"]
    with pytest.raises(BadFrameError, match="^frame 2: missing colour file"):
        list(iter_frames(seq, on_bad_frame="error"))


def test_bad_input_missing_depth_file(synth_copy):
    (synth_copy / "results" / "depth000001.png").unlink()
    with pytest.raises(BadFrameError) as e:
        _open("synthetic", synth_copy).load(1)
    assert str(e.value) == "frame 1: missing depth file results/depth000001.png"


def test_bad_input_truncated_image(synth_copy):
    for name, i in (("frame000001.jpg", 1), ("depth000003.png", 3)):
        p = synth_copy / "results" / name
        data = p.read_bytes()
        p.write_bytes(data[: len(data) // 2])
    seq = _open("synthetic", synth_copy)
    with pytest.raises(BadFrameError) as e:
        seq.load(1)
    assert str(e.value) == "frame 1: results/frame000001.jpg: truncated or unreadable image"
    with pytest.raises(BadFrameError) as e:
        seq.load(3)
    assert str(e.value) == "frame 3: results/depth000003.png: truncated or unreadable image"


def test_bad_input_size_mismatch(synth_copy):
    cv2.imwrite(str(synth_copy / "results" / "frame000003.jpg"), np.full((24, 32, 3), 128, np.uint8))
    with pytest.raises(BadFrameError) as e:
        _open("synthetic", synth_copy).load(3)
    assert str(e.value) == ("frame 3: size mismatch: colour results/frame000003.jpg is 32x24, "
                            "depth results/depth000003.png is 64x48")
    cv2.imwrite(str(synth_copy / "results" / "depth000004.png"), np.full((24, 32), 1000, np.uint16))
    with pytest.raises(BadFrameError) as e:
        _open("synthetic", synth_copy).load(4)
    assert str(e.value) == "frame 4: size mismatch: depth results/depth000004.png is 32x24, intrinsics are for 64x48"


def test_bad_input_depth_all_zero(synth_copy):
    cv2.imwrite(str(synth_copy / "results" / "depth000000.png"), np.zeros((48, 64), np.uint16))
    with pytest.raises(BadFrameError) as e:
        _open("synthetic", synth_copy).load(0)
    assert str(e.value) == "frame 0: results/depth000000.png: depth all zero (no valid pixels)"


def test_bad_input_8bit_depth_png(synth_copy):
    cv2.imwrite(str(synth_copy / "results" / "depth000000.png"), np.full((48, 64), 200, np.uint8))
    with pytest.raises(BadFrameError) as e:
        _open("synthetic", synth_copy).load(0)
    assert str(e.value) == "frame 0: results/depth000000.png: 8-bit depth PNG, expected 16-bit"


def test_bad_input_nan_float_depth(tmp_path):
    d = np.ones((4, 5), np.float32)
    d[1, 2] = np.nan
    d[0, 0] = np.inf
    cv2.imwrite(str(tmp_path / "d.tiff"), d)
    with pytest.raises(BadFrameError) as e:
        read_depth(tmp_path / "d.tiff", 7, tmp_path, 1.0)
    assert str(e.value) == "frame 7: d.tiff: depth has 2 NaN/inf values"


def _edit_traj(path: Path, line: int, fn) -> None:
    rows = (path / "traj.txt").read_text().splitlines()
    T = np.array([float(x) for x in rows[line].split()]).reshape(4, 4)
    rows[line] = " ".join(repr(float(x)) for x in fn(T).reshape(-1))
    (path / "traj.txt").write_text("\n".join(rows) + "\n")


def test_bad_input_nan_pose(synth_copy):
    def nan(T):
        T[0, 3] = np.nan
        return T
    _edit_traj(synth_copy, 1, nan)
    seq = _open("synthetic", synth_copy)
    msg = "frame 1 (traj.txt line 2): pose has NaN/inf values; ground truth unavailable for this frame"
    assert seq.warnings == [msg]
    log: list[str] = []
    frames = list(iter_frames(seq, log=log.append))
    assert frames[1].gt_pose is None and frames[0].gt_pose is not None and log == [msg]


def test_bad_input_non_orthonormal_rotation(synth_copy):
    def scale(T):
        T[:3, :3] *= 1.1
        return T
    _edit_traj(synth_copy, 2, scale)
    seq = _open("synthetic", synth_copy)
    assert seq.load(2).gt_pose is None
    assert seq.warnings == ["frame 2 (traj.txt line 3): rotation is not orthonormal (max |R R^T - I| = 0.21, "
                            "det 1.331); ground truth unavailable for this frame"]


def test_bad_input_missing_pose_line(synth_copy):
    rows = (synth_copy / "traj.txt").read_text().splitlines()
    (synth_copy / "traj.txt").write_text("\n".join(rows[:4]) + "\n")
    with pytest.raises(DataError) as e:
        _open("synthetic", synth_copy)
    assert str(e.value) == f"{synth_copy}/traj.txt: has 4 poses but results/ has 5 frames (missing pose line 5)"


def _tum_lists(path: Path, stamps: list[str]) -> None:
    path.mkdir(parents=True)
    (path / "rgb.txt").write_text("# color images\n" + "".join(f"{t} rgb/{t}.png\n" for t in stamps))
    (path / "depth.txt").write_text("# depth maps\n" + "".join(f"{t} depth/{t}.png\n" for t in stamps))


def test_bad_input_tum_duplicated_timestamp(tmp_path):
    p = tmp_path / "rgbd_dataset_freiburg1_desk"
    _tum_lists(p, ["1.000000", "1.033000", "1.033000"])
    with pytest.raises(DataError) as e:
        _open("tum", p)
    assert str(e.value) == f"{p}/rgb.txt line 4: duplicated timestamp 1.033000 (same as line 3)"


def test_bad_input_tum_non_monotonic_timestamp(tmp_path):
    p = tmp_path / "rgbd_dataset_freiburg1_desk"
    _tum_lists(p, ["1.000000", "1.066000", "1.033000"])
    with pytest.raises(DataError) as e:
        _open("tum", p)
    assert str(e.value) == (f"{p}/rgb.txt line 4: timestamp 1.033000 is earlier than line 3 (1.066000); "
                            "timestamps must increase")


def test_bad_input_empty_sequence(tmp_path):
    p = tmp_path / "room0"
    (p / "results").mkdir(parents=True)
    (p / "traj.txt").write_text("")
    with pytest.raises(DataError) as e:
        _open("replica", p)
    assert str(e.value) == f"{p}: empty sequence (no results/frame*.jpg or results/depth*.png)"
    q = tmp_path / "rgbd_dataset_freiburg3_x"
    _tum_lists(q, [])
    with pytest.raises(DataError) as e:
        _open("tum", q)
    assert str(e.value) == f"{q}/rgb.txt: empty sequence (no entries)"


def test_bad_input_fewer_frames_than_requested(synth_base):
    seq = _open("synthetic", synth_base.path)
    with pytest.raises(DataError) as e:
        list(iter_frames(seq, frames=10))
    assert str(e.value) == f"{synth_base.path}: 10 frames requested but only 5 available (the sequence has 5 frames)"
    with pytest.raises(DataError) as e:
        list(iter_frames(seq, start=1, frames=3, stride=2))
    assert str(e.value) == (f"{synth_base.path}: 3 frames requested but only 2 available from frame 1 with "
                            "stride 2 (the sequence has 5 frames)")


def test_bad_input_wrong_dataset_kind(fixtures):
    p = fixtures["7scenes"].path
    with pytest.raises(DataError) as e:
        _open("tum", p)
    assert str(e.value) == (f"{p}: wrong dataset kind: expected a tum folder but it looks like 7scenes "
                            "(set dataset.kind: 7scenes)")
    p = fixtures["tum"].path
    with pytest.raises(DataError) as e:
        _open("scannet", p)
    assert str(e.value).endswith("expected a scannet folder but it looks like tum (set dataset.kind: tum)")


def test_bad_input_intrinsics_inconsistent_with_image_size(synth_base):
    p = synth_base.path
    with pytest.raises(DataError) as e:  # Replica defaults are for 1200x680
        _open("replica", p)
    assert str(e.value) == (f"{p}: intrinsics are for 1200x680 images but results/depth000000.png is 64x48; "
                            "set dataset.intrinsics for this size")
    ic = IntrinsicsConfig(fx=50.0, fy=50.0, cx=100.0, cy=23.5)  # size from the layout, cx outside the image
    with pytest.raises(DataError) as e:
        _open("synthetic", p, intrinsics=IntrinsicsConfig(fx=50.0, fy=50.0, cx=100.0, cy=23.5, width=64, height=48))
    assert str(e.value) == (f"{p}: principal point (100.0, 23.5) lies outside the 64x48 image; "
                            "intrinsics inconsistent with image size")
    del ic


def test_bad_input_cli_one_line(tmp_path, capsys):
    from bench.cli import main

    (tmp_path / "results").mkdir()
    (tmp_path / "traj.txt").write_text("")
    assert main(["data", "check", "--dataset", "replica", "--path", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert err == f"bench data: error: {tmp_path}: empty sequence (no results/frame*.jpg or results/depth*.png)\n"


def test_data_check_json(fixtures, capsys):
    import json

    from bench.cli import main

    assert main(["data", "check", "--path", str(fixtures["tum"].path)]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["kind"] == "tum" and out["frames"] == 5 and out["gt_poses"] == 4
    assert out["image_size"] == [640, 480] and out["raw_distortion"][0] == pytest.approx(0.2624)
    assert 0.5 < out["depth_min_m"] < out["depth_max_m"] < 4.0 and 0.9 < out["depth_valid_fraction"] <= 1.0
    assert out["n_missing_files"] == 0 and out["missing_files"] == []


def test_data_check_names_every_missing_file_not_only_sampled_ones(fixtures, tmp_path, capsys):
    import json
    import shutil

    from bench.cli import main

    d = tmp_path / fixtures["tum"].path.name
    shutil.copytree(fixtures["tum"].path, d)
    depth = sorted((d / "depth").iterdir())
    depth[1].unlink()
    assert main(["data", "check", "--path", str(d), "--samples", "1"]) == 0  # frame 1 is not among the sampled
    out = json.loads(capsys.readouterr().out)
    assert out["bad_sampled_frames"] == [] and out["n_missing_files"] == 1
    assert out["missing_files"] == [f"frame 1: depth/{depth[1].name}: missing"]


# ----------------------------------------------------------------------------- shared real data

@pytest.mark.shared_data
def test_shared_seven_scenes_redkitchen():
    p = SHARED / "7scenes-redkitchen"
    if not p.is_dir():
        pytest.skip(f"{p} absent")
    seq = _open("7scenes", p)
    assert len(seq) == 300 and seq.gt_count() == 300 and seq.warnings == []
    assert seq.intrinsics.fx == 585.0 and seq.intrinsics.cx == 320.0
    lo, hi = np.inf, 0.0
    for i in (0, 150, 299):
        f = seq.load(i)
        v = f.depth[f.depth > 0]
        lo, hi = min(lo, v.min()), max(hi, v.max())
        R = f.gt_pose[:3, :3]
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-12)
    assert 0.8 <= lo and hi <= 3.61


@pytest.mark.shared_data
@pytest.mark.parametrize("name,n", [("rgbd_dataset_freiburg1_desk_snippet", 9), ("rgbd_dataset_freiburg1_xyz_snippet", 9)])
def test_shared_tum_snippets(name, n):
    p = SHARED / "tum" / name
    if not p.is_dir():
        pytest.skip(f"{p} absent")
    seq = _open("tum", p)
    assert len(seq) == n and seq.gt_count() == n
    assert seq.intrinsics.fx == 517.3 and seq.intrinsics.distortion == ()
    # recomputed association equals the shipped associate.txt
    pairs = [ln.split() for ln in (p / "associate.txt").read_text().splitlines() if ln.strip()]
    assert [float(a[0]) for a in pairs] == [seq.timestamp(i) for i in range(n)]
    assert [str(p / a[3]) for a in pairs] == [str(seq.frames[i].depth) for i in range(n)]
    f = seq.load(0)
    v = f.depth[f.depth > 0]
    assert 0.7 < v.min() and v.max() < 3.8 and f.gt_pose is not None
