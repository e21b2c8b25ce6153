#!/bin/bash
# run.sh NAME syn|7s ARGS... : one full GT-pose run with the reduced identical evaluation (20 random views,
# seed 0, no LPIPS), nice 19, threads=1, into $RUNS/NAME (RUNS defaults to /work/runs/qual3); the code is this
# script's checkout. EVAL=full: the field's protocol instead (100 random views, LPIPS on).
name=$1; scene=$2; shift 2
source /work/main/.venv/bin/activate
repo=$(cd "$(dirname "$0")/../../.." && pwd); runs=${RUNS:-/work/runs/qual3}; mkdir -p "$runs"
export NGEL_CACHE=/work/main/.cache PYTHONPATH=$repo NGEL_PROGRESS=0
cd "$repo"
if [ "$scene" = syn ]; then sargs="--scene synthetic/default"
else sargs="--scene 7scenes/redkitchen --set dataset.path=/work/shared/data/7scenes-redkitchen"; fi
if [ "${EVAL:-reduced}" = full ]; then eargs="--set eval.every=0"
else eargs="--set eval.n_random=20 --set eval.every=0 --set eval.lpips=false"; fi
echo "== $name start $(date +%T) $(uptime) rev $(git rev-parse --short HEAD) args $*"
nice -n 19 python -m bench.cli run --overwrite --out $runs/$name $sargs --tracker gt --mapper octree \
  --quiet --set threads=1 $eargs "$@" > $runs/$name.log 2>&1
rc=$?
echo "== $name rc=$rc end $(date +%T) $(uptime)"
python "$(dirname "$0")/summ.py" $runs/$name
