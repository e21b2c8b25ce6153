"""One line per run folder from its metrics.json. Usage: python summ.py RUN_DIR [RUN_DIR ...]"""
import json
import sys

for r in sys.argv[1:]:
    try:
        d = json.load(open(r + "/metrics.json"))
    except (OSError, ValueError) as e:
        print(r, "no metrics", e)
        continue
    print(f"{r.rstrip('/').split('/')[-1]}: PSNR {d.get('psnr'):.2f} dB, L1 {d.get('depth_l1_cm'):.2f} cm, SSIM {d.get('ssim'):.3f}, "
          f"{d.get('map_mb'):.2f} MB, KF {d.get('n_keyframes')}, iters {d.get('mapping_iters')}, mapping_s {d.get('mapping_s'):.1f}, "
          f"ms/it {d.get('mapping_ms_per_iter'):.1f}, wall {d.get('wall_s'):.0f} s, {d.get('status')}")
