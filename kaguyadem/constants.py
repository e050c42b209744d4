"""Kaguya Terrain Camera constants used across the library."""

from __future__ import annotations

#: Nominal look angle of each TC telescope from nadir, along track (degrees): the labels'
#: "Slant angle: +/-15 [degree]". The geometry uses the kernels' angles below.
TC_LOOK_ANGLE_DEG: float = 15.0

#: Along-track look angles (deg) of the TC1 and TC2 boresights from the spacecraft's +Z
#: (nadir): TC1 toward +X, TC2 toward -X. The boresight vectors of the TC instrument kernel
#: SEL_TC_V01.TI rotated into SELENE_M_SPACECRAFT by the frames kernel SEL_V01.TF
#: (``tests/test_spice_geometry.py`` recomputes them with SPICE). The spacecraft flies
#: toward +X at SATELLITE_MOVING_DIRECTION = +1, so TC1 then looks forward; at -1, TC2.
TC1_LOOK_DEG: float = 14.878
TC2_LOOK_DEG: float = 15.088

#: Instantaneous field of view of one TC detector (rad / pixel).
TC_IFOV_RAD: float = 9.66e-5

#: Number of detectors across track in full-swath mode.
TC_FULL_SWATH_SAMPLES: int = 4096

#: Mean radius of the Moon (m), IAU sphere.
MOON_RADIUS_M: float = 1_737_400.0

#: Gravitational parameter of the Moon (m^3 / s^2).
MOON_GM_M3_S2: float = 4.9028e12

#: Raw A/D resolution of TC (bits).
TC_ADC_BITS: int = 10

#: Mean-DN boundaries of the DN bands used in the evaluation (paper, Tables III-IV).
DN_BANDS: tuple[float, ...] = (155.0, 388.0, 776.0)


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
