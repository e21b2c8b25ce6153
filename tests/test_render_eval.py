"""Loop-closure snapshots: which views, at what size, and the reference images matched to them."""
from pathlib import Path

import numpy as np

from bench import runfolder as rf
from bench.eval.image import read_rgb
from bench.render_eval import LoopSnapshots, downsample_image, loop_views
from ngel.mapping.reports import LoopStage
from ngel.types import Frame, Intrinsics, PoseUpdate, PoseUpdateKind, RenderOutput

K = Intrinsics(80.0, 80.0, 31.5, 23.5, 64, 48)


def test_loop_views_oldest_newest_and_between():
    assert loop_views([5, 1, 3]) == [1, 3, 5]
    assert loop_views(range(0, 100, 4), max_views=3) == [0, 48, 96]
    assert loop_views([7], max_views=3) == [7]


def test_downsample_image_area_mean_and_depth_holes():
    img = np.arange(16, dtype=np.uint8).reshape(4, 4)[..., None].repeat(3, 2)
    small = downsample_image(img, (2, 2))
    assert small.shape == (2, 2, 3) and np.allclose(small[..., 0], [[2.5, 4.5], [10.5, 12.5]])
    depth = np.array([[0, 2, 0, 0], [0, 0, 0, 0], [1, 1, 3, 3], [1, 1, 3, 3]], np.float32)
    assert np.allclose(downsample_image(depth, (2, 2)), [[2, 0], [1, 3]])  # holes left out, none valid -> 0


class _Seq:
    def load(self, i):
        rgb = np.full((48, 64, 3), 10 * i % 256, np.uint8)
        return Frame(i, i * 0.1, rgb, np.full((48, 64), 2.0, np.float32), K, np.eye(4))


class _Mapper:
    def __init__(self):
        self.sizes = []

    def render(self, c2w, Ki):
        self.sizes.append((Ki.width, Ki.height))
        z = np.zeros((Ki.height, Ki.width), np.float32)
        return RenderOutput(z + 2.0, np.zeros((Ki.height, Ki.width, 3), np.float32), z, z)


def test_loop_snapshots_render_few_small_views_with_matching_reference(tmp_path: Path):
    snap, m = LoopSnapshots(tmp_path, _Seq(), scale=0.25, max_views=2), _Mapper()
    up = PoseUpdate(PoseUpdateKind.LOOP, 50, {i: np.eye(4) for i in range(0, 40, 4)})
    for stage in (LoopStage.BEFORE, LoopStage.ADJUSTED, LoopStage.FINETUNED):
        snap(stage, up, m)
    assert m.sizes == [(16, 12)] * 6  # 2 views x 3 stages, each at a quarter of the frame size
    d = tmp_path / rf.RENDERS / rf.LOOP_RENDERS / "000050"
    for sub in ("gt", "before", "adjusted", "finetuned"):
        assert sorted(p.name for p in (d / sub).glob("*.rgb.png")) == ["000000.rgb.png", "000036.rgb.png"]
    gt = read_rgb(d / "gt" / "000036.rgb.png")
    assert gt.shape == (12, 16, 3) and np.allclose(gt, 104 / 255, atol=1 / 255)


def test_select_eval_frames_from_a_first_frame():
    from bench.render_eval import select_eval_frames

    assert select_eval_frames(list(range(100)), 0, 20, 0) == {"every20": [0, 20, 40, 60, 80]}
    assert select_eval_frames(list(range(100)), 0, 20, 0, first=50) == {"every20": [50, 70, 90]}
    sets = select_eval_frames(list(range(100)), 5, 0, 0, first=90)
    assert list(sets) == ["random5"] and all(p >= 90 for p in sets["random5"])


def test_select_eval_frames_random_over_the_whole_sequence_every_k_after_first():
    from bench.render_eval import select_eval_frames

    sets = select_eval_frames(list(range(100)), 30, 20, 0, first=90, random_from_start=True)
    assert sets["every20"] == [90] and len(sets["random30"]) == 30
    assert min(sets["random30"]) < 90  # drawn from the whole sequence, not only after frame 90
    assert sets == select_eval_frames(list(range(100)), 30, 20, 0, first=90, random_from_start=True)  # seeded


class _TrackedSeq(_Seq):
    def __len__(self):
        return 3

    def timestamp(self, i):
        return i * 0.1

    def gt_mesh(self):
        return None


class _MeshlessMapper(_Mapper):
    def extract_mesh(self):
        return None


def test_render_and_save_at_the_estimate_only_without_gt_pose(tmp_path: Path):
    import logging

    from bench.render_eval import render_and_save
    from ngel.config import RunConfig

    for gt_pose, want in ((True, {"est", "gt"}), (False, {"est"})):
        cfg = RunConfig()
        cfg.tracker.kind, cfg.eval.n_random, cfg.eval.every, cfg.eval.gt_pose = "orb", 0, 1, gt_pose
        out, m = tmp_path / str(gt_pose), _MeshlessMapper()
        render_and_save(cfg, _TrackedSeq(), m, out, [0, 1, 2], [(i * 0.1, np.eye(4)) for i in range(3)],
                        logging.getLogger("t"), quiet=True)
        d = out / rf.RENDERS / "every1"
        assert {p.name for p in d.iterdir() if p.is_dir()} == want
        assert len(m.sizes) == 3 * len(want)  # one render per frame and pose source


class _BadSeq(_TrackedSeq):
    def load(self, i):
        if i == 1:
            from bench.loaders.base import BadFrameError

            raise BadFrameError(1, "frame 1: rgb/1.png: truncated or unreadable image")
        return super().load(i)


def test_render_and_save_leaves_out_an_unreadable_view_with_a_warning(tmp_path: Path, caplog):
    """A drawn view whose frame cannot be read (the replay skipped it too) is left out and logged; the
    other views are rendered and ``frames.txt`` lists only them."""
    import logging

    from bench.render_eval import render_and_save
    from ngel.config import RunConfig

    cfg = RunConfig()
    cfg.tracker.kind, cfg.eval.n_random, cfg.eval.every = "orb", 0, 1
    m = _MeshlessMapper()
    with caplog.at_level(logging.WARNING, logger="t"):
        render_and_save(cfg, _BadSeq(), m, tmp_path, [0, 1, 2], [(i * 0.1, np.eye(4)) for i in range(3)],
                        logging.getLogger("t"), quiet=True)
    d = tmp_path / rf.RENDERS / "every1"
    assert (d / rf.FRAMES_TXT).read_text() == "0\n2\n"
    assert sorted(p.name for p in (d / "est").glob("*.rgb.png")) == ["000000.rgb.png", "000002.rgb.png"]
    assert len(m.sizes) == 4  # two views, at the estimate and the reference pose
    assert any("every1 left out: frame 1: rgb/1.png" in r.getMessage() for r in caplog.records)


class _ExposureMapper(_MeshlessMapper):
    def __init__(self):
        super().__init__()
        self.frames = []

    def render(self, c2w, Ki, exposure_frame=None):
        self.frames.append(exposure_frame)
        return super().render(c2w, Ki)


def test_render_and_save_passes_the_view_frame_only_with_eval_exposure_keyframes(tmp_path: Path):
    import logging

    from bench.render_eval import render_and_save
    from ngel.config import RunConfig

    for mode, want in (("canonical", [None] * 3), ("keyframes", [0, 1, 2])):
        cfg = RunConfig()
        cfg.tracker.kind, cfg.eval.n_random, cfg.eval.every, cfg.eval.gt_pose = "orb", 0, 1, False
        cfg.mapper.train.exposure, cfg.eval.exposure = "affine", mode
        m = _ExposureMapper()
        render_and_save(cfg, _TrackedSeq(), m, tmp_path / mode, [0, 1, 2], [(i * 0.1, np.eye(4)) for i in range(3)],
                        logging.getLogger("t"), quiet=True)
        assert m.frames == want
