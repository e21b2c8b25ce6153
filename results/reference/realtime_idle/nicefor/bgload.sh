#!/bin/bash
# the same pairs with one CPU hog (a busy loop at nice 0) beside the runs
cd /work/main && source .venv/bin/activate && export NGEL_CACHE=/work/main/.cache
exec 9>> /work/wt/timing.lock; flock 9
OUT=/work/runs/lead/s3/bgload; mkdir -p $OUT
D7="--scene 7scenes/redkitchen --set dataset.path=/work/shared/data/7scenes-redkitchen"
RT="--mode realtime --set eval.n_random=6 --set eval.every=0 --set eval.lpips=false --quiet --overwrite --tracker orb --set mapper.train.final_iters=0 --mapper ngel"
python -c "while True: pass" & HOG=$!
run() { name=$1; shift; echo "== $name load $(cut -d' ' -f1 /proc/loadavg) $(date +%T)"
  python -m bench.cli run "$@" --out "$OUT/$name" > "$OUT/$name.log" 2>&1; echo "rc $?"; }
for r in 1 2 3; do
  run k_all$r $D7 $RT
  run k_bg$r $D7 $RT --set mapper.schedule.nice_for=background
done
kill $HOG
python results/reference/realtime_idle/show.py $OUT/*/
