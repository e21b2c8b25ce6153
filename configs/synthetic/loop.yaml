# Loop-closure ablation scene (issue: multiple sub-maps): the first 150 frames of the default
# synthetic loop, tracked by the drift-injecting tracker (GT + random-walk drift) whose drift is
# corrected at frame 100 with a global-BA-style pose update. Sub-maps built on drifted poses must be
# moved (stage 1) and fine-tuned (stage 2). Evaluation: every 10th replayed frame (15 views) at the
# GT-aligned and the estimated pose, to keep a 4-variant sweep affordable on 2 cores.
#   bench sweep --scenes synthetic/loop --ablate none no-ft no-adjust single-map --out results/sweeps/loop
inherit_from: default.yaml
name: synthetic/loop
dataset:
  frames: 150
tracker:
  kind: drift
  keyframes: {policy: rate}  # every 10th frame, as its README tables were measured (run default: motion)
  drift: {trans_per_m: 0.05, rot_deg_per_m: 3.0, correct_at: 100, seed: 0}
mapper:
  kind: ngel
  # fine-tuning runs between new keyframes (lower priority); 30 iterations of idle time per keyframe
  # lets stage 2 finish within the 5 keyframes after the loop at frame 100
  submaps: {ft_iters_per_step: 30}
  train: {final_iters: 0}  # no final refinement, as its README tables were measured (run default: 300)
eval: {n_random: 0, every: 10}
