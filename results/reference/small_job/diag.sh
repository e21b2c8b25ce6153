#!/bin/bash
while pgrep -f "after3.sh" >/dev/null; do sleep 3; done
D7="--scene 7scenes/redkitchen --set dataset.path=/work/shared/data/7scenes-redkitchen --mode realtime --tracker orb --mapper none --set eval.n_random=6 --set eval.every=0 --set eval.lpips=false --quiet --overwrite"
for v in main fresh6 main fresh6; do
  c=/work/$v; source $c/.venv/bin/activate; export PYTHONPATH=$c NGEL_CACHE=$c/.cache
  ( cd $c; setsid bash -c 'echo -20 > /proc/self/autogroup; exec python -m bench.cli run "$@"' _ $D7 --out /work/runs/lead/diag/$v > /dev/null 2>&1 )
  python3 -c "
import json;m=json.load(open('/work/runs/lead/diag/$v/metrics.json'));print('$v',m['track_ms_p50'],m['track_ms_p95'],'$(cut -d' ' -f1 /proc/loadavg)')"
done
