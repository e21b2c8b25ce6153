# The paper's public mapping configuration (read from the NGEL-SLAM repository; its code does not run) on
# synthetic/default: 20 feature channels at the finest level, 2 for occupancy and 18 for colour, a 3-layer
# colour decoder, 10 000 warm-up iterations on the first keyframe. On this CPU the warm-up alone takes
# hours (~0.2-1 s per iteration at M = 5000); the map is ~2.5x the default's memory (20 vs 8 channels).
inherit_from: default.yaml
name: synthetic/paper
mapper:
  octree: {feature_dim: 20}
  decoder: {occ_channels: 2, color_blocks: 3}
  train: {first_iters: 10000, final_iters: 0}  # no final refinement (not in the paper; the run default has 300)
