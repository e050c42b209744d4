"""Heights from TC stereo disparity and back: the parallax arithmetic and plane removal.

With disparity ``d`` in TC1 geometry (``left[y, x] ~= right[y - d, x]``) the height above the
reference surface is

    h = height_m_per_px * (d - d0)

where ``d0`` is the disparity of the reference surface and ``height_m_per_px`` the signed
metres of height per px of disparity of the pair's geometry
(:attr:`kaguyadem.dem.geometry.StereoGeometry.height_m_per_px`: along-track metres per line
over the stereo base, signed by ``SATELLITE_MOVING_DIRECTION``). For real pairs this is a
*relative* DEM (absolute heights need camera models or LOLA); :func:`remove_plane` takes out
the remaining tilt and offset.

Image axis 0 = line (y), axis 1 = sample (x). Height arrays are float32, NaN = invalid.
"""

from __future__ import annotations

import numpy as np

from ..errors import ImageError, KaguyaDemError


def _check_scale(height_m_per_px: float) -> float:
    scale = float(height_m_per_px)
    if not (np.isfinite(scale) and scale != 0.0):
        raise KaguyaDemError(f"height_m_per_px must be finite and non-zero, got {scale!r}")
    return scale


def height_from_disparity(
    disparity_px: np.ndarray | float, *, height_m_per_px: float, d0_px: np.ndarray | float
) -> np.ndarray:
    """Height (m) from TC1-geometry disparity (px): ``height_m_per_px * (d - d0)``.

    ``d0_px`` (scalar or broadcastable array) is the disparity of the zero-height surface.
    NaN stays NaN.
    """
    scale = _check_scale(height_m_per_px)
    d = np.asarray(disparity_px, dtype=np.float64)
    return (scale * (d - np.asarray(d0_px, dtype=np.float64))).astype(np.float32)


def disparity_from_height(
    height_m: np.ndarray | float, *, height_m_per_px: float, d0_px: np.ndarray | float
) -> np.ndarray:
    """Inverse of :func:`height_from_disparity`: ``d0 + h / height_m_per_px`` (px)."""
    scale = _check_scale(height_m_per_px)
    h = np.asarray(height_m, dtype=np.float64)
    return (np.asarray(d0_px, dtype=np.float64) + h / scale).astype(np.float32)


def remove_plane(height_m: np.ndarray) -> tuple[np.ndarray, tuple[float, float, float]]:
    """Subtract the least-squares plane ``a*x + b*y + c`` fitted to the valid pixels.

    ``x`` is the sample index (axis 1), ``y`` the line index (axis 0). Returns the detrended
    float32 array (NaN kept) and ``(a, b, c)`` in m/px, m/px, m. Raises
    :class:`KaguyaDemError` if fewer than 3 non-collinear valid pixels exist.
    """
    z = np.asarray(height_m, dtype=np.float64)
    if z.ndim != 2:
        raise ImageError(f"remove_plane needs a 2-D array, got shape {z.shape}")
    valid = np.isfinite(z)
    n = int(valid.sum())
    if n < 3:
        raise KaguyaDemError("fewer than 3 valid pixels: cannot fit a plane")
    # moments from row/column sums (no per-pixel coordinate arrays); coordinates centred on
    # the array centre for a well-conditioned system
    x = np.arange(z.shape[1], dtype=np.float64) - (z.shape[1] - 1) / 2.0
    y = np.arange(z.shape[0], dtype=np.float64) - (z.shape[0] - 1) / 2.0
    zf = np.where(valid, z, 0.0)
    vf = valid.astype(np.float64)
    col_n, row_n = vf.sum(axis=0), vf.sum(axis=1)
    sx, sy = col_n @ x, row_n @ y
    sxx, syy, sxy = col_n @ x**2, row_n @ y**2, y @ (vf @ x)
    sz, sxz, syz = zf.sum(), zf.sum(axis=0) @ x, zf.sum(axis=1) @ y
    normal = np.array([[sxx, sxy, sx], [sxy, syy, sy], [sx, sy, n]])
    # collinear pixels make the centred 2x2 covariance singular
    cov = normal[:2, :2] - np.outer([sx, sy], [sx, sy]) / n
    if abs(np.linalg.det(cov)) <= 1e-9 * max(cov[0, 0] * cov[1, 1], 1e-300):
        raise KaguyaDemError("valid pixels are collinear: cannot fit a plane")
    a, b, c0 = np.linalg.solve(normal, np.array([sxz, syz, sz]))
    out = (z - (a * x[None, :] + b * y[:, None] + c0)).astype(np.float32)
    c = c0 - a * (z.shape[1] - 1) / 2.0 - b * (z.shape[0] - 1) / 2.0
    return out, (float(a), float(b), float(c))
