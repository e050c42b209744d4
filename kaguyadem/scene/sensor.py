"""Synthetic TC sensor: exposure, shot and read noise, 10-bit A/D, L2B0-like DN.

The radiance of a rendered view (:mod:`kaguyadem.scene.render`, arbitrary units) is converted to
raw counts with an exposure chosen to hit a target mean DN (:func:`expose`), then
(:func:`sensor_dn`) to electrons (:data:`GAIN_E_PER_COUNT`), Poisson shot noise plus
Gaussian read noise (:data:`READ_NOISE_E`), rounding and clipping to 10-bit counts
(:data:`~kaguyadem.constants.TC_ADC_BITS`) and scaling by :data:`DN_PER_COUNT`.

``noise=False`` gives the ideal sensor: no shot or read noise and no A/D rounding (float
DN, only clipped at the 10-bit full scale), so that a noise-free pair differs from the
continuous scene only by where it samples it. Written as a PDS3 product it is rounded to
integer DN (1 DN steps, :func:`kaguyadem.io.pds.write_product`).
"""

from __future__ import annotations

import numpy as np

from ..constants import TC_ADC_BITS
from ..errors import KaguyaDemError

#: L2B0-like DN per raw 10-bit count (1023 counts -> 4092 DN).
DN_PER_COUNT: float = 4.0
#: Electrons per raw count (full well ~30.7 ke- at 1023 counts).
GAIN_E_PER_COUNT: float = 30.0
#: Read noise (electrons RMS).
READ_NOISE_E: float = 20.0


def expose(radiance: np.ndarray, target_mean_dn: float, n_iter: int = 6) -> float:
    """Counts per radiance unit so that the mean of the (saturating) image is the target DN."""
    target = float(target_mean_dn) / DN_PER_COUNT
    full = float(2**TC_ADC_BITS - 1)
    mean_r = float(np.mean(radiance, dtype=np.float64))
    if mean_r <= 0:
        raise KaguyaDemError("rendered scene is black (no lit pixel)")
    scale = target / mean_r
    sample = radiance[:: max(1, radiance.shape[0] // 512), :: max(1, radiance.shape[1] // 512)]
    for _ in range(n_iter):
        got = float(np.mean(np.minimum(sample * scale, full), dtype=np.float64))
        if got <= 0 or abs(got - target) < 1e-4 * target:
            break
        scale *= target / got
    return scale


def sensor_dn(
    rng: np.random.Generator,
    radiance: np.ndarray,
    counts_per_unit: float,
    noise: bool = True,
    gain_e_per_count: float = GAIN_E_PER_COUNT,
    read_noise_e: float = READ_NOISE_E,
) -> tuple[np.ndarray, float]:
    """Shot + read noise, 10-bit quantisation and scaling to DN (float32).

    With ``noise=False`` neither noise nor rounding is applied (``rng`` is not used): DN =
    ``min(radiance * counts_per_unit, 1023) * DN_PER_COUNT``. ``gain_e_per_count`` and
    ``read_noise_e`` default to the synthetic sensor's (:data:`GAIN_E_PER_COUNT`,
    :data:`READ_NOISE_E`); other values model a quieter or noisier camera at the same DN.
    Returns the DN image and the fraction of saturated pixels.
    """
    full = 2**TC_ADC_BITS - 1
    if not noise:
        counts = np.minimum(np.asarray(radiance, dtype=np.float64) * counts_per_unit, full)
        counts = np.maximum(counts, 0.0)
        saturated = float(np.mean(counts >= full))
        return (counts * DN_PER_COUNT).astype(np.float32), saturated
    electrons = np.asarray(radiance, dtype=np.float64) * (counts_per_unit * gain_e_per_count)
    noisy = rng.poisson(np.maximum(electrons, 0.0)).astype(np.float32)
    noisy += rng.standard_normal(noisy.shape, dtype=np.float32) * np.float32(read_noise_e)
    counts = np.clip(np.rint(noisy / np.float32(gain_e_per_count)), 0, full)
    saturated = float(np.mean(counts >= full))
    return (counts * np.float32(DN_PER_COUNT)).astype(np.float32), saturated
