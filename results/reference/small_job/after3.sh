#!/bin/bash
while pgrep -f "after2.sh|final2.sh" >/dev/null; do sleep 5; done
source /work/main/.venv/bin/activate; export NGEL_CACHE=/work/main/.cache
S="--scene 7scenes/redkitchen --set dataset.path=/work/shared/data/7scenes-redkitchen --frames 60 --tracker gt --mapper octree --set eval.n_random=6 --set eval.every=0 --quiet"
run() { n=$1; c=$2; shift 2; rm -rf /work/runs/lead/small/$n; echo "== small $n $(uptime)"; ( cd $c && PYTHONPATH=$c /usr/bin/time -f "%e s wall" python -m bench.cli run $S "$@" --out /work/runs/lead/small/$n ) > /work/runs/lead/small/$n.log 2>&1; echo "rc $? $(tail -1 /work/runs/lead/small/$n.log) $(uptime)"; }
run fresh6_eqwork /work/fresh6 --set mapper.train.final_iters=0 --set tracker.keyframes.policy=rate
run oldq2 /tmp/oldq
run fresh6_2 /work/fresh6
