#!/bin/bash
# make bench's own command, before (no final refinement, = main's defaults) and after (this branch's defaults),
# side by side, under the timing lock; run folders /tmp/qual2-bench-{before,after}, logs in $RUNS (default /work/runs/qual2)
repo=$(cd "$(dirname "$0")/../../.." && pwd); runs=${RUNS:-/work/runs/qual2}; mkdir -p "$runs"
source /work/main/.venv/bin/activate
export NGEL_CACHE=/work/main/.cache PYTHONPATH=$repo NGEL_PROGRESS=0
cd "$repo"
echo "== start $(date +%T) $(uptime) rev $(git rev-parse --short HEAD) dirty: $(git status --short | wc -l)"
cmd="python -m bench.cli run --overwrite --scene synthetic/default --tracker gt --mapper octree"
( /usr/bin/time -f "before %e s" $cmd --out /tmp/qual2-bench-before --set mapper.train.final_iters=0 --set mapper.train.final_lr_end=1.0 > "$runs/bench_before.log" 2>&1 ) &
( /usr/bin/time -f "after %e s" $cmd --out /tmp/qual2-bench-after > "$runs/bench_after.log" 2>&1 ) &
wait
echo "== end $(date +%T) $(uptime)"
tail -n 1 "$runs/bench_before.log" "$runs/bench_after.log"
python "$repo/results/reference/quality_keyframes/summ.py" /tmp/qual2-bench-before /tmp/qual2-bench-after
