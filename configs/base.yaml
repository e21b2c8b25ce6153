# Defaults for every run; dataset files inherit from this, scene files from their dataset file.
seed: 0
device: cpu
threads: 0
replay: {rate_hz: 10.0, mode: lockstep, speed: 1.0}
tracker:
  kind: gt
  keyframe_every: 10
mapper:
  kind: octree
  # final refinement after the last frame: 300 iterations on all keyframes of each sub-map, learning
  # rates decayed (cosine) to 0.1x (README "Map quality: the final refinement"); the online map is the
  # same run with mapper.train.final_iters=0
  train: {final_iters: 300, final_lr_end: 0.1}
eval: {n_random: 100, every: 5, seed: 0, mesh_samples: 200000, lpips: true}
