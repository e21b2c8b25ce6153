"""Run a tracker in its own process so native crashes and leaks cannot take the harness down.

``TrackerProcess(factory, *args, **kwargs)`` starts a ``spawn`` child, builds
``factory(*args, **kwargs)`` there and forwards the Tracker protocol over a Pipe (Frames and
TrackResults are pickled; ~2 MB per 640x480 frame). In the child, file descriptors 1 and 2 go to
``log_path`` for its whole life, so ORB-SLAM3's console output and any native error message end up
in the log. If the child dies (segfault, ``exit(-1)`` from C++, OOM kill), the next call raises
``TrackerCrashed`` with one line: what was running, the exit code or signal, and the last native
log lines. Python exceptions raised by the tracker in the child are re-raised in the parent.

``factory`` must be picklable: a module-level function (e.g.
``ngel.tracking.orbslam3.make_tracker``) or a ``"module:function"`` string.
"""
from __future__ import annotations

import dataclasses
import importlib
import multiprocessing as mp
import os
import signal
import sys
import tempfile
import traceback
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ngel.types import Frame, TrackResult


class TrackerCrashed(RuntimeError):
    """The tracker's worker process died; the message is one line."""


def _resolve(factory: str | Callable[..., Any]) -> Callable[..., Any]:
    if callable(factory):
        return factory
    mod, _, name = str(factory).partition(":")
    return getattr(importlib.import_module(mod), name)


def _child(conn, factory, args, kwargs, log_path: str) -> None:  # pragma: no cover - runs in the child
    # Ctrl-C reaches the whole process group: the parent decides (it closes the worker on the way
    # out); a KeyboardInterrupt here would leave ORB-SLAM3's threads joinable and abort the process
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    fd = os.open(log_path, os.O_WRONLY | os.O_CREAT | os.O_APPEND, 0o644)
    sys.stdout.flush()
    sys.stderr.flush()
    os.dup2(fd, 1)
    os.dup2(fd, 2)
    os.close(fd)
    try:
        tracker = _resolve(factory)(*args, **kwargs)
    except BaseException as e:  # noqa: BLE001 - reported to the parent
        traceback.print_exc()
        _send_error(conn, e)
        return
    conn.send(("ready", None))
    while True:
        try:
            cmd, payload = conn.recv()
        except EOFError:
            break
        try:
            if cmd == "track":
                out = tracker.track(payload)
            elif cmd == "final":
                out = tracker.final_trajectory()
            elif cmd == "call":
                name, a, kw = payload
                if name.startswith("_"):
                    raise AttributeError(f"refusing to call private attribute {name!r}")
                attr = getattr(tracker, name)
                out = attr(*a, **kw) if callable(attr) else attr
            elif cmd == "close":
                tracker.close()
                sys.stdout.flush()
                conn.send(("ok", None))
                break
            else:
                raise ValueError(f"unknown worker command {cmd!r}")
        except BaseException as e:  # noqa: BLE001
            traceback.print_exc()
            _send_error(conn, e)
            continue
        conn.send(("ok", out))
    sys.stdout.flush()
    sys.stderr.flush()
    conn.close()
    os._exit(0)  # skip native static destructors (ORB-SLAM3 threads may still run)


def _send_error(conn, e: BaseException) -> None:
    try:
        conn.send(("error", e))
    except Exception:  # unpicklable exception
        conn.send(("error", RuntimeError(f"{type(e).__name__}: {e}")))


def log_tail(path: Path, n: int = 3, width: int = 300) -> str:
    try:
        with open(path, "rb") as f:
            f.seek(0, os.SEEK_END)
            size = f.tell()
            f.seek(max(0, size - 8192))
            lines = [ln.strip() for ln in f.read().decode("utf-8", "replace").splitlines() if ln.strip()]
    except OSError:
        return ""
    tail = " | ".join(lines[-n:])
    return tail[-width:]


def describe_exit(code: int | None) -> str:
    if code is None:
        return "still running"
    if code < 0:
        try:
            return f"killed by signal {signal.Signals(-code).name}"
        except ValueError:
            return f"killed by signal {-code}"
    return f"exit code {code}"


class TrackerProcess:
    """The Tracker protocol, served by a child process (see module docstring)."""

    def __init__(self, factory: str | Callable[..., Any], *args: Any, log_path: str | os.PathLike | None = None,
                 start_timeout: float = 600.0, name: str = "tracker", keep_frames: int = 64,
                 **kwargs: Any) -> None:
        self.name = name
        self.keep_frames = keep_frames  # recent Frames kept to hand out as Keyframe.frame (by identity)
        if log_path is None:
            fd, lp = tempfile.mkstemp(prefix="ngel_tracker_", suffix=".log")
            os.close(fd)
            log_path = lp
        self.log_path = Path(log_path)
        self.log_path.parent.mkdir(parents=True, exist_ok=True)
        ctx = mp.get_context("spawn")
        self._conn, child_conn = ctx.Pipe(duplex=True)
        self._proc = ctx.Process(target=_child, args=(child_conn, factory, args, kwargs, str(self.log_path)),
                                 name=f"ngel-{name}", daemon=True)
        self._proc.start()
        child_conn.close()
        self._closed = False
        self._frames: dict[int, Frame] = {}
        self._last_index: int | None = None
        self._recv("start-up", timeout=start_timeout)

    # -- plumbing

    def _crashed(self, what: str) -> TrackerCrashed:
        self._proc.join(timeout=5.0)
        code = self._proc.exitcode
        tail = log_tail(self.log_path)
        self._closed = True
        msg = f"{self.name} worker died ({describe_exit(code)}) during {what}"
        if tail:
            msg += f"; log {self.log_path}: {tail}"
        else:
            msg += f"; log {self.log_path} is empty"
        return TrackerCrashed(msg.replace("\n", " "))

    def _recv(self, what: str, timeout: float | None = None) -> Any:
        waited = 0.0
        while True:
            try:
                if self._conn.poll(0.2):
                    kind, payload = self._conn.recv()
                    break
            except (EOFError, OSError, ConnectionResetError):
                raise self._crashed(what) from None
            waited += 0.2
            if not self._proc.is_alive() and not self._conn.poll(0):
                raise self._crashed(what)
            if timeout is not None and waited > timeout:
                self._kill()
                raise TrackerCrashed(f"{self.name} worker did not answer within {timeout:.0f}s during {what}; "
                                     f"log {self.log_path}: {log_tail(self.log_path)}")
        if kind == "error":
            raise payload
        return payload

    def _call(self, cmd: str, payload: Any, what: str) -> Any:
        if self._closed:
            raise TrackerCrashed(f"{self.name} worker is not running (called {what} after close or crash)")
        try:
            self._conn.send((cmd, payload))
        except (BrokenPipeError, OSError):
            raise self._crashed(what) from None
        return self._recv(what)

    def _kill(self) -> None:
        if self._proc.is_alive():
            self._proc.kill()
        self._proc.join(timeout=5.0)
        self._closed = True

    # -- Tracker protocol

    def track(self, frame: Frame) -> TrackResult:
        self._frames[frame.index] = frame
        while len(self._frames) > self.keep_frames:  # insertion order = replay order
            del self._frames[next(iter(self._frames))]
        res: TrackResult = self._call("track", frame, f"track(frame {frame.index})")
        if res.new_keyframes:  # hand out the caller's own Frame objects, not unpickled copies
            # dataclasses.replace keeps every other field (map_generation, covisible, ...) as sent
            kfs = tuple(dataclasses.replace(kf, frame=self._frames.get(kf.kf_id, kf.frame))
                        for kf in res.new_keyframes)
            res = dataclasses.replace(res, new_keyframes=kfs)
        return res

    def final_trajectory(self) -> list[tuple[float, np.ndarray]]:
        return self._call("final", None, "final_trajectory()")

    def call(self, name: str, *args: Any, **kwargs: Any) -> Any:
        """Call (or read) a public attribute of the tracker in the child, e.g. ``call("stats")``."""
        return self._call("call", (name, args, kwargs), f"{name}()")

    @property
    def alive(self) -> bool:
        return not self._closed and self._proc.is_alive()

    def close(self, timeout: float = 60.0) -> None:
        if self._closed:
            if self._proc.is_alive():
                self._kill()
            return
        try:
            self._conn.send(("close", None))
            self._recv("close()", timeout=timeout)
        except TrackerCrashed:
            pass  # dying while shutting down is not worth failing the run for
        except (BrokenPipeError, OSError):
            pass
        finally:
            self._closed = True
            self._proc.join(timeout=10.0)
            if self._proc.is_alive():
                self._proc.kill()
                self._proc.join(timeout=5.0)
            self._conn.close()

    def __enter__(self) -> "TrackerProcess":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def __del__(self) -> None:  # best effort
        try:
            if not self._closed:
                self._kill()
        except Exception:
            pass
