"""The stereo geometry of a TC product: from its label to metres on the ground and of height.

Everything that turns disparity into height or places pixels on the ground uses this module
(the DEM and apply stages, the georeference, the evaluation's metres per pixel, the
synthetic generator). A TC image is a push-broom strip: its lines are not square pixels.

* **Along track** a line advances the footprint by the ground speed times the line interval,
  ``m_per_line = SPACECRAFT_GROUND_SPEED x CORRECTED_SAMPLING_INTERVAL`` (both in every
  L2B0 label; 1.603 km/s x 6.5 ms = 10.4 m at the 50-km orbit of 2009).
* **Across track** a sample is the detector's IFOV at the slant range of the view,
  ``m_per_sample = TC_IFOV_RAD x slant_range_m(look, altitude)`` (5.3 m at 53 km: the
  same product's corners give 5.29 m).
* **Emission.** The cameras look :data:`~kaguyadem.constants.TC1_LOOK_DEG` toward the
  spacecraft's +X and :data:`~kaguyadem.constants.TC2_LOOK_DEG` toward -X (SELENE frames
  and TC kernels). From orbit the ray meets the curved Moon at a larger emission angle,
  ``sin e = (R + H) / R sin theta`` (:func:`emission_deg`).
* **Height per px of disparity.** With ``tc1[y, x] ~= tc2[y - d, x]``, a point ``h`` above
  the reference sphere is seen ``h tan e_F / m_per_line`` lines later by the forward view and
  ``h tan e_A / m_per_line`` lines earlier by the aft view, so

      h = height_m_per_px * (d - d0),   height_m_per_px = dir * m_per_line / (tan e_F + tan e_A)

  with ``dir`` the label's ``SATELLITE_MOVING_DIRECTION``: +1 (the spacecraft flies toward
  its +X) TC1 looks forward, -1 (yawed 180 deg) TC2 does. A label without a valid direction
  is refused (:class:`~kaguyadem.errors.LabelError`) unless a direction is given explicitly.

``docs/pds.md`` says which keyword gives which quantity and the evidence for the sign;
``tests/test_spice_geometry.py`` checks these figures against JAXA's SPICE geometry.
"""

from __future__ import annotations

import logging
import math
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..constants import MOON_GM_M3_S2, MOON_RADIUS_M, TC1_LOOK_DEG, TC2_LOOK_DEG, TC_IFOV_RAD
from ..errors import KaguyaDemError, LabelError

log = logging.getLogger(__name__)

#: Altitude assumed when a label has no usable ``SPACECRAFT_ALTITUDE`` (km).
DEFAULT_ALTITUDE_KM = 100.0

#: Look angle (deg, from the spacecraft nadir along track) of each camera.
LOOK_DEG: dict[str, float] = {"TC1": TC1_LOOK_DEG, "TC2": TC2_LOOK_DEG}


# --------------------------------------------------------------------------- spherical Moon
def emission_deg(look_deg: float, altitude_m: float, radius_m: float = MOON_RADIUS_M) -> float:
    """Emission angle (deg) at the surface of a ray ``look_deg`` off the spacecraft's nadir.

    ``sin e = (R + H) / R sin theta`` (the triangle Moon centre - spacecraft - ground point).
    """
    s = (radius_m + altitude_m) / radius_m * math.sin(math.radians(look_deg))
    if not 0.0 <= s < 1.0:
        raise KaguyaDemError(f"a {look_deg} deg look from {altitude_m:.0f} m misses the Moon")
    return math.degrees(math.asin(s))


def slant_range_m(look_deg: float, altitude_m: float, radius_m: float = MOON_RADIUS_M) -> float:
    """Distance (m) from the spacecraft to the surface along a ray ``look_deg`` off nadir."""
    theta = math.radians(look_deg)
    rs = radius_m + altitude_m
    return rs * math.cos(theta) - math.sqrt(radius_m**2 - (rs * math.sin(theta)) ** 2)


def altitude_for_slant_range_m(
    range_m: float, look_deg: float, radius_m: float = MOON_RADIUS_M
) -> float:
    """The altitude (m) at which a ray ``look_deg`` off nadir is ``range_m`` long (inverse of
    :func:`slant_range_m`)."""
    c = math.cos(math.radians(look_deg))
    return range_m * c + math.sqrt((range_m * c) ** 2 - range_m**2 + radius_m**2) - radius_m


def circular_ground_speed_m_s(altitude_m: float, radius_m: float = MOON_RADIUS_M) -> float:
    """Speed (m/s) of the sub-spacecraft point of a circular orbit at ``altitude_m``."""
    rs = radius_m + altitude_m
    return math.sqrt(MOON_GM_M3_S2 / rs) * radius_m / rs


def stereo_height_m_per_px(
    m_per_line: float, emission_fore_deg: float, emission_aft_deg: float, moving_direction: int
) -> float:
    """Signed metres of height per px of TC1-geometry disparity:
    ``dir * m_per_line / (tan e_F + tan e_A)``."""
    if moving_direction not in (1, -1):
        raise KaguyaDemError(f"moving_direction must be +1 or -1, got {moving_direction!r}")
    base = math.tan(math.radians(emission_fore_deg)) + math.tan(math.radians(emission_aft_deg))
    if not (base > 0 and m_per_line > 0):
        raise KaguyaDemError("no stereo parallax: need m_per_line > 0 and a stereo base")
    return int(moving_direction) * float(m_per_line) / base


# --------------------------------------------------------------------------- a product
@dataclass(frozen=True)
class StereoGeometry:
    """A product's geometry: what its label says, and what follows from it.

    ``instrument`` is the camera whose samples ``m_per_sample`` describes; ``sources`` says
    for each input which keyword (or assumption) gave it.
    """

    altitude_m: float
    ground_speed_m_s: float
    line_interval_s: float | None  # None: not in the label, square pixels assumed
    moving_direction: int
    instrument: str = "TC1"
    sources: dict[str, str] = field(default_factory=dict, compare=False)

    @property
    def emission_deg(self) -> dict[str, float]:
        """Emission angle (deg) of each camera's view at the reference sphere."""
        return {cam: emission_deg(look, self.altitude_m) for cam, look in LOOK_DEG.items()}

    @property
    def forward(self) -> str:
        """The camera looking forward: TC1 at moving direction +1, TC2 at -1."""
        return "TC1" if self.moving_direction == 1 else "TC2"

    @property
    def m_per_sample(self) -> float:
        """Across-track metres per sample: the IFOV at the slant range of the view."""
        return TC_IFOV_RAD * slant_range_m(LOOK_DEG[self.instrument], self.altitude_m)

    @property
    def m_per_line(self) -> float:
        """Along-track metres per line: ground speed x line interval."""
        if self.line_interval_s is None:
            return self.m_per_sample
        return self.ground_speed_m_s * self.line_interval_s

    @property
    def height_m_per_px(self) -> float:
        """Signed metres of height per px of disparity (``h = height_m_per_px (d - d0)``)."""
        e = self.emission_deg
        aft = "TC2" if self.forward == "TC1" else "TC1"
        return stereo_height_m_per_px(
            self.m_per_line, e[self.forward], e[aft], self.moving_direction
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-friendly figures (for tags and the stages' info)."""
        return {
            "m_per_line": self.m_per_line,
            "m_per_sample": self.m_per_sample,
            "height_m_per_px": self.height_m_per_px,
            "emission_deg": self.emission_deg,
            "moving_direction": self.moving_direction,
            "altitude_m": self.altitude_m,
            "ground_speed_m_s": self.ground_speed_m_s,
            "line_interval_s": self.line_interval_s,
        }


def _positive(value: float | None) -> float | None:
    return float(value) if value is not None and np.isfinite(value) and value > 0 else None


def label_geometry(label: Any, moving_direction: int | None = None) -> StereoGeometry:
    """The :class:`StereoGeometry` of a product from its label.

    ``SPACECRAFT_ALTITUDE`` (km; missing: 100 km with a warning), ``SPACECRAFT_GROUND_SPEED``
    (km/s; missing: a circular orbit's, with a warning), ``CORRECTED_SAMPLING_INTERVAL`` (ms;
    missing: ``LINE_SAMPLING_INTERVAL``, else square pixels with a warning) and
    ``SATELLITE_MOVING_DIRECTION``: a label without +1 or -1 raises :class:`LabelError`
    naming the file, unless ``moving_direction`` is given (an explicit assumption, which then
    wins over the label).
    """
    path = getattr(label, "path", None)
    sources: dict[str, str] = {}
    alt_km = _positive(label.spacecraft_altitude_km)
    sources["altitude"] = "SPACECRAFT_ALTITUDE"
    if alt_km is None:
        log.warning("%s: no SPACECRAFT_ALTITUDE; assuming %.0f km", path, DEFAULT_ALTITUDE_KM)
        alt_km, sources["altitude"] = DEFAULT_ALTITUDE_KM, "assumed"
    speed = _positive(getattr(label, "spacecraft_ground_speed_km_s", None))
    sources["ground_speed"] = "SPACECRAFT_GROUND_SPEED"
    if speed is None:
        speed = circular_ground_speed_m_s(alt_km * 1000.0) / 1000.0
        log.warning("%s: no SPACECRAFT_GROUND_SPEED; a circular orbit's %.4f km/s", path, speed)
        sources["ground_speed"] = "circular orbit"
    interval_ms = _positive(getattr(label, "corrected_sampling_interval_ms", None))
    sources["line_interval"] = "CORRECTED_SAMPLING_INTERVAL"
    if interval_ms is None:
        extra = getattr(label, "extra", {}) or {}
        interval_ms = _positive(_float_or_none(extra.get("LINE_SAMPLING_INTERVAL")))
        sources["line_interval"] = "LINE_SAMPLING_INTERVAL"
    if interval_ms is None:
        log.warning("%s: no line interval; assuming square pixels along track", path)
        sources["line_interval"] = "square pixels assumed"
    if moving_direction is not None:
        direction = int(moving_direction)
        if direction not in (1, -1):
            raise KaguyaDemError(f"assumed moving direction must be +1 or -1, got {direction}")
        sources["moving_direction"] = "assumed"
    else:
        direction = label.satellite_moving_direction
        if direction not in (1, -1):
            raise LabelError(
                "no valid SATELLITE_MOVING_DIRECTION (+1 or -1): the sign of heights is unknown",
                path,
            )
        sources["moving_direction"] = "SATELLITE_MOVING_DIRECTION"
    instrument = str(getattr(label, "instrument_id", "TC1") or "TC1").upper()
    return StereoGeometry(
        altitude_m=alt_km * 1000.0,
        ground_speed_m_s=speed * 1000.0,
        line_interval_s=None if interval_ms is None else interval_ms / 1000.0,
        moving_direction=int(direction),
        instrument=instrument if instrument in LOOK_DEG else "TC1",
        sources=sources,
    )


def _float_or_none(value: Any) -> float | None:
    try:
        return None if value is None else float(value)
    except (TypeError, ValueError):
        return None


# --------------------------------------------------------------------------- heights, georef
def disparity_to_height(
    disparity_px: np.ndarray,
    label: Any,
    d0_px: float | None = None,
    *,
    moving_direction: int | None = None,
) -> tuple[np.ndarray, dict[str, Any]]:
    """Height (m) from TC1-geometry disparity, with the TC1 label's geometry.

    With a known ``d0_px`` (synthetic pairs) heights are absolute (relative to the datum of
    the generator). Without it (real pairs) the height is relative: the median disparity is
    taken as d0 and the best-fit plane is removed - absolute heights need camera models or
    LOLA control, which this workflow does not do. ``moving_direction``: an explicit
    assumption for a label without one (:func:`label_geometry`).

    Returns the height (m, NaN where the disparity is invalid) and an info dict (the
    :meth:`StereoGeometry.to_dict` figures, ``spacing_m`` = ``(m_per_line, m_per_sample)``,
    ``d0_px``, ``relative`` and, for relative DEMs, ``plane_removed``).
    """
    from .height import height_from_disparity, remove_plane

    geom = label_geometry(label, moving_direction)
    finite = np.isfinite(disparity_px)
    if not finite.any():
        raise KaguyaDemError("disparity map has no valid pixel", label.path)
    relative = d0_px is None or not np.isfinite(d0_px)
    d0 = float(np.median(disparity_px[finite])) if relative else float(d0_px)
    height = height_from_disparity(disparity_px, height_m_per_px=geom.height_m_per_px, d0_px=d0)
    info: dict[str, Any] = {
        **geom.to_dict(),
        "spacing_m": (geom.m_per_line, geom.m_per_sample),
        "d0_px": d0,
        "relative": relative,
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
