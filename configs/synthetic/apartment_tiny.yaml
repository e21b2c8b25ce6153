# CI variant of synthetic/apartment: the same apartment and walk at 160x120, a frame every 18 cm
# (every 4th frame of the full walk; 160 frames), for quick checks of the generator / loader / mapper
# paths. The ORB-SLAM3 loop regression test replays a loop recorded on synthetic/apartment instead
# (tests/test_manager.py, tests/data/orbslam3_apartment_loop.npz).
inherit_from: synthetic.yaml
name: synthetic/apartment_tiny
dataset:
  path: datasets/data/synthetic/apartment_tiny
