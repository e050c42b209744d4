"""Co-registration of a map-projected DEM to a reference DEM, as ``pc_align`` + ``geodiff``.

The fit (:func:`fit_alignment`) finds the transform that takes the DEM onto the reference:
a 3-D shift ``(dx, dy, dz)`` (m, map east, north, up) and a tilt ``(a, b)`` (m of height per
m east and north, about the DEM's centre), minimising, over the cells both cover,

    ref(x + dx, y + dy) - [dem(x, y) + dz + a (x - xc) + b (y - yc)]

by Gauss-Newton on the reference's gradient (the least-squares surface matching of
Rosenholm & Torlegard 1988 that Nuth & Kaab 2011 and ``pc_align``'s point-to-plane ICP
approximate), with outliers beyond 4 NMAD left out at each step. The DEM is box-averaged
to the reference's posting for the fit, so that a coarse reference (SLDEM2015's 59 m) is
compared with a DEM of its own resolution. Nothing here knows the Moon: the grids are in
metres of one projected CRS (:mod:`.mapproj`), the reference resampled onto the DEM's grid
beforehand.

:func:`difference_stats` gives the statistics the Ames Stereo Pipeline prints: ``geodiff``'s
mean, median, standard deviation, min and max of DEM - reference, ``pc_align``'s 16th,
50th and 84th percentiles of ``|DEM - reference|`` and the means of its smallest 25, 50,
75 and 100 %.

``docs/maps.md`` says why this fit is written here rather than taken from xdem.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import KaguyaDemError
from .metrics import nmad

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Alignment:
    """The transform that takes a DEM onto a reference, and how the fit went."""

    dx_m: float
    dy_m: float
    dz_m: float
    tilt_x: float  # m per m east
    tilt_y: float  # m per m north
    centre_x_m: float
    centre_y_m: float
    iterations: int
    cells: int

    def height_correction(self, x_m: np.ndarray, y_m: np.ndarray) -> np.ndarray:
        """``dz + a (x - xc) + b (y - yc)`` at DEM coordinates (before the shift)."""
        return (
            self.dz_m
            + self.tilt_x * (np.asarray(x_m) - self.centre_x_m)
            + self.tilt_y * (np.asarray(y_m) - self.centre_y_m)
        )

    def to_dict(self) -> dict[str, Any]:
        return {
            "shift_m": {"x": self.dx_m, "y": self.dy_m, "z": self.dz_m},
            "tilt_m_per_m": {"x": self.tilt_x, "y": self.tilt_y},
            "tilt_centre_m": {"x": self.centre_x_m, "y": self.centre_y_m},
            "iterations": self.iterations,
            "cells": self.cells,
        }


def difference_stats(diff_m: np.ndarray) -> dict[str, float]:
    """``geodiff`` and ``pc_align`` statistics of the finite cells of ``diff_m`` (m).

    Keys: ``count``, ``mean``, ``median``, ``std`` (population), ``min``, ``max``, ``nmad``,
    ``rmse``, ``abs_p16``, ``abs_p50``, ``abs_p84`` (percentiles of ``|diff|``, linear
    interpolation) and ``abs_mean_smallest_25``/``50``/``75``/``100`` (the mean of the
    smallest ``ceil(q n)`` values of ``|diff|``).
    """
    d = np.asarray(diff_m, dtype=np.float64)
    d = d[np.isfinite(d)]
    if d.size == 0:
        raise KaguyaDemError("no cell is covered by both the DEM and the reference")
    a = np.sort(np.abs(d))
    out = {
        "count": int(d.size),
        "mean": float(d.mean()),
        "median": float(np.median(d)),
        "std": float(d.std()),
        "min": float(d.min()),
        "max": float(d.max()),
        "nmad": float(nmad(d)),
        "rmse": float(np.sqrt(np.mean(d**2))),
    }
    for q in (16, 50, 84):
        out[f"abs_p{q}"] = float(np.percentile(a, q))
    for q in (25, 50, 75, 100):
        n = max(1, int(np.ceil(q / 100.0 * a.size)))
        out[f"abs_mean_smallest_{q}"] = float(a[:n].mean())
    return out


def _box_mean(a: np.ndarray, size: int) -> np.ndarray:
    from scipy import ndimage

    if size <= 1:
        return a
    ok = np.isfinite(a)
    num = ndimage.uniform_filter(np.where(ok, a, 0.0), size, mode="constant")
    den = ndimage.uniform_filter(ok.astype(np.float64), size, mode="constant")
    with np.errstate(invalid="ignore", divide="ignore"):
        out = num / den
    return np.where(ok & (den > 0.5), out, np.nan)


def fit_alignment(
    dem_m: np.ndarray,
    reference_m: np.ndarray,
    *,
    posting_m: float,
    pad_cells: int,
    x0_m: float,
    y0_m: float,
    reference_posting_m: float | None = None,
    tilt: bool = True,
    max_iterations: int = 30,
    tolerance_m: float = 1e-3,
) -> Alignment:
    """The shift and tilt that take ``dem_m`` onto ``reference_m``.

    ``dem_m`` is a north-up grid of ``posting_m`` whose cell ``(i, j)`` centre is at
    ``(x0_m + (j + 0.5) posting, y0_m - (i + 0.5) posting)``; ``reference_m`` is the
    reference resampled onto the same grid grown by ``pad_cells`` on every side (so that
    shifts up to ``pad_cells * posting_m`` can be found). ``reference_posting_m``: the
    reference's own posting (the DEM is box-averaged to it for the fit; default: no
    averaging). ``tilt``: fit the tilt too (else shift only).
    """
    from scipy import ndimage

    dem = np.asarray(dem_m, dtype=np.float64)
    ref = np.asarray(reference_m, dtype=np.float64)
    p = int(pad_cells)
    if ref.shape != (dem.shape[0] + 2 * p, dem.shape[1] + 2 * p):
        raise KaguyaDemError(f"reference grid {ref.shape} is not the DEM's {dem.shape} + {p}")
    # an odd box (an even one is centred half a cell off)
    box = 1 if not reference_posting_m else int(round(reference_posting_m / posting_m)) | 1
    smooth = _box_mean(dem, box)
    # the reference's gradient on its grid (m per m), NaN-safe: filled with the local mean
    ref_ok = np.isfinite(ref)
    if not ref_ok.any():
        raise KaguyaDemError("the reference has no valid cell over the DEM")
    filled = np.where(ref_ok, ref, np.nanmean(ref))
    gy_img, gx_img = np.gradient(filled, posting_m)  # per row (southward), per column (east)
    rows, cols = np.nonzero(np.isfinite(smooth))
    if rows.size < 10:
        raise KaguyaDemError("fewer than 10 DEM cells to align")
    z = smooth[rows, cols]
    xc = (cols + 0.5) * posting_m  # local, east
    yc = -(rows + 0.5) * posting_m  # local, north
    cx, cy = xc.mean(), yc.mean()
    dx = dy = 0.0
    dz = a = b = 0.0
    keep = np.ones(rows.size, bool)
    it = 0
    for it in range(1, max_iterations + 1):
        # reference at (x + dx, y + dy): grid row + p - dy / posting, column + p + dx / posting
        rr, cc = rows + p - dy / posting_m, cols + p + dx / posting_m
        coords = np.vstack([rr, cc])
        r_at = ndimage.map_coordinates(filled, coords, order=1, mode="nearest")
        ok_at = ndimage.map_coordinates(ref_ok.astype(np.float64), coords, order=1) > 0.999
        gx = ndimage.map_coordinates(gx_img, coords, order=1, mode="nearest")
        gy = -ndimage.map_coordinates(gy_img, coords, order=1, mode="nearest")  # per m north
        use = ok_at & keep
        if use.sum() < 10:
            raise KaguyaDemError("the DEM and the reference overlap in fewer than 10 cells")
        # ref(x + d + e) ~ r_at + g.e = z + dz + a X + b Y, i.e.
        # r_at - z = -g.e + dz + a X + b Y: linear in (e_x, e_y, dz, a, b)
        resid = r_at - z
        terms = [-gx, -gy, np.ones_like(z)]
        if tilt:
            terms += [xc - cx, yc - cy]
        sol, *_ = np.linalg.lstsq(np.column_stack(terms)[use], resid[use], rcond=None)
        ex, ey, dz = float(sol[0]), float(sol[1]), float(sol[2])
        a, b = (float(sol[3]), float(sol[4])) if tilt else (0.0, 0.0)
        dx, dy = dx + ex, dy + ey
        log.debug("iteration %d: shift %.3f %.3f m, dz %.3f m", it, dx, dy, dz)
        fit = resid + gx * ex + gy * ey - dz - a * (xc - cx) - b * (yc - cy)
        spread = nmad(fit[use]) if use.sum() > 2 else 0.0
        keep = np.abs(fit - np.median(fit[use])) <= max(4.0 * spread, 1e-6)
        if abs(ex) < tolerance_m and abs(ey) < tolerance_m:
            break
    return Alignment(
        dx_m=float(dx),
        dy_m=float(dy),
        dz_m=float(dz),
        tilt_x=float(a),
        tilt_y=float(b),
        centre_x_m=float(x0_m + cx),
        centre_y_m=float(y0_m + cy),
        iterations=it,
        cells=int(use.sum()),
    )


#: The columns of :func:`alignment_columns` (``apply_all``'s summary with a reference).
ALIGNMENT_COLUMNS: tuple[str, ...] = (
    "align_dx_m",
    "align_dy_m",
    "align_dz_m",
    "align_tilt_x",
    "align_tilt_y",
    "align_cells",
    "before_nmad_m",
    "after_mean_m",
    "after_median_m",
    "after_std_m",
    "after_nmad_m",
    "after_rmse_m",
    "after_abs_p84_m",
)


def alignment_columns(align: dict[str, Any]) -> dict[str, float]:
    """One table row of an ``align.json`` (``kaguyadem.stages.maps.align_stage``'s): the
    shift, the tilt, and the geodiff/pc_align statistics before and after."""
    try:
        shift, tilt = align["shift_m"], align["tilt_m_per_m"]
        before, after = align["before"], align["after"]
        values = (
            shift["x"],
            shift["y"],
            shift["z"],
            tilt["x"],
            tilt["y"],
            align["cells"],
            before["nmad"],
            after["mean"],
            after["median"],
            after["std"],
            after["nmad"],
            after["rmse"],
            after["abs_p84"],
        )
    except (KeyError, TypeError) as exc:
        raise KaguyaDemError(f"not an alignment record (missing {exc})") from exc
    return {k: float(v) for k, v in zip(ALIGNMENT_COLUMNS, values, strict=True)}
