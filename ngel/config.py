"""Typed, nested configuration loaded from YAML.

A YAML file may start with ``inherit_from: <path>`` (relative to that file); keys are merged
recursively over the parent. Unknown keys are rejected with the closest valid key named, so a typo
never silently falls back to a default. CLI flags override fields by dotted path
(``mapper.train.iters_per_keyframe=20``).
"""
from __future__ import annotations

import dataclasses
import difflib
import typing
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import yaml


class ConfigError(ValueError):
    """A configuration file or override is invalid; the message is one line naming the key."""


@dataclass
class IntrinsicsConfig:
    """Camera intrinsics in pixels for the image size as stored on disk (before crop/resize)."""

    fx: float = 0.0
    fy: float = 0.0
    cx: float = 0.0
    cy: float = 0.0
    width: int = 0
    height: int = 0
    distortion: list[float] = field(default_factory=list)


@dataclass
class ColorRegistrationConfig:
    """Resample colour into the depth camera for layouts whose colour and depth come from two
    uncalibrated cameras (7-Scenes). Colour camera pinhole (pixels, raw image size) and the depth-
    to-colour translation ``t`` [m] (colour-camera point = depth-camera point + t; rotation taken as
    identity). The depth camera keeps ``dataset.intrinsics``; poses are the depth camera's."""

    enabled: bool = False
    fx: float = 0.0
    fy: float = 0.0  # 0 = fx
    cx: float = 0.0
    cy: float = 0.0
    t: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])


@dataclass
class DatasetConfig:
    """Where the frames come from. ``kind``: replica|scannet|tum|apartment|7scenes|synthetic."""

    kind: str = "synthetic"
    path: str = ""
    depth_scale: float = 0.0  # 0 = the layout's default
    intrinsics: IntrinsicsConfig = field(default_factory=IntrinsicsConfig)
    color_registration: ColorRegistrationConfig = field(default_factory=ColorRegistrationConfig)
    crop_edge: int = 0
    resize_width: int = 0  # 0 = keep; colour/depth resized to this width (aspect kept)
    start: int = 0
    frames: int = 0  # 0 = all
    stride: int = 1
    on_bad_frame: str = "skip"  # skip | error


PERTURB_KINDS = ("color_noise", "depth_noise", "depth_holes", "motion_blur", "exposure", "frame_drop")
_PERTURB_DOMAIN = {  # kind -> (low, high, unit) of ``level`` (see bench/perturb.py for each meaning)
    "color_noise": (0.0, 255.0, "std in 8-bit units"), "depth_noise": (0.0, 1.0, "std [m] at 1 m"),
    "depth_holes": (0.0, 1.0, "fraction of 16 px blocks"), "motion_blur": (1.0, 200.0, "kernel length [px]"),
    "exposure": (0.0, 8.0, "std [stops]"), "frame_drop": (0.0, 1.0, "drop probability"),
}


@dataclass
class PerturbConfig:
    """One deterministic input perturbation applied by the replay (``bench/perturb.py``)."""

    kind: str = "color_noise"  # one of PERTURB_KINDS
    level: float = 0.0  # meaning and domain per kind: _PERTURB_DOMAIN
    seed: int = 0

    def __post_init__(self) -> None:
        if self.kind not in PERTURB_KINDS:
            close = difflib.get_close_matches(str(self.kind), PERTURB_KINDS, n=1, cutoff=0.5)
            hint = f"; did you mean '{close[0]}'?" if close else f" (one of {', '.join(PERTURB_KINDS)})"
            raise ConfigError(f"config key 'replay.perturb.kind': unknown perturbation {self.kind!r}{hint}")
        lo, hi, unit = _PERTURB_DOMAIN[self.kind]
        if not lo <= self.level <= hi:
            raise ConfigError(f"config key 'replay.perturb.level' for {self.kind} must be in [{lo:g}, {hi:g}] "
                              f"({unit}), got {self.level!r}")
        if self.seed < 0:
            raise ConfigError(f"config key 'replay.perturb.seed' must be >= 0, got {self.seed}")


@dataclass
class ReplayConfig:
    rate_hz: float = 10.0
    mode: str = "lockstep"  # lockstep | realtime
    speed: float = 1.0  # realtime only: >1 plays faster than recorded, <1 slower
    blackout: list[int] = field(default_factory=list)  # [first, end) frame indices delivered black with zero depth
    perturb: list[PerturbConfig] = field(default_factory=list)  # applied in order to every delivered frame


@dataclass
class DriftConfig:
    """GT + random-walk drift per metre travelled, corrected at ``correct_at`` (frame index, -1 never)."""

    trans_per_m: float = 0.02  # metres of translation drift per metre travelled (std of the walk)
    rot_deg_per_m: float = 1.0
    correct_at: int = -1
    seed: int = 0


@dataclass
class OrbConfig:
    vocab: str = ""  # path to ORBvoc.txt; empty = NGEL_ORB_VOCAB or the cached trained vocabulary
    n_features: int = 1000
    scale_factor: float = 1.2
    n_levels: int = 8
    ini_th_fast: int = 20
    min_th_fast: int = 7
    th_depth: float = 40.0
    poll_every: int = 1  # export keyframe poses every n frames
    worker: bool = True  # run ORB-SLAM3 in its own process


@dataclass
class O3dConfig:
    """Open3D tensor RGB-D odometry (``ngel/tracking/o3d_odometry.py``); metres, degrees."""

    mode: str = "frame_to_frame"  # frame_to_frame | frame_to_model (TSDF voxel block grid ray-cast)
    method: str = "auto"  # auto | hybrid | point_to_plane | intensity; auto = hybrid (frame_to_frame),
    # point_to_plane (frame_to_model, as Open3D's dense SLAM; hybrid against the model's ray-cast colour
    # measured 10.2 vs 2.0 cm ATE on 60 redkitchen frames)
    iterations: list[int] = field(default_factory=lambda: [10, 5, 3])  # per pyramid level, finest first
    depth_max: float = 3.0  # (0, 100]
    depth_diff: float = 0.07  # correspondence depth-outlier threshold, (0, 1]
    min_fitness: float = 0.1  # [0, 1]: fewer valid correspondences -> frame lost
    max_translation_m: float = 0.3  # > 0: a larger step from the reference frame -> lost
    max_rotation_deg: float = 30.0  # (0, 180]
    voxel_size: float = 0.02  # frame_to_model, (0, 1]
    block_resolution: int = 8  # frame_to_model, [1, 64]
    block_count: int = 20000  # frame_to_model, >= 1
    trunc_voxels: float = 8.0  # frame_to_model, > 0

    def __post_init__(self) -> None:
        k = "tracker.o3d."
        if self.mode not in ("frame_to_frame", "frame_to_model"):
            raise ConfigError(f"config key '{k}mode' must be frame_to_frame or frame_to_model, got {self.mode!r}")
        if self.method not in ("auto", "hybrid", "point_to_plane", "intensity"):
            raise ConfigError(f"config key '{k}method' must be auto, hybrid, point_to_plane or intensity, "
                              f"got {self.method!r}")
        if not self.iterations or any(n < 1 for n in self.iterations):
            raise ConfigError(f"config key '{k}iterations' must be a non-empty list of integers >= 1, got {self.iterations}")
        checks = (("depth_max", 0.0 < self.depth_max <= 100.0, "in (0, 100]"),
                  ("depth_diff", 0.0 < self.depth_diff <= 1.0, "in (0, 1]"),
                  ("min_fitness", 0.0 <= self.min_fitness <= 1.0, "in [0, 1]"),
                  ("max_translation_m", self.max_translation_m > 0.0, "> 0"),
                  ("max_rotation_deg", 0.0 < self.max_rotation_deg <= 180.0, "in (0, 180]"),
                  ("voxel_size", 0.0 < self.voxel_size <= 1.0, "in (0, 1]"),
                  ("block_resolution", 1 <= self.block_resolution <= 64, "in [1, 64]"),
                  ("block_count", self.block_count >= 1, ">= 1"),
                  ("trunc_voxels", self.trunc_voxels > 0.0, "> 0"))
        for name, ok, dom in checks:
            if not ok:
                raise ConfigError(f"config key '{k}{name}' must be {dom}, got {getattr(self, name)!r}")


@dataclass
class TrackerConfig:
    kind: str = "gt"  # gt | drift | orb | o3d
    keyframe_every: int = 10  # gt/drift/o3d: every k-th processed (tracked) frame is a keyframe
    drift: DriftConfig = field(default_factory=DriftConfig)
    orb: OrbConfig = field(default_factory=OrbConfig)
    o3d: O3dConfig = field(default_factory=O3dConfig)


@dataclass
class OctreeConfig:
    """Sparse octree over a cube of side ``bound`` metres centred at the sub-map origin."""

    bound: float = 10.24
    voxel_size: float = 0.04  # finest level voxel edge [m]
    feature_levels: int = 2  # finest levels carrying features (each coarser level doubles the voxel)
    feature_dim: int = 8
    n_points_per_voxel: int = 10
    truncation: float = 0.0  # >0: only trace voxels within this distance [m] of observed depth when training
    max_points_per_frame: int = 20000
    feature_init_std: float = 0.01  # std of the normal init of new corner features
    train_far_margin: float = 0.1  # >0: training rays stop at observed depth + this [m] (occluded voxels skipped)


@dataclass
class DecoderConfig:
    hidden: int = 32
    blocks: int = 2


@dataclass
class TrainConfig:
    rays_per_iter: int = 5000
    iters_per_keyframe: int = 30
    window: int = 5  # newest keyframe + (window-1) earlier keyframes of the sub-map
    lr_features: float = 0.02
    lr_decoder: float = 0.005
    lambda_color: float = 1.0
    final_iters: int = 0  # extra iterations on all keyframes at the end of the sequence


@dataclass
class SubmapConfig:
    covis_threshold: float = 0.3
    new_every: int = 0  # no-lms ablation: new sub-map every N keyframes
    ft_threshold_m: float = 0.01
    ft_threshold_deg: float = 0.5
    ft_iters_per_keyframe: int = 10  # fine-tuning iterations scheduled per keyframe of a moved sub-map
    ft_iters_per_step: int = 10  # at most this many fine-tuning iterations after each new keyframe


@dataclass
class MapperConfig:
    kind: str = "none"  # none | octree | ngel
    octree: OctreeConfig = field(default_factory=OctreeConfig)
    decoder: DecoderConfig = field(default_factory=DecoderConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    submaps: SubmapConfig = field(default_factory=SubmapConfig)
    ablations: list[str] = field(default_factory=list)


@dataclass
class DiagnosticsConfig:
    """Per-frame diagnostics and failure detection (``bench/eval/diagnostics.py``)."""

    spike_k: float = 5.0  # > 1: an RPE (translational or rotational) above k x the run's median is a spike
    rpe_delta: int = 1  # >= 1: RPE between tracked frames this many tracked frames apart
    spike_min_cm: float = 0.5  # >= 0: translational RPE below this is never a spike (GT-like runs: median ~ 0)
    spike_min_deg: float = 0.5  # >= 0: same for rotational RPE

    def __post_init__(self) -> None:
        if self.spike_min_cm < 0 or self.spike_min_deg < 0:
            raise ConfigError("config keys 'eval.diagnostics.spike_min_cm' / 'spike_min_deg' must be >= 0, got "
                              f"{self.spike_min_cm!r} / {self.spike_min_deg!r}")
        if not self.spike_k > 1.0:
            raise ConfigError(f"config key 'eval.diagnostics.spike_k' must be > 1, got {self.spike_k!r}")
        if self.rpe_delta < 1:
            raise ConfigError(f"config key 'eval.diagnostics.rpe_delta' must be >= 1, got {self.rpe_delta!r}")


@dataclass
class EvalConfig:
    n_random: int = 100
    every: int = 5
    seed: int = 0
    mesh_samples: int = 200000
    lpips: bool = True
    diagnostics: DiagnosticsConfig = field(default_factory=DiagnosticsConfig)


@dataclass
class RunConfig:
    name: str = ""
    seed: int = 0
    device: str = "cpu"
    threads: int = 0  # 0 = torch default
    checkpoint_every: int = 10  # lock-step: checkpoint the run every N keyframes (0 = never)
    memory_cap_mb: float = 0.0  # refuse to grow the map past this (0 = half the available RAM)
    dataset: DatasetConfig = field(default_factory=DatasetConfig)
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    mapper: MapperConfig = field(default_factory=MapperConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)


# ----------------------------------------------------------------------------- loading

def _field_types(cls: type) -> dict[str, Any]:
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}


def _coerce(value: Any, tp: Any, key: str) -> Any:
    origin = typing.get_origin(tp)
    if dataclasses.is_dataclass(tp):
        if not isinstance(value, dict):
            raise ConfigError(f"config key '{key}' must be a mapping, got {type(value).__name__}")
        return _build(tp, value, key + ".")
    if origin is list:
        (inner,) = typing.get_args(tp) or (Any,)
        if isinstance(value, str):
            value = [v for v in value.split(",") if v != ""]
        if not isinstance(value, (list, tuple)):
            raise ConfigError(f"config key '{key}' must be a list, got {value!r}")
        return [_coerce(v, inner, f"{key}[{i}]") for i, v in enumerate(value)]
    if tp is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, str) and value.lower() in ("true", "1", "yes", "on", "false", "0", "no", "off"):
            return value.lower() in ("true", "1", "yes", "on")
        raise ConfigError(f"config key '{key}' must be true/false, got {value!r}")
    if tp in (int, float):
        if isinstance(value, bool):
            raise ConfigError(f"config key '{key}' must be a number, got {value!r}")
        try:
            out = tp(value)
        except (TypeError, ValueError):
            raise ConfigError(f"config key '{key}' must be {tp.__name__}, got {value!r}") from None
        if tp is int and isinstance(value, float) and value != int(value):
            raise ConfigError(f"config key '{key}' must be an integer, got {value!r}")
        return out
    if tp is str:
        if isinstance(value, (dict, list)):
            raise ConfigError(f"config key '{key}' must be a string, got {value!r}")
        return str(value)
    return value


def _build(cls: type, data: dict[str, Any], prefix: str = "") -> Any:
    types = _field_types(cls)
    kwargs = {}
    for k, v in data.items():
        if k not in types:
            close = difflib.get_close_matches(str(k), list(types), n=1, cutoff=0.5)
            hint = f"; did you mean '{prefix}{close[0]}'?" if close else f"; valid keys: {', '.join(types)}"
            raise ConfigError(f"unknown config key '{prefix}{k}'{hint}")
        kwargs[k] = _coerce(v, types[k], prefix + k)
    return cls(**kwargs)


def _deep_merge(base: dict, over: dict) -> dict:
    out = dict(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = _deep_merge(out[k], v)
        else:
            out[k] = v
    return out


def load_yaml_tree(path: str | Path, _seen: tuple[Path, ...] = ()) -> dict[str, Any]:
    """Read a YAML config and its ``inherit_from`` chain into one merged dict."""
    path = Path(path).resolve()
    if path in _seen:
        raise ConfigError(f"{path}: inherit_from cycle")
    if not path.is_file():
        raise ConfigError(f"{path}: config file not found")
    try:
        data = yaml.safe_load(path.read_text()) or {}
    except yaml.YAMLError as e:
        raise ConfigError(f"{path}: invalid YAML ({str(e).splitlines()[0]})") from None
    if not isinstance(data, dict):
        raise ConfigError(f"{path}: top level must be a mapping")
    parent = data.pop("inherit_from", None)
    if parent:
        base = load_yaml_tree(path.parent / parent, _seen + (path,))
        data = _deep_merge(base, data)
    return data


def parse_override(text: str) -> tuple[str, Any]:
    """``a.b.c=value`` -> ("a.b.c", yaml-parsed value)."""
    if "=" not in text:
        raise ConfigError(f"override '{text}' must look like key.path=value")
    key, raw = text.split("=", 1)
    try:
        value = yaml.safe_load(raw) if raw != "" else ""
    except yaml.YAMLError:
        value = raw
    return key.strip(), value


def _set_dotted(tree: dict, key: str, value: Any) -> None:
    parts = key.split(".")
    node = tree
    for p in parts[:-1]:
        node = node.setdefault(p, {})
        if not isinstance(node, dict):
            raise ConfigError(f"config key '{key}': '{p}' is not a section")
    node[parts[-1]] = value


def load_config(path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> RunConfig:
    """Build a RunConfig from an optional YAML file plus dotted overrides (CLI)."""
    tree = load_yaml_tree(path) if path else {}
    for k, v in (overrides or {}).items():
        _set_dotted(tree, k, v)
    return _build(RunConfig, tree)


def config_from_dict(tree: dict[str, Any]) -> RunConfig:
    return _build(RunConfig, tree)


def to_dict(cfg: Any) -> dict[str, Any]:
    return dataclasses.asdict(cfg)


def dump_yaml(cfg: Any) -> str:
    return yaml.safe_dump(to_dict(cfg), sort_keys=False)
