#!/bin/bash
# synthetic loop (make table-ablation-ft's fallback preset), one variant: loop.sh NAME [ablation] ; EXTRA as variant.sh
cd /work/wt/loop2 && source /work/main/.venv/bin/activate && export PYTHONPATH=/work/wt/loop2 NGEL_CACHE=/work/main/.cache
NAME=$1; ABL=${2:+--ablate $2}
echo "start $NAME $(date) $(uptime)"
nice -n 19 python -m bench.cli run --scene synthetic/loop $ABL $EXTRA --out /work/runs/loop2/loop/$NAME --quiet
echo "end $NAME $(date) $(uptime)"
