"""Meshes from octree sub-maps: marching cubes at o = 0.5 evaluated only inside occupied voxels.

The finest voxels are grouped into blocks of ``2**block_shift`` voxels per edge; each block gets a
small dense lattice (``resolution`` cells per voxel edge) whose points inside occupied voxels
are evaluated; cubes outside occupied voxels are masked out (skimage 0.26's ``mask`` is read at
a cube's maximum corner, i.e. ``mask[i, j, k]`` enables the cube ``[i-1, i] x [j-1, j] x [k-1, k]``;
tests/test_mesh.py checks this). Blocks share their boundary lattice planes, so no cube is meshed twice;
:func:`merge_meshes` welds duplicated boundary vertices. No dense grid over the scene is built.
Several sub-maps: :func:`merge_submap_meshes` places each sub-map's mesh by its pose and keeps
each region from the sub-map anchored closest to it.
"""
from __future__ import annotations

from pathlib import Path
from typing import Protocol, Sequence

import numpy as np
import torch

from ngel.geometry import se3
from ngel.octree.octree import Octree
from ngel.types import Mesh


class MeshSource(Protocol):
    """What meshing needs of a sub-map (``ngel.mapping.submap.SubMap`` is one), in its own frame:
    the octree, occupancy at local coordinates of its finest voxels and colour at points (metres)."""

    octree: Octree
    device: torch.device

    def query_voxel_occupancy(self, voxel: torch.Tensor, u: torch.Tensor) -> torch.Tensor: ...

    def query_points(self, points_sub: torch.Tensor) -> tuple: ...


class PlacedMeshSource(MeshSource, Protocol):
    """A :class:`MeshSource` placed in the world: ``pose`` is its frame's camera-to-world (4, 4)."""

    @property
    def pose(self) -> np.ndarray: ...


def _empty_mesh() -> Mesh:
    return Mesh(np.zeros((0, 3), np.float32), np.zeros((0, 3), np.int64), np.zeros((0, 3), np.float32))


def transform_mesh(mesh: Mesh, T: np.ndarray) -> Mesh:
    """Apply a 4x4 rigid transform to the vertices."""
    v = mesh.vertices.astype(np.float64) @ T[:3, :3].T + T[:3, 3]
    return Mesh(v.astype(np.float32), mesh.faces, mesh.colors)


def merge_meshes(meshes: list[Mesh], weld: float = 0.0) -> Mesh:
    """Concatenate meshes; with ``weld > 0`` vertices closer than ``weld`` (quantised) are merged
    and degenerate faces dropped."""
    meshes = [m for m in meshes if m.vertices.shape[0]]
    if not meshes:
        return _empty_mesh()
    verts, faces, cols, off = [], [], [], 0
    for m in meshes:
        verts.append(m.vertices)
        faces.append(m.faces + off)
        cols.append(m.colors if m.colors is not None else np.full_like(m.vertices, 0.5))
        off += m.vertices.shape[0]
    v, f, c = np.concatenate(verts), np.concatenate(faces), np.concatenate(cols)
    if weld > 0:
        q = np.round(v / weld).astype(np.int64)
        _, first, inv = np.unique(q, axis=0, return_index=True, return_inverse=True)
        v, c, f = v[first], c[first], inv.reshape(-1)[f]
        f = f[(f[:, 0] != f[:, 1]) & (f[:, 1] != f[:, 2]) & (f[:, 0] != f[:, 2])]
    return Mesh(v.astype(np.float32), f.astype(np.int64), c.astype(np.float32))


def extract_octree_mesh(submap: MeshSource, resolution: int = 4, block_shift: int = 3, level: float = 0.5,
                        chunk_voxels: int = 4096) -> Mesh:
    """Mesh of a sub-map in its own frame (metres) with vertex colours from the colour decoder."""
    from skimage.measure import marching_cubes

    oc = submap.octree
    n_vox = oc.n_voxels
    if n_vox == 0:
        return _empty_mesh()
    r = max(2, int(resolution))
    bsz = 1 << block_shift
    n_lat = bsz * r + 1
    fine = oc.coords(oc.depth)
    block = fine >> block_shift
    local = fine - (block << block_shift)
    bkey, binv = torch.unique(block, dim=0, return_inverse=True)
    nb = bkey.shape[0]
    vals = torch.zeros(nb, n_lat, n_lat, n_lat)
    cube = torch.zeros(nb, bsz, bsz, bsz, dtype=torch.bool)
    cube[binv, local[:, 0], local[:, 1], local[:, 2]] = True
    cube = cube.repeat_interleave(r, 1).repeat_interleave(r, 2).repeat_interleave(r, 3)  # per lattice cell
    mask = torch.zeros(nb, n_lat, n_lat, n_lat, dtype=torch.bool)
    mask[:, 1:, 1:, 1:] = cube
    g = torch.arange(r + 1, dtype=torch.float32)
    lat = torch.stack(torch.meshgrid(g, g, g, indexing="ij"), dim=-1).reshape(-1, 3)  # (P, 3) in cells
    u = (lat / r)[None]  # (1, P, 3)
    lat_i = lat.long()
    for s in range(0, n_vox, chunk_voxels):
        vi = torch.arange(s, min(n_vox, s + chunk_voxels))
        occ = submap.query_voxel_occupancy(vi.to(submap.device), u.expand(vi.numel(), -1, -1).to(submap.device))
        idx = local[vi][:, None, :] * r + lat_i[None]  # (V, P, 3)
        b = binv[vi][:, None].expand(-1, lat_i.shape[0])
        vals[b, idx[..., 0], idx[..., 1], idx[..., 2]] = occ.float().cpu()
    cell = oc.voxel_size / r
    meshes = []
    for bi in range(nb):
        vol, m = vals[bi].numpy(), mask[bi].numpy()
        vm = vol[m | np.pad(m[1:, 1:, 1:], ((0, 1), (0, 1), (0, 1)))]
        if vm.size == 0 or vm.min() >= level or vm.max() <= level:
            continue
        try:
            v, f, _, _ = marching_cubes(vol, level, mask=m)
        except (RuntimeError, ValueError):
            continue
        origin = oc.origin.cpu().numpy() + bkey[bi].numpy() * (bsz * oc.voxel_size)
        meshes.append(Mesh((origin + v * cell).astype(np.float32), f.astype(np.int64), None))
    mesh = merge_meshes(meshes, weld=cell * 1e-3)
    if mesh.vertices.shape[0]:
        cols = []
        pv = torch.from_numpy(mesh.vertices)
        for s in range(0, pv.shape[0], 65536):
            _, c, _ = submap.query_points(pv[s:s + 65536])
            cols.append(c.cpu().numpy())
        mesh = Mesh(mesh.vertices, mesh.faces, np.concatenate(cols).astype(np.float32))
    return mesh


def submap_mesh(submap: PlacedMeshSource, world: bool = True, resolution: int = 4) -> Mesh:
    """:func:`extract_octree_mesh` of a sub-map (``resolution`` cells per voxel edge); vertices in
    the world frame (``world``, through ``submap.pose``) or the sub-map frame."""
    mesh = extract_octree_mesh(submap, resolution=resolution)
    return transform_mesh(mesh, submap.pose) if world else mesh


def merge_submap_meshes(submaps: Sequence[PlacedMeshSource]) -> Mesh | None:
    """Per-sub-map meshes placed by their poses and merged (world frame; None when no sub-map has a
    triangle). Overlap rule: a triangle of sub-map i whose centroid lies in an occupied voxel of
    another sub-map j with an anchor nearer to the centroid is dropped (each region is kept from
    the sub-map anchored closest to it)."""
    meshes = [submap_mesh(sm, world=True) for sm in submaps]
    V, F, C = [], [], []
    off = 0
    anchors = np.array([sm.pose[:3, 3] for sm in submaps]) if submaps else np.zeros((0, 3))
    for i, m in enumerate(meshes):
        if m is None or len(m.faces) == 0:
            continue
        faces = np.asarray(m.faces)
        cen = np.asarray(m.vertices)[faces].mean(1)
        keep = np.ones(len(faces), bool)
        di = np.linalg.norm(cen - anchors[i], axis=1)
        for j, sm in enumerate(submaps):
            if j == i:
                continue
            dj = np.linalg.norm(cen - anchors[j], axis=1)
            cand = keep & (dj < di)
            if not cand.any():
                continue
            Tinv = se3.inv(sm.pose)
            ps = torch.from_numpy((cen[cand] @ Tinv[:3, :3].T + Tinv[:3, 3]).astype(np.float32))
            inside = (sm.octree.lookup_points(ps) >= 0).cpu().numpy()
            idx = np.nonzero(cand)[0]
            keep[idx[inside]] = False
        faces = faces[keep]
        used = np.unique(faces)
        remap = -np.ones(len(m.vertices), np.int64)
        remap[used] = np.arange(len(used))
        V.append(np.asarray(m.vertices)[used])
        C.append(np.asarray(m.colors)[used] if m.colors is not None else np.full((len(used), 3), 0.5))
        F.append(remap[faces] + off)
        off += len(used)
    if not V:
        return None
    return Mesh(np.concatenate(V), np.concatenate(F), np.concatenate(C))


def ply_bytes(vertices: np.ndarray, faces: np.ndarray, colors: np.ndarray | None = None) -> bytes:
    """Binary little-endian PLY: float32 xyz [m], uchar rgb (when ``colors`` has one row per vertex:
    uint8 taken as is, floats in [0, 1] rounded), int32 triangle indices."""
    v = np.asarray(vertices, dtype="<f4").reshape(-1, 3)
    f = np.asarray(faces, dtype="<i4").reshape(-1, 3)
    has_c = colors is not None and len(colors) == len(v)
    head = ["ply", "format binary_little_endian 1.0", f"element vertex {len(v)}",
            "property float x", "property float y", "property float z"]
    if has_c:
        head += ["property uchar red", "property uchar green", "property uchar blue"]
    head += [f"element face {len(f)}", "property list uchar int vertex_indices", "end_header"]
    vdt = [("x", "<f4"), ("y", "<f4"), ("z", "<f4")] + ([("r", "u1"), ("g", "u1"), ("b", "u1")] if has_c else [])
    va = np.empty(len(v), dtype=vdt)
    va["x"], va["y"], va["z"] = v[:, 0], v[:, 1], v[:, 2]
    if has_c:
        c = np.asarray(colors)
        if c.dtype != np.uint8:
            c = np.clip(np.round(c.astype(np.float64) * 255.0), 0, 255).astype(np.uint8)
        va["r"], va["g"], va["b"] = c[:, 0], c[:, 1], c[:, 2]
    fa = np.empty(len(f), dtype=[("n", "u1"), ("i", "<i4", (3,))])
    fa["n"], fa["i"] = 3, f
    return ("\n".join(head) + "\n").encode("ascii") + va.tobytes() + fa.tobytes()


def write_ply(path: str | Path, mesh: Mesh) -> Path:
    """:func:`ply_bytes` of ``mesh`` written to ``path`` (the harness writes run folders atomically
    through ``bench.runfolder.write_mesh_ply``)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_bytes(ply_bytes(mesh.vertices, mesh.faces, mesh.colors))
    return path
