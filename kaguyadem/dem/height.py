"""Heights from TC stereo disparity and back: the parallax arithmetic and plane removal.

TC1 and TC2 look ``look_angle_deg`` (15 deg) fore and aft. With disparity ``d`` in TC1
geometry (``left[y, x] ~= right[y - d, x]``) the height above the reference surface is

    h = moving_direction * (d - d0) * GSD / (tan(theta_fore) + tan(theta_aft))

where ``d0`` is the disparity of the reference surface and ``moving_direction`` is the label's
``SATELLITE_MOVING_DIRECTION`` (+1: TC1 looks forward, higher ground -> larger ``d``; -1: the
sign of the height term flips). For real pairs this is a *relative* DEM (absolute heights need
camera models or LOLA); :func:`remove_plane` takes out the remaining tilt and offset.

Image axis 0 = line (y), axis 1 = sample (x). Height arrays are float32, NaN = invalid.
"""

from __future__ import annotations

import math

import numpy as np

from ..constants import TC_LOOK_ANGLE_DEG
from ..errors import ImageError, KaguyaDemError

# --------------------------------------------------------------------------- geometry


def _stereo_factor(look_angle_deg: float | tuple[float, float]) -> float:
    if isinstance(look_angle_deg, tuple | list):
        fore, aft = (float(a) for a in look_angle_deg)
    else:
        fore = aft = float(look_angle_deg)
    factor = math.tan(math.radians(fore)) + math.tan(math.radians(aft))
    if not factor > 0:
        raise KaguyaDemError(f"look angles {look_angle_deg} give no stereo parallax")
    return factor


def _check_direction(moving_direction: int) -> int:
    if moving_direction not in (1, -1):
        raise KaguyaDemError(f"moving_direction must be +1 or -1, got {moving_direction!r}")
    return int(moving_direction)


def height_from_disparity(
    disparity_px: np.ndarray | float,
    *,
    gsd_m: float,
    d0_px: np.ndarray | float,
    moving_direction: int = 1,
    look_angle_deg: float | tuple[float, float] = TC_LOOK_ANGLE_DEG,
) -> np.ndarray:
    """Height (m) from TC1-geometry disparity (px): ``dir * (d - d0) * GSD / (tan + tan)``.

    ``d0_px`` (scalar or broadcastable array) is the disparity of the zero-height surface;
    ``look_angle_deg`` is one angle for both telescopes or ``(fore, aft)``. NaN stays NaN.
    """
    sign = _check_direction(moving_direction)
    d = np.asarray(disparity_px, dtype=np.float64)
    h = sign * (d - np.asarray(d0_px, dtype=np.float64)) * float(gsd_m)
    return (h / _stereo_factor(look_angle_deg)).astype(np.float32)


def disparity_from_height(
    height_m: np.ndarray | float,
    *,
    gsd_m: float,
    d0_px: np.ndarray | float,
    moving_direction: int = 1,
    look_angle_deg: float | tuple[float, float] = TC_LOOK_ANGLE_DEG,
) -> np.ndarray:
    """Inverse of :func:`height_from_disparity`: ``d0 + dir * h * (tan + tan) / GSD`` (px)."""
    sign = _check_direction(moving_direction)
    h = np.asarray(height_m, dtype=np.float64)
    d = np.asarray(d0_px, dtype=np.float64) + sign * h * _stereo_factor(look_angle_deg) / gsd_m
    return d.astype(np.float32)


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


