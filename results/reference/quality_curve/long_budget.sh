#!/bin/bash
# The 7-Scenes long-budget points of README "Equal time at long budgets: the frame store" (2026-12-22).
# Usage: NEW=<checkout of this code> OLD=<checkout of 7386e1d> RUNS=<dir> results/reference/quality_curve/long_budget.sh
# Each run in an autogroup of niceness 19 (the x-axis is the mapping thread's CPU time, see timed_run.py).
set -u
echo 19 > /proc/self/autogroup 2>/dev/null || true
source "$NEW/.venv/bin/activate" 2>/dev/null || true
C="--scene 7scenes/redkitchen --set dataset.path=/work/shared/data/7scenes-redkitchen --tracker gt --mapper octree --quiet --set threads=1 --set eval.n_random=20 --set eval.every=0 --set eval.lpips=false"
T="$NEW/results/reference/quality_curve/timed_run.py"
r() { n=$1; d=$2; shift 2; rm -rf "$RUNS/$n"; echo "== $n $(date +%T) $(uptime)"
      (cd "$d" && PYTHONPATH="$d" python "$T" --out "$RUNS/$n" $C "$@" 2>&1 | tail -1)
      python3 -c "import json; m=json.load(open('$RUNS/$n/metrics.json')); print('$n', round(m['curve_mapping_cpu_s'],1), round(m['psnr'],2), round(m['depth_l1_cm'],2), m.get('mapping_iters'))"; }
r fs_def "$NEW" --set mapper.train.final_from=frames
r fs_f1200 "$NEW" --set mapper.train.final_from=frames --set mapper.train.final_iters=1200
r kf_f1200 "$NEW" --set mapper.train.final_iters=1200
r old_7s_it37 "$OLD" --set mapper.train.iters_per_keyframe=37
r fs_f1200_s1 "$NEW" --set mapper.train.final_from=frames --set mapper.train.final_iters=1200 --set seed=1
r kf_f1200_s1 "$NEW" --set mapper.train.final_iters=1200 --set seed=1
echo "done $(date +%T) $(uptime)"
