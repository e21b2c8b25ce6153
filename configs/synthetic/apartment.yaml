# REALISTIC scene: the multi-room apartment of bench/apartment.py (living room, corridor, bedroom;
# 640x480, 10 Hz, ~28.7 m walk that leaves the living room through its east door and comes back
# through the bedroom door from the north, then re-traces the start), home-like surfaces (painted
# walls with baked lamp light, plank / tile floors, rugs, furniture, framed photographs), Kinect-like
# depth noise and holes, colour noise. Its frame statistics are inside the range of the real frames
# in ../shared/data (`bench data stats`). The loop-closing scene for the real tracker:
#   bench run --scene synthetic/apartment --tracker orb --mapper none     # loop detection only
#   bench run --scene synthetic/apartment --tracker orb --mapper ngel
# Generated on first use into the folder below (a few minutes), or `bench synth --preset apartment --out ...`.
inherit_from: synthetic.yaml
name: synthetic/apartment
dataset:
  path: datasets/data/synthetic/apartment
mapper:
  train: {final_iters: 0}  # no final refinement, as its README tables were measured (run default: 300)
