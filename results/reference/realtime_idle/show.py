"""Print the real-time metrics of run folders or ``metrics.json`` files (issue #14): ``python show.py RUN [RUN ...]``."""
from __future__ import annotations

import json
import sys
from pathlib import Path

KEYS = ("n_dropped", "n_frames", "n_keyframes", "kf_integrated_before_next", "latency_kf_ms_p50", "latency_kf_ms_p95",
        "sched_iters_per_kf", "sched_iters_before_next_mean", "mapping_ms_per_iter", "track_ms_p50", "track_ms_p95",
        "psnr", "depth_l1_cm", "ate_rmse_cm", "mapping_iters")


def main(argv: list[str]) -> int:
    for d in argv:
        p = Path(d) if d.endswith(".json") else Path(d) / "metrics.json"
        if not p.exists():
            print(f"{d}: no metrics.json")
            continue
        m = json.loads(p.read_text())
        if m.get("status") == "failed":
            print(f"{d}: failed: {m.get('error')}")
            continue
        vals = (f"{k}={round(m[k], 3) if isinstance(m[k], float) else m[k]}" for k in KEYS if k in m)
        print(p.name if d.endswith(".json") else Path(d).name, " ".join(vals))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
