"""Run options -> resolved :class:`~ngel.config.RunConfig` (the library behind ``bench run``'s flags).

``bench run``, ``bench sweep`` and the regression cases all describe a run by the same options
(``scene``, ``tracker``, ``set``, ...); :func:`run_config` maps them onto config keys, so harness
libraries build configs without a command-line round trip (argv -> argparse).
"""
from __future__ import annotations

import re
import typing
from pathlib import Path
from typing import Any, Mapping

from bench.ablations import parse_ablations
from bench.errors import BenchError
from bench.scenes import CONFIGS, resolve_scene
from ngel.config import DatasetConfig, ReplayConfig, RunConfig, load_config, parse_override

REPO = Path(__file__).resolve().parent.parent

# option -> config key (dotted)
FLAG_KEYS = {
    "dataset": "dataset.kind", "path": "dataset.path", "tracker": "tracker.kind", "mapper": "mapper.kind",
    "start": "dataset.start", "frames": "dataset.frames", "stride": "dataset.stride", "mode": "replay.mode",
    "speed": "replay.speed", "seed": "seed", "vocab": "tracker.orb.vocab", "on_bad_frame": "dataset.on_bad_frame",
}


def _choices(cls: type, name: str) -> tuple[str, ...]:
    """The closed set of a ``Literal`` config field (the config is the one place that lists it)."""
    return typing.get_args(typing.get_type_hints(cls)[name])


# tracker / mapper names are open (plugins) and checked by the component registry (ngel.registry)
CHOICES = {"mode": _choices(ReplayConfig, "mode"), "on_bad_frame": _choices(DatasetConfig, "on_bad_frame")}
_TYPES = {"start": int, "frames": int, "stride": int, "seed": int, "speed": float}
CONFIG_OPTIONS = ("scene", "config", *FLAG_KEYS, "ablate", "set")
# options that steer the runner, not the config (accepted and ignored here)
RUNNER_OPTIONS = ("no_resample", "out", "quiet", "if_present", "resume", "overwrite", "viewer")


def _typed(name: str, v: Any) -> Any:
    if name in _TYPES:
        try:
            return _TYPES[name](str(v))
        except ValueError:
            raise BenchError(f"option {name}: invalid {_TYPES[name].__name__} value: '{v}'") from None
    v = str(v)
    if name in CHOICES and v not in CHOICES[name]:
        raise BenchError(f"option {name}: invalid choice: '{v}' (choose from {', '.join(CHOICES[name])})")
    return v


def _overrides_of(sets: Any) -> dict[str, Any]:
    """``set`` as a list of ``key=value`` strings (values YAML-parsed) or a mapping key -> value
    (a string value is YAML-parsed, others are taken as they are)."""
    out: dict[str, Any] = {}
    if isinstance(sets, Mapping):
        for k, v in sets.items():
            out[str(k)] = parse_override(f"{k}={v}")[1] if isinstance(v, str) else v
        return out
    for s in sets or ():
        k, v = parse_override(str(s))
        out[k] = v
    return out


def run_config(options: Mapping[str, Any]) -> RunConfig:
    """The resolved config of one run. ``options``: ``scene`` (configs/<dataset>/<scene>.yaml) or
    ``config`` (a YAML path), the flags of :data:`FLAG_KEYS`, ``ablate`` (comma-separated names, one
    string or a list) and ``set`` (overrides, see :func:`_overrides_of`). ``None`` = not given."""
    bad = set(options) - set(CONFIG_OPTIONS) - set(RUNNER_OPTIONS)
    if bad:
        raise BenchError(f"unknown run option(s) {', '.join(sorted(bad))}")
    scene, config = options.get("scene"), options.get("config")
    path = Path(config) if config else (resolve_scene(scene) if scene else CONFIGS / "base.yaml")
    overrides: dict[str, Any] = {}
    for flag, key in FLAG_KEYS.items():
        v = options.get(flag)
        if v is not None:
            overrides[key] = _typed(flag, v)
    ablate = options.get("ablate")
    abl = parse_ablations([ablate] if isinstance(ablate, str) else ablate)
    if abl:
        overrides["mapper.ablations"] = abl
    overrides.update(_overrides_of(options.get("set")))
    cfg = load_config(path, overrides)
    if not cfg.name:
        cfg.name = scene.replace("/", "_") if scene else (Path(cfg.dataset.path).name or cfg.dataset.kind)
    return cfg


def default_out(cfg: RunConfig) -> Path:
    """results/runs/<name>-<tracker>-<mapper>[-<ablations>]."""
    tag = "-".join([cfg.name, cfg.tracker.kind, cfg.mapper.kind] + cfg.mapper.ablations)
    return REPO / "results" / "runs" / re.sub(r"[^A-Za-z0-9_.+-]", "_", tag)
