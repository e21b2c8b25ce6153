# HARD-TEXTURE scene: one procedural 5x4x2.6 m room whose every surface carries the same busy
# camouflage texture (busier than real indoor frames: `bench data stats` gradient fraction ~0.35,
# spectrum slope ~-2.9). The realistic multi-room scene is synthetic/apartment.
inherit_from: synthetic.yaml
name: synthetic/default
dataset:
  path: datasets/data/synthetic/default
