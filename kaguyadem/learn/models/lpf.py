"""Non-learned baselines: no correction and the paper's Gaussian low-pass filter (LPF).

Both return a predicted residual in px (TC1 geometry, NaN where ``disp_c`` is NaN) that is
subtracted from the compressed disparity: ``d_corrected = d_c - r_hat``.
"""

from __future__ import annotations

import numpy as np

from ...smoothing import TRUNCATE, nan_gaussian

#: Gaussian sigma (px) of the paper's LPF baseline.
LPF_SIGMA_PX: float = 3.0


def lpf_residual(
    disp_c: np.ndarray, sigma: float = LPF_SIGMA_PX, truncate: float = TRUNCATE
) -> np.ndarray:
    """LPF residual ``d_c - G_sigma(d_c)`` (px) with a NaN-aware Gaussian.

    ``G`` is the normalised convolution ``G(d m) / G(m)`` over finite pixels with zero padding,
    so invalid pixels and image borders do not bias the local mean. Accepts (H, W) or
    (B, H, W); returns float32 of the same shape, NaN where ``disp_c`` is NaN.
    """
    d = np.asarray(disp_c, dtype=np.float32)
    smooth = nan_gaussian(d, sigma, truncate=truncate)
    out = (d - smooth).astype(np.float32)
    out[~np.isfinite(d)] = np.nan
    return out


def none_residual(disp_c: np.ndarray) -> np.ndarray:
    """No correction: a zero residual (float32, NaN where ``disp_c`` is NaN)."""
    d = np.asarray(disp_c, dtype=np.float32)
    return np.where(np.isfinite(d), 0.0, np.nan).astype(np.float32)
