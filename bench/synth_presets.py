"""Synthetic scenes by name: a missing folder whose name is a preset is generated on first use.

The two generators are :mod:`bench.synth` (the single hard-texture room and its parametrised
variants) and :mod:`bench.apartment` (the multi-room walk); this module is the one place that knows
both, so neither imports the other's presets (no import cycle).
"""
from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING

from bench import apartment
from bench.synth import PRESETS, generate, preset_for

if TYPE_CHECKING:
    from ngel.config import DatasetConfig


def ensure_synthetic(cfg: DatasetConfig) -> Path:
    """The synthetic sequence at ``cfg.path`` (relative to the repo root), generated if absent.

    Generation parameters come from the folder name (see ``preset_for``): ``default`` = 300 frames
    640x480 seed 0 loop, ``tiny`` = 40 frames 160x120 seed 0 loop; ``apartment`` / ``apartment_tiny``
    are the multi-room walk of ``bench.apartment`` (``APARTMENT_PRESETS``).
    """
    from bench.loaders.base import DataError
    from bench.loaders.common import resolve_path

    path = resolve_path(cfg.path)
    if path.exists():
        return path
    if path.name in apartment.APARTMENT_PRESETS:
        return apartment.generate_apartment(path, **apartment.APARTMENT_PRESETS[path.name])
    params = preset_for(path.name)
    if params is None:
        known = ", ".join([*PRESETS, *apartment.APARTMENT_PRESETS])
        raise DataError(f"{path}: no such folder, and '{path.name}' is not a synthetic preset "
                        f"({known}, or f<frames>_<W>x<H>_s<seed>[_loop]); run `bench synth --out {path}`")
    return generate(path, **params)
