#!/bin/bash
# run.sh gt|orb NAME [--set ...]: 7-Scenes 0-299 on the field's protocol (100 random views, seed 0); gt: GT poses, the
# octree mapper; orb: the full system with ORB-SLAM3. README "Evaluation views through the keyframes' exposure".
# Env: WT (checkout, default /work/main), RUNS (where the runs go).
K=$1; N=$2; shift 2
[ "$K" = orb ] && M="--tracker orb --mapper ngel" || M="--tracker gt --mapper octree"
cd ${WT:-/work/main} && source /work/main/.venv/bin/activate && export PYTHONPATH=$PWD NGEL_CACHE=/work/main/.cache NGEL_PROGRESS=0
echo "== $K $N start $(date +%T) load $(cut -d' ' -f1 /proc/loadavg) rev $(git rev-parse --short HEAD) $*"
nice -n 19 python -m bench.cli run --scene 7scenes/redkitchen --set dataset.path=/work/shared/data/7scenes-redkitchen $M \
  --quiet --set threads=1 --set eval.every=0 "$@" --out ${RUNS:-/work/runs/ex7}/$N --overwrite
echo "== $K $N end $(date +%T) load $(cut -d' ' -f1 /proc/loadavg)"
