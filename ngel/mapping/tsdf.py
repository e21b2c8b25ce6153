"""Classic baseline: TSDF fusion (Curless & Levoy 1996; KinectFusion) on Open3D's tensor
``VoxelBlockGrid`` (``--mapper tsdf``, settings ``mapper.tsdf``).

Each integrated frame (every tracked frame, or only keyframes: ``tsdf.integrate``) is fused at the
camera-to-world pose the tracker reported for it, with Open3D's projective truncated signed
distance (truncation ``trunc_voxels`` x ``voxel_size``) and running weighted means of distance and
colour. Views are ray-cast (depth + colour); the mesh is marching cubes over the grid. Voxels are
float32 (TSDF, weight, RGB in [0, 1]) as in Open3D's reconstruction system; ``memory_bytes`` counts
the allocated blocks (voxels + block keys) and not the hash map's spare capacity.

Pose updates (loop closure, bundle adjustment) are counted but not applied: a fused TSDF cannot
move what it already integrated without de-integration, which this baseline does not do.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ngel.config import ConfigError, MapperConfig, TsdfConfig
from ngel.geometry import se3
from ngel.mapping.base import MapperContext, MapperInput
from ngel.mapping.reports import FrameReport, KeyframeReport, MapperStats, PoseUpdateReport
from ngel.types import Frame, Intrinsics, Keyframe, Mesh, PoseUpdate, RenderOutput

INTEGRATE = ("every_frame", "keyframes")
_VOXEL_BYTES = 4 + 4 + 3 * 4  # float32 tsdf, weight, colour
_KEY_BYTES = 3 * 4  # int32 block coordinate


@dataclass(frozen=True)
class TsdfStats(MapperStats):
    """``TsdfMapper.stats``: frames integrated, allocated voxel blocks, voxel size [m], median
    integration time [ms], pose updates received and not applied."""

    n_integrated: int = 0
    n_blocks: int = 0
    tsdf_voxel_size_m: float = 0.0
    integrate_ms_p50: float = 0.0
    pose_updates_ignored: int = 0


class TsdfMapper:
    def __init__(self, cfg: TsdfConfig, ctx: MapperContext | None = None) -> None:
        import open3d as o3d
        import open3d.core as o3c

        ctx = ctx or MapperContext()
        if cfg.integrate not in INTEGRATE:
            raise ConfigError(f"config key 'mapper.tsdf.integrate': {cfg.integrate!r} is not one of {', '.join(INTEGRATE)}")
        for key, v in (("voxel_size", cfg.voxel_size), ("depth_max", cfg.depth_max), ("trunc_voxels", cfg.trunc_voxels)):
            if not v > 0:
                raise ConfigError(f"config key 'mapper.tsdf.{key}': must be > 0, got {v}")
        if cfg.block_resolution < 1 or cfg.initial_blocks < 1:
            raise ConfigError("config keys 'mapper.tsdf.block_resolution' and 'mapper.tsdf.initial_blocks' must be >= 1")
        o3d.utility.set_verbosity_level(o3d.utility.VerbosityLevel.Error)
        self.cfg = cfg
        self.inputs = MapperInput.FRAMES if cfg.integrate == "every_frame" else MapperInput.KEYFRAMES
        self.memory_cap_bytes = ctx.memory_cap_bytes
        self._o3d, self._o3c = o3d, o3c
        dev = "CUDA:0" if ctx.device.startswith("cuda") else "CPU:0"
        self._dev = o3c.Device(dev)
        f32 = o3c.float32
        self.grid = o3d.t.geometry.VoxelBlockGrid(
            attr_names=("tsdf", "weight", "color"), attr_dtypes=(f32, f32, f32), attr_channels=((1), (1), (3)),
            voxel_size=cfg.voxel_size, block_resolution=cfg.block_resolution, block_count=cfg.initial_blocks,
            device=self._dev)
        self.n_integrated = 0
        self.n_pose_updates_ignored = 0
        self.integrate_ms: list[float] = []

    # ------------------------------------------------------------------ tensors
    def _K(self, K: Intrinsics):
        return self._o3c.Tensor(K.K, self._o3c.float64)

    def _w2c(self, c2w: np.ndarray):
        return self._o3c.Tensor(np.ascontiguousarray(se3.inv(np.asarray(c2w, np.float64))), self._o3c.float64)

    def _active_blocks(self):
        hm = self.grid.hashmap()
        return hm.key_tensor()[hm.active_buf_indices().to(self._o3c.int64)]

    def _integrate(self, frame: Frame, c2w: np.ndarray) -> FrameReport:
        import time

        if not bool((frame.depth > 0).any()):
            return FrameReport(integrated=False, skipped="no valid depth")
        t0 = time.perf_counter()
        o3d, o3c, c = self._o3d, self._o3c, self.cfg
        depth = o3d.t.geometry.Image(o3c.Tensor(np.ascontiguousarray(frame.depth, np.float32), device=self._dev))
        rgb = np.ascontiguousarray(frame.rgb, np.float32) / 255.0
        color = o3d.t.geometry.Image(o3c.Tensor(rgb, device=self._dev))
        K, T = self._K(frame.intrinsics), self._w2c(c2w)
        blocks = self.grid.compute_unique_block_coordinates(depth, K, T, 1.0, c.depth_max, c.trunc_voxels)
        self.grid.integrate(blocks, depth, color, K, K, T, 1.0, c.depth_max, c.trunc_voxels)
        self.n_integrated += 1
        self.integrate_ms.append((time.perf_counter() - t0) * 1e3)
        used = self.memory_bytes()
        if self.memory_cap_bytes and used > self.memory_cap_bytes:
            from ngel.mapping.manager import MapMemoryError

            raise MapMemoryError(f"frame {frame.index}: TSDF would use {used / 1e6:.1f} MB, over the cap of "
                                 f"{self.memory_cap_bytes / 1e6:.1f} MB (voxel_size {c.voxel_size} m); use a "
                                 f"coarser mapper.tsdf.voxel_size or raise memory_cap_mb")
        return FrameReport(integrated=True)

    # ------------------------------------------------------------------ Mapper protocol
    def add_frame(self, frame: Frame, pose: np.ndarray) -> FrameReport:
        return self._integrate(frame, pose)

    def add_keyframe(self, kf: Keyframe) -> KeyframeReport:
        if self.inputs is MapperInput.FRAMES:  # already integrated as a frame
            return KeyframeReport()
        return KeyframeReport(skipped=self._integrate(kf.frame, kf.pose).skipped)

    def update_poses(self, update: PoseUpdate) -> PoseUpdateReport:
        self.n_pose_updates_ignored += 1
        return PoseUpdateReport(update.kind, applied=0)

    def finish(self) -> None:
        pass

    def render(self, c2w: np.ndarray, K: Intrinsics) -> RenderOutput:
        """Ray-cast depth [m] (z along the optical axis, 0 = no surface) and colour for camera-to-world
        ``c2w``. TSDF has no uncertainty: 0 where a ray hit the surface, 0.25 (unobserved) elsewhere."""
        h, w = K.height, K.width
        c = self.cfg
        if self.grid.hashmap().size() == 0:
            z = np.zeros((h, w), np.float32)
            return RenderOutput(z, np.zeros((h, w, 3), np.float32), z, np.full((h, w), 0.25, np.float32))
        out = self.grid.ray_cast(block_coords=self._active_blocks(), intrinsic=self._K(K),
                                 extrinsic=self._w2c(c2w), width=w, height=h, render_attributes=["depth", "color"],
                                 depth_scale=1.0, depth_min=0.01, depth_max=c.depth_max,
                                 weight_threshold=c.weight_threshold, trunc_voxel_multiplier=c.trunc_voxels,
                                 range_map_down_factor=1)
        depth = np.nan_to_num(out["depth"].cpu().numpy()[..., 0].astype(np.float32))
        hit = depth > 0
        rgb = np.clip(np.nan_to_num(out["color"].cpu().numpy().astype(np.float32)), 0.0, 1.0) * hit[..., None]
        return RenderOutput(depth, rgb, hit.astype(np.float32), np.where(hit, 0.0, 0.25).astype(np.float32))

    def extract_mesh(self) -> Mesh | None:
        if self.grid.hashmap().size() == 0:
            return None
        m = self.grid.extract_triangle_mesh(weight_threshold=self.cfg.weight_threshold)
        if "positions" not in m.vertex or len(m.vertex.positions) == 0:
            return None
        V = m.vertex.positions.cpu().numpy().astype(np.float64)
        F = m.triangle.indices.cpu().numpy().astype(np.int64)
        C = np.clip(m.vertex.colors.cpu().numpy().astype(np.float64), 0, 1) if "colors" in m.vertex else None
        return Mesh(V, F, C)

    def memory_bytes(self) -> int:
        n = int(self.grid.hashmap().size())
        return n * (self.cfg.block_resolution ** 3 * _VOXEL_BYTES + _KEY_BYTES)

    def stats(self) -> TsdfStats:
        ms = np.asarray(self.integrate_ms)
        return TsdfStats(n_integrated=self.n_integrated, n_blocks=int(self.grid.hashmap().size()),
                         tsdf_voxel_size_m=self.cfg.voxel_size,
                         integrate_ms_p50=float(np.median(ms)) if len(ms) else 0.0,
                         pose_updates_ignored=self.n_pose_updates_ignored)

    # the grid is an Open3D object: a checkpoint stores it as Open3D's own .npz and loads it back
    def __getstate__(self) -> dict:
        import tempfile
        from pathlib import Path

        st = {k: v for k, v in self.__dict__.items() if k not in ("grid", "_o3d", "_o3c", "_dev")}
        with tempfile.TemporaryDirectory() as d:
            self.grid.save(str(Path(d) / "grid.npz"))
            st["_grid_npz"] = (Path(d) / "grid.npz").read_bytes()
        return st

    def __setstate__(self, st: dict) -> None:
        import tempfile
        from pathlib import Path

        blob = st.pop("_grid_npz")
        TsdfMapper.__init__(self, st["cfg"], MapperContext(memory_cap_bytes=st["memory_cap_bytes"]))
        self.__dict__.update(st)
        with tempfile.TemporaryDirectory() as d:
            (Path(d) / "grid.npz").write_bytes(blob)
            self.grid = self._o3d.t.geometry.VoxelBlockGrid.load(str(Path(d) / "grid.npz"))


def build(m: MapperConfig, ctx: MapperContext) -> TsdfMapper:
    """Registry factory (``mapper.kind: tsdf``)."""
    return TsdfMapper(m.tsdf, ctx)
