"""Reconstruction accuracy / completion from surface samples (NICE-SLAM convention).

Both meshes are sampled uniformly by area (``n_samples`` points each, default 200k, open3d
``sample_points_uniformly`` with a fixed seed); nearest neighbours use ``scipy.spatial.cKDTree``.

- accuracy [cm]: mean distance from reconstruction samples to the nearest GT sample;
- completion [cm]: mean distance from GT samples to the nearest reconstruction sample;
- completion ratio [%]: share of GT samples whose nearest reconstruction sample is < 5 cm away.

Optional frustum culling keeps only GT samples that project inside at least one camera (given
camera-to-world poses and pinhole intrinsics, in front of the camera, within ``max_depth``), so
never-observed geometry is not charged to completion. No alignment is applied (world frames must agree).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Sequence

import numpy as np

from bench.errors import BenchError
from ngel.geometry.camera import project
from ngel.types import Intrinsics

N_SAMPLES = 200_000
SEED = 0
COMP_THRESH_M = 0.05


@dataclass(frozen=True)
class MeshResult:
    acc_cm: float
    comp_cm: float
    comp_ratio_pct: float
    n_rec: int
    n_gt: int
    culled: bool

    def as_dict(self) -> dict:
        return asdict(self)


def accuracy_completion(rec_pts: np.ndarray, gt_pts: np.ndarray, thresh_m: float = COMP_THRESH_M,
                        culled: bool = False) -> MeshResult:
    """Pure numpy/scipy core on (N, 3) point sets in metres."""
    from scipy.spatial import cKDTree

    rec = np.asarray(rec_pts, dtype=np.float64).reshape(-1, 3)
    gt = np.asarray(gt_pts, dtype=np.float64).reshape(-1, 3)
    if len(rec) == 0 or len(gt) == 0:
        raise BenchError(f"mesh metrics need points on both surfaces (rec {len(rec)}, gt {len(gt)})")
    # balanced_tree=False: with the default median-split build, nearest-neighbour queries far from a
    # partial reconstruction are ~100x slower (measured: 123 s for 200k completion queries against
    # 1.2 s for both directions here); the sliding-midpoint tree gives the same exact distances.
    tree = lambda p: cKDTree(p, balanced_tree=False, compact_nodes=False)  # noqa: E731
    d_acc, _ = tree(gt).query(rec, k=1, workers=1)
    d_comp, _ = tree(rec).query(gt, k=1, workers=1)
    return MeshResult(acc_cm=float(np.mean(d_acc) * 100), comp_cm=float(np.mean(d_comp) * 100),
                      comp_ratio_pct=float(np.mean(d_comp < thresh_m) * 100), n_rec=len(rec), n_gt=len(gt),
                      culled=culled)


def frustum_mask(points: np.ndarray, poses_c2w: Sequence[np.ndarray], K: np.ndarray, width: int, height: int,
                 max_depth: float = 10.0, min_depth: float = 0.01) -> np.ndarray:
    """Boolean mask of points visible (inside the image, ``min_depth < z < max_depth``) in >= 1 camera.

    Cameras use OpenCV axes (x right, y down, z forward); poses are camera-to-world 4x4.
    """
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    K = np.asarray(K, dtype=np.float64)
    cam = Intrinsics(K[0, 0], K[1, 1], K[0, 2], K[1, 2], width, height)
    seen = np.zeros(len(pts), dtype=bool)
    for T in poses_c2w:
        T = np.asarray(T, dtype=np.float64)
        R, t = T[:3, :3], T[:3, 3]
        pc = (pts - t) @ R  # world -> camera: R^T (p - t)
        z = pc[:, 2]
        ok = (z > min_depth) & (z < max_depth)
        zz = np.where(ok, z, 1.0)
        u, v = project(cam, pc, zz)
        ok &= (u >= -0.5) & (u < width - 0.5) & (v >= -0.5) & (v < height - 0.5)
        seen |= ok
    return seen


_PLY_SIZES = {"char": 1, "uchar": 1, "int8": 1, "uint8": 1, "short": 2, "ushort": 2, "int16": 2, "uint16": 2,
              "int": 4, "uint": 4, "int32": 4, "uint32": 4, "float": 4, "float32": 4, "double": 8, "float64": 8}


def check_ply(path: str | Path) -> dict[str, int]:
    """The element counts a PLY header declares (``{"vertex": N, "face": M}``; {} for a file that is not
    a PLY: open3d reads other formats). BenchError naming the file when the header is malformed or a
    binary body is shorter than its header promises (a truncated file: open3d then returns the declared
    number of points, the unread ones zero, and no triangles)."""
    path = Path(path)
    with open(path, "rb") as f:
        if f.read(4) != b"ply\n":
            return {}
        head = f.read(65536)
    end = head.find(b"end_header\n")
    if end < 0:
        raise BenchError(f"{path}: PLY header without end_header (truncated or not a PLY)")
    fmt, counts, elem = "", {}, None
    least: int | None = 0
    try:
        for line in head[:end].decode("ascii").splitlines():
            w = line.split()
            if not w or w[0] in ("comment", "obj_info"):
                continue
            if w[0] == "format":
                fmt = w[1]
            elif w[0] == "element":
                elem = w[1]
                counts[elem] = int(w[2])
            elif w[0] == "property" and elem is not None and least is not None:  # a list holds at least its count
                size = _PLY_SIZES.get(w[2] if w[1] == "list" else w[1])
                least = None if size is None else least + counts[elem] * size  # a type open3d may know: no check
    except (UnicodeDecodeError, ValueError, IndexError, KeyError):
        raise BenchError(f"{path}: malformed PLY header") from None
    body = path.stat().st_size - 4 - end - len(b"end_header\n")
    if fmt.startswith("binary") and least is not None and body < least:
        shown = ", ".join(f"{n} {k}" for k, n in counts.items())
        raise BenchError(f"{path}: truncated PLY ({body} bytes after the header, its {shown} need at least {least})")
    return counts


def read_triangle_mesh(path: str | Path):
    """open3d ``TriangleMesh`` of the file at ``path``, after :func:`check_ply`; BenchError naming the file
    when fewer faces could be read than its PLY header declares (open3d keeps what it read before failing)."""
    import open3d as o3d

    declared = check_ply(path).get("face", 0)
    mesh = o3d.io.read_triangle_mesh(str(path))
    if len(mesh.triangles) < declared:
        raise BenchError(f"{path}: PLY declares {declared} faces, only {len(mesh.triangles)} could be read "
                         "(truncated or corrupt)")
    return mesh


def sample_mesh_file(path: str | Path, n: int = N_SAMPLES, seed: int = SEED) -> np.ndarray:
    """(n, 3) uniform surface samples of a triangle mesh file; a point-cloud PLY is subsampled instead."""
    import open3d as o3d

    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such mesh")
    mesh = read_triangle_mesh(path)
    if len(mesh.triangles) > 0:
        o3d.utility.random.seed(int(seed))
        return np.asarray(mesh.sample_points_uniformly(number_of_points=int(n)).points, dtype=np.float64)
    pts = np.asarray(o3d.io.read_point_cloud(str(path)).points, dtype=np.float64)
    if len(pts) == 0:
        raise BenchError(f"{path}: mesh has no triangles and no points")
    if len(pts) > n:
        pts = pts[np.random.default_rng(seed).choice(len(pts), size=n, replace=False)]
    return pts


def evaluate_mesh(rec_path: str | Path, gt_path: str | Path, n_samples: int = N_SAMPLES, seed: int = SEED,
                  poses_c2w: Sequence[np.ndarray] | None = None, K: np.ndarray | None = None,
                  width: int | None = None, height: int | None = None, max_depth: float = 10.0,
                  thresh_m: float = COMP_THRESH_M, gt_to_rec: np.ndarray | None = None) -> MeshResult:
    """Accuracy / completion of mesh file ``rec_path`` against ``gt_path`` (optional GT frustum culling
    with reference camera-to-world ``poses_c2w``). ``gt_to_rec`` (4x4) maps the reference frame into the
    reconstruction's world frame (applied to the GT samples and the culling poses)."""
    rec = sample_mesh_file(rec_path, n_samples, seed)
    gt = sample_mesh_file(gt_path, n_samples, seed + 1)
    if gt_to_rec is not None:
        A = np.asarray(gt_to_rec, dtype=np.float64)
        gt = gt @ A[:3, :3].T + A[:3, 3]
        if poses_c2w is not None:
            poses_c2w = [A @ np.asarray(T, dtype=np.float64) for T in poses_c2w]
    culled = False
    if poses_c2w is not None and K is not None and width and height:
        keep = frustum_mask(gt, poses_c2w, K, int(width), int(height), max_depth=max_depth)
        if not keep.any():
            raise BenchError("frustum culling removed every GT point (poses/intrinsics do not see the GT mesh)")
        gt, culled = gt[keep], True
    return accuracy_completion(rec, gt, thresh_m=thresh_m, culled=culled)
