#!/bin/bash
# drift.sh KIND NAME [--set ...]: KIND small (0.2 cm/m, 0.1 deg/m) | large (defaults, ~30 cm), corrected at 555 to GT
K=$1; N=$2; shift 2
cd ${WT:-/work/wt-fa} && source /work/main/.venv/bin/activate && export PYTHONPATH=$PWD NGEL_CACHE=/work/main/.cache NGEL_PROGRESS=0
[ $K = small ] && D="--set tracker.drift.trans_per_m=0.002 --set tracker.drift.rot_deg_per_m=0.1" || D=""
echo "== $K $N start $(date +%T) $(uptime) rev $(git rev-parse --short HEAD) $*"
nice -n 19 python -m bench.cli run --scene synthetic/apartment --set dataset.path=/work/runs/s7/data/apartment --tracker drift \
  --set tracker.drift.correct_at=555 $D --mapper ngel --set eval.n_random=12 --set eval.random_from_start=true \
  --set eval.every=10 --set eval.first_frame=556 --set eval.gt_pose=false --set eval.lpips=false --set eval.mesh_samples=50000 \
  --set checkpoint_every=0 --set threads=1 "$@" --out /work/runs/s8/drift-$K/$N --quiet
echo "== $K $N end $(date +%T) $(uptime)"
