# Revisit scene for the local-map-selection memory figure: 200 frames 640x480 of the synthetic room
# on an out-and-back path (the second half re-traces the first in reverse), generated on first use.
#   bench run --scene synthetic/revisit --tracker gt --mapper ngel [--ablate no-lms]
#   bench figure lms-memory RUN_WITH_LMS RUN_NO_LMS
inherit_from: synthetic.yaml
name: synthetic/revisit
dataset:
  path: datasets/data/synthetic/f200_640x480_s0_loop
tracker:
  kind: gt
  keyframes: {policy: rate}  # every 10th frame, as its README tables were measured (run default: motion)
mapper:
  kind: ngel
  submaps: {new_every: 3}  # no-lms ablation: a new sub-map every 3 keyframes
  train: {final_iters: 0}  # no final refinement, as its README tables were measured (run default: 300)
eval: {n_random: 0, every: 0}  # memory only: no evaluation renders
