#!/bin/bash
# Issue #14 real-time replay runs (README "Real-time replay on an idle machine"), each in its own autogroup at nice -20.
# Usage: RUNS=/path/to/runs [GROUP=name] results/reference/realtime_idle/run.sh   (from the checkout to measure, venv active)
# Rows: 7-Scenes (100 replayed frames) and synthetic/default (150 frames) with ORB-SLAM3 in real-time replay, the
# tracker alone, the default command (with the final refinement), and lock-step at the budget the real-time runs reach
# (M = 1000, 30 iterations per keyframe). Needs ../shared/data for 7-Scenes and the ORB vocabulary of `make setup`.
set -u
: "${RUNS:?set RUNS}"; G=${GROUP:-g1}; OUT=$RUNS/$G; mkdir -p "$OUT"
DATA=${DATA:-$(cd "$(dirname "$0")/../../.." && pwd)/../shared/data}
D7="--scene 7scenes/redkitchen --set dataset.path=$DATA/7scenes-redkitchen"
DS="--scene synthetic/default --frames 150"
EV="--set eval.n_random=6 --set eval.every=0 --set eval.lpips=false --quiet --overwrite --tracker orb"
RT="--mode realtime $EV --set mapper.train.final_iters=0"
LS="--mode lockstep $EV --set mapper.train.final_iters=0 --set mapper.train.rays_per_iter=1000 --set mapper.train.iters_per_keyframe=30 --set mapper.submaps.ft_iters_per_step=0"
run() { name=$1; shift; echo "== $name load $(cut -d' ' -f1 /proc/loadavg) $(date +%T)"
  setsid bash -c 'echo -20 > /proc/self/autogroup 2>/dev/null; exec python -m bench.cli run "$@"' _ "$@" --out "$OUT/$name" > "$OUT/$name.log" 2>&1
  echo "rc $? load $(cut -d' ' -f1 /proc/loadavg) $(date +%T)"; }
run k_none $D7 $RT --mapper none
run k_def $D7 $RT --mapper ngel
run k_def2 $D7 $RT --mapper ngel
run k_full $D7 --mode realtime $EV --mapper ngel
run ls_k_it30 $D7 $LS --mapper ngel
run s_none $DS $RT --mapper none
run s_def $DS $RT --mapper ngel
run s_def2 $DS $RT --mapper ngel
run ls_s_it30 $DS $LS --mapper ngel
python "$(dirname "$0")/show.py" "$OUT"/*/
