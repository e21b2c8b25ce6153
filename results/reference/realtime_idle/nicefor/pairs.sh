#!/bin/bash
# Alternating pairs of the real-time command (README "nice_for: background, measured again"): the default
# (nice_for=all, or $ALL) against --set mapper.schedule.nice_for=background, on 7-Scenes (100 replayed frames) and
# synthetic/default (150 frames), each run in its own autogroup at nice -20 (without HOG), under the timing lock.
# Usage (lead-session paths): OUT=DIR K="1 2 3" S="1 2" [ALL="--set mapper.schedule.nice_for=all"] [HOG=1] pairs.sh
#   HOG=1: one busy Python loop at nice 0 beside the runs, which then stay in the script's own group.
# The batches of the README: bg = K="1 2 3" S="1 2"; bg2 = K="4 5 6" S="3 4"; bg3 = K="7 8 9 10 11 12" S="5 6"
# ALL="--set mapper.schedule.nice_for=all"; bgload = K="1 2 3" S="" HOG=1.
set -u
: "${OUT:?OUT=run folder}" "${K?K=7-Scenes pair numbers}" "${S?S=synthetic pair numbers}"
ALL=${ALL:-}; HOG=${HOG:-}
cd /work/main && source .venv/bin/activate && export NGEL_CACHE=/work/main/.cache
exec 9>> /work/wt/timing.lock; flock 9
mkdir -p "$OUT"
D7="--scene 7scenes/redkitchen --set dataset.path=/work/shared/data/7scenes-redkitchen"
DS="--scene synthetic/default --frames 150"
RT="--mode realtime --set eval.n_random=6 --set eval.every=0 --set eval.lpips=false --quiet --overwrite --tracker orb --set mapper.train.final_iters=0 --mapper ngel"
BG="--set mapper.schedule.nice_for=background"
[ -n "$HOG" ] && { python -c "while True: pass" & hog=$!; }
run() { name=$1; shift; echo "== $name load $(cut -d' ' -f1 /proc/loadavg) $(date +%T)"
  if [ -n "$HOG" ]; then python -m bench.cli run "$@" --out "$OUT/$name" > "$OUT/$name.log" 2>&1
  else setsid bash -c 'echo -20 > /proc/self/autogroup 2>/dev/null; exec python -m bench.cli run "$@"' _ "$@" --out "$OUT/$name" > "$OUT/$name.log" 2>&1; fi
  echo "rc $?"; }
# shellcheck disable=SC2086
for r in $K; do run k_all$r $D7 $RT $ALL; run k_bg$r $D7 $RT $BG; done
# shellcheck disable=SC2086
for r in $S; do run s_all$r $DS $RT $ALL; run s_bg$r $DS $RT $BG; done
[ -n "$HOG" ] && kill "$hog"
python results/reference/realtime_idle/show.py "$OUT"/*/
