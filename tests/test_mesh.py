import numpy as np
import pytest
import torch

from ngel.mesh import extract_octree_mesh, merge_meshes, transform_mesh, write_ply
from ngel.octree import Octree
from ngel.types import Mesh


pytestmark = pytest.mark.usefixtures("one_thread")


class AnalyticMap:
    """Stands in for a SubMap: occupancy from an analytic signed distance, octree from surface points."""

    def __init__(self, sdf, surface_pts):
        self.device = torch.device("cpu")
        self.octree = Octree(1.28, 0.04)
        self.octree.insert(surface_pts)
        self.sdf = sdf

    def _occ(self, p):
        return torch.sigmoid(-self.sdf(p) * 200.0)

    def query_voxel_occupancy(self, voxel, u):
        p = self.octree.voxel_min()[voxel][:, None, :] + u * self.octree.voxel_size
        return self._occ(p)

    def query_points(self, p):
        return self._occ(p), torch.full(p.shape, 0.7), torch.ones(p.shape[0], dtype=torch.bool)


def test_sphere_mesh_at_the_right_radius(tmp_path):
    r0 = 0.3
    g = torch.Generator().manual_seed(0)
    d = torch.nn.functional.normalize(torch.randn(20000, 3, generator=g), dim=1)
    m = AnalyticMap(lambda p: p.norm(dim=-1) - r0, d * r0)
    mesh = extract_octree_mesh(m, resolution=4)
    assert mesh.faces.shape[0] > 1000
    rad = np.linalg.norm(mesh.vertices, axis=1)
    assert np.abs(rad - r0).max() < 0.01
    assert np.allclose(mesh.colors, 0.7)
    # closed surface after welding: every edge shared by two faces
    e = np.sort(np.concatenate([mesh.faces[:, [0, 1]], mesh.faces[:, [1, 2]], mesh.faces[:, [2, 0]]]), axis=1)
    _, cnt = np.unique(e, axis=0, return_counts=True)
    assert (cnt == 2).mean() > 0.99
    p = write_ply(tmp_path / "s.ply", mesh)
    assert p.stat().st_size > 1000


def test_plane_mesh_only_inside_occupied_voxels():
    xy = torch.rand(5000, 2) * 0.4 - 0.2
    pts = torch.cat([xy, torch.full((5000, 1), 0.1)], 1)
    m = AnalyticMap(lambda p: p[..., 2] - 0.1, pts)
    mesh = extract_octree_mesh(m, resolution=4)
    assert mesh.faces.shape[0] > 100
    assert np.abs(mesh.vertices[:, 2] - 0.1).max() < 1e-3
    assert np.abs(mesh.vertices[:, :2]).max() < 0.2 + 0.04 + 1e-6
    T = np.eye(4)
    T[:3, 3] = [1, 2, 3]
    moved = transform_mesh(mesh, T)
    assert np.allclose(moved.vertices - mesh.vertices, [1, 2, 3], atol=1e-5)
    both = merge_meshes([mesh, moved])
    assert both.vertices.shape[0] == 2 * mesh.vertices.shape[0]
    assert isinstance(both, Mesh)
