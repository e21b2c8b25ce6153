#!/bin/bash
# step 2: one variant replayed on the recording. usage: variant.sh NAME FIRST_FRAME [ablation]
# WT (worktree, default /work/wt/abl) and SWEEP (run folders, default /work/runs/abl/sweep) may be set;
# the fusion fix's re-runs: WT=/work/wt/fuse SWEEP=/work/runs/fuse/sweep
# EXTRA: more run arguments, e.g. (issue #16, helper loop2) WT=/work/wt/loop2 SWEEP=/work/runs/loop2/sweep
#   EXTRA="--set mapper.variant.fusion=observation_weight"
set -e
WT=${WT:-/work/wt/abl}; SWEEP=${SWEEP:-/work/runs/abl/sweep}
cd $WT && source /work/main/.venv/bin/activate && export PYTHONPATH=$WT NGEL_CACHE=/work/main/.cache
NAME=$1; FIRST=$2; ABL=${3:+--ablate $3}
S="--set mapper.train.rays_per_iter=1000 --set mapper.train.iters_per_keyframe=5 \
   --set mapper.octree.max_points_per_frame=10000 --set mapper.submaps.ft_iters_per_keyframe=2 \
   --set mapper.submaps.ft_iters_per_step=20 --set eval.n_random=12 --set eval.random_from_start=true \
   --set eval.every=10 --set eval.first_frame=$FIRST --set eval.gt_pose=false --set eval.lpips=false \
   --set eval.mesh_samples=50000 --set checkpoint_every=0 --set threads=1"
echo "start $NAME $(date) $(uptime)"
nice -n 19 python -m bench.cli run --scene synthetic/apartment --set dataset.path=/work/runs/abl/data/apartment \
  --tracker replay --set tracker.replay.path=/work/runs/abl/orb-record --mapper ngel $S $ABL \
  $EXTRA --out $SWEEP/$NAME --quiet
echo "end $NAME $(date) $(uptime)"
