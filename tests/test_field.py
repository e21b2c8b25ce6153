"""Field queries: point queries use the voxel a point lies on (faces included), agree with the
per-voxel query, and occupied_fraction reads world points through the anchor."""
import numpy as np
import pytest
import torch

from ngel.mapping import field
from tests.planes import PLANE_Z, make_submap, pose

pytestmark = pytest.mark.usefixtures("one_thread")


def test_point_queries_and_faces():
    sm = make_submap()
    vmin = sm.octree.voxel_min()[:3]
    centre = vmin + 0.5 * sm.octree.voxel_size
    occ, rgb, found = field.query_points(sm, centre)
    assert found.all() and occ.shape == (3,) and rgb.shape == (3, 3)
    occ_v, rgb_v = field.query_voxel_points(sm, torch.arange(3), torch.full((3, 1, 3), 0.5))
    assert torch.allclose(occ, occ_v[:, 0]) and torch.allclose(rgb, rgb_v[:, 0])
    u = torch.rand(3, 5, 3, generator=torch.Generator().manual_seed(0))
    occ_only = field.query_voxel_occupancy(sm, torch.arange(3), u)
    assert occ_only.shape == (3, 5) and not occ_only.requires_grad
    assert torch.equal(occ_only, field.query_voxel_points(sm, torch.arange(3), u)[0])  # the same, to the bit
    face = vmin + torch.tensor([sm.octree.voxel_size, 0.5 * sm.octree.voxel_size, 0.5 * sm.octree.voxel_size])
    assert field.query_points(sm, face)[2].all()  # on the far face: found through the neighbour shift
    _, _, none = field.query_points(sm, torch.tensor([[0.0, 0.0, -1.0]]))
    assert not none.any()


def test_occupied_fraction_follows_the_anchor():
    sm = make_submap()
    pts = np.array([[0.0, 0.0, PLANE_Z], [0.0, 0.0, 0.5]])
    assert field.occupied_fraction(sm, pts) == 0.5 and field.occupied_fraction(sm, np.zeros((0, 3))) == 0.0
    T = pose(1.0, 0.0, 0.4)
    sm.pose = T
    assert field.occupied_fraction(sm, pts @ T[:3, :3].T + T[:3, 3]) == 0.5
