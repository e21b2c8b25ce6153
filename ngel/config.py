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
from typing import Annotated, Any, Literal

import yaml

from ngel.textfile import TextFileError, read_text


class ConfigError(ValueError):
    """A configuration file or override is invalid; the message is one line naming the key."""


# ----------------------------------------------------------------------------- field domains
# Every numeric field carries its domain in its type (``Annotated[int, Range(...)]``), every choice
# field is a ``Literal`` (a closed set); both are checked when a config is loaded, so a bad value is
# refused with the key named instead of failing deep inside torch/OpenCV or being replaced silently.

@dataclass(frozen=True)
class Range:
    """Allowed interval of a numeric field: ``lo <= v`` (``lo < v`` when ``lo_open``), ``v <= hi``;
    ``zero_ok``: 0 is allowed too (a "0 = default/off" field whose other values need ``lo``).
    Floats must also be finite."""

    lo: float | None = None
    hi: float | None = None
    lo_open: bool = False
    zero_ok: bool = False

    def describe(self) -> str:
        parts = []
        if self.lo is not None:
            parts.append(f"{'>' if self.lo_open else '>='} {self.lo:g}")
        if self.hi is not None:
            parts.append(f"<= {self.hi:g}")
        text = " and ".join(parts) or "finite"
        return f"0 or {text}" if self.zero_ok else text

    def ok(self, v: float) -> bool:
        if v != v or v in (float("inf"), float("-inf")):
            return False
        if self.zero_ok and v == 0:
            return True
        if self.lo is not None and (v <= self.lo if self.lo_open else v < self.lo):
            return False
        return self.hi is None or v <= self.hi


@dataclass(frozen=True)
class Device:
    """A torch device string (``cpu``, ``cuda``, ``cuda:N``, ``mps``) that this torch build has."""


PosInt = Annotated[int, Range(1)]
NonNegInt = Annotated[int, Range(0)]
PosFloat = Annotated[float, Range(0, lo_open=True)]
NonNegFloat = Annotated[float, Range(0)]
Fraction = Annotated[float, Range(0, 1)]
DatasetKind = Literal["replica", "scannet", "tum", "apartment", "7scenes", "synthetic"]
Ablation = Literal["no-ft", "no-adjust", "no-lms", "single-map", "no-uncertainty"]
Precision = Literal["fp32", "bf16"]


def check_device(name: str, key: str = "device") -> str:
    """``name`` if torch can allocate on it here, else ConfigError naming ``key``."""
    import torch

    try:
        dev = torch.device(name)
    except (RuntimeError, TypeError, ValueError):
        raise ConfigError(f"config key '{key}': '{name}' is not a torch device (cpu, cuda, cuda:N, mps)") from None
    if dev.type == "cpu":
        return name
    if dev.type == "cuda":
        n = torch.cuda.device_count() if torch.cuda.is_available() else 0
        if n == 0:
            build = "a CPU-only torch build" if torch.version.cuda is None else "no visible CUDA GPU"
            raise ConfigError(f"config key '{key}': '{name}' is not available ({build}); use cpu")
        if dev.index is not None and dev.index >= n:
            raise ConfigError(f"config key '{key}': '{name}' is not available ({n} CUDA device(s))")
        return name
    if dev.type == "mps":
        if not torch.backends.mps.is_available():
            raise ConfigError(f"config key '{key}': '{name}' is not available in this torch build; use cpu")
        return name
    raise ConfigError(f"config key '{key}': device type '{dev.type}' is not supported (cpu, cuda, cuda:N, mps)")


@dataclass
class IntrinsicsConfig:
    """Camera intrinsics in pixels for the image size as stored on disk (before crop/resize)."""

    fx: NonNegFloat = 0.0  # 0 = the layout's own (all four or none)
    fy: NonNegFloat = 0.0
    cx: NonNegFloat = 0.0
    cy: NonNegFloat = 0.0
    width: NonNegInt = 0
    height: NonNegInt = 0
    distortion: list[float] = field(default_factory=list)


@dataclass
class ColorRegistrationConfig:
    """Resample colour into the depth camera for layouts whose colour and depth come from two
    uncalibrated cameras (7-Scenes). Colour camera pinhole (pixels, raw image size) and the depth-
    to-colour translation ``t`` [m] (colour-camera point = depth-camera point + t; rotation taken as
    identity). The depth camera keeps ``dataset.intrinsics``; poses are the depth camera's."""

    enabled: bool = False
    fx: NonNegFloat = 0.0
    fy: NonNegFloat = 0.0  # 0 = fx
    cx: NonNegFloat = 0.0
    cy: NonNegFloat = 0.0
    t: list[float] = field(default_factory=lambda: [0.0, 0.0, 0.0])


@dataclass
class DatasetConfig:
    """Where the frames come from. ``kind``: replica|scannet|tum|apartment|7scenes|synthetic."""

    kind: DatasetKind = "synthetic"
    path: str = ""
    depth_scale: NonNegFloat = 0.0  # 0 = the layout's default
    intrinsics: IntrinsicsConfig = field(default_factory=IntrinsicsConfig)
    color_registration: ColorRegistrationConfig = field(default_factory=ColorRegistrationConfig)
    crop_edge: NonNegInt = 0
    resize_width: Annotated[int, Range(8, zero_ok=True)] = 0  # 0 = keep; else >= 8 [px], aspect kept
    start: NonNegInt = 0
    frames: NonNegInt = 0  # 0 = all
    stride: PosInt = 1
    on_bad_frame: Literal["skip", "error"] = "skip"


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
    rate_hz: PosFloat = 10.0
    mode: Literal["lockstep", "realtime"] = "lockstep"
    speed: PosFloat = 1.0  # realtime only: >1 plays faster than recorded, <1 slower
    prefetch: NonNegInt = 20  # realtime only: frames a camera thread decodes ahead of their release (0 = at release)
    # realtime only: ... or as many as fit in this many MB when that is more (all when the replay fits), so
    # that decoding (7-Scenes: half a core at 10 Hz) is done before the clock starts, as a live camera's
    # costs the system nothing (bench/replay.py)
    preload_mb: NonNegFloat = 1000.0
    blackout: list[NonNegInt] = field(default_factory=list)  # [first, end) frame indices delivered black with zero depth
    perturb: list[PerturbConfig] = field(default_factory=list)  # applied in order to every delivered frame


@dataclass
class DriftConfig:
    """GT + random-walk drift per metre travelled, corrected at ``correct_at`` (frame index, -1 never)."""

    trans_per_m: NonNegFloat = 0.02  # metres of translation drift per metre travelled (std of the walk)
    rot_deg_per_m: NonNegFloat = 1.0
    correct_at: Annotated[int, Range(-1)] = -1
    seed: int = 0


@dataclass
class OrbConfig:
    vocab: str = ""  # path to ORBvoc.txt; empty = NGEL_ORB_VOCAB or the cached trained vocabulary
    n_features: PosInt = 1000
    scale_factor: Annotated[float, Range(1.0, lo_open=True)] = 1.2
    n_levels: PosInt = 8
    ini_th_fast: PosInt = 20
    min_th_fast: PosInt = 7
    th_depth: PosFloat = 40.0
    poll_every: PosInt = 1  # export keyframe poses every n frames
    worker: bool = True  # run ORB-SLAM3 in its own process
    # track: hand a keyframe to mapping when track() returns (at its tracking pose); export: when it shows
    # up in the keyframe export (after ORB-SLAM3's local mapping took it); ngel/tracking/orbslam3.py,
    # "Early keyframes"; auto = track in real-time replay, export in lock-step
    keyframe_signal: Literal["auto", "track", "export"] = "auto"


@dataclass
class ReplayTrackerConfig:
    """``--tracker replay``: hand back a recorded tracker's output (``ngel/tracking/recorded.py``).
    ``path``: a run folder recorded with ``tracker.record: true`` or its ``tracker_record.jsonl``
    (relative to the working directory)."""

    path: str = ""


@dataclass
class O3dConfig:
    """Open3D tensor RGB-D odometry (``ngel/tracking/o3d_odometry.py``); metres, degrees."""

    mode: Literal["frame_to_frame", "frame_to_model"] = "frame_to_frame"  # frame_to_model: TSDF voxel block grid ray-cast
    method: Literal["auto", "hybrid", "point_to_plane", "intensity"] = "auto"  # auto = hybrid (frame_to_frame),
    # point_to_plane (frame_to_model, as Open3D's dense SLAM; hybrid against the model's ray-cast colour
    # measured 10.2 vs 2.0 cm ATE on 60 redkitchen frames)
    iterations: list[PosInt] = field(default_factory=lambda: [10, 5, 3])  # per pyramid level, finest first
    depth_max: Annotated[float, Range(0, 100, lo_open=True)] = 3.0
    depth_diff: Annotated[float, Range(0, 1, lo_open=True)] = 0.07  # correspondence depth-outlier threshold
    min_fitness: Fraction = 0.1  # fewer valid correspondences -> frame lost
    max_translation_m: PosFloat = 0.3  # a larger step from the reference frame -> lost
    max_rotation_deg: Annotated[float, Range(0, 180, lo_open=True)] = 30.0
    voxel_size: Annotated[float, Range(0, 1, lo_open=True)] = 0.02  # frame_to_model
    block_resolution: Annotated[int, Range(1, 64)] = 8  # frame_to_model
    block_count: PosInt = 20000  # frame_to_model
    trunc_voxels: PosFloat = 8.0  # frame_to_model

    def __post_init__(self) -> None:
        if not self.iterations:
            raise ConfigError("config key 'tracker.o3d.iterations' must be a non-empty list of integers >= 1, got []")


@dataclass
class KeyframePolicyConfig:
    """Keyframe choice of the GT and drift trackers (``ngel.tracking.keyframe_policy.py``). ``policy``:
    rate (every ``tracker.keyframe_every``-th tracked frame) | motion (the default: a frame whose pose
    moved more than ``trans_m`` metres or ``rot_deg`` degrees from the last keyframe's, or the
    ``tracker.keyframe_every``-th tracked frame since it, whichever comes first; the first tracked
    frame is always a keyframe). Motion gave 7-Scenes 0-299 15 keyframes instead of 10 and
    synthetic/default 46 instead of 30: +0.85 / +0.86 dB, -1.18 / -0.28 cm (README, map quality)."""

    policy: Literal["rate", "motion"] = "motion"
    trans_m: PosFloat = 0.15
    rot_deg: PosFloat = 10.0


@dataclass
class TrackerConfig:
    """``kind``: a registered name (``ngel.registry.TRACKERS``: gt | drift | orb | o3d | replay | an installed
    ``ngel.trackers`` entry point) or ``package.module:Class``, checked by the registry before the
    run starts. ``options``: a third-party tracker's settings, validated against its ``Config``
    dataclass when the tracker is built (docs/plugins.md)."""

    kind: str = "gt"
    keyframe_every: PosInt = 10  # o3d and the rate policy: every k-th tracked frame is a keyframe; motion policy: at the latest
    keyframes: KeyframePolicyConfig = field(default_factory=KeyframePolicyConfig)  # gt/drift only
    drift: DriftConfig = field(default_factory=DriftConfig)
    orb: OrbConfig = field(default_factory=OrbConfig)
    o3d: O3dConfig = field(default_factory=O3dConfig)
    replay: ReplayTrackerConfig = field(default_factory=ReplayTrackerConfig)
    record: bool = False  # write every TrackResult to <run folder>/tracker_record.jsonl (for --tracker replay)
    options: dict[str, Any] = field(default_factory=dict)


@dataclass
class OctreeConfig:
    """Sparse octree over a cube of side ``bound`` metres centred at the sub-map origin (its anchor camera),
    moved just far enough that what the anchor sees fits (``ngel.octree.octree.view_center``)."""

    bound: PosFloat = 10.24
    voxel_size: PosFloat = 0.04  # finest level voxel edge [m]
    feature_levels: PosInt = 2  # finest levels carrying features (each coarser level doubles the voxel)
    feature_dim: PosInt = 8
    n_points_per_voxel: PosInt = 10
    truncation: NonNegFloat = 0.0  # >0: only trace voxels within this distance [m] of observed depth when training
    max_points_per_frame: PosInt = 20000
    feature_init_std: NonNegFloat = 0.01  # std of the normal init of new corner features
    train_far_margin: NonNegFloat = 0.1  # >0: training rays stop at observed depth + this [m] (occluded voxels skipped)
    render_min_transmittance: Fraction = 1e-4  # >0: evaluation renders stop a ray once its transmittance is below this (0: every sample decoded)
    render_normalize: bool = True  # renders divide depth and colour by the accumulated weight (ngel/render/normalize.py)


@dataclass
class DecoderConfig:
    """Occupancy and colour MLPs (``ngel/mapping/decoders.py``). ``occ_channels``: 0 = both decoders
    read all ``octree.feature_dim`` channels of the interpolated feature; k > 0 = the occupancy
    decoder reads the first k channels and the colour decoder the other ones (the paper's public
    configuration: 2 of 20). ``color_blocks``: hidden layers of the colour MLP (0 = ``blocks``)."""

    hidden: PosInt = 32
    blocks: PosInt = 2
    occ_channels: NonNegInt = 0  # 0 = both decoders read all channels; 2 helped the short screen, hurt make bench (README)
    color_blocks: NonNegInt = 0
    color_hidden: NonNegInt = 0  # 0 = hidden


@dataclass
class TrainConfig:
    rays_per_iter: PosInt = 5000
    iters_per_keyframe: NonNegInt = 30
    window: PosInt = 5  # newest keyframe + (window-1) earlier keyframes of the sub-map
    lr_features: NonNegFloat = 0.02
    lr_decoder: NonNegFloat = 0.005
    lambda_color: NonNegFloat = 1.0
    final_iters: NonNegInt = 0  # final refinement: extra iterations on all keyframes at the end of the sequence
    final_lr_end: Fraction = 1.0  # learning rates over the final refinement: cosine from 1x to this x (1 = constant)
    skip_weight: NonNegFloat = 1e-4  # >0: samples whose weight (no-grad pre-pass) is below this get no gradient pass
    first_iters: NonNegInt = 0  # warm-up: extra iterations after a sub-map's first keyframe
    rays_from: Literal["window", "all"] = "window"  # window: ``window``; all: every keyframe of the sub-map
    error_rays: Fraction = 0.0  # share of each iteration's rays drawn by recent tile error (ngel/mapping/error_tiles.py); 0 = uniform
    exposure: Literal["none", "affine"] = "none"  # affine: per-keyframe colour gain + bias learned with the map
    lr_exposure: NonNegFloat = 0.01
    final_from: Literal["keyframes", "frames"] = "keyframes"  # frames: the final refinement also draws from every tracked frame (ngel/mapping/frame_store.py)
    frame_pixels: PosInt = 20000  # final_from=frames: valid pixels kept per tracked non-keyframe frame
    frame_max: PosInt = 256  # final_from=frames: frames kept in all (a uniform sample; <= frame_max * frame_pixels * 19 B)
    exposure_gauge: Literal["first", "mean"] = "first"  # canonical colour = the anchor keyframe's exposure | the keyframes' mean (ngel/mapping/exposure.py)
    final_exposure: Literal["train", "freeze", "raw"] = "train"  # exposure table in the final refinement: trained (rates decayed like the rest) | frozen | not applied (raw colours)


@dataclass
class SubmapConfig:
    """Local map selection (``ngel.mapping.local_map_selection``): a keyframe joins the sub-map whose
    co-visibility score reaches ``covis_threshold``; ``covis_source`` depth (geometric, against the
    anchor and the keyframes older than the last ``covis_recent``) | tracker (``Keyframe.covisible``)."""

    covis_threshold: Fraction = 0.3
    covis_source: Literal["depth", "tracker"] = "depth"
    covis_recent: NonNegInt = 10  # latest keyframes of the sequence not used as revisit evidence
    new_every: NonNegInt = 0  # no-lms ablation: new sub-map every N keyframes
    ft_threshold_m: NonNegFloat = 0.01
    ft_threshold_deg: NonNegFloat = 0.5
    ft_iters_per_keyframe: NonNegInt = 10  # fine-tuning iterations scheduled per keyframe of a moved sub-map
    ft_iters_per_step: NonNegInt = 10  # fine-tuning iterations after each new keyframe, at least (0: all at the end)
    ft_within_keyframes: NonNegInt = 10  # a loop's fine-tuning ends within this many keyframes (0: no bound)


@dataclass
class ScheduleConfig:
    """When training runs (``ngel/mapping/scheduler.py``). ``kind``: fixed (each keyframe trains
    ``train.iters_per_keyframe`` iterations when it arrives; then a step of fine-tuning, at least
    ``submaps.ft_iters_per_step``, sized to end a loop's within ``submaps.ft_within_keyframes`` keyframes) | budgeted (time-budgeted: a keyframe is inserted and gets a first block at once, the rest
    of its schedule, fine-tuning and backfill run in idle time, newest first, pre-empted by the next
    keyframe; needs the real-time clock) | auto (budgeted in real-time replay, fixed in lock-step).
    ``integrate_iters``: own iterations after which an inserted keyframe counts as integrated; they are
    *integration iterations*, whose rays come from that keyframe alone (``integrate_from: keyframe``) or
    from its training window like every other iteration (``window``, the old behaviour).
    ``rays_per_iter``: rays of every iteration of this schedule (0 = ``train.rays_per_iter``): a unit is
    one iteration, so this bounds how long a new keyframe waits and what integration costs.
    ``threads``: torch threads of the mapping thread (0 = torch's default, the core count): 1 leaves a
    core to tracking; 2 threads beside ORB-SLAM3's oversubscribe 2 cores (OpenMP teams wait on a
    descheduled member: keyframe insertion 0.5-5 s instead of 0.15 s under load). ``nice``: the mapping
    thread's niceness above the process's (Linux threads have their own), so tracking gets the CPU first
    (not applied to the thread that built the mapper). ``nice_for``: all (every unit at ``+nice``) |
    background (insertion and the integration iterations run at the process's niceness, every other
    unit at ``+nice``; where the OS refuses to lower a thread's niceness again, i.e. without CAP_SYS_NICE
    or an RLIMIT_NICE that allows it, the thread stays at ``+nice`` from its first background unit on).
    ``backfill``: owed (idle time serves the owed schedules) | continuous (and then extra iterations on
    the least-trained keyframe) | off (first blocks and fine-tuning only). ``finish``: stop (the map is
    what the budget gave when the sequence ended, except that the last keyframe still gets its
    integration iterations) | drain (run the owed work at the end)."""

    kind: Literal["auto", "fixed", "budgeted"] = "auto"
    integrate_iters: PosInt = 3
    integrate_from: Literal["keyframe", "window"] = "keyframe"
    rays_per_iter: NonNegInt = 1000  # the paper's M; 3 x 1000 keyframe rays = its share of 3 x 5000 over 5 keyframes
    threads: NonNegInt = 1
    nice: Annotated[int, Range(0, 19)] = 19  # the mapping thread's niceness above the process's (tracking first)
    nice_for: Literal["all", "background"] = "all"  # which units run at +nice
    first_block_max: PosInt = 10  # iterations at most in a keyframe's first block
    busy_fraction: Fraction = 0.8  # share of the keyframe interval a first block may fill
    backfill: Literal["owed", "continuous", "off"] = "owed"
    age_every: Annotated[int, Range(2)] = 4  # every n-th unit of a tier goes to its longest-waiting job
    cost_window: PosInt = 20  # medians over the last n measured costs / keyframe intervals
    finish: Literal["stop", "drain"] = "stop"


PRECISIONS: tuple[str, ...] = typing.get_args(Precision)


@dataclass
class VariantConfig:
    """Sub-map manager behaviour switches; the harness's named ablations (``--ablate``) set these
    before the mapper is built. ``selection``: covis (local map selection by co-visibility) |
    every_n (no-lms: new sub-map every ``submaps.new_every`` keyframes) | single (one map per tracker
    map, retrained on loop closure); ``fusion``: uncertainty (lowest sigma^2 per pixel, the paper's) |
    nearest_anchor | observation_weight (not the paper's: the render whose keyframes observed its
    surface most, sum of 1 / z^2; sigma^2 where none did; :func:`ngel.render.fusion.fuse_observation_weight`)."""

    selection: Literal["covis", "every_n", "single"] = "covis"
    adjust: bool = True  # loop-closing stage 1: sub-maps take their anchor's corrected pose
    finetune: bool = True  # loop-closing stage 2: fine-tune moved sub-maps
    fusion: Literal["uncertainty", "nearest_anchor", "observation_weight"] = "uncertainty"


@dataclass
class TsdfConfig:
    """TSDF fusion on Open3D's voxel block grid (``--mapper tsdf``). ``integrate``: every_frame
    (each tracked frame at its tracked pose) | keyframes. Depth beyond ``depth_max`` [m] is ignored;
    the truncation distance is ``trunc_voxels`` voxels."""

    voxel_size: PosFloat = 0.02  # [m]
    integrate: Literal["every_frame", "keyframes"] = "every_frame"
    block_resolution: PosInt = 8  # voxels per block edge
    trunc_voxels: PosFloat = 8.0
    depth_max: PosFloat = 6.0  # [m]
    weight_threshold: NonNegFloat = 1.0  # ray casting / meshing ignore voxels observed fewer times
    initial_blocks: PosInt = 10000  # hash map capacity at start (grows as needed)


@dataclass
class MapperConfig:
    """``kind``: a registered name (``ngel.registry.MAPPERS``: none | octree | ngel | tsdf | an
    installed ``ngel.mappers`` entry point) or ``package.module:Class``, checked by the registry
    before the run starts; ``options``: a third-party mapper's settings, validated against its
    ``Config`` dataclass when it is built."""

    kind: str = "none"
    octree: OctreeConfig = field(default_factory=OctreeConfig)
    decoder: DecoderConfig = field(default_factory=DecoderConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    submaps: SubmapConfig = field(default_factory=SubmapConfig)
    variant: VariantConfig = field(default_factory=VariantConfig)
    schedule: ScheduleConfig = field(default_factory=ScheduleConfig)
    tsdf: TsdfConfig = field(default_factory=TsdfConfig)
    ablations: list[Ablation] = field(default_factory=list)  # names applied (record; see bench/ablations.py)
    precision: Precision = "fp32"  # decoder matmuls under torch.autocast (features, Adam state stay fp32)
    options: dict[str, Any] = field(default_factory=dict)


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
    n_random: NonNegInt = 100  # 0 = no random protocol
    every: NonNegInt = 5  # 0 = no every-k protocol
    first_frame: NonNegInt = 0  # only replayed frames at or after this sequence position are evaluated (e.g. after a loop)
    random_from_start: bool = False  # True: first_frame restricts the every-k views only; the random ones span the whole sequence
    gt_pose: bool = True  # also render at the GT-aligned reference pose (False: at the final estimate only; tracker != gt)
    seed: int = 0
    mesh_samples: PosInt = 200000
    lpips: bool = True
    # loop-closure figure input (renders/loop): a few small renders at each loop event, drawn in the mapping
    # thread before and after sub-map adjustment and after fine-tuning. auto = in lock-step replay only: in
    # real-time replay they would spend the mapper's time (~1 s a stage on the 2-core CPU) | on | off
    loop_figure: Literal["auto", "on", "off"] = "auto"
    # colour of the evaluation views: canonical (the map's own colour, no per-view correction) | keyframes (seen
    # through the exposure of the sub-map's keyframes nearest in time, interpolated; needs mapper.train.exposure:
    # affine; ngel/mapping/exposure.py). Nothing of the evaluated view is used either way.
    exposure: Literal["canonical", "keyframes"] = "canonical"
    diagnostics: DiagnosticsConfig = field(default_factory=DiagnosticsConfig)


@dataclass
class RunConfig:
    name: str = ""
    seed: int = 0
    device: Annotated[str, Device()] = "cpu"  # cpu | cuda[:N] | mps, and present in this torch build
    threads: NonNegInt = 0  # 0 = torch default
    checkpoint_every: NonNegInt = 10  # lock-step: checkpoint the run every N keyframes (0 = never)
    memory_cap_mb: NonNegFloat = 0.0  # refuse to grow the map past this (0 = half the available RAM)
    dataset: DatasetConfig = field(default_factory=DatasetConfig)
    replay: ReplayConfig = field(default_factory=ReplayConfig)
    tracker: TrackerConfig = field(default_factory=TrackerConfig)
    mapper: MapperConfig = field(default_factory=MapperConfig)
    eval: EvalConfig = field(default_factory=EvalConfig)

    def __post_init__(self) -> None:
        if self.eval.exposure == "keyframes" and (self.mapper.train.exposure != "affine"
                                                  or self.mapper.kind not in ("octree", "ngel")):
            raise ConfigError("config key 'eval.exposure': keyframes needs the keyframes' exposure model "
                              f"(mapper.kind octree or ngel with mapper.train.exposure: affine), got mapper.kind: "
                              f"{self.mapper.kind}, mapper.train.exposure: {self.mapper.train.exposure}")


# ----------------------------------------------------------------------------- loading

def _field_types(cls: type) -> dict[str, Any]:
    hints = typing.get_type_hints(cls, include_extras=True)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)}


def _coerce(value: Any, tp: Any, key: str) -> Any:
    origin = typing.get_origin(tp)
    if origin is Annotated:
        base, *marks = typing.get_args(tp)
        out = _coerce(value, base, key)
        for m in marks:
            if isinstance(m, Range) and not m.ok(out):
                raise ConfigError(f"config key '{key}' must be {m.describe()}, got {value!r}")
            if isinstance(m, Device):
                check_device(out, key)
        return out
    if origin is Literal:
        choices = typing.get_args(tp)
        if value not in choices:
            close = difflib.get_close_matches(str(value), [str(c) for c in choices], n=1, cutoff=0.5)
            hint = f"; did you mean '{close[0]}'?" if close else ""
            raise ConfigError(f"config key '{key}' must be one of {', '.join(map(str, choices))}, "
                              f"got {value!r}{hint}")
        return value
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
        if tp is float and not Range().ok(out):
            raise ConfigError(f"config key '{key}' must be a finite number, got {value!r}")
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
        text = read_text(path, "config file")
    except TextFileError as e:
        raise ConfigError(str(e)) from None
    try:
        data = yaml.safe_load(text) or {}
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


def set_dotted(tree: dict, key: str, value: Any) -> None:
    """``tree[a][b]... = value`` for ``key`` 'a.b...' (sections created; ConfigError where one is not a mapping)."""
    parts = key.split(".")
    node = tree
    for p in parts[:-1]:
        node = node.setdefault(p, {})
        if not isinstance(node, dict):
            raise ConfigError(f"config key '{key}': '{p}' is not a section")
    node[parts[-1]] = value


def _check_relations(cfg: RunConfig) -> RunConfig:
    """Constraints between fields (each field's own domain is checked by its type)."""
    bo = cfg.replay.blackout
    if bo and (len(bo) != 2 or bo[0] >= bo[1]):
        raise ConfigError(f"config key 'replay.blackout' must be [first, end) with first < end, got {bo}")
    orb = cfg.tracker.orb
    if orb.min_th_fast > orb.ini_th_fast:
        raise ConfigError(f"config key 'tracker.orb.min_th_fast' ({orb.min_th_fast}) must be <= "
                          f"'tracker.orb.ini_th_fast' ({orb.ini_th_fast})")
    abl = cfg.mapper.ablations
    if "no-lms" in abl and "single-map" in abl:
        raise ConfigError("config key 'mapper.ablations': 'no-lms' and 'single-map' contradict each other")
    occ, fdim = cfg.mapper.decoder.occ_channels, cfg.mapper.octree.feature_dim
    if occ >= fdim:
        raise ConfigError(f"config key 'mapper.decoder.occ_channels' ({occ}) must be < 'mapper.octree.feature_dim' "
                          f"({fdim}): the colour decoder needs at least one channel")
    t = cfg.dataset.color_registration.t
    if len(t) != 3:
        raise ConfigError(f"config key 'dataset.color_registration.t' must have 3 values [m], got {t}")
    return cfg


def load_config(path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> RunConfig:
    """Build a RunConfig from an optional YAML file plus dotted overrides (CLI)."""
    tree = load_yaml_tree(path) if path else {}
    for k, v in (overrides or {}).items():
        set_dotted(tree, k, v)
    return _check_relations(_build(RunConfig, tree))


def build_section(cls: type, data: Any, key: str) -> Any:
    """Validate ``data`` (a mapping) against dataclass ``cls`` as every config section is (unknown keys
    named with the closest valid one, values coerced to the field types); ``key`` is its dotted path."""
    return _coerce(data if data is not None else {}, cls, key)


def config_from_dict(tree: dict[str, Any]) -> RunConfig:
    return _check_relations(_build(RunConfig, tree))


def to_dict(cfg: Any) -> dict[str, Any]:
    return dataclasses.asdict(cfg)


def dump_yaml(cfg: Any) -> str:
    return yaml.safe_dump(to_dict(cfg), sort_keys=False)
