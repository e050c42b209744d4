"""DEM error metrics against a reference DEM: bias, SD, NMAD, slope errors, by DN band.

DN bands are those of :data:`kaguyadem.constants.DN_BANDS`, assigned by the local-mean DN
(:data:`DN_BAND_BOX_PX` box) of the TC1 image.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..constants import DN_BANDS, dn_band
from ..errors import ImageError
from .shade import slope_deg

#: Slope baselines (m) reported by :func:`dem_metrics`.
SLOPE_BASELINES_M: tuple[float, ...] = (10.0, 30.0)

#: Box size (pixels) of the local-mean DN used to assign pixels to DN bands.
DN_BAND_BOX_PX: int = 32

#: Band labels in the order of :data:`kaguyadem.constants.DN_BANDS`.
DN_BAND_NAMES: tuple[str, ...] = ("<155", "155-388", "388-776", ">=776")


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


