"""Test-image generators shared by the test files (a helper module, not a test).

All are deterministic from ``seed``; float32 DN images, axis 0 = line (y), axis 1 = sample.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import gaussian_filter


def smooth_noise(shape: tuple[int, ...], sigma: float, seed: int | np.random.Generator = 0):
    """Standard normal noise (float64) smoothed by a Gaussian of ``sigma`` px.

    ``seed`` is a seed or a generator (then it is drawn from, in place).
    """
    rng = seed if isinstance(seed, np.random.Generator) else np.random.default_rng(seed)
    return gaussian_filter(rng.normal(0.0, 1.0, shape), sigma)


def textured(
    shape: tuple[int, int] = (256, 320),
    seed: int = 0,
    mean: float = 128.0,
    std: float = 40.0,
    sigma: float = 1.2,
    hi: float = 255,
) -> np.ndarray:
    """Integer-valued DN texture of the given mean and SD, clipped to ``[0, hi]``."""
    field = smooth_noise(shape, sigma, seed)
    field = (field - field.mean()) / field.std()
    return np.clip(np.round(field * std + mean), 0, hi).astype(np.float32)


def dark(shape: tuple[int, int] = (256, 320), seed: int = 1) -> np.ndarray:
    """A dark, low-contrast texture (mean 20 DN, SD 7) of :func:`textured`."""
    return textured(shape, seed=seed, mean=20.0, std=7.0, sigma=1.5)


def bright_texture(
    shape: tuple[int, int], seed: int = 0, mean: float = 1000.0, std: float = 300.0
) -> np.ndarray:
    """A smooth, unclipped, non-integer DN texture (Gaussian sigma 2 px) around ``mean``."""
    img = smooth_noise(shape, 2.0, seed)
    return (mean + std * img / img.std()).astype(np.float32)
