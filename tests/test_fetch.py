"""bench.fetch against a local HTTP server (127.0.0.1, Range support) serving fixture archives in
every layout: good -> unpacked in the loader's layout and data-checked; corrupt / truncated /
interrupted -> one line, no partial folder, the interrupted download resumes."""
from __future__ import annotations

import hashlib
import http.server
import io as _io
import tarfile
import threading
import zipfile
from pathlib import Path

import pytest

from bench import fetch, sources
from bench.cli import main
from bench.loaders import fixtures


def _zip_dir(src: Path, arc_root: str) -> bytes:
    buf = _io.BytesIO()
    with zipfile.ZipFile(buf, "w", zipfile.ZIP_DEFLATED) as z:
        for p in sorted(src.rglob("*")):
            if p.is_file():
                z.write(p, f"{arc_root}/{p.relative_to(src).as_posix()}")
    return buf.getvalue()


def _tgz_dir(src: Path, arc_root: str) -> bytes:
    buf = _io.BytesIO()
    with tarfile.open(fileobj=buf, mode="w:gz") as t:
        t.add(src, arcname=arc_root)
    return buf.getvalue()


@pytest.fixture(scope="module")
def archives(tmp_path_factory) -> dict[str, tuple[str, str | None, bytes]]:
    """dataset -> (archive name, fetch name, bytes), laid out as the official archives are."""
    root = tmp_path_factory.mktemp("fx")
    out = {}
    fixtures.write_replica(root / "replica" / "Replica", frames=2, scene="room0")
    out["replica"] = ("Replica.zip", None, _zip_dir(root / "replica" / "Replica", "Replica"))
    fixtures.write_apartment(root / "apartment", frames=2, scene="Apartment")
    out["apartment"] = ("Apartment.zip", None, _zip_dir(root / "apartment" / "Apartment", "Apartment"))
    fixtures.write_tum(root / "tum", n_color=4, no_depth_at=1, no_gt_at=-1)
    name = "rgbd_dataset_freiburg1_desk"
    out["tum"] = (f"{name}.tgz", "fr1_desk", _tgz_dir(root / "tum" / name, name))
    fixtures.write_scannet(root / "scannet", frames=2)
    out["scannet"] = ("scene0000_00.zip", "scene0000_00", _zip_dir(root / "scannet" / "scene0000_00", "scene0000_00"))
    fixtures.write_seven_scenes(root / "7s", frames=2, seq="seq-01")
    inner = root / "7s_outer" / "redkitchen"
    inner.mkdir(parents=True)
    (inner / "seq-01.zip").write_bytes(_zip_dir(root / "7s" / "seq-01", "seq-01"))  # official: a zip of zips
    (inner / "TrainSplit.txt").write_text("sequence1\n")
    out["7scenes"] = ("redkitchen.zip", "redkitchen", _zip_dir(inner, "redkitchen"))
    return out


class _Server:
    """Serves ``files`` (path -> bytes) with Range support; ``/drop/...`` sends half the body and
    closes the connection (an interrupted transfer); ``/short/...`` advertises the full length but
    sends only half (a truncated one)."""

    def __init__(self, files: dict[str, bytes]) -> None:
        self.files, self.requests = files, []
        srv = self

        class H(http.server.BaseHTTPRequestHandler):
            def log_message(self, *a):  # quiet
                pass

            def do_GET(self):
                srv.requests.append((self.path, self.headers.get("Range")))
                mode, _, name = self.path.lstrip("/").partition("/")
                data = srv.files.get(name)
                if data is None:
                    self.send_error(404)
                    return
                start = 0
                rng = self.headers.get("Range")
                if rng and rng.startswith("bytes="):
                    start = int(rng[6:].split("-")[0])
                    if start >= len(data):
                        self.send_response(416)
                        self.end_headers()
                        return
                    self.send_response(206)
                    self.send_header("Content-Range", f"bytes {start}-{len(data) - 1}/{len(data)}")
                else:
                    self.send_response(200)
                body = data[start:]
                self.send_header("Content-Length", str(len(body)))
                self.end_headers()
                if mode in ("drop", "short") and not rng:
                    self.wfile.write(body[: len(body) // 2])
                    self.wfile.flush()
                    self.close_connection = True
                    return
                self.wfile.write(body)

        self.httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), H)
        self.url = f"http://127.0.0.1:{self.httpd.server_address[1]}"
        threading.Thread(target=self.httpd.serve_forever, daemon=True).start()

    def close(self) -> None:
        self.httpd.shutdown()
        self.httpd.server_close()


@pytest.fixture()
def server(archives):
    s = _Server({name: data for name, _, data in archives.values()})
    yield s
    s.close()


def _sums(tmp_path: Path, archives, corrupt: str | None = None) -> Path:
    p = tmp_path / "checksums.sha256"
    lines = []
    for k, (name, _, data) in archives.items():
        d = hashlib.sha256(data).hexdigest()
        lines.append(f"{d}  {name}")
    p.write_text("\n".join(lines) + "\n")
    return p


def _no_leftovers(out: Path) -> None:
    assert not list(out.glob(".fetch-*")), "temporary unpack folder left behind"


@pytest.mark.parametrize("kind", ["replica", "tum", "scannet", "7scenes", "apartment"])
def test_good_archive_unpacks_into_loader_layout(kind, archives, server, tmp_path):
    name, seq, data = archives[kind]
    out = tmp_path / "data"
    res = fetch.fetch(kind, seq, out, url=f"{server.url}/ok/{name}", checksums=_sums(tmp_path, archives), quiet=True)
    assert res.verified and res.sha256 == hashlib.sha256(data).hexdigest()
    expect = {"replica": out / "Replica" / "room0", "tum": out / "TUM_RGBD" / "rgbd_dataset_freiburg1_desk",
              "scannet": out / "scannet/scans/scene0000_00", "7scenes": out / "7scenes/redkitchen/seq-01",
              "apartment": out / "Apartment"}[kind]
    assert expect in res.sequences and expect.is_dir()
    assert all(c["frames"] >= 2 for c in res.checks)
    if kind == "replica":
        assert (out / "Replica" / "room0_mesh.ply").is_file()
    if kind == "7scenes":
        assert not (out / "7scenes/redkitchen/seq-01.zip").exists()
    from bench.loaders.check import check

    assert check(kind, expect)["frames"] == res.checks[res.sequences.index(expect)]["frames"]
    assert not (out / ".downloads" / name).exists() and not (out / ".downloads" / f"{name}.part").exists()
    _no_leftovers(out)


def test_corrupt_archive_checksum_mismatch(archives, server, tmp_path, capsys):
    name, _, data = archives["apartment"]
    bad = bytearray(data)
    bad[len(bad) // 2] ^= 0xFF
    server.files[name] = bytes(bad)
    out = tmp_path / "data"
    rc = main(["data", "fetch", "apartment", "--url", f"{server.url}/ok/{name}", "--out", str(out), "--quiet",
               "--sha256", hashlib.sha256(data).hexdigest()])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "SHA-256 mismatch" in err[0]
    assert not (out / "Apartment").exists() and not (out / ".downloads" / name).exists()
    _no_leftovers(out)


def test_corrupt_archive_without_checksum_leaves_nothing(archives, server, tmp_path, capsys):
    name, _, data = archives["apartment"]
    server.files[name] = data[:200] + b"\0" * 64 + data[264:]  # damaged member data, no checksum known
    out = tmp_path / "data"
    rc = main(["data", "fetch", "apartment", "--url", f"{server.url}/ok/{name}", "--out", str(out), "--quiet"])
    cap = capsys.readouterr()
    err = cap.err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "corrupt archive" in err[0], cap.err
    assert "no checksum known" in cap.out
    assert not (out / "Apartment").exists()
    _no_leftovers(out)


def test_truncated_archive_is_one_line_and_no_folder(archives, server, tmp_path, capsys):
    name, _, data = archives["tum"]
    server.files[name] = data[: len(data) // 2]  # a short file served whole
    out = tmp_path / "data"
    rc = main(["data", "fetch", "tum", "fr1_desk", "--url", f"{server.url}/ok/{name}", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "corrupt archive" in err[0]
    assert not (out / "TUM_RGBD").exists()
    _no_leftovers(out)


@pytest.mark.parametrize("mode", ["drop", "short"])
def test_interrupted_download_resumes(mode, archives, server, tmp_path, capsys):
    name, _, data = archives["replica"]
    out = tmp_path / "data"
    url = f"{server.url}/{mode}/{name}"
    sums = _sums(tmp_path, archives)
    with pytest.raises(fetch.FetchError) as e:
        fetch.fetch("replica", None, out, url=url, checksums=sums, quiet=True)
    assert "run the same command again to resume" in str(e.value) and "\n" not in str(e.value)
    part = out / ".downloads" / f"{name}.part"
    assert 0 < part.stat().st_size < len(data)
    assert not (out / "Replica").exists()
    _no_leftovers(out)
    res = fetch.fetch("replica", None, out, url=url, checksums=sums, quiet=True)  # resumes with a Range request
    assert server.requests[-1][1] == f"bytes={len(data) // 2}-"
    assert res.verified and (out / "Replica" / "room0").is_dir()


def test_network_error_and_existing_target(tmp_path, capsys):
    out = tmp_path / "data"
    rc = main(["data", "fetch", "apartment", "--url", "http://127.0.0.1:9/none.zip", "--out", str(out), "--quiet"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "cannot connect" in err[0]
    (out / "Apartment").mkdir(parents=True)
    assert main(["data", "fetch", "apartment", "--out", str(out)]) == 2
    assert "already exists" in capsys.readouterr().err


def test_scannet_names_the_licence_step(tmp_path, capsys):
    assert main(["data", "fetch", "scannet", "scene0000_00", "--out", str(tmp_path)]) == 2
    err = capsys.readouterr().err
    assert "terms of use" in err and "--url file://" in err and len(err.strip().splitlines()) == 1


def test_official_sources_and_checksum_file():
    assert sources.source("tum", "fr1_desk").url.endswith("/freiburg1/rgbd_dataset_freiburg1_desk.tgz")
    assert sources.source("tum", "rgbd_dataset_freiburg3_long_office_household").target == \
        "TUM_RGBD/rgbd_dataset_freiburg3_long_office_household"
    assert sources.source("7scenes", "redkitchen").url.endswith("/redkitchen.zip")
    sums = fetch.known_checksums()
    assert "Replica.zip" in sums and sums["Replica.zip"] is None  # recorded honestly as unknown
    with pytest.raises(sources.FetchError):
        sources.source("7scenes", "kitchen")


def test_run_on_missing_dataset_names_the_fetch_command(tmp_path, capsys):
    rc = main(["run", "--scene", "replica/room0", "--set", "dataset.path=" + str(tmp_path / "Replica/room0"),
               "--out", str(tmp_path / "run"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2 and "bench data fetch replica" in err
    from bench.sources import fetch_command

    assert fetch_command("tum", "datasets/data/TUM_RGBD/rgbd_dataset_freiburg1_desk") == "bench data fetch tum fr1_desk"
    assert fetch_command("scannet", "datasets/data/scannet/scans/scene0059_00") == "bench data fetch scannet scene0059_00"
    assert fetch_command("7scenes", "../shared/data/7scenes-redkitchen") == "bench data fetch 7scenes redkitchen"


def test_scannet_sens_file_is_exported(tmp_path):
    """The file ScanNet's download script gives (scene.sens) -> frames/ layout -> data check."""
    import cv2
    import numpy as np

    from bench.loaders import open_sequence
    from bench.scannet_sens import write_sens
    from ngel.config import DatasetConfig

    src = fixtures.write_scannet(tmp_path / "fx", frames=3)
    frames = src.path / "frames"
    colors = [(frames / "color" / f"{i}.jpg").read_bytes() for i in range(3)]
    depths = [cv2.imread(str(frames / "depth" / f"{i}.png"), cv2.IMREAD_UNCHANGED) for i in range(3)]
    poses = [np.loadtxt(frames / "pose" / f"{i}.txt") for i in range(3)]
    sens = write_sens(tmp_path / "scene0000_00.sens", colors, depths, poses, np.eye(4), np.eye(4), (1296, 968))
    out = tmp_path / "data"
    res = fetch.fetch("scannet", "scene0000_00", out, url=sens.as_uri(), quiet=True, checksums=tmp_path / "none")
    seq = res.sequences[0]
    assert seq == out / "scannet/scans/scene0000_00" and res.checks[0]["frames"] == 3
    assert res.checks[0]["gt_poses"] == 2  # fixture frame 1 has ScanNet's -inf "no pose"
    a = open_sequence(DatasetConfig(kind="scannet", path=str(seq)))
    b = open_sequence(DatasetConfig(kind="scannet", path=str(src.path)))
    for i in (0, 2):
        fa, fb = a.load(i), b.load(i)
        assert np.array_equal(fa.depth, fb.depth) and np.array_equal(fa.rgb, fb.rgb)
        assert np.allclose(fa.gt_pose, fb.gt_pose, atol=1e-6)  # float32 in .sens
    assert sens.is_file()  # the user's file is never deleted
    bad = tmp_path / "bad" / "scene0000_00.sens"
    bad.parent.mkdir()
    bad.write_bytes(sens.read_bytes()[:-100])
    with pytest.raises(fetch.FetchError, match="truncated .sens"):
        fetch.fetch("scannet", "scene0000_00", tmp_path / "data2", url=bad.as_uri(), quiet=True,
                    checksums=tmp_path / "none")
    assert not (tmp_path / "data2/scannet").exists()
    _no_leftovers(tmp_path / "data2")


def test_cli_good_fetch_prints_check_and_next_step(archives, server, tmp_path, capsys):
    name, _, data = archives["apartment"]
    out = tmp_path / "data"
    assert main(["data", "fetch", "apartment", "--url", f"{server.url}/ok/{name}", "--out", str(out), "--quiet",
                 "--sha256", hashlib.sha256(data).hexdigest()]) == 0
    o = capsys.readouterr().out
    assert f"data check {out / 'Apartment'}: apartment, 2 frames" in o and "verified" in o
    assert f"bench run --dataset apartment --path {out / 'Apartment'}" in o
