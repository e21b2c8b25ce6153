"""Named ablations of the paper (Sec. V-D): each name is a patch of typed ``mapper.variant`` fields,
applied to the config before the mapper is built (the mapper never sees the names).

- ``no-ft``: skip loop-closing stage 2 (fine-tuning of moved sub-maps);
- ``no-adjust``: skip both stages, sub-maps keep their old poses;
- ``no-lms``: no local-map selection, a new sub-map every ``mapper.submaps.new_every`` keyframes;
- ``single-map``: one map for the whole scene, retrained on loop closure;
- ``no-uncertainty``: fuse sub-maps by nearest anchor instead of lowest sigma^2.
"""
from __future__ import annotations

import dataclasses
import typing

from bench.errors import BenchError
from ngel.config import Ablation, RunConfig

ABLATIONS: tuple[str, ...] = typing.get_args(Ablation)  # the closed set lives in the config
PATCHES: dict[str, dict[str, object]] = {
    "no-ft": {"finetune": False},
    "no-adjust": {"adjust": False},
    "no-lms": {"selection": "every_n"},
    "single-map": {"selection": "single"},
    "no-uncertainty": {"fusion": "nearest_anchor"},
}
if set(PATCHES) != set(ABLATIONS):  # pragma: no cover - a programming error, caught at import
    raise ImportError(f"bench.ablations: PATCHES {sorted(PATCHES)} != config Ablation {sorted(ABLATIONS)}")


def parse_ablations(text: str | list[str] | None) -> list[str]:
    if not text:
        return []
    items = text.split(",") if isinstance(text, str) else [x for t in text for x in t.split(",")]
    items = [x.strip() for x in items if x.strip()]
    for a in items:
        if a not in ABLATIONS:
            raise BenchError(f"unknown ablation '{a}' (choose from {', '.join(ABLATIONS)})")
    if "no-lms" in items and "single-map" in items:
        raise BenchError("ablations 'no-lms' and 'single-map' contradict each other")
    return sorted(set(items), key=ABLATIONS.index)


def apply_ablations(cfg: RunConfig) -> RunConfig:
    """``cfg`` with ``mapper.variant`` patched by the ablations named in ``mapper.ablations``
    (validated; idempotent, so a resumed run's saved config stays the same)."""
    names = parse_ablations(list(cfg.mapper.ablations))
    patch: dict[str, object] = {}
    for a in names:
        patch.update(PATCHES[a])
    if not patch:
        return cfg
    variant = dataclasses.replace(cfg.mapper.variant, **patch)
    return dataclasses.replace(cfg, mapper=dataclasses.replace(cfg.mapper, ablations=names, variant=variant))
