#!/bin/bash
# The ablations on ORB-SLAM3 recordings 4..6 (ninth session, code 3224aaf), two queues side by side:
#   abl.sh A & abl.sh B
# First evaluation frame = the loop's frame + 1. Recordings: OUT=/work/runs/s7 ../../run.sh record4 | record5 | record6.
S=$(cd "$(dirname "$0")/../.." && pwd)/run.sh
WT=${WT:-/work/main}; OUT=${OUT:-/work/runs/s7}; RUNS=${RUNS:-/work/runs/s9}
q=$1
run() { WT=$WT OUT=$OUT REC=orb-record$1 SWEEP=$RUNS/sweep-r$1 "$S" "$2" "$3" $4 > "$RUNS/abl-r$1-$2.log" 2>&1; }
if [ "$q" = A ]; then run 4 full 559; run 4 no-adjust 559 no-adjust; run 5 no-ft 560 no-ft; run 6 full 551; run 6 no-adjust 551 no-adjust; fi
if [ "$q" = B ]; then run 4 no-ft 559 no-ft; run 5 full 560; run 5 no-adjust 560 no-adjust; run 6 no-ft 551 no-ft; fi
