# CI variant of synthetic/apartment: the same apartment and walk at 160x120, a frame every 18 cm
# (every 4th frame of the full walk; ~160 frames). Too small for ORB-SLAM3 to close the loop; used
# for the loader / generator / mapper paths (the ORB-SLAM3 loop is replayed from a recorded event).
inherit_from: synthetic.yaml
name: synthetic/apartment_tiny
dataset:
  path: datasets/data/synthetic/apartment_tiny
