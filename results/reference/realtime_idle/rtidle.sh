#!/bin/bash
# idle-machine real-time runs of main (issue #14), each in its own autogroup at nice -20
cd /work/main && source .venv/bin/activate && export PYTHONPATH=/work/main NGEL_CACHE=/work/main/.cache
G=${G:-i1}
D7="--scene 7scenes/redkitchen --set dataset.path=/work/shared/data/7scenes-redkitchen"
DS="--scene synthetic/default"
E="--mode realtime --tracker orb --set eval.n_random=6 --set eval.every=0 --set eval.lpips=false --set mapper.train.final_iters=0 --quiet --overwrite"
run() { name=$1; shift; echo "== $name load $(cut -d' ' -f1 /proc/loadavg) $(date +%T)";
  setsid bash -c 'echo -20 > /proc/self/autogroup; exec python -m bench.cli run "$@"' _ "$@" --out /work/runs/lead/$G/$name > /work/runs/lead/$G/$name.log 2>&1; echo "rc $? load $(cut -d' ' -f1 /proc/loadavg) $(date +%T)"; }
mkdir -p /work/runs/lead/$G
run k_none $D7 $E --mapper none
run k_def $D7 $E --mapper ngel
run k_def2 $D7 $E --mapper ngel
run s_none $DS $E --mapper none --frames 150
run s_def $DS $E --mapper ngel --frames 150
run s_def2 $DS $E --mapper ngel --frames 150
