# Metric regression cases for CI (`bench regress`, tests/test_regression.py).
# run:      options of `bench run` (scene | config | dataset + path, tracker, mapper, frames, set: [k=v], ...).
# requires: [shared_data] = skipped when ../shared/data is absent (NGEL_SHARED_DATA overrides the path;
#           "{shared_data}" in a run value stands for that folder).
# checks:   {metric, min and/or max, measured, margin}. `measured` is the value a real run gave when the
#           threshold was set and `margin` its distance to the threshold; `measured: null` = the threshold is
#           a placeholder that nobody has measured yet (set it from a real run: threshold = measured -/+ margin).
# Thresholds below were set from `bench regress` runs on 2026-12-13 (2-core CPU, torch 2 threads,
# lock-step, seed 0): quality thresholds = measured -/+ margin (2 dB PSNR; ~1.5x depth error). The cases
# keep the keyframe rate they were measured with (tracker.keyframes.policy: rate; the run default is motion)
# and no final refinement (mapper.train.final_iters: 0; the run default is 300).
cases:
  # Harness only (loader, replay, GT tracker, logs, trajectory evaluation); no mapper.
  - name: tiny-gt-none
    run: {scene: synthetic/tiny, tracker: gt, mapper: none, set: {tracker.keyframes.policy: rate}}
    checks:
      - {metric: n_frames, min: 40, max: 40, measured: 40, margin: 0}
      - {metric: n_tracked, min: 40, measured: 40, margin: 0}
      - {metric: n_keyframes, min: 4, max: 4, measured: 4, margin: 0}
      - {metric: ate_rmse_cm, max: 0.01, measured: 9.2e-15, margin: 0.01}

  # The octree mapper (one sub-map) on the tiny synthetic room with GT poses, reduced training budget.
  - name: tiny-gt-octree
    run:
      scene: synthetic/tiny
      tracker: gt
      mapper: octree
      set: {tracker.keyframes.policy: rate, tracker.keyframe_every: 5, mapper.train.iters_per_keyframe: 10, mapper.train.final_iters: 0, mapper.train.rays_per_iter: 1000,
            eval.n_random: 10, eval.every: 5, threads: 2}
    checks:
      - {metric: psnr, min: 19.32, measured: 21.32, margin: 2.0}
      - {metric: depth_l1_cm, max: 1.6, measured: 1.065, margin: 0.535}
      - {metric: map_mb, max: 1.2, measured: 0.999, margin: 0.2}

  # Full system (sub-map manager) on the tiny room with the drift tracker and a scripted loop correction.
  - name: tiny-drift-ngel
    run:
      scene: synthetic/tiny
      tracker: drift
      mapper: ngel
      set: {tracker.keyframes.policy: rate, tracker.keyframe_every: 5, tracker.drift.correct_at: 30, tracker.drift.trans_per_m: 0.05,
            mapper.train.iters_per_keyframe: 10, mapper.train.final_iters: 0, mapper.train.rays_per_iter: 1000, mapper.submaps.ft_iters_per_step: 30,
            eval.n_random: 10, eval.every: 5, threads: 2}
    checks:
      - {metric: psnr, min: 19.91, measured: 21.91, margin: 2.0}
      - {metric: depth_l1_cm, max: 1.0, measured: 0.646, margin: 0.354}

  # Real RGB-D data from ../shared/data (7-Scenes redkitchen, first 50 frames = 17 at 10 Hz), GT poses.
  - name: redkitchen50-gt-octree
    requires: [shared_data]
    run:
      dataset: 7scenes
      path: "{shared_data}/7scenes-redkitchen"
      frames: 50
      tracker: gt
      mapper: octree
      set: {tracker.keyframes.policy: rate, tracker.keyframe_every: 4, mapper.train.iters_per_keyframe: 10, mapper.train.final_iters: 0, mapper.train.rays_per_iter: 1000,
            eval.n_random: 3, eval.every: 8, threads: 2}
    checks:
      - {metric: psnr, min: 16.95, measured: 18.95, margin: 2.0}
      - {metric: depth_l1_cm, max: 4.5, measured: 3.434, margin: 1.07}

  # TUM fr1/xyz snippet (9 frames, every frame) with ORB-SLAM3: initialisation, tracking and ATE.
  - name: tum-xyz-orb-none
    requires: [shared_data]
    run: {dataset: tum, path: "{shared_data}/tum/rgbd_dataset_freiburg1_xyz_snippet", tracker: orb, mapper: none,
          no_resample: true}
    checks:
      - {metric: n_tracked, min: 8, measured: 9, margin: 1}
      - {metric: ate_rmse_cm, max: 1.0, measured: 0.3715, margin: 0.63}  # ORB-SLAM3 varies run to run
