#!/bin/bash
# run.sh NAME [--set ...]: 7-Scenes 0-299 on the field's protocol (100 random views, seed 0, GT poses); README "Evaluation views through the keyframes' exposure". Env: WT (checkout), RUNS (where the runs go).
N=$1; shift
cd ${WT:-/work/main} && source /work/main/.venv/bin/activate && export PYTHONPATH=$PWD NGEL_CACHE=/work/main/.cache NGEL_PROGRESS=0
echo "== $N start $(date +%T) load $(cut -d' ' -f1 /proc/loadavg) rev $(git rev-parse --short HEAD) $*"
nice -n 19 python -m bench.cli run --scene 7scenes/redkitchen --set dataset.path=/work/shared/data/7scenes-redkitchen --tracker gt --mapper octree \
  --quiet --set threads=1 --set eval.every=0 "$@" --out ${RUNS:-/work/runs/ex7}/$N --overwrite
echo "== $N end $(date +%T) load $(cut -d' ' -f1 /proc/loadavg)"
