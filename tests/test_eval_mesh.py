import numpy as np
import open3d as o3d
import pytest

from bench.eval import mesh as me


def _plane(path, z=0.0, size=1.0, n=20):
    xs = np.linspace(0, size, n + 1)
    X, Y = np.meshgrid(xs, xs)
    V = np.column_stack([X.ravel(), Y.ravel(), np.full(X.size, z)])
    F = []
    for i in range(n):
        for j in range(n):
            a = i * (n + 1) + j
            F += [[a, a + 1, a + n + 1], [a + 1, a + n + 2, a + n + 1]]
    m = o3d.geometry.TriangleMesh(o3d.utility.Vector3dVector(V), o3d.utility.Vector3iVector(np.array(F)))
    o3d.io.write_triangle_mesh(str(path), m)
    return path


def test_identical_meshes_are_near_zero(tmp_path):
    p = _plane(tmp_path / "a.ply")
    r = me.evaluate_mesh(p, p, n_samples=20000)
    assert r.acc_cm < 0.5 and r.comp_cm < 0.5 and r.comp_ratio_pct == pytest.approx(100.0)


def test_shifted_plane_gives_known_accuracy(tmp_path):
    gt = _plane(tmp_path / "gt.ply", z=0.0)
    rec = _plane(tmp_path / "rec.ply", z=0.03)  # 3 cm above
    r = me.evaluate_mesh(rec, gt, n_samples=20000)
    assert r.acc_cm == pytest.approx(3.0, abs=0.1)
    assert r.comp_cm == pytest.approx(3.0, abs=0.1)
    assert r.comp_ratio_pct == pytest.approx(100.0)
    far = _plane(tmp_path / "far.ply", z=0.08)
    assert me.evaluate_mesh(far, gt, n_samples=5000).comp_ratio_pct == pytest.approx(0.0)


def test_deterministic_sampling(tmp_path):
    p = _plane(tmp_path / "a.ply")
    assert np.array_equal(me.sample_mesh_file(p, 1000, 3), me.sample_mesh_file(p, 1000, 3))


def test_frustum_culling():
    pts = np.array([[0, 0, 2.0], [0, 0, -2.0], [50, 0, 2.0]])
    K = np.array([[100, 0, 50], [0, 100, 40], [0, 0, 1.0]])
    keep = me.frustum_mask(pts, [np.eye(4)], K, 100, 80)
    assert keep.tolist() == [True, False, False]
    T = np.eye(4)
    T[:3, :3] = np.diag([-1, 1, -1])  # camera turned around (rotation about y by 180 deg)
    assert me.frustum_mask(pts, [np.eye(4), T], K, 100, 80).tolist() == [True, True, False]


def test_reference_frame_transform_is_applied(tmp_path):
    """A reconstruction in a tracker world 3 cm above the reference frame matches once the
    reference is mapped into that world."""
    gt = _plane(tmp_path / "gt.ply", z=0.0)
    rec = _plane(tmp_path / "rec.ply", z=0.03)
    A = np.eye(4)
    A[2, 3] = 0.03
    r = me.evaluate_mesh(rec, gt, n_samples=20000, gt_to_rec=A)
    assert r.acc_cm < 0.5 and r.comp_cm < 0.5


def test_truncated_ply_is_refused_not_read_as_zero_points(tmp_path):
    """Before: open3d returned the header's vertex count (unread points zero) and no triangles, and the
    point-cloud fallback computed mesh metrics from them; a cut inside the faces gave a partial mesh."""
    from bench.errors import BenchError

    data = _plane(tmp_path / "a.ply").read_bytes()
    assert me.check_ply(tmp_path / "a.ply") == {"vertex": 441, "face": 800}
    for cut, needle in ((len(data) // 4, "truncated PLY"), (len(data) - 5, "only 799 could be read"),
                        (30, "without end_header")):
        (tmp_path / "t.ply").write_bytes(data[:cut])
        with pytest.raises(BenchError, match=needle):
            me.sample_mesh_file(tmp_path / "t.ply", 100)
