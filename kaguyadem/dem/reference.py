"""An SLDEM2015-like reference DEM made from a known truth, for testing the alignment.

SLDEM2015 is Kaguya TC DEMs co-registered to LOLA: 59 m posting, 3-4 m vertical error.
:func:`sldem_like_reference` makes such a reference from a truth grid: the truth moved by a
known 3-D shift and tilt, block-averaged to a coarse posting, plus Gaussian noise. The
relation is the one :func:`kaguyadem.dem.align.fit_alignment` recovers: with the truth as
the DEM, ``ref(x + dx, y + dy) = truth(x, y) + dz + a (x - xc) + b (y - yc)`` (+ noise,
block averaging), ``(xc, yc)`` the given tilt centre.
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from ..errors import KaguyaDemError


def sldem_like_reference(
    truth_m: np.ndarray,
    transform: Any,
    *,
    shift_m: tuple[float, float, float],
    tilt: tuple[float, float],
    tilt_centre_m: tuple[float, float],
    posting_m: float = 59.0,
    noise_m: float = 3.0,
    rng: np.random.Generator,
    subsamples: int = 6,
) -> tuple[np.ndarray, Any]:
    """A coarse reference grid (float32, NaN outside the truth) and its north-up affine.

    ``truth_m`` is a north-up grid with affine ``transform`` (square cells); the reference
    covers the same extent at ``posting_m``; each of its cells is the mean of
    ``subsamples``\u00b2 points of the truth (bilinear) over the cell, taken ``shift_m[:2]``
    back, plus ``dz + a (x - dx - xc) + b (y - dy - yc)`` and ``noise_m`` of Gaussian noise.
    """
    from affine import Affine
    from scipy import ndimage

    truth = np.asarray(truth_m, dtype=np.float64)
    step = float(transform.a)
    if not (step > 0 and math.isclose(-transform.e, step) and transform.b == transform.d == 0):
        raise KaguyaDemError("the truth grid must be north-up with square cells")
    x0, y1 = transform.c, transform.f
    width, height = truth.shape[1] * step, truth.shape[0] * step
    nx, ny = int(width // posting_m), int(height // posting_m)
    if nx < 2 or ny < 2:
        raise KaguyaDemError("the truth grid is smaller than two reference cells")
    dx, dy, dz = (float(v) for v in shift_m)
    a, b = (float(v) for v in tilt)
    xc, yc = (float(v) for v in tilt_centre_m)
    sub = (np.arange(subsamples) + 0.5) / subsamples * posting_m
    xs = x0 + (np.arange(nx)[:, None] * posting_m + sub[None, :]).ravel()  # east
    ys = y1 - (np.arange(ny)[:, None] * posting_m + sub[None, :]).ravel()  # north
    gx, gy = np.meshgrid(xs - dx, ys - dy)  # where the truth is taken from
    cols = (gx - x0) / step - 0.5
    rows = (y1 - gy) / step - 0.5
    ok = np.isfinite(truth)
    filled = np.where(ok, truth, 0.0)
    vals = ndimage.map_coordinates(filled, [rows, cols], order=1, mode="constant", cval=np.nan)
    inside = ndimage.map_coordinates(ok.astype(float), [rows, cols], order=1, cval=0.0) > 0.999
    vals = np.where(inside, vals, np.nan)
    block = vals.reshape(ny, subsamples, nx, subsamples).mean(axis=(1, 3))
    cx = x0 + (np.arange(nx) + 0.5) * posting_m
    cy = y1 - (np.arange(ny) + 0.5) * posting_m
    px, py = np.meshgrid(cx, cy)
    block = block + dz + a * (px - dx - xc) + b * (py - dy - yc)
    block = block + rng.normal(0.0, noise_m, block.shape)
    return block.astype(np.float32), Affine(posting_m, 0.0, x0, 0.0, -posting_m, y1)


def truth_in_reference_frame(
    truth_m: np.ndarray,
    transform: Any,
    x_m: np.ndarray,
    y_m: np.ndarray,
    *,
    shift_m: tuple[float, float, float],
    tilt: tuple[float, float],
    tilt_centre_m: tuple[float, float],
) -> np.ndarray:
    """The truth where :func:`sldem_like_reference`'s frame puts it, at map points
    ``(x_m, y_m)``: ``truth(x - dx, y - dy) + dz + a (x - dx - xc) + b (y - dy - yc)``, the
    truth bilinear between its cells (NaN outside them), without the reference's block
    averaging and noise: what a DEM aligned to that reference should read there."""
    from scipy import ndimage

    truth = np.asarray(truth_m, dtype=np.float64)
    step = float(transform.a)
    if not (step > 0 and math.isclose(-transform.e, step) and transform.b == transform.d == 0):
        raise KaguyaDemError("the truth grid must be north-up with square cells")
    dx, dy, dz = (float(v) for v in shift_m)
    a, b = (float(v) for v in tilt)
    xc, yc = (float(v) for v in tilt_centre_m)
    gx, gy = np.asarray(x_m, np.float64) - dx, np.asarray(y_m, np.float64) - dy
    cols = (gx - transform.c) / step - 0.5
    rows = (transform.f - gy) / step - 0.5
    ok = np.isfinite(truth)
    vals = ndimage.map_coordinates(np.where(ok, truth, 0.0), [rows, cols], order=1, cval=np.nan)
    inside = ndimage.map_coordinates(ok.astype(float), [rows, cols], order=1, cval=0.0) > 0.999
    out = np.where(inside, vals, np.nan) + dz + a * (gx - xc) + b * (gy - yc)
    return out.astype(np.float32)
