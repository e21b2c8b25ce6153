#!/bin/bash
# The whole small job (issue #14), timed back to back inside the timing lock, alternating, twice:
# OLD (7386e1d, its defaults), NEW at OLD's work (2 keyframes x 30 iterations), NEW at its defaults.
# Usage: NEW=/path/to/checkout OLD=/path/to/7386e1d-checkout RUNS=/path/to/run-folders [VENV=...] [DATA=...] run2.sh
# Both checkouts get their own modules byte-compiled first (what this branch's `make setup-bench` does;
# done for OLD too, so that it is not charged for compiling them); the venv is shared by both sides:
# the script prints how many .pyc torch._dynamo has there (compiled: `make setup-bench` of this branch).
set -u
: "${NEW:?NEW=checkout of this branch}" "${OLD:?OLD=checkout of 7386e1d}" "${RUNS:?RUNS=folder for the runs}"
VENV=${VENV:-/work/main/.venv}; DATA=${DATA:-/work/shared/data/7scenes-redkitchen}
source "$VENV/bin/activate"; export NGEL_CACHE=${NGEL_CACHE:-/work/main/.cache}
S="--scene 7scenes/redkitchen --set dataset.path=$DATA --frames 60 --tracker gt --mapper octree --set eval.n_random=6 --set eval.every=0 --quiet"
EQ="--set mapper.train.final_iters=0 --set tracker.keyframes.policy=rate"
mkdir -p "$RUNS"
for c in "$NEW" "$OLD"; do (cd "$c" && env -u PYTHONDONTWRITEBYTECODE python -m compileall -q ngel bench); done
dyn=$(python -c "import torch, os; print(os.path.dirname(torch.__file__))")/_dynamo
echo "venv $VENV: torch/_dynamo $(ls "$dyn"/*.py | wc -l) .py, $(ls "$dyn"/__pycache__/*.pyc 2>/dev/null | wc -l) .pyc; NEW $(git -C "$NEW" log --oneline -1 | cut -c1-60); OLD $(git -C "$OLD" log --oneline -1 | cut -c1-60)"
one() {  # name checkout [args]
  local n=$1 c=$2; shift 2; rm -rf "$RUNS/$n"
  echo "== $n $(uptime)"
  ( cd "$c" && PYTHONPATH=$c /usr/bin/time -f "%e s wall %U s user" python -m bench.cli run $S "$@" --out "$RUNS/$n" ) > "$RUNS/$n.log" 2>&1
  echo "rc $? $(tail -1 "$RUNS/$n.log")"
}
LOCK=${LOCK:-/work/wt/timing.lock}; exec 9>> "$LOCK"; flock 9  # released when the script ends
echo "start $(uptime)"
for r in 1 2; do
  one old$r "$OLD"
  one eq$r "$NEW" $EQ
  one def$r "$NEW"
done
echo "end $(uptime)"
python - "$RUNS" <<'PY'
import json, sys, re
runs = sys.argv[1]
wall = {}
for n in ("old1", "eq1", "def1", "old2", "eq2", "def2"):
    t = re.search(r"([\d.]+) s wall", open(f"{runs}/{n}.log").read())
    m = json.load(open(f"{runs}/{n}/metrics.json"))
    wall[n] = float(t.group(1))
    print(f"{n:5s} {wall[n]:6.1f} s  KF {m.get('n_keyframes')}  iters {m.get('mapping_iters')}  PSNR {m.get('psnr'):.2f}  "
          f"depth L1 {m.get('depth_l1_cm'):.2f} cm")
for r in "12":
    o = wall[f"old{r}"]
    print(f"pair {r}: equal work {o / wall[f'eq{r}']:.2f}x less wall time, defaults {o / wall[f'def{r}']:.2f}x")
PY
