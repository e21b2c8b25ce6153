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


@dataclass
class ReplayConfig:
    rate_hz: float = 10.0
    mode: str = "lockstep"  # lockstep | realtime
    speed: float = 1.0  # realtime only: >1 plays faster than recorded, <1 slower
    blackout: list[int] = field(default_factory=list)  # [first, end) frame indices delivered black with zero depth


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
class TrackerConfig:
    """``kind``: a registered name (``ngel.registry.TRACKERS``: gt | drift | orb | an installed
    ``ngel.trackers`` entry point) or ``package.module:Class``. ``options``: a third-party tracker's
    settings, validated against its ``Config`` dataclass when the tracker is built (docs/plugins.md)."""

    kind: str = "gt"
    keyframe_every: int = 10  # gt/drift: every k-th processed frame is a keyframe
    drift: DriftConfig = field(default_factory=DriftConfig)
    orb: OrbConfig = field(default_factory=OrbConfig)
    options: dict[str, Any] = field(default_factory=dict)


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
    render_min_transmittance: float = 0.0  # >0: evaluation renders stop a ray once its transmittance is below this (off: did not pay, see README)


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
    skip_weight: float = 1e-4  # >0: samples whose weight (no-grad pre-pass) is below this get no gradient pass


@dataclass
class SubmapConfig:
    covis_threshold: float = 0.3
    new_every: int = 0  # no-lms ablation: new sub-map every N keyframes
    ft_threshold_m: float = 0.01
    ft_threshold_deg: float = 0.5
    ft_iters_per_keyframe: int = 10  # fine-tuning iterations scheduled per keyframe of a moved sub-map
    ft_iters_per_step: int = 10  # at most this many fine-tuning iterations after each new keyframe


PRECISIONS = ("fp32", "bf16")


@dataclass
class VariantConfig:
    """Sub-map manager behaviour switches; the harness's named ablations (``--ablate``) set these
    before the mapper is built. ``selection``: covis (local map selection by co-visibility) |
    every_n (no-lms: new sub-map every ``submaps.new_every`` keyframes) | single (one map per tracker
    map, retrained on loop closure); ``fusion``: uncertainty (lowest sigma^2 per pixel) |
    nearest_anchor."""

    selection: str = "covis"
    adjust: bool = True  # loop-closing stage 1: sub-maps take their anchor's corrected pose
    finetune: bool = True  # loop-closing stage 2: fine-tune moved sub-maps
    fusion: str = "uncertainty"


@dataclass
class TsdfConfig:
    """TSDF fusion on Open3D's voxel block grid (``--mapper tsdf``). ``integrate``: every_frame
    (each tracked frame at its tracked pose) | keyframes. Depth beyond ``depth_max`` [m] is ignored;
    the truncation distance is ``trunc_voxels`` voxels."""

    voxel_size: float = 0.02  # [m]
    integrate: str = "every_frame"
    block_resolution: int = 8  # voxels per block edge
    trunc_voxels: float = 8.0
    depth_max: float = 6.0  # [m]
    weight_threshold: float = 1.0  # ray casting / meshing ignore voxels observed fewer times
    initial_blocks: int = 10000  # hash map capacity at start (grows as needed)


@dataclass
class MapperConfig:
    """``kind``: a registered name (``ngel.registry.MAPPERS``: none | octree | ngel | tsdf | an
    installed ``ngel.mappers`` entry point) or ``package.module:Class``; ``options``: a third-party
    mapper's settings, validated against its ``Config`` dataclass when it is built."""

    kind: str = "none"
    octree: OctreeConfig = field(default_factory=OctreeConfig)
    decoder: DecoderConfig = field(default_factory=DecoderConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    submaps: SubmapConfig = field(default_factory=SubmapConfig)
    variant: VariantConfig = field(default_factory=VariantConfig)
    tsdf: TsdfConfig = field(default_factory=TsdfConfig)
    ablations: list[str] = field(default_factory=list)  # names applied (record; see bench/ablations.py)
    precision: str = "fp32"  # fp32 | bf16: decoder matmuls under torch.autocast (features, Adam state stay fp32)
    options: dict[str, Any] = field(default_factory=dict)


@dataclass
class EvalConfig:
    n_random: int = 100
    every: int = 5
    seed: int = 0
    mesh_samples: int = 200000
    lpips: bool = True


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
    if origin is dict:
        if not isinstance(value, dict):
            raise ConfigError(f"config key '{key}' must be a mapping, got {value!r}")
        return dict(value)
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


def build_section(cls: type, data: Any, key: str) -> Any:
    """Validate ``data`` (a mapping) against dataclass ``cls`` as every config section is (unknown keys
    named with the closest valid one, values coerced to the field types); ``key`` is its dotted path."""
    return _coerce(data if data is not None else {}, cls, key)


def config_from_dict(tree: dict[str, Any]) -> RunConfig:
    return _build(RunConfig, tree)


def to_dict(cfg: Any) -> dict[str, Any]:
    return dataclasses.asdict(cfg)


def dump_yaml(cfg: Any) -> str:
    return yaml.safe_dump(to_dict(cfg), sort_keys=False)
