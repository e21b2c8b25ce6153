#!/bin/bash
# drift.sh NAME [ablation]: the apartment with the drift tracker (GT + random walk, corrected at frame 555 to GT), default mapping schedule
cd ${WT:-/work/main} && source /work/main/.venv/bin/activate && export PYTHONPATH=$PWD NGEL_CACHE=/work/main/.cache NGEL_PROGRESS=0
echo "== $* start $(date +%T) $(uptime) rev $(git rev-parse --short HEAD)"
nice -n 19 python -m bench.cli run --scene synthetic/apartment --set dataset.path=${OUT:-/work/runs/s7}/data/apartment --tracker drift \
  --set tracker.drift.correct_at=555 --mapper ngel ${2:+--ablate $2} --set eval.n_random=12 --set eval.random_from_start=true \
  --set eval.every=10 --set eval.first_frame=556 --set eval.gt_pose=false --set eval.lpips=false --set eval.mesh_samples=50000 \
  --set checkpoint_every=0 --set threads=1 --out ${OUT:-/work/runs/s7}/drift/$1 --quiet
echo "== $* end $(date +%T) $(uptime)"
