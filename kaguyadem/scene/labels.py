"""PDS3-like labels of synthetic TC products: ids, footprints, times, geometry keywords.

Real-style L2B0 product ids (``TC1W2B0_01_<rev><N|S><lat*10>E<lon*10>``), footprint
corners on a spherical Moon (the generator's ground frame, :func:`ground_latlon`: the track
runs south along the meridian ``m_per_line`` apart, each line a great circle across it with
samples east ``m_per_sample`` apart), start times from a nominal 100 km circular orbit
(period 7078 s from 2007-10-19) and the TC2 acquisition delay of the stereo pair, and the
:class:`~kaguyadem.io.pds.TCLabel` of each view with the scene's geometry (altitude, ground
speed, line interval, emission angle: :class:`~kaguyadem.dem.geometry.StereoGeometry`).
"""

from __future__ import annotations

import datetime as _dt
import math
from collections.abc import Mapping
from typing import Any

import numpy as np

from ..constants import MOON_RADIUS_M, TC_FULL_SWATH_SAMPLES
from ..dem.geometry import LOOK_DEG, StereoGeometry
from ..io.pds import DEFAULT_INVALID_VALUES, TCLabel

_EPOCH = _dt.datetime(2007, 10, 19, 0, 0, 0)  # start of the ~100 km circular orbit
_ORBIT_PERIOD_S = 7078.0

#: SCALING_FACTOR of real TC Level-2B0 products (DN to radiance, W/m^2/um/sr).
L2B0_SCALING_FACTOR = 0.013


def product_id(sensor: str, revolution: int, latitude: float, longitude: float) -> str:
    """Real-style L2B0 stereo product id, e.g. ``TC1W2B0_01_02936N034E0938``."""
    lat10 = int(round(abs(latitude) * 10))
    lon10 = int(round((longitude % 360.0) * 10)) % 3600
    ns = "N" if latitude >= 0 else "S"
    return f"{sensor}W2B0_01_{int(revolution):05d}{ns}{lat10:03d}E{lon10:04d}"


def ground_latlon(
    center_lat: float,
    center_lon: float,
    shape: tuple[int, int],
    m_per_line: float,
    m_per_sample: float,
    rows: np.ndarray,
    cols: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """(lat, lon) in degrees (lon 0..360 east) of the generator's ground frame.

    ``(rows, cols)`` in the pixel-corner units of a view's footprint at height 0 (the centre
    of pixel ``(i, j)`` is ``(i + 0.5, j + 0.5)``, the footprint's centre ``(H/2, W/2)`` is
    at ``(center_lat, center_lon)``). The track runs south along the meridian
    ``m_per_line`` metres per line; a line is the great circle across the track (the
    detector's fan of rays on a polar orbit) with samples ``m_per_sample`` metres apart
    along it, east positive. Spherical Moon of radius ``MOON_RADIUS_M``.
    """
    h, w = shape
    rows, cols = np.broadcast_arrays(np.asarray(rows, float), np.asarray(cols, float))
    phi0 = np.radians(center_lat) - (rows - h / 2.0) * m_per_line / MOON_RADIUS_M
    delta = (cols - w / 2.0) * m_per_sample / MOON_RADIUS_M
    lat = np.arcsin(np.sin(phi0) * np.cos(delta))
    dlon = np.arctan2(np.sin(delta) * np.cos(phi0), np.cos(delta) - np.sin(phi0) * np.sin(lat))
    return np.degrees(lat), (center_lon + np.degrees(dlon)) % 360.0


def footprint_corners(
    center_lat: float,
    center_lon: float,
    shape: tuple[int, int],
    m_per_line: float,
    m_per_sample: float,
) -> list[tuple[float, float]]:
    """(lat, lon) of the pixel corners (0,0), (0,W), (H,0), (H,W) = UL, UR, LL, LR (deg).

    Spherical Moon; the generator's ground frame (:func:`ground_latlon`): lines are great
    circles across a track that runs south along the meridian, samples east.
    """
    h, w = shape
    rows = np.array([0.0, 0.0, h, h])
    cols = np.array([0.0, w, 0.0, w])
    lat, lon = ground_latlon(center_lat, center_lon, shape, m_per_line, m_per_sample, rows, cols)
    return [(round(float(a), 6), round(float(b), 6)) for a, b in zip(lat, lon, strict=True)]


def _illumination_condition(incidence_deg: float, sun_azimuth_deg: float) -> str:
    if incidence_deg < 45.0:
        return "NOON"
    return "MORNING" if (sun_azimuth_deg % 360.0) < 180.0 else "EVENING"


def _start_time(revolution: int, latitude: float, extra_s: float = 0.0) -> str:
    t = _EPOCH + _dt.timedelta(
        seconds=revolution * _ORBIT_PERIOD_S + (90.0 - latitude) / 360.0 * _ORBIT_PERIOD_S + extra_s
    )
    return t.strftime("%Y-%m-%dT%H:%M:%S.") + f"{t.microsecond // 1000:03d}"


def pair_labels(
    p: Mapping[str, Any],
    images: Mapping[str, np.ndarray],
    phases_deg: Mapping[str, float],
    geometry: StereoGeometry,
    d0_total_px: float,
    offset_samples: float,
) -> dict[str, TCLabel]:
    """Labels of the TC1 and TC2 products of a synthetic pair (``{"TC1": ..., "TC2": ...}``).

    ``p`` holds the scene parameters (latitude, longitude, revolution, altitude_km,
    incidence_deg, sun_azimuth_deg, moving_direction); TC2's footprint centre is
    ``d0_total_px`` lines south and ``offset_samples`` samples east of TC1's, and it is
    acquired later by the ground travel time of that distance plus the stereo base (the
    ground arcs between each view's footprint and the sub-spacecraft point).
    """
    n_lines, n_samples = images["TC1"].shape
    shape = (n_lines, n_samples)
    md = int(p["moving_direction"])
    m_line, m_sample = geometry.m_per_line, geometry.m_per_sample
    lat_c, lon_c = p["latitude"], p["longitude"]
    lat2 = lat_c - math.degrees(d0_total_px * m_line / MOON_RADIUS_M)
    lon2 = (
        lon_c
        + math.degrees(offset_samples * m_sample / (MOON_RADIUS_M * math.cos(math.radians(lat2))))
    ) % 360
    emission = geometry.emission_deg
    base_m = MOON_RADIUS_M * sum(math.radians(emission[c] - LOOK_DEG[c]) for c in LOOK_DEG)
    dt2 = (d0_total_px * m_line + md * base_m) / geometry.ground_speed_m_s
    first_pixel = 1 + max(0, (TC_FULL_SWATH_SAMPLES - n_samples) // 2)
    labels = {}
    for name, lat, lon, extra_s in (("TC1", lat_c, lon_c, 0.0), ("TC2", lat2, lon2, dt2)):
        img = images[name]
        labels[name] = TCLabel(
            product_id=product_id(name, p["revolution"], lat, lon),
            instrument_id=name,
            lines=n_lines,
            line_samples=n_samples,
            # as real L2B0 products: stored DN x 0.013 = radiance (W/m^2/um/sr); every stage
            # works on the stored DN, so this only exercises the real scaling end to end
            scaling_factor=L2B0_SCALING_FACTOR,
            offset=0.0,
            invalid_values=DEFAULT_INVALID_VALUES,
            revolution_number=p["revolution"],
            swath_mode_id="NOMINAL",
            first_pixel_number=first_pixel,
            q_table_id=None,
            huffman_table_id=None,
            compression_type="N/A",
            data_compression_percent_mean=100.0,
            corners=footprint_corners(lat, lon, shape, m_line, m_sample),
            scene_center_latitude=round(lat, 6),
            scene_center_longitude=round(lon, 6),
            incidence_angle=round(p["incidence_deg"], 4),
            emission_angle=round(emission[name], 4),
            phase_angle=round(phases_deg[name], 4),
            solar_azimuth_angle=round(p["sun_azimuth_deg"], 4),
            spacecraft_altitude_km=round(p["altitude_km"], 6),
            spacecraft_ground_speed_km_s=round(geometry.ground_speed_m_s / 1000.0, 6),
            corrected_sampling_interval_ms=round(geometry.line_interval_s * 1000.0, 6),
            illumination_condition=_illumination_condition(
                p["incidence_deg"], p["sun_azimuth_deg"]
            ),
            corrected_start_time=_start_time(p["revolution"], lat_c, extra_s),
            scene_average_dn=round(float(img.mean()), 3),
            scene_stdev_dn=round(float(img.std()), 3),
            satellite_moving_direction=md,
        )
    return labels
