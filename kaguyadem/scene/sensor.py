"""Synthetic TC sensor: exposure, shot and read noise, 10-bit A/D, L2B0-like DN.

The radiance of a rendered view (:mod:`kaguyadem.scene.render`, arbitrary units) is converted to
raw counts with an exposure chosen to hit a target mean DN (:func:`expose`), then
(:func:`sensor_dn`) to electrons (:data:`GAIN_E_PER_COUNT`), Poisson shot noise plus
Gaussian read noise (:data:`READ_NOISE_E`), rounding and clipping to 10-bit counts
(:data:`~kaguyadem.constants.TC_ADC_BITS`) and scaling by :data:`DN_PER_COUNT`.

With ``ground_calibration`` (:func:`calibrated_sensor_step`, the onboard chain of
``docs/onboard.md``) the counts are those of TC's A/D before the ground calibration: the
signal through the column's flat field, the dark added, the sensor's nonlinearity, then the
per-column calibration (:class:`kaguyadem.compression.calibration.Calibration`) to L2B0 DN,
at the exposure mode's DN per count (``1 / (0.013 RAD_CNV_COEF t)``, from the real labels'
RAD_CNV_COEF and LINE_EXPOSURE_DURATION).

Where the numbers come from: the 10-bit A/D and the saturation at 1023 counts are TC's (the
labels' ``L2A_SATURATION_THRESHOLD``); the exposure durations and RAD_CNV_COEF are the real
labels'. **Assumptions** (no public source gives them): the gain of 30 e-/count and the read
noise of 20 e-, the dark (8 +- 1 counts per pixel), the flat field (4 % vignetting at the
swath edge, 1 % pixel to pixel), the nonlinearity (up to +-1 % at full scale) and the rule
that picks the exposure mode (:data:`AUTO_MAX_MEAN_COUNTS`).

``noise=False`` gives the ideal sensor: no shot or read noise and no A/D rounding (float
DN, only clipped at the 10-bit full scale), so that a noise-free pair differs from the
continuous scene only by where it samples it. Written as a PDS3 product it is rounded to
integer DN (1 DN steps, :func:`kaguyadem.io.pds.write_product`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

from ..constants import TC_ADC_BITS
from ..errors import KaguyaDemError

#: L2B0-like DN per raw 10-bit count (1023 counts -> 4092 DN).
DN_PER_COUNT: float = 4.0
#: Electrons per raw count (full well ~30.7 ke- at 1023 counts).
GAIN_E_PER_COUNT: float = 30.0
#: Read noise (electrons RMS).
READ_NOISE_E: float = 20.0


def expose(
    radiance: np.ndarray,
    target_mean_dn: float,
    n_iter: int = 6,
    dn_per_count: float = DN_PER_COUNT,
) -> float:
    """Counts per radiance unit so that the mean of the (saturating) image is the target DN
    (at ``dn_per_count`` DN per count)."""
    target = float(target_mean_dn) / float(dn_per_count)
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


# --------------------------------------------------------------------------- the L2B0 chain
#: Full-swath TC detector pixels (FIRST_PIXEL_NUMBER counts from 1 on it).
DETECTOR_PIXELS: int = 4096
#: The synthetic ground calibration (assumptions, not JAXA's values, which are not public):
#: the dark of each detector pixel in counts (mean, SD), the flat field's vignetting at the
#: swath edges and its pixel-to-pixel SD, and the largest nonlinearity at full scale.
DARK_COUNTS: tuple[float, float] = (8.0, 1.0)
FLAT_VIGNETTING: float = 0.04
FLAT_PIXEL_SD: float = 0.01
MAX_NONLINEARITY: float = 0.01
#: A scene's exposure mode by default ("auto"): the longest exposure whose mean raw count is
#: at most this (TC chose exposures by the expected brightness).
AUTO_MAX_MEAN_COUNTS: float = 256.0


def auto_exposure_mode(target_mean_dn: float, dn_per_count_of: dict[str, float]) -> str:
    """The longest exposure (LONG, MIDDLE, SHORT) whose mean raw count at ``target_mean_dn`` is
    at most :data:`AUTO_MAX_MEAN_COUNTS` (SHORT when none is)."""
    for mode in ("LONG", "MIDDLE", "SHORT"):
        if target_mean_dn / dn_per_count_of[mode] <= AUTO_MAX_MEAN_COUNTS:
            return mode
    return "SHORT"


def draw_ground_calibration(
    rng: np.random.Generator, width: int, first_pixel: int, dn_per_count: float
) -> tuple[Any, np.ndarray]:
    """A view's ground calibration: per-column dark (counts), flat (vignetting plus
    pixel-to-pixel) and a shared nonlinearity, drawn from ``rng`` for the ``width`` columns
    from detector pixel ``first_pixel``. Returns the
    :class:`~kaguyadem.compression.calibration.Calibration` (gain ``dn_per_count / flat``,
    ``source = "generator"``) and the flat."""
    from ..compression.calibration import Calibration

    pixel = np.arange(int(first_pixel), int(first_pixel) + int(width), dtype=np.float64)
    edge = (pixel - (DETECTOR_PIXELS + 1) / 2.0) / (DETECTOR_PIXELS / 2.0)
    dark = DARK_COUNTS[0] + DARK_COUNTS[1] * rng.standard_normal(int(width))
    flat = (1.0 - FLAT_VIGNETTING * edge**2) * (1.0 + FLAT_PIXEL_SD * rng.standard_normal(int(width)))
    nu = float(rng.uniform(-MAX_NONLINEARITY, MAX_NONLINEARITY))
    return Calibration(float(dn_per_count) / flat, dark, nu, "generator"), flat


def sensor_l2b0(
    rng: np.random.Generator,
    radiance: np.ndarray,
    counts_per_unit: float,
    calibration: Any,
    flat: np.ndarray,
    noise: bool = True,
    gain_e_per_count: float = GAIN_E_PER_COUNT,
    read_noise_e: float = READ_NOISE_E,
) -> tuple[np.ndarray, np.ndarray, float]:
    """Raw counts and L2B0 DN through the onboard and ground chain.

    The linear signal ``radiance * counts_per_unit * flat[x]`` (counts) gets shot and read
    noise (electrons, as :func:`sensor_dn`), the column's dark, the sensor's nonlinearity
    (the inverse of the calibration's correction), rounding and the 10-bit clip: the raw
    counts. The ground calibration (``calibration.to_dn(rounded=True)``) makes the DN.
    ``noise=False``: no noise and no rounding of the counts. Returns the DN (float32 integers),
    the raw counts (float32) and the saturated fraction.
    """
    full = 2**TC_ADC_BITS - 1
    signal = np.asarray(radiance, dtype=np.float64) * counts_per_unit * flat[None, :]
    if noise:
        electrons = rng.poisson(np.maximum(signal * gain_e_per_count, 0.0)).astype(np.float64)
        electrons += rng.standard_normal(signal.shape) * read_noise_e
        signal = electrons / gain_e_per_count
    raw = calibration.delinearize(signal + calibration.dark_counts[None, :])
    if noise:
        raw = np.floor(raw + 0.5)
    raw = np.clip(raw, 0.0, full)
    saturated = float(np.mean(raw >= full))
    dn = calibration.to_dn(raw, rounded=noise)
    return dn, raw.astype(np.float32), saturated


def l2b0_dn_per_count(instrument_id: str, mode: str) -> float:
    """Nominal DN per raw count of a view at an exposure mode (``1 / (0.013 RAD_CNV_COEF t)``)."""
    from ..io.radiometry import EXPOSURE_MS, RAD_CNV_COEF
    from .labels import L2B0_SCALING_FACTOR

    return 1.0 / (L2B0_SCALING_FACTOR * RAD_CNV_COEF[instrument_id] * EXPOSURE_MS[mode])


def calibrated_sensor_step(
    p: dict[str, Any],
    views: Mapping[str, Mapping[str, Any]],
    seeds: list[Any],
    seed: int,
    first_pixel: int,
) -> tuple[tuple[np.ndarray, float], tuple[np.ndarray, float], float, dict[str, Any]]:
    """As the plain sensor step of :func:`kaguyadem.scene.synth.make_pair` through the onboard and ground chain (:func:`sensor_l2b0`):
    one exposure mode for the scene, each view's own calibration (drawn from its own seed, so
    the noise draws are those of the plain sensor). Also returns ``{"TC1": (calibration,
    flat, counts), "TC2": ...}``; ``p["exposure_mode"]`` becomes the mode used."""
    from ..io.radiometry import EXPOSURE_MS
    k1 = {m: l2b0_dn_per_count("TC1", m) for m in EXPOSURE_MS}
    mode = p["exposure_mode"]
    if mode == "AUTO":
        mode = auto_exposure_mode(p["target_mean_dn"], k1)
    p["exposure_mode"] = mode
    scale = expose(views["TC1"]["radiance"], p["target_mean_dn"], dn_per_count=k1[mode])
    cal_seeds = np.random.SeedSequence([int(seed), 3]).spawn(2)
    width = views["TC1"]["radiance"].shape[1]
    out, chain = [], {}
    for name, nseed, cseed in zip(("TC1", "TC2"), seeds, cal_seeds, strict=True):
        cal, flat = draw_ground_calibration(
            np.random.default_rng(cseed), width, first_pixel, l2b0_dn_per_count(name, mode)
        )
        dn, counts, sat = sensor_l2b0(
            np.random.default_rng(nseed), views[name]["radiance"], scale, cal, flat, p["noise"]
        )
        out.append((dn, sat))
        chain[name] = (cal, flat, counts)
    return out[0], out[1], scale, chain
