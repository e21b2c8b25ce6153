#!/bin/bash
# alternating pairs: default (nice_for=all) vs nice_for=background, real-time ORB runs, idle machine
cd /work/main && source .venv/bin/activate && export NGEL_CACHE=/work/main/.cache
exec 9>> /work/wt/timing.lock; flock 9
OUT=/work/runs/lead/s3/bg; mkdir -p $OUT
D7="--scene 7scenes/redkitchen --set dataset.path=/work/shared/data/7scenes-redkitchen"
DS="--scene synthetic/default --frames 150"
RT="--mode realtime --set eval.n_random=6 --set eval.every=0 --set eval.lpips=false --quiet --overwrite --tracker orb --set mapper.train.final_iters=0 --mapper ngel"
run() { name=$1; shift; echo "== $name load $(cut -d' ' -f1 /proc/loadavg) $(date +%T)"
  setsid bash -c 'echo -20 > /proc/self/autogroup 2>/dev/null; exec python -m bench.cli run "$@"' _ "$@" --out "$OUT/$name" > "$OUT/$name.log" 2>&1; echo "rc $?"; }
for r in 1 2 3; do
  run k_all$r $D7 $RT
  run k_bg$r $D7 $RT --set mapper.schedule.nice_for=background
done
for r in 1 2; do
  run s_all$r $DS $RT
  run s_bg$r $DS $RT --set mapper.schedule.nice_for=background
done
python results/reference/realtime_idle/show.py $OUT/*/
