#!/bin/bash
# The ablations with the observation-weight fusion (ninth session, code 3224aaf), two queues side by side: ow.sh A & ow.sh B
S=$(cd "$(dirname "$0")/../.." && pwd)/run.sh; WT=${WT:-/work/main}; OUT=${OUT:-/work/runs/s7}; RUNS=${RUNS:-/work/runs/s9}
run() { WT=$WT OUT=$OUT REC=orb-record$1 SWEEP=$RUNS/sweep-ow-r$1 EXTRA="--set mapper.variant.fusion=observation_weight" "$S" "$2" "$3" $4 > $RUNS/ow-r$1-$2.log 2>&1; }
[ "$1" = A ] && { run 5 no-adjust 560 no-adjust; run 3 no-ft 556 no-ft; run 4 full 559; run 6 full 551; }
[ "$1" = B ] && { run 3 full 556; run 3 no-adjust 556 no-adjust; run 4 no-ft 559 no-ft; run 6 no-ft 551 no-ft; }
