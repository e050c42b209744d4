"""NaN-aware smoothing of disparity and image planes (numpy and OpenCV, no torch).

:func:`nan_gaussian` is used by the feature planes of the learned models
(:mod:`kaguyadem.learn.models.features`), the LPF baseline (:mod:`kaguyadem.learn.models.lpf`) and the
``dequant`` weights (:mod:`kaguyadem.dequant.weights`), so that all three smooth with the same
kernel. :func:`nan_box` is the window average of a truth disparity: what a window matcher of
that size can resolve (the benchmarks' "box truth").
"""

from __future__ import annotations

import cv2
import numpy as np

#: Gaussian truncation (in sigmas) used by every local mean of the package and by the LPF.
TRUNCATE: float = 4.0


def nan_gaussian(
    values: np.ndarray,
    sigma: float,
    valid: np.ndarray | None = None,
    truncate: float = TRUNCATE,
) -> np.ndarray:
    """NaN-aware Gaussian smoothing by normalised convolution ``G(x m) / G(m)``.

    Parameters
    ----------
    values : (H, W) or (B, H, W) float array; NaN marks invalid pixels.
    sigma : Gaussian standard deviation in pixels (same along both image axes).
    valid : optional boolean/uint8 mask of the same shape (combined with ``isfinite``).
    truncate : kernel radius in sigmas (``scipy.ndimage.gaussian_filter`` convention).

    Returns
    -------
    float32 array of the input shape; NaN where no valid pixel lies within the kernel.
    Zero padding (``mode="constant"``) is used for both numerator and denominator, so on a
    NaN-free map it equals ``gaussian_filter(x, sigma, mode="constant")`` renormalised at the
    borders and matches ``gaussian_filter`` with any mode in the interior.
    """
    x = np.asarray(values, dtype=np.float32)
    m = np.isfinite(x)
    if valid is not None:
        m &= np.asarray(valid).astype(bool)
    if x.ndim not in (2, 3):
        raise ValueError(f"expected an (H, W) or (B, H, W) array, got shape {x.shape}")
    num = _gaussian_zero_pad(np.where(m, x, np.float32(0.0)), sigma, truncate)
    den = _gaussian_zero_pad(m.astype(np.float32), sigma, truncate)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = num / den
    out[den < 1e-6] = np.nan
    return out.astype(np.float32, copy=False)


def _gaussian_zero_pad(x: np.ndarray, sigma: float, truncate: float) -> np.ndarray:
    """Gaussian filter with zero padding; same kernel as ``ndimage.gaussian_filter``.

    OpenCV (float32, separable) is ~5x faster than scipy and agrees to ~1e-7.
    """
    radius = gaussian_radius_px(sigma, truncate)
    if radius == 0:
        return x.astype(np.float32, copy=True)
    k = 2 * radius + 1
    imgs = x[None] if x.ndim == 2 else x
    out = np.empty(imgs.shape, dtype=np.float32)
    for i, img in enumerate(imgs):
        out[i] = cv2.GaussianBlur(
            np.ascontiguousarray(img, dtype=np.float32),
            (k, k),
            float(sigma),
            borderType=cv2.BORDER_CONSTANT,
        )
    return out[0] if x.ndim == 2 else out


def gaussian_radius_px(sigma: float, truncate: float = TRUNCATE) -> int:
    """Kernel radius (px) of ``scipy.ndimage.gaussian_filter`` for ``sigma``/``truncate``."""
    return int(truncate * float(sigma) + 0.5)


def nan_box(values: np.ndarray, window: int, min_valid_fraction: float = 0.0) -> np.ndarray:
    """NaN-aware mean over a ``window`` x ``window`` box, ``blur(x m) / blur(m)``.

    ``values`` is an (H, W) float array with NaN at invalid pixels; borders are reflected
    (OpenCV's ``BORDER_REFLECT_101``, in numerator and denominator alike). The result
    (float32) is NaN where less than ``min_valid_fraction`` of the box is valid (and always
    where none is). Applied to a truth disparity with the matcher's window it gives the
    resolution-limited truth that a window matcher measures on flat texture.
    """
    x = np.asarray(values, dtype=np.float32)
    if x.ndim != 2:
        raise ValueError(f"expected an (H, W) array, got shape {x.shape}")
    if window < 1:
        raise ValueError(f"window must be >= 1, got {window}")
    m = np.isfinite(x)
    num = cv2.blur(np.where(m, x, np.float32(0.0)), (window, window))
    den = cv2.blur(m.astype(np.float32), (window, window))
    with np.errstate(invalid="ignore", divide="ignore"):
        out = num / den
    out[(den < 1e-6) | (den < np.float32(min_valid_fraction) - np.float32(1e-6))] = np.nan
    return out.astype(np.float32, copy=False)
