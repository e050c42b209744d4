"""Posterior samples of the uncompressed image given its DCT-compressed version.

:func:`kaguyadem.dequant.rematch.dequantize` puts every coefficient at its conditional mean; the
matcher is not linear, though, and the mean of the disparity over the images that could have
produced the compressed one is not the disparity of the mean image (sensor noise, which the
quantizer removed, biases a least-squares matcher; on the dark synthetic pairs that bias is
most of the compression residual for the coarser tables: ``docs/dequant.md``). This module
draws such images: every coefficient of every whole block independently from the
prior restricted to its quantization bin, the Laplacian ``p(F) ~ exp(-lambda |F|)``
(truncated exponential in ``|F|``; the sign is the level's, random in the zero bin), the DC
coefficient uniform in its bin.

With a sensor noise model (``noise_var_dn``, :func:`sensor_noise_var`) the zero-level
coefficients whose fitted Laplacian is narrower than the sensor noise (at the coarse tables
whole frequencies are all zero, so the levels alone say ``lambda = inf``) are drawn from the
noise's Gaussian truncated to the bin instead: the quantizer removed that noise, and the
uncompressed match carried its bias.

``lambda`` per activity class and frequency comes from the image's own levels for a
``"laplace"`` prior, and, for a ``"fitted"`` prior, is the Laplacian whose conditional mean in
the bin ``|k| = 1`` equals the fitted offset (:func:`lambda_from_offset`).
:func:`posterior_pair` returns the posterior mean image and one deviation from it, so that a
caller can average a function over ``mean + deviation`` (a draw) and its antithetic mirror
``mean - deviation``: that cancels the part linear in the deviation and leaves the
noise-bias term with far less Monte Carlo noise.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
from scipy.special import ndtr, ndtri

from ..errors import ConfigError
from .blocks import (
    MIN_STEP,
    block_idct,
)
from .image import CompressedImage, compressed_image
from .prior import (
    DequantPrior,
    block_activity,
    block_classes,
    check_prior_table,
    class_lambdas,
    laplace_offset,
    laplace_prior,
)

__all__ = [
    "coefficient_lambdas",
    "lambda_from_offset",
    "posterior_draw",
    "posterior_pair",
    "sensor_noise_var",
]


def lambda_from_offset(offset: np.ndarray, q: np.ndarray) -> np.ndarray:
    """``lambda`` whose :func:`~kaguyadem.dequant.prior.laplace_offset` is ``offset`` (bisection).

    Offsets ``>= 0`` give 0 (flat), offsets ``<= -1/2`` give ``inf`` (spike).
    """
    off = np.asarray(offset, dtype=np.float64)
    qq = np.broadcast_to(np.asarray(q, dtype=np.float64), off.shape)
    lo = np.full(off.shape, np.log(1e-6))
    hi = np.full(off.shape, np.log(1e3))
    for _ in range(60):  # laplace_offset decreases with s = lambda q
        mid = 0.5 * (lo + hi)
        too_flat = laplace_offset(np.exp(mid), 1.0) > off
        lo = np.where(too_flat, mid, lo)
        hi = np.where(too_flat, hi, mid)
    lam = np.exp(0.5 * (lo + hi)) / qq
    return np.where(off >= 0.0, 0.0, np.where(off <= -0.5, np.inf, lam))


def coefficient_lambdas(
    levels: np.ndarray,
    usable: np.ndarray,
    q: np.ndarray,
    prior: DequantPrior | None,
    classes: np.ndarray,
) -> np.ndarray:
    """Laplacian ``lambda`` of every coefficient, float64 ``(nby, nbx, 8, 8)``.

    ``classes`` is each block's activity class (``(nby, nbx)``).
    """
    prior = laplace_prior() if prior is None else prior
    if prior.kind == "laplace":
        per = class_lambdas(levels, usable, classes, q, prior.n_activity_classes)
    else:
        per = lambda_from_offset(np.asarray(prior.offsets)[..., 0], q)
    per = np.where(np.isnan(per), 0.0, per)
    return per[classes]


def sensor_noise_var(
    dn_per_count: float, gain_e_per_count: float, read_noise_e: float
) -> tuple[float, float]:
    """``(a, b)`` of the noise model ``var_dn = a * mean_dn + b`` of a photon-counting sensor.

    DN = ``dn_per_count`` x counts, counts = electrons / ``gain_e_per_count`` rounded, Poisson
    electrons plus Gaussian read noise ``read_noise_e``: ``a = dn_per_count / gain``,
    ``b = (dn_per_count * read_noise_e / gain)**2 + dn_per_count**2 / 12`` (count rounding).
    """
    k, g, r = float(dn_per_count), float(gain_e_per_count), float(read_noise_e)
    if not (k > 0 and g > 0 and r >= 0):
        raise ConfigError("sensor_noise_var needs dn_per_count > 0, gain > 0, read noise >= 0")
    return k / g, (k * r / g) ** 2 + k * k / 12.0


def _sample_abs(lo: np.ndarray, width: np.ndarray, lam: np.ndarray, u: np.ndarray) -> np.ndarray:
    """``|F|`` from ``exp(-lam |F|)`` truncated to ``[lo, lo + width)`` by inversion."""
    s = lam * width
    flat = s < 1e-8
    spike = ~np.isfinite(s)
    ls = np.where(flat | spike, 1.0, lam)
    x = lo - np.log1p(-u * -np.expm1(-np.where(flat | spike, 1.0, s))) / ls
    return np.where(flat, lo + u * width, np.where(spike, lo, x))


def _mean_abs(lo: np.ndarray, width: np.ndarray, lam: np.ndarray) -> np.ndarray:
    """Mean of ``|F|`` under ``exp(-lam |F|)`` on ``[lo, lo + width)``."""
    off = laplace_offset(lam, width)  # relative to the bin centre, units of width
    return lo + width * (0.5 + off)


def posterior_pair(
    dn: np.ndarray | CompressedImage,
    table: str | np.ndarray,
    rng: np.random.Generator,
    *,
    phase_yx: Sequence[int] = (0, 0),
    prior: DequantPrior | None = None,
    max_dn: float | None = None,
    level_shift: float | None = None,
    dn_per_count: float | None = None,
    zero_bins: bool = True,
    noise_var_dn: tuple[float, float] | None = None,
    calibration: Any = None,
    noise_var_counts: tuple[float, float] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """The posterior mean image and one posterior deviation from it.

    Parameters
    ----------
    dn : numpy.ndarray or CompressedImage
        2-D decompressed DN image in its own compression geometry (NaN invalid), or the image
        decoded once (:func:`kaguyadem.dequant.image.compressed_image`; what follows must
        agree with it).
    table : str or numpy.ndarray
        Its quantization table.
    rng : numpy.random.Generator
        Source of the draw.
    phase_yx, prior, max_dn, level_shift, dn_per_count, calibration
        As for :func:`kaguyadem.dequant.rematch.dequantize` (with a calibration the draw is
        made in raw counts, the noise model taken to counts by the mean gain, or given there
        as ``noise_var_counts``: ``var = a * mean_counts + b`` in counts^2).
    zero_bins : bool
        Also draw the coefficients whose level is 0 (default); ``False`` keeps them at 0.
    noise_var_dn : (float, float), optional
        Sensor noise model ``var = a * mean_dn + b`` (DN^2, white, so the same variance in
        every coefficient; :func:`sensor_noise_var`). A zero-level AC coefficient whose
        Laplacian is narrower than that noise (``sqrt(2) / lambda < sigma``; all levels 0
        gives ``lambda = inf``) is drawn from ``N(0, sigma^2)`` truncated to its bin instead,
        ``sigma`` from its block's mean DN: the quantizer removed that noise, the prior fitted
        to the levels cannot see it.

    Returns
    -------
    mean : numpy.ndarray
        float32 posterior mean image (the Laplacian conditional mean; unusable and partial
        blocks as in ``dn``, NaN where ``dn`` is NaN).
    deviation : numpy.ndarray
        float32 ``sample - mean`` (0 outside the drawn blocks, NaN where ``dn`` is NaN).
        ``mean + deviation`` is a posterior draw (inside every bin); ``mean - deviation`` is
        its antithetic mirror (not always inside the bins, the bins being asymmetric about
        the mean), and averaging a function over both cancels its part linear in the
        deviation.
    """
    image = compressed_image(
        dn,
        table,
        phase_yx=phase_yx,
        prior=prior,
        max_dn=max_dn,
        level_shift=level_shift,
        dn_per_count=dn_per_count,
        calibration=calibration,
    )
    return posterior_draw(image, rng, zero_bins, noise_var_dn, noise_var_counts)


def posterior_draw(
    image: CompressedImage,
    rng: np.random.Generator,
    zero_bins: bool = True,
    noise_var_dn: tuple[float, float] | None = None,
    noise_var_counts: tuple[float, float] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`posterior_pair` of an image already decoded (in its raw counts on the onboard
    chain, the noise model taken there, then mapped back to DN)."""
    cal = image.calibration
    if cal is None:
        return _coded_draw(image, rng, zero_bins, noise_var_dn)
    dpc = cal.mean_gain_dn_per_count
    noise = noise_var_counts
    if noise is None and noise_var_dn is not None:  # the DN model on the count scale
        noise = (noise_var_dn[0] / dpc, noise_var_dn[1] / dpc**2)
    mean, dev = _coded_draw(image, rng, zero_bins, noise)
    mean_dn = cal.to_dn(mean)
    return mean_dn, (cal.to_dn(mean + dev) - mean_dn).astype(np.float32)


def _coded_draw(
    img: CompressedImage,
    rng: np.random.Generator,
    zero_bins: bool,
    noise_var_dn: tuple[float, float] | None,
) -> tuple[np.ndarray, np.ndarray]:
    """The mean and one deviation in the coded image (counts or DN; ``noise_var_dn`` there)."""
    image, q, prior = img.coded, img.table_q, img.prior
    levels, usable, grid = img.levels, img.usable, img.grid
    p = laplace_prior() if prior is None else prior
    check_prior_table(p, q)
    classes = block_classes(p, block_activity(levels), usable)
    lam = coefficient_lambdas(levels, usable, q, p, classes)
    absk = np.abs(levels)
    width = np.where(absk == 0, 0.5 * q, q) * np.ones(levels.shape)
    lo = np.maximum(absk - 0.5, 0.0) * q
    sign = np.where(levels != 0, np.sign(levels), np.where(rng.random(levels.shape) < 0.5, -1, 1))
    mean_f = np.where(levels != 0, np.sign(levels) * _mean_abs(lo, width, lam), 0.0)
    draw_f = sign * _sample_abs(lo, width, lam, rng.random(levels.shape))
    if noise_var_dn is not None:
        a, b = (float(v) for v in noise_var_dn)
        block_mean = np.maximum(grid.blocks(image).mean(axis=(2, 3)), 0.0)
        sigma = np.sqrt(np.maximum(a * block_mean + b, 1e-12))[..., None, None]
        edge = ndtr(-0.5 * q / sigma)  # truncated normal on the zero bin by inversion
        z = ndtri(edge + rng.random(levels.shape) * (1.0 - 2.0 * edge))
        noisy = (levels == 0) & (lam * sigma > np.sqrt(2.0))
        draw_f = np.where(noisy, z * sigma, draw_f)
    if not zero_bins:
        draw_f = np.where(levels == 0, 0.0, draw_f)
    lattice = levels * q
    mean_f[..., 0, 0] = lattice[..., 0, 0]
    draw_f[..., 0, 0] = lattice[..., 0, 0] + (rng.random(levels.shape[:2]) - 0.5) * q[0, 0]
    keep = (q < MIN_STEP) | ~usable[..., None, None]
    mean_f = np.where(keep, lattice, mean_f)
    draw_f = np.where(keep, lattice, draw_f)
    mean_px = np.clip(block_idct(mean_f, level_shift=img.shift), 0.0, img.hi)
    mean_px = np.where(usable[..., None, None], mean_px, grid.blocks(image))
    dev_px = np.where(usable[..., None, None], block_idct(draw_f - mean_f, level_shift=0.0), 0.0)
    mean = grid.paste(image, mean_px)
    dev = grid.paste(np.zeros_like(image), dev_px)
    nan = np.isnan(image)
    mean[nan] = np.nan
    dev[nan] = np.nan
    return mean, dev
