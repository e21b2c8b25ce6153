"""Per run: integrated %, dropped, KF, tracking p50/p95, ms/iter, PSNR, insertion / 3-iteration medians [ms], and the
misses (keyframes integrated after the next keyframe's frame release: gap to it, and when the keyframe reached the
mapper, was inserted and integrated, in ms after its own release). Arguments: run folders, or prefixes of the files
kept here (``python ins_show.py ins-j_def ins-m_def5``)."""
import csv
import json
import sys
import os
import numpy as np


def at(d, name):
    return os.path.join(d, name) if os.path.isdir(d) else f"{d}.{name}"


for d in sys.argv[1:]:
    m = json.load(open(at(d, "metrics.json")))
    name = os.path.basename(d.rstrip("/"))
    row = f"{name:10s} drop {m.get('n_dropped')} KF {m.get('n_keyframes')} trk {m.get('track_ms_p50', 0):.1f}/{m.get('track_ms_p95', 0):.1f}"
    if not os.path.exists(at(d, "schedule.csv")):
        print(row, "ATE", round(m["ate_rmse_cm"], 2)); continue
    lk = list(csv.DictReader(open(at(d, "latency_kf.csv"))))
    sc = {r["kf_id"]: r for r in csv.DictReader(open(at(d, "schedule.csv")))}
    rel = [float(r["arrival_s"]) for r in lk]  # frame release of each keyframe
    ins, it3, miss = [], [], []
    for i, r in enumerate(lk):
        s = sc[r["kf_id"]]
        ins.append((float(s["inserted_s"]) - float(s["arrival_s"])) * 1e3)
        it3.append((float(s["integrated_s"]) - float(s["inserted_s"])) * 1e3)
        if i + 1 < len(lk) and float(r["integrated_s"]) > rel[i + 1]:
            miss.append(f"kf{r['kf_id']}(gap {rel[i+1]-rel[i]:.1f}s, rel {rel[i]:.2f} mapper +{(float(s['arrival_s'])-rel[i])*1e3:.0f} ins +{(float(s['inserted_s'])-rel[i])*1e3:.0f} int +{(float(r['integrated_s'])-rel[i])*1e3:.0f} ms)")
    print(row, f"int {100*m['kf_integrated_before_next']:.1f}% ms/it {m['mapping_ms_per_iter']:.1f} PSNR {m['psnr']:.2f}"
          f" ins/3it p50 {np.median(ins):.1f}/{np.median(it3):.1f} lat p50/p95 {m['latency_kf_ms_p50']:.0f}/{m['latency_kf_ms_p95']:.0f}", "misses:", " ".join(miss) or "-")
