"""Named ablations of the paper (Sec. V-D), applied as config patches / mapper switches.

- ``no-ft``: skip loop-closing stage 2 (fine-tuning of moved sub-maps);
- ``no-adjust``: skip both stages, sub-maps keep their old poses;
- ``no-lms``: no local-map selection, a new sub-map every ``mapper.submaps.new_every`` keyframes;
- ``single-map``: one map for the whole scene, retrained on loop closure;
- ``no-uncertainty``: fuse sub-maps by nearest anchor instead of lowest sigma^2.
"""
from __future__ import annotations

import typing

from bench.errors import BenchError
from ngel.config import Ablation

ABLATIONS: tuple[str, ...] = typing.get_args(Ablation)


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
