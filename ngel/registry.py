"""Typed component registry: trackers and mappers by name (the plugin API; docs/plugins.md).

A component is built by a *factory* ``factory(section, ctx)``: ``section`` is the typed config
section it reads (``TrackerConfig`` / ``MapperConfig``), ``ctx`` the dependencies the caller hands
it (``TrackerContext`` / ``MapperContext``); nothing is attached to a component after it is built.

Names resolve, in order, to: a built-in (one line each at the bottom of this module), an installed
Python entry point in the group ``ngel.trackers`` / ``ngel.mappers``, or ``package.module:Class``.
A third-party entry is a class ``Class(config, ctx)`` whose optional nested ``Config`` dataclass
types its settings, given as ``tracker.options`` / ``mapper.options`` and validated like every
other config key (unknown keys named, values coerced) before anything runs. Errors are one-line
``ConfigError``s naming the component.
"""
from __future__ import annotations

import dataclasses
import difflib
import importlib
from importlib import metadata
from typing import Any, Callable

from ngel.config import ConfigError, MapperConfig, RunConfig, TrackerConfig, build_section
from ngel.mapping.base import LoopHook, MapperContext, MapperInput  # noqa: F401  (LoopHook re-exported for plugins)
from ngel.tracking.base import TrackerContext

TRACKER_GROUP = "ngel.trackers"
MAPPER_GROUP = "ngel.mappers"

Factory = Callable[[Any, Any], Any]
REQUIRED = {"tracker": ("track", "final_trajectory", "close"),
            "mapper": ("inputs", "add_keyframe", "update_poses", "finish", "render", "extract_mesh",
                       "memory_bytes", "stats")}


class _PluginFactory:
    """Adapts a third-party class ``Class(config, ctx)`` to a factory: its settings are the section's
    ``options`` validated against ``Class.Config`` (a dataclass) when it has one, else must be empty."""

    def __init__(self, cls: type, label: str, role: str) -> None:
        self.cls, self.label, self.role = cls, label, role
        cfg_cls = vars(cls).get("Config") if isinstance(cls, type) else None
        if cfg_cls is not None and not dataclasses.is_dataclass(cfg_cls):
            raise ConfigError(f"{role} '{label}': its Config must be a dataclass")
        self.config_cls = cfg_cls

    def settings(self, section: TrackerConfig | MapperConfig) -> Any:
        key = f"{self.role}.options"
        if self.config_cls is None:
            if section.options:
                raise ConfigError(f"config key '{key}': {self.role} '{self.label}' takes no options "
                                  f"(got {', '.join(map(str, section.options))})")
            return None
        return build_section(self.config_cls, section.options, key)

    def __call__(self, section: TrackerConfig | MapperConfig, ctx: Any) -> Any:
        obj = self.cls(self.settings(section), ctx)
        missing = [n for n in REQUIRED[self.role] if not hasattr(obj, n)]  # API check, once, at build
        if self.role == "mapper" and not missing and obj.inputs is MapperInput.FRAMES and not hasattr(obj, "add_frame"):
            missing.append("add_frame")
        if missing:
            raise ConfigError(f"{self.role} '{self.label}' does not implement the {self.role} protocol: "
                              f"missing {', '.join(missing)} (docs/plugins.md)")
        return obj


def _load_object(ref: str, what: str) -> Any:
    """``package.module:attr`` -> the object, or ConfigError naming what failed."""
    mod_name, _, attr = ref.partition(":")
    if not mod_name or not attr:
        raise ConfigError(f"{what} '{ref}': expected package.module:Name")
    try:
        mod = importlib.import_module(mod_name)
    except ImportError as e:
        raise ConfigError(f"{what} '{ref}': cannot import module '{mod_name}' ({type(e).__name__}: {e})") from None
    obj = mod
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise ConfigError(f"{what} '{ref}': module '{mod_name}' has no attribute '{attr}'") from None
    return obj


class Registry:
    """Names -> factories for one role (``tracker`` or ``mapper``)."""

    def __init__(self, role: str, group: str) -> None:
        self.role, self.group = role, group
        self._builtin: dict[str, Factory | str] = {}

    def add(self, name: str, factory: Factory | str) -> None:
        """Register a built-in: ``factory(section, ctx)`` or a lazy ``"package.module:function"``."""
        if name in self._builtin:
            raise ValueError(f"{self.role} '{name}' is registered twice")
        self._builtin[name] = factory

    def builtin_names(self) -> list[str]:
        return list(self._builtin)

    def entry_point_names(self) -> list[str]:
        return sorted(ep.name for ep in metadata.entry_points(group=self.group) if ep.name not in self._builtin)

    def names(self) -> list[str]:
        return self.builtin_names() + self.entry_point_names()

    def resolve(self, kind: str) -> Factory:
        """The factory for ``kind`` (built-in name, entry-point name or ``package.module:Class``)."""
        if kind in self._builtin:
            f = self._builtin[kind]
            if isinstance(f, str):
                f = _load_object(f, self.role)
            return f
        eps = [ep for ep in metadata.entry_points(group=self.group) if ep.name == kind]
        if eps:
            ep = eps[0]
            try:
                obj = ep.load()
            except Exception as e:  # a broken plugin is reported, not raised through
                raise ConfigError(f"{self.role} '{kind}' (entry point {ep.value} in group {self.group}) "
                                  f"failed to load: {type(e).__name__}: {e}") from None
            return self._adapt(obj, kind)
        if ":" in kind:
            return self._adapt(_load_object(kind, self.role), kind)
        close = difflib.get_close_matches(kind, self.names(), n=1, cutoff=0.5)
        hint = f"; did you mean '{close[0]}'?" if close else ""
        raise ConfigError(f"config key '{self.role}.kind': unknown {self.role} '{kind}' (choose from "
                          f"{', '.join(self.names())}, or package.module:Class){hint}")

    def _adapt(self, obj: Any, label: str) -> Factory:
        if not isinstance(obj, type):
            raise ConfigError(f"{self.role} '{label}': expected a class taking (config, ctx), got {type(obj).__name__}")
        return _PluginFactory(obj, label, self.role)

    def check(self, section: TrackerConfig | MapperConfig) -> None:
        """Resolve ``section.kind`` and validate its options without building anything."""
        f = self.resolve(section.kind)
        if isinstance(f, _PluginFactory):
            f.settings(section)
        elif section.options:
            raise ConfigError(f"config key '{self.role}.options': the built-in {self.role} '{section.kind}' "
                              f"has typed sections instead (got {', '.join(map(str, section.options))})")

    def build(self, section: TrackerConfig | MapperConfig, ctx: Any) -> Any:
        """The component; a tracker with ``tracker.record`` comes wrapped in a ``RecordingTracker``
        writing ``<ctx.work_dir>/tracker_record.jsonl`` (``ngel/tracking/recorded.py``)."""
        self.check(section)
        obj = self.resolve(section.kind)(section, ctx)
        if isinstance(section, TrackerConfig) and section.record:
            from ngel.tracking.recorded import RECORD, RecordingTracker

            obj = RecordingTracker(obj, ctx.work_dir / RECORD, section.kind)
        return obj


TRACKERS = Registry("tracker", TRACKER_GROUP)
MAPPERS = Registry("mapper", MAPPER_GROUP)


def check(cfg: RunConfig) -> None:
    """Fail fast (before a run folder is touched) on an unknown component or invalid options."""
    TRACKERS.check(cfg.tracker)
    MAPPERS.check(cfg.mapper)


# ----------------------------------------------------------------------------- built-ins
def _gt(t: TrackerConfig, ctx: TrackerContext):
    from ngel.tracking.gt import GTTracker

    return GTTracker(t.keyframe_every, t.keyframes)


def _drift(t: TrackerConfig, ctx: TrackerContext):
    from ngel.tracking.drift import DriftTracker

    d = t.drift
    return DriftTracker(t.keyframe_every, d.trans_per_m, d.rot_deg_per_m, d.correct_at, d.seed, t.keyframes)


def _orb(t: TrackerConfig, ctx: TrackerContext):
    from ngel.tracking.orbslam3 import make_tracker

    vocab = ctx.resolve_vocab(t.orb.vocab) if ctx.resolve_vocab is not None else t.orb.vocab
    orb = t.orb
    if orb.keyframe_signal == "auto":  # early keyframes where latency counts: real-time replay
        orb = dataclasses.replace(orb, keyframe_signal="track" if ctx.realtime else "export")
    return make_tracker(vocab, ctx.intrinsics, orb, log_path=ctx.work_dir / "orbslam3.log",
                        depth_scale=1.0, work_dir=ctx.work_dir, fps=ctx.fps)


def _o3d(t: TrackerConfig, ctx: TrackerContext):
    from ngel.tracking.o3d_odometry import O3dOdometryTracker

    return O3dOdometryTracker(ctx.intrinsics, t.o3d, t.keyframe_every)


def _replay(t: TrackerConfig, ctx: TrackerContext):
    from ngel.tracking.recorded import RecordedTracker

    if not t.replay.path:
        raise ConfigError("config key 'tracker.replay.path': --tracker replay needs a run folder recorded with "
                          "tracker.record=true (or its tracker_record.jsonl)")
    return RecordedTracker(t.replay.path)


def _none(m: MapperConfig, ctx: MapperContext):
    return None


def _octree(m: MapperConfig, ctx: MapperContext):
    from ngel.mapping.budgeted import with_schedule
    from ngel.mapping.octree_mapper import OctreeMapper

    return with_schedule(OctreeMapper(m, ctx), m, ctx)


def _ngel(m: MapperConfig, ctx: MapperContext):
    from ngel.mapping.budgeted import with_schedule
    from ngel.mapping.manager import SubmapManager

    return with_schedule(SubmapManager(m, ctx), m, ctx)


TRACKERS.add("gt", _gt)
TRACKERS.add("drift", _drift)
TRACKERS.add("orb", _orb)
TRACKERS.add("o3d", _o3d)
TRACKERS.add("replay", _replay)
MAPPERS.add("none", _none)
MAPPERS.add("octree", _octree)
MAPPERS.add("ngel", _ngel)
MAPPERS.add("tsdf", "ngel.mapping.tsdf:build")
