"""Slope and hillshade of a DEM, and the hillshade GeoTIFF written beside a hillshade PNG.

Heights are float32 with NaN = invalid, axis 0 = line (y); spacings are in metres.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..errors import ImageError, KaguyaDemError
from ..io.geotiff import write_geotiff

# --------------------------------------------------------------------------- terrain


def _baseline_gradient(z: np.ndarray, half_px: float, axis: int, length: float) -> np.ndarray:
    """``(z(i + h) - z(i - h)) / length`` along ``axis``, linear interpolation, NaN border.

    With ``h = n + f``: ``z(i+h) - z(i-h) = (1-f) (z[i+n] - z[i-n]) + f (z[i+n+1] - z[i-n-1])``.
    """
    n = int(math.floor(half_px + 1e-9))
    frac = half_px - n
    if frac < 1e-9:
        frac = 0.0
    reach = n + 1 if frac > 0 else n
    zt = np.moveaxis(z, axis, 0)
    size = zt.shape[0]
    out = np.full(zt.shape, np.nan, dtype=z.dtype)
    if size <= 2 * reach:
        return np.moveaxis(out, 0, axis)
    inner = slice(reach, size - reach)

    def diff(k: int) -> np.ndarray:
        return zt[reach + k : size - reach + k] - zt[reach - k : size - reach - k]

    grad = diff(n) if frac == 0.0 else (1.0 - frac) * diff(n) + frac * diff(n + 1)
    out[inner] = grad / length
    return np.moveaxis(out, 0, axis)


def slope_deg(
    height_m: np.ndarray, spacing_m: float, baseline_m: float | None = None
) -> np.ndarray:
    """Slope (degrees) at a horizontal baseline.

    The gradient along lines and along samples is the height difference between the two
    points ``baseline_m / 2`` either side of the pixel (linearly interpolated between pixels)
    divided by ``baseline_m``; slope = ``atan(|grad|)`` (computed in float32 for float32
    input, else float64). ``baseline_m = spacing_m`` (the
    default) is exactly the central difference ``(z[i+1] - z[i-1]) / (2 * spacing)``; a 30 m
    baseline on a 10 m grid uses ``(z[i+1] + z[i+2] - z[i-1] - z[i-2]) / (2 * 30 m)``.
    Baselines below the spacing fall back to central differences. Pixels whose stencil leaves
    the array or touches NaN are NaN.
    """
    z = np.asarray(height_m)
    z = z.astype(np.float32 if z.dtype == np.float32 else np.float64, copy=False)
    if z.ndim != 2:
        raise ImageError(f"slope_deg needs a 2-D array, got shape {z.shape}")
    spacing = float(spacing_m)
    baseline = spacing if baseline_m is None else float(baseline_m)
    if not (spacing > 0 and baseline > 0):
        raise KaguyaDemError("spacing_m and baseline_m must be positive")
    half_px = max(baseline, spacing) / (2.0 * spacing)
    length = 2.0 * half_px * spacing
    gy = _baseline_gradient(z, half_px, 0, length)
    gx = _baseline_gradient(z, half_px, 1, length)
    return np.degrees(np.arctan(np.hypot(gy, gx))).astype(np.float32)


def hillshade(
    height_m: np.ndarray,
    spacing_m: float | tuple[float, float],
    azimuth_deg: float = 315.0,
    altitude_deg: float = 45.0,
) -> np.ndarray:
    """Lambertian hillshade in ``[0, 1]`` (float32, NaN where the height is NaN).

    ``spacing_m``: one grid spacing, or ``(m_per_line, m_per_sample)`` for non-square TC
    pixels (:mod:`kaguyadem.dem.geometry`). Image up (decreasing line index) is taken as north, azimuth is clockwise from north
    (315 = light from the upper left), altitude above the horizon.
    """
    z = np.asarray(height_m, dtype=np.float64)
    if z.ndim != 2 or min(z.shape) < 2:
        raise ImageError(f"hillshade needs a 2-D array of at least 2x2, got shape {z.shape}")
    spacing = np.broadcast_to(np.asarray(spacing_m, dtype=np.float64), (2,))
    dz_dline, dz_dsample = np.gradient(z, float(spacing[0]), float(spacing[1]))
    dz_de, dz_dn = dz_dsample, -dz_dline
    az, alt = math.radians(azimuth_deg), math.radians(altitude_deg)
    light = (math.sin(az) * math.cos(alt), math.cos(az) * math.cos(alt), math.sin(alt))
    shade = (-dz_de * light[0] - dz_dn * light[1] + light[2]) / np.sqrt(1.0 + dz_de**2 + dz_dn**2)
    return np.clip(shade, 0.0, 1.0).astype(np.float32)


def hillshades(
    dems: dict[str, np.ndarray],
    spacing_m: float | tuple[float, float],
    azimuth_deg: float = 315.0,
    altitude_deg: float = 45.0,
) -> dict[str, np.ndarray]:
    """:func:`hillshade` of each DEM of ``dems`` (same keys): made once, then handed to both
    :func:`write_hillshade_geotiff` and :func:`kaguyadem.dem.plots.plot_hillshades`
    (``shades``) where a stage writes both."""
    return {k: hillshade(v, spacing_m, azimuth_deg, altitude_deg) for k, v in dems.items()}


def hillshade_bytes(shade: np.ndarray) -> np.ndarray:
    """A hillshade in ``[0, 1]`` (NaN = no data) as uint8 ``1..255``, 0 for no data.

    The convention of ``gdaldem hillshade`` (Byte, nodata 0).
    """
    s = np.asarray(shade, dtype=np.float64)
    out = np.zeros(s.shape, dtype=np.uint8)
    ok = np.isfinite(s)
    out[ok] = np.rint(1.0 + 254.0 * np.clip(s[ok], 0.0, 1.0)).astype(np.uint8)
    return out


def write_hillshade_geotiff(
    path: str | os.PathLike,
    dems: dict[str, np.ndarray],
    spacing_m: float | tuple[float, float],
    *,
    transform: Any | None = None,
    gcps: Sequence[Any] | None = None,
    crs: Any | None = None,
    azimuth_deg: float = 315.0,
    altitude_deg: float = 45.0,
    shades: dict[str, np.ndarray] | None = None,
) -> None:
    """Hillshades of one or more DEMs of one grid as a Byte COG, one band per DEM.

    The GeoTIFF beside a hillshade PNG (:func:`plot_hillshades`): band ``i``
    is :func:`hillshade` of the ``i``-th DEM of ``dems`` (heights in m, grid spacing
    ``spacing_m``), stored as :func:`hillshade_bytes` (1..255, nodata 0, no stretch), the
    band description is its key. Georeferencing as in :func:`write_geotiff`; the light's
    azimuth and altitude are written as tags. ``shades``: :func:`hillshades` of ``dems`` at
    this light, already made (not made again).
    """
    if not dems:
        raise KaguyaDemError("write_hillshade_geotiff needs at least one DEM", path)
    if shades is None:
        shades = hillshades(dems, spacing_m, azimuth_deg, altitude_deg)
    bands = [shades[k] for k in dems]
    if len({s.shape for s in bands}) != 1:
        raise ImageError(f"DEMs of different shapes: {[s.shape for s in bands]}")
    write_geotiff(
        path,
        np.stack([hillshade_bytes(s) for s in bands]),
        transform=transform,
        gcps=gcps,
        crs=crs,
        nodata=0.0,
        tags={"azimuth_deg": azimuth_deg, "altitude_deg": altitude_deg, "spacing_m": spacing_m},
        descriptions=list(dems),
        dtype="uint8",
    )
