"""Frame statistics: gradient fraction and power-spectrum slope on images with known answers."""
from __future__ import annotations

import numpy as np
import pytest

from bench.framestats import dataset_stats, gradient_fraction, spectrum_slope


def test_gradient_fraction_ramp_and_flat():
    flat = np.full((64, 64), 0.5)
    assert gradient_fraction(flat) == 0.0
    ramp = np.tile(np.linspace(0, 1, 64), (64, 1))  # 1/63 per pixel = 0.0159 < 0.02
    assert gradient_fraction(ramp) == 0.0
    steep = np.tile(np.linspace(0, 2, 64), (64, 1)) % 1.0  # 0.032 per pixel except at the wrap
    assert gradient_fraction(steep) > 0.9


@pytest.mark.parametrize("beta", [2.0, 3.0])
def test_spectrum_slope_of_power_law_noise(beta):
    rng = np.random.default_rng(0)
    n = 256
    fy, fx = np.meshgrid(np.fft.fftfreq(n), np.fft.fftfreq(n), indexing="ij")
    f = np.hypot(fx, fy)
    f[0, 0] = 1.0
    spec = (rng.standard_normal((n, n)) + 1j * rng.standard_normal((n, n))) * f ** (-beta / 2)
    img = np.real(np.fft.ifft2(spec))
    assert abs(spectrum_slope(img) + beta) < 0.25


def test_dataset_stats_on_synthetic(tmp_path):
    from bench.synth import generate

    s = dataset_stats(generate(tmp_path / "r", frames=3, size=(64, 48)), samples=2).to_json()
    assert len(s["sampled_frames"]) == 2
    assert 0.0 <= s["gradient_fraction"]["mean"] <= 1.0
    assert s["spectrum_slope"]["mean"] < 0


def test_dataset_stats_bad_folder(tmp_path):
    from bench.loaders import DataError

    with pytest.raises(DataError):
        dataset_stats(tmp_path)
