"""``bench run`` of whichever revision is on PYTHONPATH, with the mapping seconds counted the same way
for every revision (the quality-vs-time curve of README "Map quality at equal time").

Usage: ``PYTHONPATH=<checkout> python results/reference/quality_curve/timed_run.py --out RUN_DIR [bench run args]``

Mapping seconds = the time inside ``Slam._handle`` (every mapper call of a keyframe, frame or pose
update) plus ``Slam.finish``: the span of the runner's ``metrics.json`` ``mapping_s`` since that key
exists (revisions before it, e.g. 7386e1d, do not write it). Two clocks: wall (``perf_counter``,
``curve_mapping_s``) and the CPU time of the calling thread (``thread_time``, ``curve_mapping_cpu_s``;
lock-step maps inline, so with ``--set threads=1`` this is all of the mapping work and is far less
sensitive to other processes on a shared machine than wall time). Both are added to
``RUN_DIR/metrics.json`` next to ``curve_code`` (the imported ``bench`` folder).
"""
from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import ngel.slam

_wall = [0.0]
_cpu = [0.0]


def _timed(fn):  # type: ignore[no-untyped-def]
    def wrapper(*args, **kwargs):  # type: ignore[no-untyped-def]
        w0, c0 = time.perf_counter(), time.thread_time()
        try:
            return fn(*args, **kwargs)
        finally:
            _wall[0] += time.perf_counter() - w0
            _cpu[0] += time.thread_time() - c0
    return wrapper


def main() -> int:
    argv = sys.argv[1:]
    out = Path(argv[argv.index("--out") + 1])
    ngel.slam.Slam._handle = _timed(ngel.slam.Slam._handle)  # type: ignore[method-assign]
    ngel.slam.Slam.finish = _timed(ngel.slam.Slam.finish)  # type: ignore[method-assign]
    import bench
    from bench.cli import main as cli_main

    rc = cli_main(["run", *argv])
    mpath = out / "metrics.json"
    if rc == 0 and mpath.exists():
        m = json.loads(mpath.read_text())
        m["curve_mapping_s"] = _wall[0]
        m["curve_mapping_cpu_s"] = _cpu[0]
        m["curve_code"] = str(Path(bench.__file__).parent.parent)
        mpath.write_text(json.dumps(m, indent=1))
    print(f"curve_mapping_s {_wall[0]:.1f} wall, {_cpu[0]:.1f} cpu (mapping thread)")
    return rc


if __name__ == "__main__":
    sys.exit(main())
