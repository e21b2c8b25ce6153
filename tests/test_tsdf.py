"""TSDF fusion mapper: a fronto-parallel plane is reconstructed where it is (render, mesh), memory is
counted per allocated block, keyframe vs every-frame integration through the SLAM facade, pickling."""
import pickle

import numpy as np
import pytest

from ngel.config import ConfigError, TsdfConfig
from ngel.geometry import se3
from ngel.mapping.base import MapperContext, MapperInput
from ngel.mapping.reports import FrameReport
from ngel.mapping.tsdf import TsdfMapper
from ngel.slam import Slam
from ngel.tracking.gt import GTTracker
from ngel.types import Frame, Intrinsics, Keyframe

K = Intrinsics(60.0, 60.0, 39.5, 29.5, 80, 60)
PLANE_Z = 1.5


def _pose(x: float) -> np.ndarray:
    return se3.make(np.eye(3), np.array([x, 0.0, 0.0]))


def _frame(i: int, x: float) -> Frame:
    rgb = np.zeros((60, 80, 3), np.uint8)
    rgb[..., 0] = 200  # a red wall
    return Frame(i, i * 0.1, rgb, np.full((60, 80), PLANE_Z, np.float32), K, _pose(x))


def _mapper(**kw) -> TsdfMapper:
    return TsdfMapper(TsdfConfig(voxel_size=0.02, **kw), MapperContext())


def test_plane_renders_at_its_depth_and_mesh_lies_on_it():
    m = _mapper()
    for i in range(3):
        m.add_frame(_frame(i, 0.02 * i), _pose(0.02 * i))
    r = m.render(_pose(0.01), K)
    hit = r.depth > 0
    assert hit.mean() > 0.9
    assert abs(float(np.median(r.depth[hit])) - PLANE_Z) < 0.01  # half a voxel
    assert abs(float(np.median(r.rgb[hit][:, 0])) - 200 / 255) < 0.02 and float(r.rgb[hit][:, 1].max()) < 0.02
    np.testing.assert_array_equal(r.uncertainty[hit], 0.0)
    mesh = m.extract_mesh()
    assert mesh is not None and len(mesh.faces) > 100
    assert abs(float(np.median(mesh.vertices[:, 2])) - PLANE_Z) < 0.01
    n_blocks = m.stats().n_blocks
    assert n_blocks > 0 and m.memory_bytes() == n_blocks * (8 ** 3 * 20 + 12)


def test_empty_map_renders_nothing_and_has_no_mesh():
    m = _mapper()
    r = m.render(_pose(0.0), K)
    assert not r.depth.any() and np.all(r.uncertainty == 0.25) and m.extract_mesh() is None
    assert m.add_frame(Frame(0, 0.0, np.zeros((60, 80, 3), np.uint8), np.zeros((60, 80), np.float32), K),
                       _pose(0)) == FrameReport(integrated=False, skipped="no valid depth")


@pytest.mark.parametrize("mode,expected", [("every_frame", 6), ("keyframes", 2)])
def test_slam_feeds_every_frame_or_only_keyframes(mode, expected):
    m = _mapper(integrate=mode)
    assert m.inputs is (MapperInput.FRAMES if mode == "every_frame" else MapperInput.KEYFRAMES)
    kinds = []
    slam = Slam(GTTracker(keyframe_every=3), m, on_map_event=lambda ev: kinds.append(ev.kind))
    for i in range(6):
        slam.step(_frame(i, 0.01 * i))
    slam.finish()
    assert m.n_integrated == expected
    assert kinds.count("keyframe") == 2 and kinds.count("frame") == (6 if mode == "every_frame" else 0)
    if mode == "every_frame":  # the frame comes before that step's keyframe
        assert kinds[:2] == ["frame", "keyframe"]


def test_finer_voxels_cost_more_memory():
    mem = []
    for vs in (0.04, 0.02):
        m = TsdfMapper(TsdfConfig(voxel_size=vs, integrate="keyframes"), MapperContext())
        m.add_keyframe(Keyframe(0, _frame(0, 0.0), _pose(0.0)))
        mem.append(m.memory_bytes())
    assert mem[1] > 2 * mem[0]


def test_pickle_round_trip_renders_the_same():
    m = _mapper(integrate="keyframes")
    m.add_keyframe(Keyframe(0, _frame(0, 0.0), _pose(0.0)))
    m2 = pickle.loads(pickle.dumps(m))
    a, b = m.render(_pose(0.01), K), m2.render(_pose(0.01), K)
    np.testing.assert_array_equal(a.depth, b.depth)
    assert m2.n_integrated == 1 and m2.inputs is MapperInput.KEYFRAMES


def test_bad_input_config_values_are_one_line_errors():
    with pytest.raises(ConfigError, match="mapper.tsdf.integrate"):
        _mapper(integrate="sometimes")
    with pytest.raises(ConfigError, match="mapper.tsdf.voxel_size"):
        TsdfMapper(TsdfConfig(voxel_size=0.0))


def test_bad_input_memory_cap_stops_with_the_fix_named():
    from ngel.mapping.manager import MapMemoryError

    m = TsdfMapper(TsdfConfig(voxel_size=0.02), MapperContext(memory_cap_bytes=1000))
    with pytest.raises(MapMemoryError, match="coarser mapper.tsdf.voxel_size"):
        m.add_frame(_frame(0, 0.0), _pose(0.0))
