"""Local image statistics that modulate the weights of the ``dequant`` predictors.

The per-table blend of the dequant predictors (:func:`kaguyadem.dequant.weights.predictor_planes`,
fitted by rule ``dequant_gain``) weighs each predictor the same everywhere in a scene. How much
of the residual a predictor carries depends on the terrain, though: on a rough, contrasty
highland the Monte Carlo and cross-view rematches pick up a share of the matcher's relief error
that a smooth mare does not (``docs/dequant.md``, "Against the truth"), and how far the
quantizer cut into the texture depends on the texture's amplitude against the bins. So each
weight may vary linearly with two covariates of the compressed TC1 image, both in TC1 geometry
(the disparity's):

* ``log_contrast``: ``log(s / m)``, with ``m`` and ``s`` the local mean and standard deviation of
  the DN in a Gaussian window of :data:`SIGMA_PX` (the texture's relative amplitude; mare
  ~0.14, highland ~0.24 on the synthetic scenes);
* ``log_dn``: ``log(m)``, the local brightness (the sensor noise's level against the texture).

A weight is ``w + u . (z - z0)``, with ``z`` the covariates clipped to the training range
``[lo, hi]`` and centred on their training median ``z0`` (so a scene outside the training
range is weighed as the nearest trained one, not extrapolated).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..smoothing import nan_gaussian

__all__ = ["COVARIATES", "SIGMA_PX", "covariate_planes", "standardise", "training_range"]

#: Names of the covariates, in the order :func:`covariate_planes` returns them.
COVARIATES: tuple[str, ...] = ("log_contrast", "log_dn")
#: Gaussian sigma (px) of the local mean and standard deviation.
SIGMA_PX: float = 16.0
#: Floors of the local mean (DN) and of the relative contrast before the logarithms
#: (shadows and saturated flats would give log 0).
_MIN_DN: float = 1.0
_MIN_CONTRAST: float = 1e-3


def covariate_planes(tc1_dn: np.ndarray, sigma_px: float = SIGMA_PX) -> list[np.ndarray]:
    """The covariates (:data:`COVARIATES`) of a compressed TC1 image, float32 (H, W) each.

    NaN pixels of ``tc1_dn`` are left out of the local statistics; a pixel with no valid
    neighbour within the window is NaN.
    """
    dn = np.asarray(tc1_dn, np.float64)
    if dn.ndim != 2:
        raise ValueError(f"covariate_planes needs an (H, W) image, got shape {dn.shape}")
    m = nan_gaussian(dn, sigma_px).astype(np.float64)
    m2 = nan_gaussian(dn * dn, sigma_px).astype(np.float64)
    with np.errstate(invalid="ignore"):
        s = np.sqrt(np.maximum(m2 - m * m, 0.0))
        m_floor = np.maximum(m, _MIN_DN)
        contrast = np.maximum(s / m_floor, _MIN_CONTRAST)
        return [np.log(contrast).astype(np.float32), np.log(m_floor).astype(np.float32)]


def training_range(
    samples: Sequence[np.ndarray],
) -> tuple[list[float], list[float], list[float]]:
    """``(center, lo, hi)`` of each covariate's training samples: the median and the 1st and
    99th percentiles (the clip range of :func:`standardise`)."""
    center = [float(np.median(z)) for z in samples]
    lo = [float(np.percentile(z, 1.0)) for z in samples]
    hi = [float(np.percentile(z, 99.0)) for z in samples]
    return center, lo, hi


def standardise(
    planes: Sequence[np.ndarray],
    center: Sequence[float],
    lo: Sequence[float],
    hi: Sequence[float],
) -> list[np.ndarray]:
    """``clip(z, lo, hi) - center`` for each covariate plane (float32; NaN stays NaN)."""
    if not (len(planes) == len(center) == len(lo) == len(hi)):
        raise ValueError("standardise: one center, lo and hi per covariate plane")
    return [
        (np.clip(np.asarray(z, np.float32), np.float32(a), np.float32(b)) - np.float32(c)).astype(
            np.float32
        )
        for z, c, a, b in zip(planes, center, lo, hi, strict=True)
    ]
