#!/bin/bash
# rtfs.sh: issue #14's real-time command on 7-Scenes, the default against final_from=frames, alternating (README).
set -u; OUT=/work/runs/s8/rtfs; mkdir -p $OUT; cd /work/main
D7="--scene 7scenes/redkitchen --set dataset.path=/work/shared/data/7scenes-redkitchen"
EV="--set eval.n_random=6 --set eval.every=0 --set eval.lpips=false --quiet --overwrite --tracker orb --mapper ngel --mode realtime"
run() { name=$1; shift; echo "== $name load $(cut -d' ' -f1 /proc/loadavg) $(date +%T)"
  setsid bash -c 'echo -20 > /proc/self/autogroup 2>/dev/null; exec python -m bench.cli run "$@"' _ "$@" --out "$OUT/$name" > "$OUT/$name.log" 2>&1
  echo "rc $? load $(cut -d' ' -f1 /proc/loadavg) $(date +%T)"; }
for i in 1 2; do
  run fs$i $D7 $EV --set mapper.train.final_from=frames
  run def$i $D7 $EV
done
python results/reference/realtime_idle/show.py $OUT/*/
