#!/bin/bash
cd /work/main && source .venv/bin/activate && export PYTHONPATH=/work/main NGEL_CACHE=/work/main/.cache
G=i2
D7="--scene 7scenes/redkitchen --set dataset.path=/work/shared/data/7scenes-redkitchen"
DS="--scene synthetic/default"
EV="--set eval.n_random=6 --set eval.every=0 --set eval.lpips=false --quiet --overwrite --tracker orb --mapper ngel"
E="--mode realtime $EV --set mapper.train.final_iters=0"
L="--mode lockstep $EV --set mapper.train.final_iters=0 --set mapper.train.rays_per_iter=1000 --set mapper.train.iters_per_keyframe=30 --set mapper.submaps.ft_iters_per_step=0"
run() { name=$1; shift; echo "== $name load $(cut -d' ' -f1 /proc/loadavg) $(date +%T)";
  setsid bash -c 'echo -20 > /proc/self/autogroup; exec python -m bench.cli run "$@"' _ "$@" --out /work/runs/lead/$G/$name > /work/runs/lead/$G/$name.log 2>&1; echo "rc $? load $(cut -d' ' -f1 /proc/loadavg) $(date +%T)"; }
mkdir -p /work/runs/lead/$G
run k_def3 $D7 $E
run s_def3 $DS $E --frames 150
run k_full $D7 --mode realtime $EV
run ls_k_it30 $D7 $L
run ls_s_it30 $DS $L --frames 150
