"""Per-view colour of run folders' reduced evaluation (renders/random20 against renders/gt_frames).

Usage: python views.py RUN_DIR [RUN_DIR ...]
Prints, per evaluation view, each run's PSNR [dB] and mean colour bias (render - GT, RGB in [0, 1]),
then per run the mean PSNR and what it would be with each view's mean bias removed or with a
least-squares affine colour fitted per view (a diagnosis only: the protocol corrects nothing).
"""
import sys

import numpy as np
from PIL import Image


def _pair(run: str, frame: int) -> tuple[np.ndarray, np.ndarray]:
    est = np.asarray(Image.open(f"{run}/renders/random20/est/{frame:06d}.rgb.png"), np.float64)[..., :3] / 255
    gt = np.asarray(Image.open(f"{run}/renders/gt_frames/{frame:06d}.rgb.png"), np.float64)[..., :3] / 255
    return est.reshape(-1, 3), gt.reshape(-1, 3)


def _psnr(a: np.ndarray, b: np.ndarray) -> float:
    return float(-10 * np.log10(((a - b) ** 2).mean()))


def main(runs: list[str]) -> None:
    frames = [int(f) for f in open(f"{runs[0]}/renders/random20/frames.txt").read().split()]
    print("frame " + " ".join(f"{r.rstrip('/').split('/')[-1]:>26}" for r in runs))
    stats = {r: ([], [], []) for r in runs}
    for f in frames:
        cells = []
        for r in runs:
            est, gt = _pair(r, f)
            bias = (est - gt).mean(0)
            affine = np.c_[est, np.ones(len(est))]
            fit = affine @ np.linalg.lstsq(affine, gt, rcond=None)[0]
            p, pb, pa = stats[r]
            p.append(_psnr(est, gt))
            pb.append(_psnr(est - bias, gt))
            pa.append(_psnr(fit, gt))
            cells.append(f"{p[-1]:6.2f} {bias[0]:+.3f}{bias[1]:+.3f}{bias[2]:+.3f}")
        print(f"{f:>5} " + " ".join(f"{c:>26}" for c in cells))
    for r, (p, pb, pa) in stats.items():
        print(f"{r}: PSNR {np.mean(p):.2f} dB; per-view bias removed {np.mean(pb):.2f}; per-view affine {np.mean(pa):.2f}")


if __name__ == "__main__":
    main(sys.argv[1:])
