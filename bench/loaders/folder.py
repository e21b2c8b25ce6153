"""Open any dataset folder by its layout (for the ``bench data`` commands): detection + evenly spaced picks."""
from __future__ import annotations

from pathlib import Path

import numpy as np


def open_folder(path: Path, kind: str | None = None):
    """The sequence at ``path`` (layout detected when ``kind`` is None). Raises DataError."""
    from bench.loaders import DataError, detect_kind, open_sequence
    from ngel.config import DatasetConfig

    path = Path(path).expanduser().absolute()
    if kind is None:
        kind = detect_kind(path)
        if kind is None:
            raise DataError(f"{path}: not a folder of any known dataset layout; pass --dataset")
    return open_sequence(DatasetConfig(kind=kind, path=str(path)))


def evenly_spaced(n: int, samples: int) -> list[int]:
    """Up to ``samples`` frame indices spread evenly over [0, n - 1], first and last included."""
    return sorted(set(np.linspace(0, n - 1, min(samples, n)).round().astype(int).tolist()))
