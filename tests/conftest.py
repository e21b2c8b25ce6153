import pytest
import torch


@pytest.fixture
def one_thread():
    """Run a test with one torch thread (tiny tensors: threading only adds noise), then restore."""
    n = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(n)


def assert_depth_matches_mesh(folder, K, n: int = 50) -> None:
    """The z-depth PNGs of a bench.synth / bench.apartment sequence agree with ray casts into its
    mesh.ply at ``n`` random pixels per frame (to the PNG quantisation)."""
    import cv2
    import numpy as np
    import open3d as o3d

    from bench.synth import REPLICA_DEPTH_SCALE

    mesh = o3d.t.io.read_triangle_mesh(str(folder / "mesh.ply"))
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(mesh)
    poses = np.loadtxt(folder / "traj.txt").reshape(-1, 4, 4)
    rng = np.random.default_rng(0)
    for i, T in enumerate(poses):
        d = cv2.imread(str(folder / f"results/depth{i:06d}.png"), cv2.IMREAD_UNCHANGED).astype(np.float64) / REPLICA_DEPTH_SCALE
        u, v = rng.integers(0, K.width, n), rng.integers(0, K.height, n)
        dirs = np.stack([(u - K.cx) / K.fx, (v - K.cy) / K.fy, np.ones(n)], 1) @ T[:3, :3].T
        unit = dirs / np.linalg.norm(dirs, axis=1, keepdims=True)
        rays = np.concatenate([np.broadcast_to(T[:3, 3], (n, 3)), unit], 1).astype(np.float32)
        dist = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()  # ray length along unit rays
        z = dist * (unit @ T[:3, :3][:, 2])  # -> z-depth (distance along the optical axis)
        np.testing.assert_allclose(d[v, u], z, atol=1.0 / REPLICA_DEPTH_SCALE + 2e-4)
