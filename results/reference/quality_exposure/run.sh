#!/bin/bash
# run.sh NAME 7s|syn|tum ARGS... : one GT-pose run with the reduced identical evaluation (20 random views, seed 0,
# no LPIPS), nice 19, threads 1, into $RUNS/NAME (RUNS defaults to /work/runs/expo3; the code is this script's checkout,
# or a `git archive` of a commit with its hash in REV: snap.sh)
name=$1; scene=$2; shift 2
source /work/main/.venv/bin/activate
repo=$(cd "$(dirname "$0")/../../.." && pwd); runs=${RUNS:-/work/runs/expo3}; mkdir -p "$runs"
export NGEL_CACHE=/work/main/.cache PYTHONPATH=$repo NGEL_PROGRESS=0
cd "$repo"
case $scene in
  syn) sargs="--scene synthetic/default --set dataset.path=/work/main/datasets/data/synthetic/default";;
  tum) sargs="--scene tum/fr1_desk_snippet --set dataset.path=/work/shared/data/tum/rgbd_dataset_freiburg1_desk_snippet";;
  *) sargs="--scene 7scenes/redkitchen --set dataset.path=/work/shared/data/7scenes-redkitchen";;
esac
echo "== $name start $(date +%T) $(uptime) rev $(cat REV 2>/dev/null || git rev-parse --short HEAD) args $*"
nice -n 19 python -m bench.cli run --overwrite --out $runs/$name $sargs --tracker gt --mapper octree \
  --quiet --set threads=1 --set eval.n_random=20 --set eval.every=0 --set eval.lpips=false "$@" > $runs/$name.log 2>&1
rc=$?
echo "== $name rc=$rc end $(date +%T) $(uptime)"
python "$repo/results/reference/quality_keyframes/summ.py" $runs/$name
