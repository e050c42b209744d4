"""Validity tests after the refinement: outliers against the neighbourhood median
(:func:`outlier_mask`), precision far below the pair's (:func:`relative_precision_mask`)."""

from __future__ import annotations

import cv2
import numpy as np


def outlier_mask(
    disparity_px: np.ndarray,
    sigma_px: np.ndarray,
    outlier_px: float,
    outlier_sigma: float,
    size: int = 5,
    min_support: float = 0.3,
) -> np.ndarray:
    """Pixels whose disparity departs from the median of their ``size`` x ``size`` window.

    ``disparity_px`` and ``sigma_px`` are float32 (NaN invalid). A valid pixel is an outlier
    when ``|d - median| > outlier_px + outlier_sigma * sigma_px``; invalid neighbours are
    replaced by the mean of the valid ones in a 7 x 7 box before the median. A valid pixel
    with fewer than ``min_support`` of its 7 x 7 box valid is an outlier too (isolated
    specks: chance matches among rejected pixels). Returns a bool mask (False where invalid).
    """
    d = np.asarray(disparity_px, dtype=np.float32)
    valid = np.isfinite(d)
    if outlier_px <= 0 or not valid.any():
        return np.zeros(d.shape, bool)
    f32 = np.float32
    vals = d[valid]
    base = f32(np.median(vals[:: max(1, vals.size // 100_000)]))
    rel = np.where(valid, d - base, f32(0.0))
    v = valid.astype(np.float32)
    num = cv2.blur(rel, (7, 7), borderType=cv2.BORDER_REFLECT_101)
    den = cv2.blur(v, (7, 7), borderType=cv2.BORDER_REFLECT_101)
    np.maximum(den, f32(1e-6), out=v)  # v is free: the clamped denominator
    np.divide(num, v, out=num)
    filled = np.where(valid, rel, num)
    med = cv2.medianBlur(filled, size)
    sig = np.asarray(sigma_px, dtype=np.float32)
    with np.errstate(invalid="ignore"):
        tol = f32(outlier_sigma) * np.where(np.isnan(sig), f32(0.0), sig)
        tol += f32(outlier_px)
        np.subtract(rel, med, out=rel)
        far = np.abs(rel, out=rel) > tol
    return valid & (far | (den < f32(min_support)))


def relative_precision_mask(sigma_px: np.ndarray, max_ratio: float) -> np.ndarray:
    """Pixels whose predicted precision is over ``max_ratio`` x the pair's median ``sigma_px``.

    ``sigma_px`` is float32 (NaN invalid). The median is the precision the pair reaches
    where its signal is typical; a window far less precise than that has too little signal
    for the product (measured on real lunar images: shadow floors and their compression
    blocks, where ``sigma_px`` under-predicts the error because the residual is not white).
    ``max_ratio`` <= 0 disables the test, and so does a median of 0. Returns a bool mask
    (False where invalid).
    """
    sig = np.asarray(sigma_px, dtype=np.float32)
    valid = np.isfinite(sig)
    if max_ratio <= 0 or not valid.any():
        return np.zeros(sig.shape, bool)
    vals = sig[valid]
    med = np.float32(np.median(vals[:: max(1, vals.size // 200_000)]))
    if not med > 0:  # no precision scale (sigma 0 at most pixels): nothing to compare with
        return np.zeros(sig.shape, bool)
    return valid & (sig > np.float32(max_ratio) * med)
