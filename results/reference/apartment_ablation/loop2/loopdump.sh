#!/bin/bash
# synthetic loop, mapping only, mapper saved (fuse_dump.py): loopdump.sh NAME [ablation]
cd /work/wt/loop2 && source /work/main/.venv/bin/activate && export PYTHONPATH=/work/wt/loop2 NGEL_CACHE=/work/main/.cache
NAME=$1; ABL=${2:+--ablate $2}
echo "start $NAME $(date) $(uptime)"
nice -n 19 python results/reference/apartment_ablation/fuse/fuse_dump.py /work/runs/loop2/loopdump/$NAME run --scene synthetic/loop $ABL \
  --set eval.every=0 --set eval.n_random=0 --out /work/runs/loop2/loopdump/$NAME --quiet
echo "end $NAME $(date) $(uptime)"
