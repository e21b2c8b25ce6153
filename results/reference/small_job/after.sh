#!/bin/bash
while pgrep -f final.sh >/dev/null; do sleep 5; done
source /work/main/.venv/bin/activate; export NGEL_CACHE=/work/main/.cache
R=/work/runs/lead/eq
A="--scene 7scenes/redkitchen --set dataset.path=/work/shared/data/7scenes-redkitchen --tracker gt --mapper octree --quiet --set threads=1 --set eval.n_random=20 --set eval.every=0 --set eval.lpips=false"
echo "== new_7s_x18 $(uptime)"; rm -rf $R/new_7s_x18
( cd /work/main && PYTHONPATH=/work/main python results/reference/quality_curve/timed_run.py --out $R/new_7s_x18 $A --set mapper.train.iters_per_keyframe=54 --set mapper.train.final_iters=540 ) > $R/new_7s_x18.log 2>&1; echo "rc $? $(tail -1 $R/new_7s_x18.log) $(uptime)"
S="--scene 7scenes/redkitchen --set dataset.path=/work/shared/data/7scenes-redkitchen --frames 60 --tracker gt --mapper octree --set eval.n_random=6 --set eval.every=0 --quiet"
mkdir -p /work/runs/lead/small
for c in /work/fresh6 /tmp/oldq; do n=$(basename $c); rm -rf /work/runs/lead/small/$n
  echo "== small $n $(uptime)"; ( cd $c && PYTHONPATH=$c /usr/bin/time -f "%e s wall" python -m bench.cli run $S --out /work/runs/lead/small/$n ) > /work/runs/lead/small/$n.log 2>&1; echo "rc $? $(tail -1 /work/runs/lead/small/$n.log) $(uptime)"; done
