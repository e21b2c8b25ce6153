"""``bench data fetch``: download a dataset archive, verify it, unpack it into the loaders' layout.

Steps: (1) download the archive to ``OUT/.downloads/<archive>.part`` over HTTP(S), resuming a
partial file with an HTTP ``Range`` request, renamed to ``<archive>`` when complete; a short or
interrupted transfer keeps the ``.part`` (the next run resumes it) and fails with one line;
(2) SHA-256 of the archive checked against ``datasets/checksums.sha256`` (kept in the repo) or
``--sha256``; a mismatch deletes the archive and fails; where no checksum is known the digest is
printed so it can be recorded; (3) unpack into a temporary folder inside ``OUT`` (nested
``seq-XX.zip`` of 7-Scenes included), check every sequence with ``bench data check``'s code, and
only then rename the finished folders into place -- a failure at any step leaves no half-unpacked
folder. Final layouts (the paths ``configs/`` use, relative to ``OUT`` = ``datasets/data``):

=========  ============================================  ==========================================
dataset    archive (official source)                     folder
=========  ============================================  ==========================================
replica    NICE-SLAM ``Replica.zip``                     ``Replica/<scene>`` (+ ``<scene>_mesh.ply``)
tum SEQ    TUM ``rgbd_dataset_freiburgN_<seq>.tgz``      ``TUM_RGBD/rgbd_dataset_freiburgN_<seq>``
7scenes S  Microsoft ``<scene>.zip`` (seq-XX.zip inside)  ``7scenes/<scene>/seq-XX``
apartment  NICE-SLAM ``Apartment.zip``                   ``Apartment``
scannet S  none (licence): user's prepared archive      ``scannet/scans/<scene>``
=========  ============================================  ==========================================
"""
from __future__ import annotations

import hashlib
import os
import shutil
import tarfile
import tempfile
import urllib.error
import urllib.request
import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

from bench.errors import BenchError
from bench.sources import SCANNET_LICENCE, FetchError, Source, source  # noqa: F401 - FetchError re-exported

REPO = Path(__file__).resolve().parent.parent
CHECKSUMS = REPO / "datasets" / "checksums.sha256"
DEFAULT_OUT = REPO / "datasets" / "data"
CHUNK = 1 << 16


# ----------------------------------------------------------------------------- checksums
def known_checksums(path: Path = CHECKSUMS) -> dict[str, str | None]:
    """``archive -> sha256`` from a sha256sum-style file; the digest ``unknown`` maps to None."""
    out: dict[str, str | None] = {}
    if not path.is_file():
        return out
    for ln, line in enumerate(path.read_text().splitlines(), 1):
        s = line.strip()
        if not s or s.startswith("#"):
            continue
        parts = s.split(maxsplit=1)
        if len(parts) != 2:
            raise FetchError(f"{path}:{ln}: expected '<sha256>  <archive>'")
        digest, name = parts[0].lower(), parts[1].strip().lstrip("*")
        if digest != "unknown" and (len(digest) != 64 or any(c not in "0123456789abcdef" for c in digest)):
            raise FetchError(f"{path}:{ln}: '{parts[0]}' is not a SHA-256 hex digest (or 'unknown')")
        out[name] = None if digest == "unknown" else digest
    return out


def sha256_file(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


# ----------------------------------------------------------------------------- download
def download(url: str, dest: Path, quiet: bool = False, timeout_s: float = 30.0) -> Path:
    """Download ``url`` to ``dest``, resuming ``dest.part`` with a Range request. FetchError (one
    line, ``.part`` kept for the next try) on a network error or a short transfer."""
    from bench import progress

    part = dest.with_name(dest.name + ".part")
    dest.parent.mkdir(parents=True, exist_ok=True)
    have = part.stat().st_size if part.exists() else 0
    req = urllib.request.Request(url, headers={"User-Agent": "ngel-slam-bench"})
    if have:
        req.add_header("Range", f"bytes={have}-")
    try:
        resp = urllib.request.urlopen(req, timeout=timeout_s)
    except urllib.error.HTTPError as e:
        if e.code == 416 and have:  # nothing left to send: the part is complete
            part.replace(dest)
            return dest
        raise FetchError(f"{url}: HTTP {e.code} {e.reason}") from None
    except (urllib.error.URLError, OSError) as e:
        raise FetchError(f"{url}: cannot connect ({getattr(e, 'reason', e)})") from None
    with resp:
        status = getattr(resp, "status", 200)
        length = resp.headers.get("Content-Length")
        if have and status == 206:
            mode, start = "ab", have
        else:  # server ignored the range (or fresh start): begin again
            mode, start = "wb", 0
        total = start + int(length) if length is not None else None
        got = start
        bar = progress.bar(total, f"download {dest.name}", "B", quiet, initial=start, unit_scale=True)
        try:
            with open(part, mode) as f:
                while True:
                    try:
                        block = resp.read(CHUNK)
                    except (OSError, ValueError) as e:  # connection reset / incomplete read
                        raise FetchError(f"{url}: download interrupted after {got} of {total or '?'} bytes "
                                         f"({type(e).__name__}); run the same command again to resume") from None
                    if not block:
                        break
                    f.write(block)
                    got += len(block)
                    bar.update(len(block))
        finally:
            bar.close()
    if total is not None and got < total:
        raise FetchError(f"{url}: truncated download ({got} of {total} bytes); run the same command again to resume")
    part.replace(dest)
    return dest


# ----------------------------------------------------------------------------- unpack
def _safe_members(names: list[str], archive: Path) -> None:
    for n in names:
        p = Path(n)
        if p.is_absolute() or ".." in p.parts:
            raise FetchError(f"{archive}: member '{n}' would unpack outside the target folder")


def unpack(archive: Path, into: Path, nested: bool = True) -> None:
    """Unpack a zip / tar(.gz|.bz2|.xz) archive into ``into``; nested ``*.zip`` members of a
    7-Scenes scene (``seq-XX.zip``) are unpacked next to themselves and removed."""
    try:
        if zipfile.is_zipfile(archive):
            with zipfile.ZipFile(archive) as z:
                _safe_members(z.namelist(), archive)
                bad = z.testzip()
                if bad is not None:
                    raise FetchError(f"{archive}: corrupt archive (CRC error in {bad})")
                z.extractall(into)
        elif tarfile.is_tarfile(archive):
            with tarfile.open(archive) as t:
                _safe_members(t.getnames(), archive)
                t.extractall(into, filter="data")
        else:
            raise FetchError(f"{archive}: not a zip or tar archive (corrupt or an HTML error page?)")
    except (zipfile.BadZipFile, tarfile.TarError, zlib.error, EOFError, OSError, ValueError) as e:
        raise FetchError(f"{archive}: corrupt archive ({type(e).__name__}: {e})") from None
    if nested:
        for inner in sorted(into.rglob("seq-*.zip")):
            unpack(inner, inner.parent, nested=False)
            inner.unlink()


@dataclass(frozen=True)
class FetchResult:
    target: Path
    sequences: tuple[Path, ...]
    sha256: str
    verified: bool  # False: no checksum was known (the digest is printed to be recorded)
    checks: tuple[dict, ...]


def _sequences(src: Source, base: Path) -> list[Path]:
    if not src.sequences:
        return [base]
    out: list[Path] = []
    for pat in src.sequences:
        out += sorted(p for p in base.glob(pat) if p.is_dir())
    return out


def fetch(dataset: str, name: str | None = None, out: Path = DEFAULT_OUT, url: str | None = None,
          sha256: str | None = None, checksums: Path = CHECKSUMS, quiet: bool = False,
          log=print) -> FetchResult:
    """Download (or resume), verify, unpack, check and place one dataset; see the module docstring."""
    from bench import progress
    from bench.loaders.check import check

    src = source(dataset, name)
    out = Path(out).expanduser().absolute()
    target = out / src.target
    if target.exists():
        raise FetchError(f"{target}: already exists (remove it to fetch again; bench data check --path {target} "
                         f"checks it)")
    link = url or src.url
    if link is None:
        raise FetchError(SCANNET_LICENCE.replace("SCENE", name or "SCENE"))
    from urllib.parse import urlparse

    arch = out / ".downloads" / (Path(urlparse(link).path).name or src.archive)
    progress.stage(f"download {link}", quiet)
    if not arch.is_file():
        if link.startswith("file://") or "://" not in link:
            local = Path(urllib.request.url2pathname(link.removeprefix("file://")))
            if not local.is_file():
                raise FetchError(f"{local}: no such archive")
            arch = local
        else:
            download(link, arch, quiet=quiet)
    expected = sha256.lower() if sha256 else known_checksums(checksums).get(arch.name)
    progress.stage("verify sha256", quiet)
    digest = sha256_file(arch)
    if expected is not None and digest != expected:
        if arch.parent == out / ".downloads":
            arch.unlink()
        raise FetchError(f"{arch}: SHA-256 mismatch (got {digest}, expected {expected}); the archive was deleted, "
                         f"run again to download it afresh")
    if expected is None:
        log(f"no checksum known for {arch.name} in {checksums.name}: sha256 {digest} (unverified; pass "
            f"--sha256 to verify, or record it in {checksums})")
    progress.stage(f"unpack into {target}", quiet)
    out.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".fetch-", dir=out))
    try:
        if arch.suffix == ".sens":  # ScanNet's own per-scene file: export its frames
            from bench.scannet_sens import export_sens

            if src.kind != "scannet":
                raise FetchError(f"{arch}: a ScanNet .sens file given for {src.kind}")
            try:
                export_sens(arch, tmp / src.root)
            except BenchError as e:
                raise FetchError(str(e)) from None
        else:
            unpack(arch, tmp)
        root = tmp / src.root
        if not root.is_dir():
            tops = sorted(p.name for p in tmp.iterdir())
            raise FetchError(f"{arch}: expected a top-level folder '{src.root}/' in the archive, found "
                             f"{', '.join(tops) or 'nothing'}")
        seqs = _sequences(src, root)
        if not seqs:
            raise FetchError(f"{arch}: no {'/'.join(src.sequences)} sequence folder inside '{src.root}/'")
        checks = []
        for s in progress.iterate(seqs, "data check", "sequence", quiet):
            try:
                checks.append(check(src.kind, s, samples=3))
            except BenchError as e:
                raise FetchError(f"{arch}: unpacked {s.relative_to(root) if s != root else src.root} fails the "
                                 f"data check: {str(e).replace(str(tmp) + os.sep, '')}") from None
        target.parent.mkdir(parents=True, exist_ok=True)
        os.replace(root, target)  # one rename: the folder appears complete or not at all
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    if arch.parent == out / ".downloads":
        arch.unlink(missing_ok=True)  # unpacked and checked: the archive is no longer needed
    fixed = tuple(target / s.relative_to(root) for s in seqs)
    for c, s in zip(checks, fixed):
        c["path"] = str(s)
    return FetchResult(target, fixed, digest, expected is not None, tuple(checks))
