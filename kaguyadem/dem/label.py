"""Heights from TC1-geometry disparity with a product's label geometry, and its georeference.

The arithmetic of parallax to height is :func:`kaguyadem.dem.height.height_from_disparity`; this
module supplies what a label knows: the ground sample distance from the spacecraft altitude,
the sign from ``SATELLITE_MOVING_DIRECTION``, the datum (``d0``) and the corner-based
georeference of the raster.
"""

from __future__ import annotations

import logging
from typing import Any

import numpy as np

from ..errors import KaguyaDemError

log = logging.getLogger(__name__)

#: Altitude assumed when a label has no usable ``SPACECRAFT_ALTITUDE`` (km).
DEFAULT_ALTITUDE_KM = 100.0


def altitude_km(label: Any) -> float:
    """The label's spacecraft altitude (km), or 100 km with a warning when it has none."""
    from ..constants import gsd_m

    alt = label.spacecraft_altitude_km
    if alt is None or not np.isfinite(alt) or alt <= 0:
        log.warning(
            "%s: no SPACECRAFT_ALTITUDE; assuming %.0f km (GSD %.2f m)",
            label.path,
            DEFAULT_ALTITUDE_KM,
            gsd_m(DEFAULT_ALTITUDE_KM),
        )
        return DEFAULT_ALTITUDE_KM
    return float(alt)


def label_gsd_m(label: Any) -> float:
    """Ground sample distance (m/px) of a product, from its altitude."""
    from ..constants import gsd_m

    return gsd_m(altitude_km(label))


def disparity_to_height(
    disparity_px: np.ndarray, label: Any, d0_px: float | None = None
) -> tuple[np.ndarray, dict[str, Any]]:
    """Height (m) from TC1-geometry disparity, with the label's geometry.

    With a known ``d0_px`` (synthetic pairs) heights are absolute (relative to the datum of
    the generator). Without it (real pairs) the height is relative: the median disparity is
    taken as d0 and the best-fit plane is removed — absolute heights need camera models or
    LOLA control, which this workflow does not do.

    Returns the height (m, NaN where the disparity is invalid) and an info dict (``gsd_m``,
    ``d0_px``, ``relative``, ``moving_direction`` and, for relative DEMs, ``plane_removed``).
    """
    from .height import height_from_disparity, remove_plane

    gsd = label_gsd_m(label)
    finite = np.isfinite(disparity_px)
    if not finite.any():
        raise KaguyaDemError("disparity map has no valid pixel", label.path)
    relative = d0_px is None or not np.isfinite(d0_px)
    d0 = float(np.median(disparity_px[finite])) if relative else float(d0_px)
    height = height_from_disparity(
        disparity_px, gsd_m=gsd, d0_px=d0, moving_direction=label.satellite_moving_direction
    )
    info: dict[str, Any] = {
        "gsd_m": gsd,
        "d0_px": d0,
        "relative": relative,
        "moving_direction": label.satellite_moving_direction,
    }
    if relative:
        height, plane = remove_plane(height)
        info["plane_removed"] = [float(c) for c in plane]
    return height, info


def georef(label: Any, shape: tuple[int, int]) -> dict[str, Any]:
    """``transform`` and ``crs`` for a raster in a product's image geometry (from corners).

    Empty when the label has no corner coordinates (the raster is then written without a
    georeference).
    """
    from ..io.geotiff import geotransform_from_corners, lunar_crs

    if not getattr(label, "corners", None):
        return {}
    transform, _ = geotransform_from_corners(label.corners, shape)
    return {"transform": transform, "crs": lunar_crs()}
