# The paper's public mapping configuration on 7-Scenes redkitchen (see configs/synthetic/paper.yaml for
# what it sets and what it costs here).
inherit_from: redkitchen.yaml
name: 7scenes/paper
mapper:
  octree: {feature_dim: 20}
  decoder: {occ_channels: 2, color_blocks: 3}
  train: {first_iters: 10000, final_iters: 0}  # no final refinement (not in the paper; the run default has 300)
