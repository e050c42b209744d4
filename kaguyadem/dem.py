"""Digital elevation models from TC stereo disparity: heights, slopes, metrics, plots.

Geometry: TC1 and TC2 look ``look_angle_deg`` (15 deg) fore and aft. With disparity ``d`` in
TC1 geometry (``left[y, x] ~= right[y - d, x]``) the height above the reference surface is

    h = moving_direction * (d - d0) * GSD / (tan(theta_fore) + tan(theta_aft))

where ``d0`` is the disparity of the reference surface and ``moving_direction`` is the label's
``SATELLITE_MOVING_DIRECTION`` (+1: TC1 looks forward, higher ground -> larger ``d``; -1: the
sign of the height term flips). For real pairs this is a *relative* DEM (absolute heights need
camera models or LOLA); :func:`remove_plane` takes out the remaining tilt and offset.

Image axis 0 = line (y), axis 1 = sample (x). Height arrays are float32, NaN = invalid.

The GeoTIFF I/O (:func:`write_geotiff`, :func:`read_geotiff`, :func:`lunar_crs`,
:func:`geotransform_from_corners`, ...) lives in :mod:`kaguyadem.geotiff` and is re-exported
here: DEMs are Cloud-Optimized GeoTIFFs, float32, NaN nodata, band unit ``m``, longitudes in
-180..180. :func:`write_hillshade_geotiff` writes the hillshade GeoTIFF beside a hillshade PNG.
"""

from __future__ import annotations

import math
import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from . import atomic
from .constants import DN_BANDS, TC_LOOK_ANGLE_DEG, dn_band
from .errors import ImageError, KaguyaDemError
from .geotiff import (  # noqa: F401 - the GeoTIFF I/O, re-exported (see kaguyadem.geotiff)
    COG_BLOCK_PX,
    gcps_from_corners,
    geotransform_from_corners,
    lunar_crs,
    read_geotiff,
    wrap_longitude_deg,
    write_geotiff,
)

#: Slope baselines (m) reported by :func:`dem_metrics`.
SLOPE_BASELINES_M: tuple[float, ...] = (10.0, 30.0)

#: Box size (pixels) of the local-mean DN used to assign pixels to DN bands.
DN_BAND_BOX_PX: int = 32

#: Band labels in the order of :data:`kaguyadem.constants.DN_BANDS`.
DN_BAND_NAMES: tuple[str, ...] = ("<155", "155-388", "388-776", ">=776")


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
    spacing_m: float,
    azimuth_deg: float = 315.0,
    altitude_deg: float = 45.0,
) -> np.ndarray:
    """Lambertian hillshade in ``[0, 1]`` (float32, NaN where the height is NaN).

    Image up (decreasing line index) is taken as north, azimuth is clockwise from north
    (315 = light from the upper left), altitude above the horizon.
    """
    z = np.asarray(height_m, dtype=np.float64)
    if z.ndim != 2 or min(z.shape) < 2:
        raise ImageError(f"hillshade needs a 2-D array of at least 2x2, got shape {z.shape}")
    dz_dline, dz_dsample = np.gradient(z, float(spacing_m))
    dz_de, dz_dn = dz_dsample, -dz_dline
    az, alt = math.radians(azimuth_deg), math.radians(altitude_deg)
    light = (math.sin(az) * math.cos(alt), math.cos(az) * math.cos(alt), math.sin(alt))
    shade = (-dz_de * light[0] - dz_dn * light[1] + light[2]) / np.sqrt(1.0 + dz_de**2 + dz_dn**2)
    return np.clip(shade, 0.0, 1.0).astype(np.float32)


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
    spacing_m: float,
    *,
    transform: Any | None = None,
    gcps: Sequence[Any] | None = None,
    crs: Any | None = None,
    azimuth_deg: float = 315.0,
    altitude_deg: float = 45.0,
) -> None:
    """Hillshades of one or more DEMs of one grid as a Byte COG, one band per DEM.

    The GeoTIFF beside a hillshade PNG (:func:`plot_hillshades`): band ``i``
    is :func:`hillshade` of the ``i``-th DEM of ``dems`` (heights in m, grid spacing
    ``spacing_m``), stored as :func:`hillshade_bytes` (1..255, nodata 0, no stretch), the
    band description is its key. Georeferencing as in :func:`write_geotiff`; the light's
    azimuth and altitude are written as tags.
    """
    if not dems:
        raise KaguyaDemError("write_hillshade_geotiff needs at least one DEM", path)
    shades = [hillshade(z, spacing_m, azimuth_deg, altitude_deg) for z in dems.values()]
    if len({s.shape for s in shades}) != 1:
        raise ImageError(f"DEMs of different shapes: {[s.shape for s in shades]}")
    write_geotiff(
        path,
        np.stack([hillshade_bytes(s) for s in shades]),
        transform=transform,
        gcps=gcps,
        crs=crs,
        nodata=0.0,
        tags={"azimuth_deg": azimuth_deg, "altitude_deg": altitude_deg, "spacing_m": spacing_m},
        descriptions=list(dems),
        dtype="uint8",
    )


# --------------------------------------------------------------------------- metrics


def nmad(values: np.ndarray) -> float:
    """Normalised median absolute deviation ``1.4826 * median(|e - median(e)|)`` of finite e."""
    e = np.asarray(values, dtype=np.float64)
    e = e[np.isfinite(e)]
    if e.size == 0:
        return float("nan")
    return float(1.4826 * np.median(np.abs(e - np.median(e))))


def _summary(
    err: np.ndarray, slope_errs: dict[float, np.ndarray], select: np.ndarray | None = None
) -> dict[str, Any]:
    """Statistics of the finite values of ``err`` / ``slope_errs`` (within ``select``)."""

    def values(a: np.ndarray) -> np.ndarray:
        keep = np.isfinite(a) if select is None else select & np.isfinite(a)
        return a[keep].astype(np.float64, copy=False)

    e = values(err)
    out: dict[str, Any] = {"n_pixels": int(e.size)}
    if e.size:
        median = float(np.median(e))
        out.update(
            rmse_m=float(np.sqrt(np.mean(e**2))),
            nmad_m=float(1.4826 * np.median(np.abs(e - median))),
            mean_m=float(e.mean()),
            median_m=median,
        )
    else:
        out.update(rmse_m=math.nan, nmad_m=math.nan, mean_m=math.nan, median_m=math.nan)
    for baseline, se in slope_errs.items():
        v = values(se)
        key = f"{baseline:g}m"
        out[f"slope_rmse_deg_{key}"] = float(np.sqrt(np.mean(v**2))) if v.size else math.nan
        out[f"slope_medae_deg_{key}"] = float(np.median(np.abs(v))) if v.size else math.nan
    return out


def _errors(
    height_m: np.ndarray, reference_m: np.ndarray, spacing_m: float, baselines: Sequence[float]
) -> tuple[np.ndarray, dict[float, np.ndarray]]:
    h = np.asarray(height_m, dtype=np.float32)
    r = np.asarray(reference_m, dtype=np.float32)
    if h.shape != r.shape or h.ndim != 2:
        raise ImageError(f"height {h.shape} and reference {r.shape} must be equal 2-D shapes")
    slope_errs = {
        float(b): slope_deg(h, spacing_m, b) - slope_deg(r, spacing_m, b) for b in baselines
    }
    return h - r, slope_errs


def dem_metrics(
    height_m: np.ndarray,
    reference_m: np.ndarray,
    *,
    spacing_m: float,
    dn: np.ndarray | None = None,
    baselines_m: Sequence[float] = SLOPE_BASELINES_M,
) -> dict[str, Any]:
    """Error statistics of a DEM against a reference on the pixels valid in both.

    Keys: ``n_pixels``, ``rmse_m``, ``nmad_m`` (1.4826 median |e - median e|), ``mean_m``,
    ``median_m`` (e = height - reference), and per baseline ``B`` (default 10 m and 30 m, see
    :func:`slope_deg`) ``slope_rmse_deg_{B}m`` and ``slope_medae_deg_{B}m`` (median absolute
    slope error). With ``dn`` (the TC1 DN image of the same grid) also ``mean_dn`` and its
    ``dn_band`` (:func:`kaguyadem.constants.dn_band`).
    """
    err, slope_errs = _errors(height_m, reference_m, spacing_m, baselines_m)
    out: dict[str, Any] = _summary(err, slope_errs)
    if dn is not None:
        d = np.asarray(dn, dtype=np.float64)
        if d.shape != err.shape:
            raise ImageError(f"dn {d.shape} must have the DEM's shape {err.shape}")
        valid = np.isfinite(d) & np.isfinite(err)
        out["mean_dn"] = float(d[valid].mean()) if valid.any() else math.nan
        out["dn_band"] = dn_band(out["mean_dn"]) if valid.any() else None
    return out


def local_mean_dn(dn: np.ndarray, box_px: int = DN_BAND_BOX_PX) -> np.ndarray:
    """NaN-aware box mean of ``dn`` over ``box_px`` x ``box_px`` pixels (float32)."""
    from scipy.ndimage import uniform_filter

    d = np.asarray(dn, dtype=np.float64)
    valid = np.isfinite(d)
    total = uniform_filter(np.where(valid, d, 0.0), size=box_px, mode="nearest")
    count = uniform_filter(valid.astype(np.float64), size=box_px, mode="nearest")
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(count > 1e-9, total / np.maximum(count, 1e-12), np.nan)
    return mean.astype(np.float32)


def dem_metrics_by_band(
    height_m: np.ndarray,
    reference_m: np.ndarray,
    dn: np.ndarray,
    spacing_m: float,
    *,
    box_px: int = DN_BAND_BOX_PX,
    baselines_m: Sequence[float] = SLOPE_BASELINES_M,
) -> Any:
    """:func:`dem_metrics` per DN band, as a pandas DataFrame.

    Each pixel is assigned to a band of :data:`kaguyadem.constants.DN_BANDS` by the local mean
    of the TC1 DN image over a ``box_px`` box (default 32 px; NaN-aware). Slopes are computed
    on the whole DEM first, then pooled per band. Rows: ``band`` in ``"<155"``,
    ``"155-388"``, ``"388-776"``, ``">=776"``, ``"all"`` (empty bands give ``n_pixels`` 0
    and NaN metrics); columns as in :func:`dem_metrics` plus ``band``.
    """
    import pandas as pd

    err, slope_errs = _errors(height_m, reference_m, spacing_m, baselines_m)
    d = np.asarray(dn)
    if d.shape != err.shape:
        raise ImageError(f"dn {d.shape} must have the DEM's shape {err.shape}")
    local = local_mean_dn(d, box_px)
    index = np.full(err.shape, -1, dtype=np.int64)
    ok = np.isfinite(local)
    index[ok] = np.searchsorted(np.asarray(DN_BANDS), local[ok], side="right")
    rows = [
        {"band": name, **_summary(err, slope_errs, index == i)}
        for i, name in enumerate(DN_BAND_NAMES)
    ]
    rows.append({"band": "all", **_summary(err, slope_errs)})
    return pd.DataFrame(rows)


def error_maps(
    dems: dict[str, np.ndarray],
    reference_m: np.ndarray,
    spacing_m: float,
    baseline_m: float = 30.0,
) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """Height-error (m) and slope-error (deg, at ``baseline_m``) maps of each DEM vs reference."""
    ref = np.asarray(reference_m, dtype=np.float32)
    ref_slope = slope_deg(ref, spacing_m, baseline_m)
    errors = {k: (np.asarray(v, dtype=np.float32) - ref) for k, v in dems.items()}
    slopes = {k: slope_deg(v, spacing_m, baseline_m) - ref_slope for k, v in dems.items()}
    return errors, slopes


# --------------------------------------------------------------------------- plots


def _grid(n: int, rows: int) -> tuple[Any, Any]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(rows, n, figsize=(4.0 * n, 3.8 * rows), squeeze=False)
    return fig, axes


def plot_hillshades(
    path: str | os.PathLike,
    dems: dict[str, np.ndarray],
    spacing_m: float,
    *,
    titles: dict[str, str] | None = None,
    suptitle: str | None = None,
    azimuth_deg: float = 315.0,
    altitude_deg: float = 45.0,
) -> None:
    """Side-by-side hillshades (e.g. compressed | corrected | reference) as a PNG.

    All panels share one grey stretch (2nd-98th percentile of all hillshades together), so
    brighter or noisier panels are comparable. ``titles`` maps a key of ``dems`` to its
    panel title (default: the key).
    """
    if not dems:
        raise KaguyaDemError("plot_hillshades needs at least one DEM", path)
    shades = {k: hillshade(v, spacing_m, azimuth_deg, altitude_deg) for k, v in dems.items()}
    pooled = np.concatenate([s[np.isfinite(s)].ravel() for s in shades.values()])
    lo, hi = np.percentile(pooled, [2, 98]) if pooled.size else (0.0, 1.0)
    hi = hi if hi > lo else lo + 1e-3
    fig, axes = _grid(len(shades), 1)
    for ax, (key, shade) in zip(axes[0], shades.items(), strict=True):
        ax.imshow(shade, cmap="gray", vmin=lo, vmax=hi, interpolation="nearest")
        ax.set_title((titles or {}).get(key, key))
        ax.set_xticks([])
        ax.set_yticks([])
    if suptitle:
        fig.suptitle(suptitle)
    atomic.save_figure(path, fig)


def _symmetric_limit(maps: Sequence[np.ndarray], pct: float = 99.0) -> float:
    pooled = np.concatenate([np.abs(m[np.isfinite(m)]).ravel() for m in maps])
    limit = float(np.percentile(pooled, pct)) if pooled.size else 1.0
    return limit if limit > 0 else 1.0


def plot_error_maps(
    path: str | os.PathLike,
    errors: dict[str, np.ndarray],
    *,
    slope_errors: dict[str, np.ndarray] | None = None,
    titles: dict[str, str] | None = None,
    suptitle: str | None = None,
    limit_m: float | None = None,
    limit_deg: float | None = None,
    slope_baseline_m: float | None = None,
) -> None:
    """Height-error maps (top row) and optional slope-error maps (bottom row) as a PNG.

    Each row shares one symmetric diverging colour scale (``+-limit``, default the 99th
    percentile of |error| of the row's first map, the uncorrected DEM) with a colourbar. ``slope_baseline_m`` only labels
    the slope row. See :func:`error_maps`.
    """
    if not errors:
        raise KaguyaDemError("plot_error_maps needs at least one error map", path)
    rows = [("height error (m)", errors, limit_m)]
    if slope_errors:
        label = "slope error (deg)"
        if slope_baseline_m is not None:
            label = f"slope error at {slope_baseline_m:g} m (deg)"
        rows.append((label, slope_errors, limit_deg))
    ncol = max(len(m) for _, m, _ in rows)
    fig, axes = _grid(ncol, len(rows))
    for r, (label, maps, limit) in enumerate(rows):
        # scale to the first map (the uncorrected DEM): corrections that help look paler,
        # ones that hurt saturate
        lim = limit if limit is not None else _symmetric_limit([next(iter(maps.values()))])
        image = None
        for c in range(ncol):
            ax = axes[r][c]
            ax.set_xticks([])
            ax.set_yticks([])
            if c >= len(maps):
                ax.set_axis_off()
                continue
            key = list(maps)[c]
            image = ax.imshow(
                maps[key], cmap="RdBu_r", vmin=-lim, vmax=lim, interpolation="nearest"
            )
            ax.set_title(f"{(titles or {}).get(key, key)}\n{label}", fontsize=9)
        fig.colorbar(image, ax=list(axes[r]), label=label, shrink=0.85)
    if suptitle:
        fig.suptitle(suptitle)
    atomic.save_figure(path, fig)
