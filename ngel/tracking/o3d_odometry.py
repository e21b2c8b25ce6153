"""RGB-D odometry tracker on Open3D's tensor pipeline (classic baseline, no loop closure).

Two modes (``tracker.o3d.mode``):

- ``frame_to_frame``: ``o3d.t.pipelines.odometry.rgbd_odometry_multi_scale`` between the new frame
  (source) and the last successfully tracked frame (target), initialised with the previous
  frame-to-frame motion (constant velocity). The result ``T_target_source`` chains onto the target's
  pose: ``T_w_cur = T_w_ref @ T_ref_cur``.
- ``frame_to_model``: ``o3d.t.pipelines.slam.Model`` (a TSDF voxel block grid): each frame is
  tracked against the depth (and colour, for the photometric methods) ray-cast from the model at
  the previous pose, then integrated. ``method: auto`` is hybrid (depth + intensity) frame to frame
  and point-to-plane frame to model (Open3D's dense-SLAM default).

Poses are camera-to-world 4x4 float64, metres, OpenCV axes; the world frame is the first tracked
camera (identity), as for ORB-SLAM3: nothing from the ground truth is used. Settings:
``ngel.config.O3dConfig``. A frame is ``LOST`` when it has no valid depth, the odometry throws
(singular system), its fitness (fraction of valid correspondences) is below ``min_fitness`` or
its motion exceeds ``max_translation_m`` / ``max_rotation_deg`` since the reference; a lost frame gets no pose and is not used as a reference (the next frame is
tracked against the last good one). Keyframes: every ``keyframe_every``-th tracked frame, as the
GT tracker does.
"""
from __future__ import annotations

import time
from typing import Any

import numpy as np

from ngel.config import O3dConfig
from ngel.types import Frame, Intrinsics, Keyframe, TrackingState, TrackResult


def _rot_deg(T: np.ndarray) -> float:
    c = (np.trace(T[:3, :3]) - 1.0) / 2.0
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0))))


class O3dOdometryTracker:
    """Tracker protocol (``ngel.tracking.base.Tracker``) over Open3D's tensor RGB-D odometry."""

    def __init__(self, intrinsics: Intrinsics, settings: O3dConfig | None = None,
                 keyframe_every: int = 10) -> None:
        import open3d as o3d

        s = settings or O3dConfig()
        if keyframe_every < 1:
            raise ValueError("tracker.keyframe_every must be >= 1")
        self.s = s
        self.keyframe_every = keyframe_every
        self._o3d = o3d
        self._dev = o3d.core.Device("CPU:0")
        self._K = o3d.core.Tensor(intrinsics.K, o3d.core.Dtype.Float64)
        self._intr = intrinsics
        od = o3d.t.pipelines.odometry
        method = s.method if s.method != "auto" else ("hybrid" if s.mode == "frame_to_frame" else "point_to_plane")
        self.method = method
        self._method = {"hybrid": od.Method.Hybrid, "point_to_plane": od.Method.PointToPlane,
                        "intensity": od.Method.Intensity}[method]
        self._criteria = [od.OdometryConvergenceCriteria(int(n)) for n in s.iterations]
        self._params = od.OdometryLossParams(depth_outlier_trunc=s.depth_diff)
        self._ref: object | None = None  # frame_to_frame: last good RGBDImage
        self._ref_pose: np.ndarray | None = None  # camera-to-world of the reference
        self._velocity = np.eye(4)  # last T_ref_cur
        self._model: Any = None  # o3d.t.pipelines.slam.Model once the first frame arrives
        self._n_ok = 0
        self._traj: list[tuple[float, np.ndarray]] = []

    # ------------------------------------------------------------------ helpers
    def _rgbd(self, frame: Frame):
        o3d = self._o3d
        color = o3d.t.geometry.Image(o3d.core.Tensor(np.ascontiguousarray(frame.rgb, dtype=np.float32) / 255.0))
        depth = o3d.t.geometry.Image(o3d.core.Tensor(np.ascontiguousarray(frame.depth, dtype=np.float32)))
        return o3d.t.geometry.RGBDImage(color, depth)

    def _plausible(self, fitness: float, T_ref_cur: np.ndarray) -> bool:
        s = self.s
        return (np.isfinite(T_ref_cur).all() and fitness >= s.min_fitness
                and float(np.linalg.norm(T_ref_cur[:3, 3])) <= s.max_translation_m
                and _rot_deg(T_ref_cur) <= s.max_rotation_deg)

    def _lost(self, frame: Frame, t0: float) -> TrackResult:
        return TrackResult(frame.index, frame.timestamp, TrackingState.LOST, None,
                           track_ms=(time.perf_counter() - t0) * 1e3)

    # ------------------------------------------------------------------ modes
    def _f2f(self, frame: Frame) -> tuple[bool, np.ndarray | None, float]:
        o3d = self._o3d
        cur = self._rgbd(frame)
        if self._ref is None:
            self._ref, self._ref_pose = cur, np.eye(4)
            return True, np.eye(4), 1.0
        try:
            res = o3d.t.pipelines.odometry.rgbd_odometry_multi_scale(
                cur, self._ref, self._K, o3d.core.Tensor(self._velocity), 1.0, self.s.depth_max,
                self._criteria, self._method, self._params)
        except RuntimeError:
            return False, None, 0.0
        T = res.transformation.numpy().astype(np.float64)
        if not self._plausible(float(res.fitness), T):
            return False, None, float(res.fitness)
        pose = self._ref_pose @ T
        self._ref, self._ref_pose, self._velocity = cur, pose, T
        return True, pose, float(res.fitness)

    def _f2m(self, frame: Frame) -> tuple[bool, np.ndarray | None, float]:
        o3d, s = self._o3d, self.s
        slam = o3d.t.pipelines.slam
        K = self._intr
        if self._model is None:
            self._model = slam.Model(s.voxel_size, s.block_resolution, s.block_count,
                                     o3d.core.Tensor(np.eye(4)), self._dev)
            self._in = slam.Frame(K.height, K.width, self._K, self._dev)
            self._ray = slam.Frame(K.height, K.width, self._K, self._dev)
            self._ref_pose = None
        cur = self._rgbd(frame)
        self._in.set_data_from_image("depth", cur.depth)
        self._in.set_data_from_image("color", cur.color)
        fitness = 1.0
        if self._ref_pose is None:
            pose = np.eye(4)
        else:
            try:
                res = self._model.track_frame_to_model(self._in, self._ray, 1.0, s.depth_max, s.depth_diff,
                                                       self._method, self._criteria)
            except RuntimeError:
                return False, None, 0.0
            T = res.transformation.numpy().astype(np.float64)
            fitness = float(res.fitness)
            if not self._plausible(fitness, T):
                return False, None, fitness
            pose = self._ref_pose @ T
        self._model.update_frame_pose(self._n_ok, o3d.core.Tensor(pose))
        self._model.integrate(self._in, 1.0, s.depth_max, s.trunc_voxels)
        self._model.synthesize_model_frame(self._ray, 1.0, 0.1, s.depth_max, s.trunc_voxels,
                                          self.method != "point_to_plane")
        self._ref_pose = pose
        return True, pose, fitness

    # ------------------------------------------------------------------ protocol
    def track(self, frame: Frame) -> TrackResult:
        t0 = time.perf_counter()
        if not np.any(frame.depth > 0):
            return self._lost(frame, t0)
        ok, pose, _fit = (self._f2f if self.s.mode == "frame_to_frame" else self._f2m)(frame)
        if not ok or pose is None:
            return self._lost(frame, t0)
        kfs: tuple[Keyframe, ...] = ()
        if self._n_ok % self.keyframe_every == 0:
            kfs = (Keyframe(frame.index, frame, pose.copy()),)
        self._n_ok += 1
        self._traj.append((frame.timestamp, pose.copy()))
        return TrackResult(frame.index, frame.timestamp, TrackingState.OK, pose.copy(), new_keyframes=kfs,
                           track_ms=(time.perf_counter() - t0) * 1e3)

    def final_trajectory(self) -> list[tuple[float, np.ndarray]]:
        return [(t, T.copy()) for t, T in self._traj]

    def close(self) -> None:
        self._model = None
        self._ref = None

    def __getstate__(self) -> dict:
        raise TypeError("O3dOdometryTracker holds Open3D state and cannot be pickled")
