"""Move an image between the TC1 and TC2 geometries of a pair by its disparity.

The matcher's convention (:mod:`kaguyadem.stereo`): for a valid TC1 pixel ``(Y, X)``,
``tc1[Y, X] ~= tc2[Y - d[Y, X], X - c]`` with ``d`` the disparity in TC1 geometry and ``c``
the pair's global cross-track offset (``info["cross_track_px"]``).

- :func:`to_left_geometry` samples TC2 at ``(Y - d, X - c)``: TC2 seen in TC1 geometry
  (as :func:`kaguyadem.learn.tiles.rectify`, here with a cross-track offset and B-spline
  interpolation without ``cv2.remap``'s 1/32-px position grid).
- :func:`to_right_geometry` is its inverse: for every TC2 pixel ``(U, X2)`` the TC1 line
  ``Y`` with ``Y - d(Y, X2 + c) = U`` is found by fixed-point iteration
  (``Y <- U + d(Y)``, ``d`` interpolated linearly along the line; it converges where
  ``|dd/dy| < 1``, i.e. everywhere but on slopes steeper than the look angle), and TC1 is
  sampled there.

Both return float32 with NaN where the source point falls outside the source image, next to
a NaN source pixel, or where the disparity is unknown.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from ..errors import ImageError

__all__ = ["CONVERGED_PX", "fill_disparity", "to_left_geometry", "to_right_geometry"]

#: :func:`to_right_geometry` stops iterating when no line moved by more than this (px).
CONVERGED_PX: float = 1e-4


def fill_disparity(disparity_px: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(filled, known)``: NaN disparities filled smoothly from the known ones (the matcher's
    own hole filling, a normalized-convolution pyramid), so that a transfer can iterate
    through them; ``known`` marks the pixels that were finite."""
    from .common import _fill_holes

    d = np.asarray(disparity_px, dtype=np.float32)
    known = np.isfinite(d)
    if not known.any():
        raise ImageError("the disparity has no valid pixel to transfer an image with")
    return _fill_holes(np.where(known, d, np.float32(0.0)), known), known


def _sample(image: np.ndarray, rows: np.ndarray, cols: np.ndarray, order: int) -> np.ndarray:
    """``image`` at fractional ``(rows, cols)`` (B-spline of ``order``); NaN outside or near NaN."""
    from scipy.ndimage import map_coordinates

    img = np.asarray(image, dtype=np.float64)
    finite = np.isfinite(img)
    filled = np.where(finite, img, np.mean(img[finite]) if finite.any() else 0.0)
    out = map_coordinates(filled, [rows, cols], order=order, mode="mirror")
    h, w = img.shape
    inside = (rows >= 0) & (rows <= h - 1) & (cols >= 0) & (cols <= w - 1)
    if not finite.all():
        support = map_coordinates(finite.astype(np.float64), [rows, cols], order=1, mode="mirror")
        inside &= support > 0.999
    out[~inside] = np.nan
    return out.astype(np.float32)


def _check(image: np.ndarray, disparity_px: np.ndarray, name: str) -> tuple[np.ndarray, np.ndarray]:
    img = np.asarray(image)
    d = np.asarray(disparity_px)
    if img.ndim != 2 or d.ndim != 2:
        raise ImageError(f"{name} needs 2-D images, got {img.shape} and a disparity {d.shape}")
    if not np.issubdtype(img.dtype, np.number) or not np.issubdtype(d.dtype, np.number):
        raise ImageError(f"{name} needs real-valued arrays, got {img.dtype} and {d.dtype}")
    return img, d


def to_left_geometry(
    right: np.ndarray, disparity_px: np.ndarray, cross_track_px: float = 0.0, *, order: int = 3
) -> np.ndarray:
    """TC2 in TC1 geometry: ``out[Y, X] = right[Y - d[Y, X], X - cross_track_px]``.

    ``disparity_px`` is in TC1 geometry (its shape is the output's); NaN where it is NaN.
    """
    img, d = _check(right, disparity_px, "to_left_geometry")
    h, w = d.shape
    rows = np.arange(h, dtype=np.float64)[:, None] - d.astype(np.float64)
    cols = np.broadcast_to(np.arange(w, dtype=np.float64) - float(cross_track_px), (h, w))
    known = np.isfinite(rows)
    out = _sample(img, np.where(known, rows, -1.0), np.ascontiguousarray(cols), order)
    out[~known] = np.nan
    return out


def to_right_geometry(
    left: np.ndarray,
    disparity_px: np.ndarray,
    right_shape: Sequence[int] | None = None,
    cross_track_px: float = 0.0,
    *,
    iterations: int = 12,
    order: int = 3,
) -> np.ndarray:
    """TC1 in TC2 geometry, the inverse of :func:`to_left_geometry` (``right_shape`` default:
    TC1's). ``disparity_px`` (TC1 geometry, TC1's shape) may hold NaN: holes are filled for
    the iteration (:func:`fill_disparity`) and TC2 pixels that land in one are NaN. At most
    ``iterations`` rounds, fewer once no line moves by more than :data:`CONVERGED_PX`."""
    from scipy.ndimage import map_coordinates

    img, d = _check(left, disparity_px, "to_right_geometry")
    if d.shape != img.shape:
        raise ImageError(f"the disparity {d.shape} must have TC1's shape {img.shape}")
    h2, w2 = (int(v) for v in (right_shape if right_shape is not None else img.shape))
    filled, known = fill_disparity(d)
    filled = filled.astype(np.float64)
    h, w = d.shape
    u = np.arange(h2, dtype=np.float64)[:, None] * np.ones((1, w2))
    cols = np.ones((h2, 1)) * (np.arange(w2, dtype=np.float64) + float(cross_track_px))[None, :]
    cols_in = np.clip(cols, 0, w - 1)
    y = u + float(np.median(filled))
    for _ in range(int(iterations)):
        y_new = u + map_coordinates(
            filled, [np.clip(y, 0, h - 1), cols_in], order=1, mode="nearest"
        )
        converged = float(np.max(np.abs(y_new - y))) < CONVERGED_PX
        y = y_new
        if converged:
            break
    out = _sample(img, y, cols, order)
    hit = map_coordinates(known.astype(np.float64), [np.clip(y, 0, h - 1), cols_in], order=1)
    out[hit < 0.999] = np.nan
    return out
