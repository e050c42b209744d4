"""Kaguya Terrain Camera constants used across the library."""

from __future__ import annotations

#: Look angle of each TC telescope from nadir, along track (degrees). TC1 and TC2 look
#: +15 deg and -15 deg; which one looks forward is given by SATELLITE_MOVING_DIRECTION.
TC_LOOK_ANGLE_DEG: float = 15.0

#: Instantaneous field of view of one TC detector (rad / pixel).
TC_IFOV_RAD: float = 9.66e-5

#: Number of detectors across track in full-swath mode.
TC_FULL_SWATH_SAMPLES: int = 4096

#: Mean radius of the Moon (m), IAU sphere.
MOON_RADIUS_M: float = 1_737_400.0

#: Raw A/D resolution of TC (bits).
TC_ADC_BITS: int = 10

#: Mean-DN boundaries of the DN bands used in the evaluation (paper, Tables III-IV).
DN_BANDS: tuple[float, ...] = (155.0, 388.0, 776.0)


def gsd_m(altitude_km: float) -> float:
    """Ground sample distance (m/pixel) at nadir for a spacecraft altitude in km."""
    return altitude_km * 1000.0 * TC_IFOV_RAD


def dn_band(mean_dn: float) -> str:
    """Name of the DN band (``"<155"``, ``"155-388"``, ``"388-776"``, ``">=776"``)."""
    lo, mid, hi = DN_BANDS
    if mean_dn < lo:
        return "<155"
    if mean_dn < mid:
        return "155-388"
    if mean_dn < hi:
        return "388-776"
    return ">=776"
