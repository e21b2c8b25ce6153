#!/bin/bash
# Issue #14 (helper ins): one 7-Scenes real-time run (100 replayed frames) of checkout SRC, in its own autogroup at nice -20.
# usage: rt.sh SRC NAME [extra --set ...]   one real-time 7-Scenes run in its own autogroup at nice -20
SRC=$1; NAME=$2; shift 2
source /work/main/.venv/bin/activate; export PYTHONPATH=$SRC NGEL_CACHE=/work/main/.cache
cd $SRC
echo "== $NAME $(git -C /work/wt/ins rev-parse --short HEAD 2>/dev/null) src=$SRC $* load $(cut -d' ' -f1-3 /proc/loadavg) $(date +%T)"
setsid bash -c 'echo -20 > /proc/self/autogroup 2>/dev/null; exec python -m bench.cli run "$@"' _ --scene 7scenes/redkitchen --set dataset.path=/work/shared/data/7scenes-redkitchen --tracker orb --mode realtime --set eval.n_random=6 --set eval.every=0 --set eval.lpips=false --set mapper.train.final_iters=0 --quiet --overwrite "$@" --out /work/runs/ins/rt/$NAME > /work/runs/ins/rt/$NAME.log 2>&1
echo "rc $? load $(cut -d' ' -f1-3 /proc/loadavg) $(date +%T)"
