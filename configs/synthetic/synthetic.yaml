# Procedural room rendered by bench/synth.py (Replica layout + mesh.ply + scene.yaml). Intrinsics are
# read from the folder's scene.yaml. Two kinds: the hard-texture room (default, tiny, loop, revisit)
# and the realistic apartment (apartment, apartment_tiny). A missing folder named after a preset is generated on first use
# (bench.synth.ensure_synthetic): default = 300 frames 640x480 seed 0 loop, tiny = 40 frames 160x120.
inherit_from: ../base.yaml
dataset:
  kind: synthetic
  depth_scale: 6553.5
