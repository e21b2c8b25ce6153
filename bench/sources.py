"""Where each dataset comes from and where it goes: official archive URLs, the archive's top folder,
the loader layout it is placed in (paths as ``configs/`` uses them, relative to ``datasets/data``),
and the ``bench data fetch`` command that creates a given dataset folder. No I/O (see
:mod:`bench.fetch`)."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from bench.errors import BenchError


NICE_SLAM = "https://cvg-data.inf.ethz.ch/nice-slam/data"
TUM = "https://cvg.cit.tum.de/rgbd/dataset"
SEVEN_SCENES = "http://download.microsoft.com/download/2/8/5/28564B23-0828-408F-8631-23B1EFF1DAC8"
SEVEN_SCENES_NAMES = ("chess", "fire", "heads", "office", "pumpkin", "redkitchen", "stairs")
SCANNET_LICENCE = (
    "ScanNet needs its terms of use signed first: fill in the form linked from the ScanNet repository's "
    "README (ScanNet/ScanNet on GitHub), run the download-scannet.py script you then receive with --id SCENE "
    "(it writes scans/SCENE/SCENE.sens), then: bench data fetch scannet SCENE --url file:///path/to/SCENE.sens "
    "(or a zip/tar of an exported SCENE/frames/ folder)")


class FetchError(BenchError):
    """A download, checksum or unpack step failed (one line; nothing half-unpacked is left)."""


@dataclass(frozen=True)
class Source:
    """What to fetch: ``kind`` (loader layout), ``url`` (None: no public source), ``archive``
    (file name the checksum is kept under), ``root`` (folder inside the archive holding the
    data), ``target`` (final folder relative to OUT), ``sequences``: folders relative to target
    that are dataset sequences (checked with ``bench data check``); empty = target itself."""

    kind: str
    url: str | None
    archive: str
    root: str
    target: str
    sequences: tuple[str, ...] = ()


def tum_name(seq: str) -> str:
    """``fr1_desk`` / ``freiburg1_desk`` / ``rgbd_dataset_freiburg1_desk`` -> the TUM folder name."""
    s = seq.strip().removeprefix("rgbd_dataset_")
    if s.startswith("fr") and s[2:3].isdigit():
        s = "freiburg" + s[2:]
    if not (s.startswith("freiburg") and s[8:9].isdigit() and s[9:10] == "_" and len(s) > 10):
        raise FetchError(f"tum sequence '{seq}': expected a name like fr1_desk or rgbd_dataset_freiburg1_desk")
    return "rgbd_dataset_" + s


def source(dataset: str, name: str | None = None) -> Source:
    """The Source of ``dataset`` (replica | tum SEQ | scannet SCENE | 7scenes SCENE | apartment)."""
    d = dataset.lower()
    if d == "replica":
        return Source("replica", f"{NICE_SLAM}/Replica.zip", "Replica.zip", "Replica", "Replica",
                      ("room0", "room1", "room2", "office0", "office1", "office2", "office3", "office4"))
    if d == "apartment":
        return Source("apartment", f"{NICE_SLAM}/Apartment.zip", "Apartment.zip", "Apartment", "Apartment")
    if name is None:
        raise FetchError(f"bench data fetch {d}: name the {'sequence' if d == 'tum' else 'scene'} "
                         f"(e.g. {'fr1_desk' if d == 'tum' else 'redkitchen' if d == '7scenes' else 'scene0000_00'})")
    if d == "tum":
        full = tum_name(name)
        cam = full.removeprefix("rgbd_dataset_")[:9]
        return Source("tum", f"{TUM}/{cam}/{full}.tgz", f"{full}.tgz", full, f"TUM_RGBD/{full}")
    if d in ("7scenes", "seven_scenes"):
        if name not in SEVEN_SCENES_NAMES:
            raise FetchError(f"7scenes scene '{name}' is not one of {', '.join(SEVEN_SCENES_NAMES)}")
        return Source("7scenes", f"{SEVEN_SCENES}/{name}.zip", f"{name}.zip", name, f"7scenes/{name}", ("seq-*",))
    if d == "scannet":
        if not (name.startswith("scene") and len(name) == 12):
            raise FetchError(f"scannet scene '{name}': expected a name like scene0000_00")
        return Source("scannet", None, f"{name}.zip", name, f"scannet/scans/{name}")
    raise FetchError(f"unknown dataset '{dataset}' (replica, tum SEQ, scannet SCENE, 7scenes SCENE, apartment)")


def fetch_command(kind: str, path: str | Path) -> str | None:
    """The ``bench data fetch`` command that creates the dataset folder ``path`` (a configs/ path), or None."""
    p = Path(path).as_posix()
    parts = p.split("/")
    try:
        if kind == "replica" and "Replica" in parts:
            return "bench data fetch replica"
        if kind == "apartment":
            return "bench data fetch apartment"
        if kind == "tum" and parts[-1].startswith("rgbd_dataset_freiburg"):
            return f"bench data fetch tum fr{parts[-1].removeprefix('rgbd_dataset_freiburg')}"
        if kind == "scannet" and parts[-1].startswith("scene"):
            return f"bench data fetch scannet {parts[-1]}"
        if kind == "7scenes":
            scene = next((x for x in reversed(parts) for s in SEVEN_SCENES_NAMES if x == s or x.endswith("-" + s)), None)
            if scene:
                return f"bench data fetch 7scenes {scene.split('-')[-1]}"
    except (IndexError, ValueError):
        return None
    return None
