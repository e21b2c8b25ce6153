#!/bin/bash
# run.sh data|record|VARIANT FIRST_FRAME [ablation] : issue #16 at the default schedule (plan.md).
# WT (checkout, default /work/main), OUT (default /work/runs/s4abl), EXTRA (more run arguments),
# SWEEP (where the variants go, default $OUT/sweep), REC (the recording the variants replay, default orb-record; record2 .. record5 write orb-record2 ..).
set -e
WT=${WT:-/work/main}; OUT=${OUT:-/work/runs/s4abl}; D=$OUT/data/apartment
cd $WT && source /work/main/.venv/bin/activate && export PYTHONPATH=$WT NGEL_CACHE=/work/main/.cache NGEL_PROGRESS=0
echo "== $* start $(date +%T) $(uptime) rev $(git rev-parse --short HEAD)"
case $1 in
  data) nice -n 19 python -m bench.cli synth --preset apartment --out $D;;
  record*) nice -n 19 python -m bench.cli run --scene synthetic/apartment --set dataset.path=$D --tracker orb \
            --mapper none --set tracker.record=true --out $OUT/orb-$1 --quiet;;
  *) NAME=$1; FIRST=$2; ABL=${3:+--ablate $3}
     nice -n 19 python -m bench.cli run --scene synthetic/apartment --set dataset.path=$D --tracker replay \
       --set tracker.replay.path=$OUT/${REC:-orb-record} --mapper ngel $ABL --set eval.n_random=12 \
       --set eval.random_from_start=true --set eval.every=10 --set eval.first_frame=$FIRST --set eval.gt_pose=false \
       --set eval.lpips=false --set eval.mesh_samples=50000 --set checkpoint_every=0 --set threads=1 \
       $EXTRA --out ${SWEEP:-$OUT/sweep}/$NAME --quiet;;
esac
echo "== $* end $(date +%T) $(uptime)"
