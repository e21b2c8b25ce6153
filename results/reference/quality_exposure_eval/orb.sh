#!/bin/bash
# orb.sh NAME [--set ...]: the full system with ORB-SLAM3 on 7-Scenes, field protocol; README "Evaluation views through the keyframes' exposure". Env: WT, RUNS.
N=$1; shift
cd ${WT:-/work/main} && source /work/main/.venv/bin/activate && export PYTHONPATH=$PWD NGEL_CACHE=/work/main/.cache NGEL_PROGRESS=0
echo "== $N start $(date +%T) load $(cut -d' ' -f1 /proc/loadavg) rev $(git rev-parse --short HEAD) $*"
nice -n 19 python -m bench.cli run --scene 7scenes/redkitchen --set dataset.path=/work/shared/data/7scenes-redkitchen --tracker orb --mapper ngel \
  --quiet --set threads=1 --set eval.every=0 "$@" --out ${RUNS:-/work/runs/exorb}/$N --overwrite
echo "== $N end $(date +%T) load $(cut -d' ' -f1 /proc/loadavg)"
