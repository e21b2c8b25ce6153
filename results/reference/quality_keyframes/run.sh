#!/bin/bash
# run.sh NAME syn|7s ARGS... : one full run with the reduced identical evaluation, nice 19, into $RUNS/NAME
# (RUNS defaults to /work/runs/qual; the code is this script's checkout)
# (GT poses and one sub-map; TRACKER=orb MAPPER=ngel run.sh ... for the full system; SYN_DATA: the synthetic
# scene's dataset.path, empty = the checkout's own generated copy; EVAL=full: the field's protocol, 100 random
# views with LPIPS, instead of the reduced evaluation)
name=$1; scene=$2; shift 2
source /work/main/.venv/bin/activate
repo=$(cd "$(dirname "$0")/../../.." && pwd); runs=${RUNS:-/work/runs/qual}; mkdir -p "$runs"
export NGEL_CACHE=/work/main/.cache PYTHONPATH=$repo NGEL_PROGRESS=0
cd "$repo"
syn_data=${SYN_DATA-/tmp/quality-data/default}
if [ "$scene" = syn ]; then sargs="--scene synthetic/default${syn_data:+ --set dataset.path=$syn_data}"
else sargs="--scene 7scenes/redkitchen --set dataset.path=/work/shared/data/7scenes-redkitchen"; fi
if [ "${EVAL:-reduced}" = full ]; then eargs="--set eval.every=0"
else eargs="--set eval.n_random=20 --set eval.every=0 --set eval.lpips=false"; fi
echo "== $name start $(date +%T) $(uptime) rev $(git rev-parse --short HEAD) args $*"
nice -n 19 python -m bench.cli run --overwrite --out $runs/$name $sargs --tracker ${TRACKER:-gt} --mapper ${MAPPER:-octree} \
  --quiet --set threads=1 $eargs "$@" > $runs/$name.log 2>&1
rc=$?
echo "== $name rc=$rc end $(date +%T) $(uptime)"
python "$(dirname "$0")/summ.py" $runs/$name
