#!/bin/bash
# issue #14 helper "it": timings against fc97025 inside the timing lock
source /work/main/.venv/bin/activate
export NGEL_CACHE=/work/main/.cache
R=/work/runs/it
D7="--scene 7scenes/redkitchen --set dataset.path=/work/shared/data/7scenes-redkitchen"
echo "== start $(date +%T) $(uptime)"
cd /work/wt/it && export PYTHONPATH=/work/wt/it
echo "-- perf mapping M=1000 rev $(git rev-parse --short HEAD) vs fc97025"
python -m bench.cli perf mapping --rays 1000 --threads 1 --against fc97025 --set dataset.path=/work/shared/data/7scenes-redkitchen --out $R/perf2_m1000.json
echo "== $(date +%T) $(uptime)"
echo "-- perf mapping M=5000"
python -m bench.cli perf mapping --rays 5000 --threads 1 --against fc97025 --set dataset.path=/work/shared/data/7scenes-redkitchen --out $R/perf2_m5000.json
echo "== $(date +%T) $(uptime)"
echo "-- perf render"
python -m bench.cli perf render --threads 1 --against fc97025 --set dataset.path=/work/shared/data/7scenes-redkitchen --out $R/perf2_render.json
echo "== $(date +%T) $(uptime)"
RT="--tracker orb --mapper ngel --mode realtime --set eval.n_random=6 --set eval.every=0 --set eval.lpips=false --set mapper.train.final_iters=0 --quiet --overwrite"
for side in new old new2 old2; do
  if [ ${side%2} = new ]; then cd /work/wt/it; export PYTHONPATH=/work/wt/it; else cd /tmp/it_old; export PYTHONPATH=/tmp/it_old; fi
  echo "-- realtime $side rev $(git rev-parse --short HEAD) load $(cut -d' ' -f1-3 /proc/loadavg) $(date +%T)"
  setsid bash -c 'echo -20 > /proc/self/autogroup; exec python -m bench.cli run "$@"' _ $D7 $RT --out $R/rt_$side > $R/rt_$side.log 2>&1
  echo "rc $? load $(cut -d' ' -f1-3 /proc/loadavg) $(date +%T)"
done
echo "== end $(date +%T) $(uptime)"
python3 /work/wt/it/results/reference/realtime_idle/show.py $R/rt_new/ $R/rt_old/ $R/rt_new2/ $R/rt_old2/
