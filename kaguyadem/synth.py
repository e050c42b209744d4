"""Synthetic Kaguya Terrain Camera stereo scenes: the embedded default dataset.

No real TC data can be downloaded, so the default dataset is generated here, realistic
enough that onboard JPEG noise hurts the disparity as it does on real images:

* **terrain** (:mod:`kaguyadem.terrain`): fractal relief plus an equilibrium crater
  population with Fassett & Thomson (2014) fresh profiles, Stopar et al. (2017) d/D and a
  spread of degradation states; ``"mare"`` (smooth) or ``"highland"`` (rough);
* **photometry**: Lunar-Lambert reflectance (McEwen 1991) from the local surface normal,
  the sun (incidence, azimuth) and each camera's look direction, a mild low-frequency
  albedo field, cast shadows (horizon test along the sun azimuth on a rotated grid) and a
  faint secondary illumination inside shadows;
* **geometry**: two push-broom views along the line direction (TC1 and TC2 looking 15 deg
  fore/aft, which one looks forward set by ``moving_direction`` = the labels'
  SATELLITE_MOVING_DIRECTION). Each image line is a camera position ``c = y + a``; the
  ground row ``X`` seen at ``c`` solves ``X + sigma * k * h(X) = c`` (``k = tan15 / GSD``,
  ``sigma = +1`` for the view looking toward +y), inverted per column after a running
  maximum (occlusion: the first surface hit). Radiance is integrated over the pixel
  footprint (3 sub-lines, box average) and blurred by a 0.5 px Gaussian PSF;
* **sensor**: shot noise (Poisson electrons), read noise, 10-bit A/D, DN = counts *
  :data:`DN_PER_COUNT` (L2B0-like 16-bit DN), the exposure set to hit a target mean DN.

The truth disparity is in TC1 geometry, ``left[y, x] ~= right[y - d, x - offset_samples]``
(left = TC1), ``d = d0_px + moving_direction * 2 tan15 / GSD * h`` with ``d0_px`` including
any ``offset_lines``; NaN where the TC2 line falls outside the image or the point is hidden
from TC2. The truth DEM (m) is resampled into TC1 geometry as well.

Frame: image line (axis 0, +y) points along the direction of motion, which in these scenes
is southward (line 0 is the northern edge); samples (axis 1, +x) point east.
"""

from __future__ import annotations

import datetime as _dt
import math
import os
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from . import atomic, terrain
from .constants import MOON_RADIUS_M, TC_ADC_BITS, TC_FULL_SWATH_SAMPLES, TC_LOOK_ANGLE_DEG, gsd_m
from .errors import KaguyaDemError
from .pds import DEFAULT_INVALID_VALUES, TCLabel

#: Default spacecraft altitude (km): the one that makes the nadir GSD exactly 10 m.
DEFAULT_ALTITUDE_KM: float = 10.0 / 9.66e-5 / 1000.0

#: L2B0-like DN per raw 10-bit count (1023 counts -> 4092 DN).
DN_PER_COUNT: float = 4.0
#: Electrons per raw count (full well ~30.7 ke- at 1023 counts).
GAIN_E_PER_COUNT: float = 30.0
#: Read noise (electrons RMS).
READ_NOISE_E: float = 20.0
#: Sub-lines per image line for the footprint integration along track.
SUPERSAMPLE: int = 3
#: Gaussian PSF sigma (px).
PSF_SIGMA_PX: float = 0.5
#: Secondary (terrain-scattered) illumination in shadows, relative to a flat sunlit surface.
AMBIENT_FRACTION: float = 0.02
#: Default constant disparity offset (px).
DEFAULT_D0_PX: float = 97.0

_SCENE_TYPES = ("mare", "highland")
_TYPE_DEFAULTS = {
    # relief_m: RMS height difference of the fractal relief at a 1 km baseline
    "mare": {"relief_m": 6.0, "hurst": 0.85, "crater_density": 1.0},
    "highland": {"relief_m": 45.0, "hurst": 0.90, "crater_density": 1.0},
}
_PARAM_KEYS = (
    "scene_type",
    "incidence_deg",
    "sun_azimuth_deg",
    "target_mean_dn",
    "relief_m",
    "hurst",
    "crater_density",
    "crater_d_min_px",
    "crater_d_max_px",
    "albedo_variation",
    "d0_px",
    "moving_direction",
    "offset_lines",
    "offset_samples",
    "latitude",
    "longitude",
    "revolution",
    "altitude_km",
)
_EPOCH = _dt.datetime(2007, 10, 19, 0, 0, 0)  # start of the ~100 km circular orbit
_ORBIT_PERIOD_S = 7078.0
_GM_MOON = 4.9028e12


@dataclass
class SyntheticPair:
    """A synthetic TC1/TC2 stereo pair with its truth, all arrays in TC1 geometry.

    ``tc1_dn``/``tc2_dn`` are float32 DN (H, W); ``disparity_px`` (float32, NaN where TC2
    does not see the point) follows ``left[y, x] ~= right[y - d, x - offset_samples]``;
    ``dem_m`` (float32) is the height (m) of the ground seen by TC1 pixel ``(y, x)``.
    ``d0_px`` is the disparity of zero height (the ``d0_px`` parameter plus
    ``offset_lines``), so ``d = d0_px + moving_direction * 2 tan15 / gsd_m * dem_m``.
    ``params`` holds every scene parameter (given or drawn) and derived quantities (JSON
    friendly, deterministic); ``timings_s`` the wall time of each generation stage.
    """

    tc1_dn: np.ndarray
    tc2_dn: np.ndarray
    disparity_px: np.ndarray
    dem_m: np.ndarray
    tc1_label: TCLabel
    tc2_label: TCLabel
    gsd_m: float
    d0_px: float
    offset_lines: float = 0.0
    offset_samples: float = 0.0
    pair_id: str = ""
    params: dict[str, Any] = field(default_factory=dict)
    timings_s: dict[str, float] = field(default_factory=dict, compare=False)


# --------------------------------------------------------------------------- photometry
def lunar_lambert_l(phase_deg: np.ndarray | float) -> np.ndarray:
    """McEwen (1991) limb-darkening weight ``L(alpha) = 1 - 0.019a + 2.42e-4a^2 - 1.46e-6a^3``."""
    a = np.asarray(phase_deg, dtype=np.float64)
    return 1.0 - 0.019 * a + 2.42e-4 * a**2 - 1.46e-6 * a**3


def lunar_lambert(mu0: np.ndarray | float, mu: np.ndarray | float, phase_deg: float) -> np.ndarray:
    """Lunar-Lambert reflectance ``2 L mu0 / (mu0 + mu) + (1 - L) mu0`` (0 where ``mu0 <= 0``).

    ``mu0``/``mu`` are the cosines of the local incidence and emission angles; ``mu`` is
    floored at 1e-3 (surfaces facing away from the camera are hidden anyway).
    """
    big_l = float(lunar_lambert_l(phase_deg))
    mu0 = np.maximum(np.asarray(mu0, dtype=np.float32), 0.0)
    mu = np.maximum(np.asarray(mu, dtype=np.float32), 1e-3)
    return (2.0 * big_l) * mu0 / (mu0 + mu) + (1.0 - big_l) * mu0


def sun_vector(incidence_deg: float, sun_azimuth_deg: float) -> np.ndarray:
    """Unit vector toward the sun in the (line = south, sample = east, up) frame.

    ``sun_azimuth_deg`` is the direction of the sun measured clockwise from north.
    """
    i, az = math.radians(incidence_deg), math.radians(sun_azimuth_deg)
    return np.array([-math.sin(i) * math.cos(az), math.sin(i) * math.sin(az), math.cos(i)])


def view_vector(look_sign: int, look_angle_deg: float = TC_LOOK_ANGLE_DEG) -> np.ndarray:
    """Unit vector from the ground toward a camera looking toward ``look_sign * (+line)``."""
    e = math.radians(look_angle_deg)
    return np.array([-look_sign * math.sin(e), 0.0, math.cos(e)])


def phase_angle_deg(sun: np.ndarray, view: np.ndarray) -> float:
    """Angle (deg) between the sun and view directions (the phase angle)."""
    return math.degrees(math.acos(float(np.clip(np.dot(sun, view), -1.0, 1.0))))


def surface_normals(height_m: np.ndarray, gsd_m: float) -> tuple[np.ndarray, ...]:
    """Unit surface normals ``(n_line, n_sample, n_up)`` (float32) by central differences."""
    gy, gx = np.gradient(np.asarray(height_m, dtype=np.float32), np.float32(gsd_m))
    inv = 1.0 / np.sqrt(1.0 + gy * gy + gx * gx)
    return (-gy * inv, -gx * inv, inv)


def cast_shadow_fraction(
    height_m: np.ndarray,
    gsd_m: float,
    incidence_deg: float,
    sun_azimuth_deg: float,
    strip: int = 512,
) -> np.ndarray:
    """Fraction of the sun disc visible (0 = in a cast shadow, 1 = lit), float32.

    The grid is resampled onto a raster rotated so that the light travels along its rows
    (``u``); a point is shadowed when ``max_{u' < u} (h(u') + u' GSD tan e) > h(u) + u GSD
    tan e`` (``e`` = sun elevation), evaluated with a running maximum and mapped back with
    bilinear interpolation (about one pixel of soft edge). Terrain outside the grid casts
    no shadow.
    """
    elev = math.radians(90.0 - incidence_deg)
    ny, nx = height_m.shape
    if elev >= math.radians(89.9):
        return np.ones((ny, nx), np.float32)
    tan_e = math.tan(elev)
    az = math.radians(sun_azimuth_deg)
    eu = (math.cos(az), -math.sin(az))  # light propagation (line, sample)
    ev = (math.sin(az), math.cos(az))
    cy = np.array([0, 0, ny - 1, ny - 1], float)
    cx = np.array([0, nx - 1, 0, nx - 1], float)
    u_c, v_c = cy * eu[0] + cx * eu[1], cy * ev[0] + cx * ev[1]
    u0, v0 = math.floor(u_c.min()) - 1, math.floor(v_c.min()) - 1
    nu, nv = math.ceil(u_c.max()) - u0 + 2, math.ceil(v_c.max()) - v0 + 2
    src = np.ascontiguousarray(height_m, dtype=np.float32)
    low = np.float32(-1e7)
    u = (u0 + np.arange(nu, dtype=np.float64))[:, None]
    ramp = u * (gsd_m * tan_e)
    depth = np.empty((nu, nv), np.float32)
    for vs in range(0, nv, strip):
        v = (v0 + np.arange(vs, min(nv, vs + strip), dtype=np.float64))[None, :]
        map_y = (u * eu[0] + v * ev[0]).astype(np.float32)
        map_x = (u * eu[1] + v * ev[1]).astype(np.float32)
        hs = cv2.remap(
            src,
            map_x,
            map_y,
            cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_CONSTANT,
            borderValue=float(low),
        )
        outside = hs < low / 2
        a = hs + ramp
        d = np.maximum.accumulate(a, axis=0) - a
        d[outside] = 0.0
        depth[:, vs : vs + v.shape[1]] = d
    yy = np.arange(ny, dtype=np.float64)[:, None]
    xx = np.arange(nx, dtype=np.float64)[None, :]
    map_u = (yy * eu[0] + xx * eu[1] - u0).astype(np.float32)
    map_v = (yy * ev[0] + xx * ev[1] - v0).astype(np.float32)
    back = cv2.remap(depth, map_v, map_u, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return np.clip(1.0 - back / np.float32(gsd_m * tan_e), 0.0, 1.0).astype(np.float32)


# --------------------------------------------------------------------------- geometry
def first_hit_rows(surface_rows: np.ndarray, query_rows: np.ndarray, block: int = 64) -> np.ndarray:
    """Per column, the first fractional row where ``surface_rows`` reaches each query value.

    ``surface_rows`` (Ny, Nx) is ``g(X) = X + k h(X)`` along each column (nearly increasing);
    a running maximum makes it monotone (occluded stretches become plateaus, skipped: the
    first surface hit wins; the running maximum is kept in float32, ~5e-4 rows at 4000
    rows). ``query_rows`` (nq,) must be ascending. Returns (nq, Nx) float64 fractional rows,
    linear between grid rows, clamped to ``[0, Ny - 1]``.
    """
    g = np.maximum.accumulate(np.asarray(surface_rows, dtype=np.float32), axis=0)
    q = np.asarray(query_rows, dtype=np.float64)
    ny, nx = g.shape
    out = np.empty((q.size, nx), np.float64)
    for j0 in range(0, nx, block):
        sub = np.ascontiguousarray(g[:, j0 : j0 + block].T, dtype=np.float64)  # (nb, ny)
        nb = sub.shape[0]
        big = max(float(sub.max()), float(q.max())) - min(float(sub.min()), float(q.min())) + 10.0
        off = np.arange(nb, dtype=np.float64)[:, None] * big
        idx = np.searchsorted((sub + off).ravel(), (q[None, :] + off).ravel(), side="left")
        idx = idx.reshape(nb, q.size) - np.arange(nb)[:, None] * ny
        idx = np.clip(idx, 1, ny - 1)
        f_lo = np.take_along_axis(sub, idx - 1, axis=1)
        f_hi = np.take_along_axis(sub, idx, axis=1)
        frac = np.clip((q[None, :] - f_lo) / np.maximum(f_hi - f_lo, 1e-12), 0.0, 1.0)
        out[:, j0 : j0 + nb] = (idx - 1 + frac).T
    return out


def ground_rows_seen(
    height_m: np.ndarray, k_px_per_m: float, look_sign: int, camera_rows: np.ndarray
) -> np.ndarray:
    """Ground row seen from each camera position, per column (occlusion-aware).

    A view looking toward ``look_sign * (+row)`` at camera position ``c`` (in ground rows)
    sees the first surface point on its ray, where ``X + look_sign * k * h(X) = c``.
    ``camera_rows`` must be ascending; returns (len(camera_rows), Nx) float64 rows.
    """
    ny = height_m.shape[0]
    rows = np.arange(ny, dtype=np.float32)[:, None]
    g = rows + np.float32(look_sign * k_px_per_m) * height_m.astype(np.float32)
    c = np.asarray(camera_rows, dtype=np.float64)
    if look_sign > 0:
        return first_hit_rows(g, c)
    # the ray travels toward -row: flip so that it travels toward +row
    m = first_hit_rows(-g[::-1], -c[::-1])
    return (ny - 1 - m)[::-1]


def _sample_rows(field_: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``field_`` along axis 0 at fractional ``rows`` (n, len(cols))."""
    i0 = np.clip(np.floor(rows).astype(np.int64), 0, field_.shape[0] - 2)
    f = (rows - i0).astype(np.float32)
    a = field_[i0, cols[None, :]]
    b = field_[i0 + 1, cols[None, :]]
    return a + (b - a) * f


def _hidden_from(
    height_m: np.ndarray, k_px_per_m: float, look_sign: int, rows: np.ndarray, cols: np.ndarray
) -> np.ndarray:
    """True where ground rows ``rows`` (per column ``cols``) are hidden from a view.

    A point is hidden when an earlier point along the view's ray direction has a larger
    (``look_sign`` > 0) or smaller (< 0) camera row ``X + sign k h(X)``.
    """
    ny = height_m.shape[0]
    g = np.arange(ny, dtype=np.float32)[:, None] + np.float32(look_sign * k_px_per_m) * height_m[
        :, cols
    ].astype(np.float32)
    if look_sign > 0:
        ext = np.maximum.accumulate(g, axis=0)
    else:
        ext = np.minimum.accumulate(g[::-1], axis=0)[::-1]
    gap = np.abs(ext - g)
    if not np.any(gap > 1e-3):
        return np.zeros(rows.shape, bool)
    local = np.arange(len(cols))
    i0 = np.clip(np.floor(rows).astype(np.int64), 0, ny - 2)
    # hidden if either neighbouring grid row is hidden (conservative)
    return (gap[i0, local[None, :]] > 1e-3) | (gap[i0 + 1, local[None, :]] > 1e-3)


def _render_view(
    reflectance: np.ndarray,
    height_m: np.ndarray,
    k_px_per_m: float,
    look_sign: int,
    start_row: float,
    n_lines: int,
    pad: int,
    chunk: int = 256,
) -> tuple[np.ndarray, np.ndarray]:
    """Noise-free radiance of a push-broom view on the ground columns, and TC rows seen.

    Line ``y`` (``-pad <= y < n_lines + pad``) has camera row ``c = y + start_row``; the
    footprint is integrated with :data:`SUPERSAMPLE` sub-lines (box average). Returns the
    radiance ``(n_lines + 2 pad, Nx)`` (float32) and the ground rows seen at the integer lines
    ``0..n_lines-1`` (float64, (n_lines, Nx)).
    """
    nx = height_m.shape[1]
    lines = np.arange(-pad - 1, n_lines + pad + 1, dtype=np.float64)
    rows_int = ground_rows_seen(height_m, k_px_per_m, look_sign, lines + start_row)
    n_out = n_lines + 2 * pad
    sub = (np.arange(SUPERSAMPLE) + 0.5) / SUPERSAMPLE - 0.5  # sub-line offsets in a line
    radiance = np.empty((n_out, nx), np.float32)
    src = np.ascontiguousarray(reflectance, dtype=np.float32)
    cols = np.arange(nx, dtype=np.float32)
    for y0 in range(0, n_out, chunk):
        y1 = min(n_out, y0 + chunk)
        t = (np.arange(y0, y1)[:, None] + 1 + sub[None, :]).ravel()  # index into rows_int
        i0 = np.floor(t).astype(np.int64)
        f = (t - i0)[:, None]
        rows = rows_int[i0] + (rows_int[i0 + 1] - rows_int[i0]) * f
        map_y = rows.astype(np.float32)
        map_x = np.broadcast_to(cols, map_y.shape).copy()
        val = cv2.remap(src, map_x, map_y, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REPLICATE)
        radiance[y0:y1] = np.maximum(val, 0.0).reshape(y1 - y0, SUPERSAMPLE, nx).mean(axis=1)
    return radiance, rows_int[pad + 1 : pad + 1 + n_lines]


# --------------------------------------------------------------------------- sensor
def expose(radiance: np.ndarray, target_mean_dn: float, n_iter: int = 6) -> float:
    """Counts per radiance unit so that the mean of the (saturating) image is the target DN."""
    target = float(target_mean_dn) / DN_PER_COUNT
    full = float(2**TC_ADC_BITS - 1)
    mean_r = float(np.mean(radiance, dtype=np.float64))
    if mean_r <= 0:
        raise KaguyaDemError("rendered scene is black (no lit pixel)")
    scale = target / mean_r
    sample = radiance[:: max(1, radiance.shape[0] // 512), :: max(1, radiance.shape[1] // 512)]
    for _ in range(n_iter):
        got = float(np.mean(np.minimum(sample * scale, full), dtype=np.float64))
        if got <= 0 or abs(got - target) < 1e-4 * target:
            break
        scale *= target / got
    return scale


def sensor_dn(
    rng: np.random.Generator, radiance: np.ndarray, counts_per_unit: float
) -> tuple[np.ndarray, float]:
    """Shot + read noise, 10-bit quantisation and scaling to DN (float32).

    Returns the DN image and the fraction of saturated pixels.
    """
    full = 2**TC_ADC_BITS - 1
    electrons = np.asarray(radiance, dtype=np.float64) * (counts_per_unit * GAIN_E_PER_COUNT)
    noisy = rng.poisson(np.maximum(electrons, 0.0)).astype(np.float32)
    noisy += rng.standard_normal(noisy.shape, dtype=np.float32) * np.float32(READ_NOISE_E)
    counts = np.clip(np.rint(noisy / np.float32(GAIN_E_PER_COUNT)), 0, full)
    saturated = float(np.mean(counts >= full))
    return (counts * np.float32(DN_PER_COUNT)).astype(np.float32), saturated


# --------------------------------------------------------------------------- labels
def product_id(sensor: str, revolution: int, latitude: float, longitude: float) -> str:
    """Real-style L2B0 stereo product id, e.g. ``TC1W2B0_01_02936N034E0938``."""
    lat10 = int(round(abs(latitude) * 10))
    lon10 = int(round((longitude % 360.0) * 10)) % 3600
    ns = "N" if latitude >= 0 else "S"
    return f"{sensor}W2B0_01_{int(revolution):05d}{ns}{lat10:03d}E{lon10:04d}"


def footprint_corners(
    center_lat: float, center_lon: float, shape: tuple[int, int], gsd_m: float
) -> list[tuple[float, float]]:
    """(lat, lon) of the pixel corners (0,0), (0,W), (H,0), (H,W) = UL, UR, LL, LR (deg).

    Spherical Moon; lines run south along the meridian, samples east.
    """
    h, w = shape
    out = []
    for row, col in ((0.0, 0.0), (0.0, w), (h, 0.0), (h, w)):
        lat = center_lat - math.degrees((row - h / 2.0) * gsd_m / MOON_RADIUS_M)
        dlon = math.degrees((col - w / 2.0) * gsd_m / (MOON_RADIUS_M * math.cos(math.radians(lat))))
        out.append((round(lat, 6), round((center_lon + dlon) % 360.0, 6)))
    return out


def _illumination_condition(incidence_deg: float, sun_azimuth_deg: float) -> str:
    if incidence_deg < 45.0:
        return "NOON"
    return "MORNING" if (sun_azimuth_deg % 360.0) < 180.0 else "EVENING"


def _start_time(revolution: int, latitude: float, extra_s: float = 0.0) -> str:
    t = _EPOCH + _dt.timedelta(
        seconds=revolution * _ORBIT_PERIOD_S + (90.0 - latitude) / 360.0 * _ORBIT_PERIOD_S + extra_s
    )
    return t.strftime("%Y-%m-%dT%H:%M:%S.") + f"{t.microsecond // 1000:03d}"


# --------------------------------------------------------------------------- parameters
def _resolve_params(seed: int, shape: tuple[int, int], scene: Mapping[str, Any]) -> dict:
    unknown = sorted(set(scene) - set(_PARAM_KEYS))
    if unknown:
        raise KaguyaDemError(
            f"unknown synthetic scene parameter(s) {', '.join(unknown)}; known: "
            + ", ".join(_PARAM_KEYS)
        )
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 1]))
    draws = {  # always drawn, in this order, so that given values do not shift the others
        "scene_type": _SCENE_TYPES[int(rng.integers(2))],
        "incidence_deg": float(rng.uniform(30.0, 85.0)),
        "sun_azimuth_deg": float(rng.uniform(0.0, 360.0)),
        "target_mean_dn": float(math.exp(rng.uniform(math.log(150.0), math.log(3000.0)))),
        "relief_factor": float(math.exp(rng.uniform(math.log(0.6), math.log(1.6)))),
        "latitude": float(rng.uniform(-70.0, 70.0)),
        "longitude": float(rng.uniform(0.0, 360.0)),
        "revolution": int(rng.integers(500, 8000)),
    }
    p: dict[str, Any] = {}
    p["scene_type"] = str(scene.get("scene_type", draws["scene_type"]))
    if p["scene_type"] not in _SCENE_TYPES:
        raise KaguyaDemError(f"scene_type must be one of {_SCENE_TYPES}, got {p['scene_type']!r}")
    typ = _TYPE_DEFAULTS[p["scene_type"]]
    p["incidence_deg"] = float(scene.get("incidence_deg", draws["incidence_deg"]))
    p["sun_azimuth_deg"] = float(scene.get("sun_azimuth_deg", draws["sun_azimuth_deg"])) % 360.0
    p["target_mean_dn"] = float(scene.get("target_mean_dn", draws["target_mean_dn"]))
    p["relief_m"] = float(scene.get("relief_m", typ["relief_m"] * draws["relief_factor"]))
    p["hurst"] = float(scene.get("hurst", typ["hurst"]))
    p["crater_density"] = float(scene.get("crater_density", typ["crater_density"]))
    p["crater_d_min_px"] = float(scene.get("crater_d_min_px", 2.5))
    p["crater_d_max_px"] = float(scene.get("crater_d_max_px", min(shape) / 3.0))
    p["albedo_variation"] = float(scene.get("albedo_variation", 0.03))
    p["d0_px"] = float(scene.get("d0_px", DEFAULT_D0_PX))
    p["moving_direction"] = int(scene.get("moving_direction", 1))
    p["offset_lines"] = float(scene.get("offset_lines", 0.0))
    p["offset_samples"] = float(scene.get("offset_samples", 0.0))
    p["latitude"] = float(scene.get("latitude", draws["latitude"]))
    p["longitude"] = float(scene.get("longitude", draws["longitude"])) % 360.0
    p["revolution"] = int(scene.get("revolution", draws["revolution"]))
    p["altitude_km"] = float(scene.get("altitude_km", DEFAULT_ALTITUDE_KM))
    if p["moving_direction"] not in (1, -1):
        raise KaguyaDemError(f"moving_direction must be +1 or -1, got {p['moving_direction']}")
    if not 0.0 <= p["incidence_deg"] < 89.0:
        raise KaguyaDemError(f"incidence_deg must be in [0, 89), got {p['incidence_deg']}")
    if not p["target_mean_dn"] > 0:
        raise KaguyaDemError(f"target_mean_dn must be positive, got {p['target_mean_dn']}")
    if not -90.0 < p["latitude"] < 90.0:
        raise KaguyaDemError(f"latitude must be inside (-90, 90), got {p['latitude']}")
    if not 0 <= p["revolution"] <= 99999:
        raise KaguyaDemError(f"revolution must have at most 5 digits, got {p['revolution']}")
    return p


# --------------------------------------------------------------------------- the pair
def make_pair(seed: int, shape: tuple[int, int] = (512, 512), **scene: Any) -> SyntheticPair:
    """Generate a synthetic TC1/TC2 stereo pair (deterministic from ``seed``).

    ``scene`` keywords (defaults drawn from the seed where not given): ``scene_type``
    ("mare"/"highland"), ``incidence_deg`` (30-85), ``sun_azimuth_deg`` (clockwise from
    north, 0-360), ``target_mean_dn`` (log-uniform 150-3000), ``relief_m`` (RMS height
    difference of the fractal relief at 1 km; mare ~6 m, highland ~45 m), ``hurst``,
    ``crater_density`` (factor on the equilibrium SFD), ``crater_d_min_px`` (2.5),
    ``crater_d_max_px`` (a third of the smaller side), ``albedo_variation`` (0.03),
    ``d0_px`` (97.0), ``moving_direction`` (+1: TC1 looks forward), ``offset_lines`` and
    ``offset_samples`` (whole-scene TC2 offsets of an unrectified pair, 0), ``latitude``,
    ``longitude`` (scene centre, deg), ``revolution`` and ``altitude_km`` (103.52: GSD 10 m).
    """
    from tqdm.auto import tqdm

    shape = (int(shape[0]), int(shape[1]))
    n_lines, n_samples = shape
    if n_lines < 16 or n_samples < 16:
        raise KaguyaDemError(f"synthetic scenes need at least 16 x 16 pixels, got {shape}")
    p = _resolve_params(seed, shape, scene)
    gsd = gsd_m(p["altitude_km"])
    tan_look = math.tan(math.radians(TC_LOOK_ANGLE_DEG))
    k = tan_look / gsd  # image rows per metre of height, per view
    md = p["moving_direction"]
    sign1, sign2 = md, -md  # look_sign of TC1 / TC2 (+1 = looks toward +line = forward)
    d0_total = p["d0_px"] + p["offset_lines"]
    dx = p["offset_samples"]
    pad = 3  # extra lines for the PSF
    mx = int(math.ceil(abs(dx))) + 6
    nx = n_samples + 2 * mx

    ss = np.random.SeedSequence([int(seed), 2])
    seeds = ss.spawn(5)  # fractal, craters, albedo, noise TC1, noise TC2
    d_max_m = p["crater_d_max_px"] * gsd
    scene_m = max(n_lines + abs(d0_total), n_samples) * gsd
    est_h = 3.0 * p["relief_m"] * (scene_m / 1000.0) ** p["hurst"] + 0.3 * d_max_m
    margin = int(math.ceil(k * est_h)) + pad + 8
    big = n_lines * n_samples >= 1_000_000
    bar = tqdm(total=6, desc=f"synth seed {seed}", disable=not big, leave=False)
    timings: dict[str, float] = {}
    clock = [time.perf_counter()]

    def stage(name: str) -> None:
        now = time.perf_counter()
        timings[name] = round(now - clock[0], 3)
        clock[0] = now
        bar.update(1)

    for _attempt in range(4):
        ny = n_lines + int(math.ceil(abs(d0_total))) + 2 * margin
        rng_f = np.random.default_rng(seeds[0])
        rng_c = np.random.default_rng(seeds[1])
        height = terrain.fractal_relief(rng_f, (ny, nx), gsd, p["relief_m"], p["hurst"])
        craters = terrain.crater_population(
            rng_c, (ny, nx), gsd, p["crater_d_min_px"], p["crater_d_max_px"], p["crater_density"]
        )
        terrain.stamp_craters(height, craters, gsd)
        height -= np.float32(np.median(height))
        need = int(math.ceil(k * float(np.abs(height).max()))) + pad + 4
        if need <= margin:
            break
        margin = need + 8
    else:  # pragma: no cover - the margin grows with the measured relief
        raise KaguyaDemError("could not size the synthetic DEM margin")
    stage("terrain")

    start1 = margin + max(0.0, -d0_total)
    start2 = start1 + d0_total

    # --- photometry on the DEM grid
    sun = sun_vector(p["incidence_deg"], p["sun_azimuth_deg"])
    albedo = 1.0 + np.float32(p["albedo_variation"]) * terrain.smooth_random_field(
        np.random.default_rng(seeds[2]), (ny, nx), max(32.0, min(ny, nx) / 6.0)
    )
    n_line, n_sample, n_up = surface_normals(height, gsd)
    mu0 = n_line * sun[0] + n_sample * sun[1] + n_up * sun[2]
    lit = cast_shadow_fraction(height, gsd, p["incidence_deg"], p["sun_azimuth_deg"])
    stage("photometry")

    views = {}
    for name, look in (("TC1", sign1), ("TC2", sign2)):
        view = view_vector(look)
        phase = phase_angle_deg(sun, view)
        mu = n_line * view[0] + n_up * view[2]
        flat = float(lunar_lambert(math.cos(math.radians(p["incidence_deg"])), view[2], phase))
        refl = albedo * (lunar_lambert(mu0, mu, phase) * lit + np.float32(AMBIENT_FRACTION * flat))
        start = start1 if name == "TC1" else start2
        radiance, rows_seen = _render_view(refl, height, k, look, start, n_lines, pad)
        radiance = cv2.GaussianBlur(radiance, (0, 0), PSF_SIGMA_PX, borderType=cv2.BORDER_REFLECT)
        if name == "TC1":
            img = radiance[pad : pad + n_lines, mx : mx + n_samples]
        elif dx == 0.0:
            img = radiance[pad : pad + n_lines, mx : mx + n_samples]
        else:  # TC2 column x' sees ground column x' + dx
            map_x = np.broadcast_to(
                np.arange(n_samples, dtype=np.float32) + np.float32(mx + dx), shape
            ).copy()
            map_y = np.broadcast_to(
                np.arange(pad, pad + n_lines, dtype=np.float32)[:, None], shape
            ).copy()
            img = cv2.remap(radiance, map_x, map_y, cv2.INTER_CUBIC, borderMode=cv2.BORDER_REFLECT)
            img = np.maximum(img, 0.0)
        views[name] = {"radiance": np.ascontiguousarray(img), "rows": rows_seen, "phase": phase}
        stage(f"render_{name}")
    del n_line, n_sample, n_up, mu0, lit, albedo

    # --- truth in TC1 geometry
    cols = np.arange(mx, mx + n_samples)
    rows1 = views["TC1"]["rows"][:, mx : mx + n_samples]
    dem = _sample_rows(height, rows1, cols)
    # camera row of TC2 for the ground point X seen by TC1: X + sign2 k h(X) (h linear in X)
    y2 = rows1 + sign2 * k * dem.astype(np.float64) - start2
    y1 = np.arange(n_lines, dtype=np.float64)[:, None]
    disparity = (y1 - y2).astype(np.float32)
    hidden2 = _hidden_from(height, k, sign2, rows1, cols)
    valid = ~hidden2 & (y2 >= 0.0) & (y2 <= n_lines - 1)
    disparity[~valid] = np.nan
    stage("truth")

    # --- sensor
    scale = expose(views["TC1"]["radiance"], p["target_mean_dn"])
    tc1, sat1 = sensor_dn(np.random.default_rng(seeds[3]), views["TC1"]["radiance"], scale)
    tc2, sat2 = sensor_dn(np.random.default_rng(seeds[4]), views["TC2"]["radiance"], scale)
    stage("sensor")
    bar.close()

    # --- labels
    lat_c, lon_c = p["latitude"], p["longitude"]
    dlat2 = -math.degrees(d0_total * gsd / MOON_RADIUS_M)
    lat2 = lat_c + dlat2
    lon2 = (lon_c + math.degrees(dx * gsd / (MOON_RADIUS_M * math.cos(math.radians(lat2))))) % 360
    alt_m = p["altitude_km"] * 1000.0
    v_ground = (
        math.sqrt(_GM_MOON / (MOON_RADIUS_M + alt_m)) * MOON_RADIUS_M / (MOON_RADIUS_M + alt_m)
    )
    dt2 = (d0_total * gsd + md * 2.0 * alt_m * tan_look) / v_ground
    first_pixel = 1 + max(0, (TC_FULL_SWATH_SAMPLES - n_samples) // 2)
    labels = {}
    for name, img, lat, lon, extra_s in (
        ("TC1", tc1, lat_c, lon_c, 0.0),
        ("TC2", tc2, lat2, lon2, dt2),
    ):
        labels[name] = TCLabel(
            product_id=product_id(name, p["revolution"], lat, lon),
            instrument_id=name,
            lines=n_lines,
            line_samples=n_samples,
            scaling_factor=1.0,
            offset=0.0,
            invalid_values=DEFAULT_INVALID_VALUES,
            revolution_number=p["revolution"],
            swath_mode_id="NOMINAL",
            first_pixel_number=first_pixel,
            q_table_id=None,
            huffman_table_id=None,
            compression_type="N/A",
            data_compression_percent_mean=100.0,
            corners=footprint_corners(lat, lon, shape, gsd),
            scene_center_latitude=round(lat, 6),
            scene_center_longitude=round(lon, 6),
            incidence_angle=round(p["incidence_deg"], 4),
            emission_angle=float(TC_LOOK_ANGLE_DEG),
            phase_angle=round(views[name]["phase"], 4),
            solar_azimuth_angle=round(p["sun_azimuth_deg"], 4),
            spacecraft_altitude_km=round(p["altitude_km"], 4),
            illumination_condition=_illumination_condition(
                p["incidence_deg"], p["sun_azimuth_deg"]
            ),
            corrected_start_time=_start_time(p["revolution"], lat_c, extra_s),
            scene_average_dn=round(float(img.mean()), 3),
            scene_stdev_dn=round(float(img.std()), 3),
            satellite_moving_direction=md,
        )
    pair_id = labels["TC1"].product_id.split("_")[-1]
    finite = disparity[np.isfinite(disparity)]
    params = dict(p)
    params.update(
        {
            "seed": int(seed),
            "shape": list(shape),
            "gsd_m": gsd,
            "d0_total_px": d0_total,
            "stereo_px_per_m": 2.0 * tan_look / gsd,
            "dem_grid_shape": [ny, nx],
            "n_craters": len(craters),
            "counts_per_radiance": scale,
            "dn_per_count": DN_PER_COUNT,
            "gain_e_per_count": GAIN_E_PER_COUNT,
            "read_noise_e": READ_NOISE_E,
            "saturated_fraction": [sat1, sat2],
            "phase_deg": [views["TC1"]["phase"], views["TC2"]["phase"]],
            "mean_dn": [float(tc1.mean()), float(tc2.mean())],
            "disparity_range_px": [float(finite.min()), float(finite.max())]
            if finite.size
            else [None, None],
            "height_range_m": [float(dem.min()), float(dem.max())],
            "valid_disparity_fraction": float(np.mean(valid)),
        }
    )
    return SyntheticPair(
        tc1_dn=tc1,
        tc2_dn=tc2,
        disparity_px=disparity,
        dem_m=dem.astype(np.float32),
        tc1_label=labels["TC1"],
        tc2_label=labels["TC2"],
        gsd_m=gsd,
        d0_px=d0_total,
        offset_lines=p["offset_lines"],
        offset_samples=dx,
        pair_id=pair_id,
        params=params,
        timings_s=timings,
    )


# --------------------------------------------------------------------------- output
def _hillshade(height_m: np.ndarray, spacing_m: float) -> np.ndarray:
    gy, gx = np.gradient(np.asarray(height_m, dtype=np.float64), spacing_m)
    az, alt = math.radians(315.0), math.radians(45.0)
    light = (-math.cos(az) * math.cos(alt), math.sin(az) * math.cos(alt), math.sin(alt))
    shade = (-gy * light[0] - gx * light[1] + light[2]) / np.sqrt(1.0 + gy**2 + gx**2)
    return np.clip(shade, 0.0, 1.0)


def plot_pair(pair: SyntheticPair, max_px: int = 900) -> Any:
    """Figure with TC1, TC2, the truth DEM hillshade and the truth disparity (colourbars)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    step = max(1, int(math.ceil(max(pair.tc1_dn.shape) / max_px)))
    sl = (slice(None, None, step), slice(None, None, step))
    h, w = pair.tc1_dn.shape
    ext = {"extent": (-0.5, w - 0.5, h - 0.5, -0.5)}  # axes in full-resolution pixels
    fig, axes = plt.subplots(2, 2, figsize=(11, 10), constrained_layout=True)
    p = pair.params
    for ax, img, title in (
        (axes[0, 0], pair.tc1_dn, pair.tc1_label.product_id),
        (axes[0, 1], pair.tc2_dn, pair.tc2_label.product_id),
    ):
        lo, hi = np.nanpercentile(img, [0.5, 99.5])
        im = ax.imshow(img[sl], cmap="gray", vmin=lo, vmax=hi, interpolation="nearest", **ext)
        ax.set_title(f"{title}\nmean {np.nanmean(img):.0f} DN", fontsize=9)
        fig.colorbar(im, ax=ax, shrink=0.8, label="DN")
    shade = _hillshade(pair.dem_m, pair.gsd_m)
    axes[1, 0].imshow(shade[sl], cmap="gray", vmin=0, vmax=1, **ext)
    im = axes[1, 0].imshow(pair.dem_m[sl], cmap="terrain", alpha=0.45, **ext)
    fig.colorbar(im, ax=axes[1, 0], shrink=0.8, label="height (m)")
    axes[1, 0].set_title(f"truth DEM ({p.get('scene_type')}), GSD {pair.gsd_m:.2f} m", fontsize=9)
    im = axes[1, 1].imshow(pair.disparity_px[sl], cmap="viridis", **ext)
    fig.colorbar(im, ax=axes[1, 1], shrink=0.8, label="disparity (px)")
    axes[1, 1].set_title(
        f"truth disparity, d0 = {pair.d0_px:.2f} px, direction {p.get('moving_direction')}",
        fontsize=9,
    )
    for ax in axes.ravel():
        ax.set_xlabel("sample")
        ax.set_ylabel("line")
    fig.suptitle(
        f"synthetic pair {pair.pair_id}: incidence {p.get('incidence_deg', 0):.1f} deg, "
        f"sun azimuth {p.get('sun_azimuth_deg', 0):.0f} deg",
        fontsize=11,
    )
    return fig


def _write_raster(path: Path, array: np.ndarray, label: TCLabel, tags: dict[str, Any]) -> None:
    try:
        from . import dem as _dem

        transform, _ = _dem.geotransform_from_corners(label.corners, array.shape)
        _dem.write_geotiff(
            path, array, transform=transform, nodata=float("nan"), overviews=False, tags=tags
        )
        return
    except (ImportError, AttributeError):
        pass
    import rasterio

    with atomic.atomic_path(path, suffix=".tif") as tmp:
        with rasterio.open(
            tmp,
            "w",
            driver="GTiff",
            width=array.shape[1],
            height=array.shape[0],
            count=1,
            dtype="float32",
            nodata=float("nan"),
            compress="deflate",
        ) as dst:
            dst.write(np.asarray(array, np.float32)[None])
            dst.update_tags(**{k: str(v) for k, v in tags.items()})


def write_pair(pair: SyntheticPair, out_dir: str | os.PathLike) -> dict[str, Path]:
    """Write a pair: two PDS3 products, truth DEM/disparity GeoTIFFs, scene.json, a figure.

    File names: ``<product_id>.lbl/.img`` for TC1 and TC2, ``<pair_id>_truth_dem_m.tif``,
    ``<pair_id>_truth_disparity_px.tif``, ``overview.png`` and ``scene.json``
    (its ``files`` hold the names relative to ``out_dir``). Returns the paths by key
    (``tc1_lbl``, ``tc1_img``, ``tc2_lbl``, ``tc2_img``, ``truth_dem``, ``truth_disparity``,
    ``figure``, ``scene_json``). Every file is written atomically.
    """
    from . import pds

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    for key, img, label in (
        ("tc1", pair.tc1_dn, pair.tc1_label),
        ("tc2", pair.tc2_dn, pair.tc2_label),
    ):
        lbl = out / f"{label.product_id}.lbl"
        pds.write_product(lbl, img, label)
        paths[f"{key}_lbl"] = lbl
        paths[f"{key}_img"] = lbl.with_suffix(".img")
    tags = {"PAIR_ID": pair.pair_id, "GSD_M": pair.gsd_m, "D0_PX": pair.d0_px}
    paths["truth_dem"] = out / f"{pair.pair_id}_truth_dem_m.tif"
    _write_raster(paths["truth_dem"], pair.dem_m, pair.tc1_label, {**tags, "UNIT": "m"})
    paths["truth_disparity"] = out / f"{pair.pair_id}_truth_disparity_px.tif"
    _write_raster(
        paths["truth_disparity"], pair.disparity_px, pair.tc1_label, {**tags, "UNIT": "px"}
    )
    paths["figure"] = out / "overview.png"
    atomic.save_figure(paths["figure"], plot_pair(pair))
    paths["scene_json"] = out / "scene.json"
    meta = {
        "pair_id": pair.pair_id,
        "tc1_product_id": pair.tc1_label.product_id,
        "tc2_product_id": pair.tc2_label.product_id,
        "files": {k: v.name for k, v in paths.items() if k != "scene_json"},
        "gsd_m": pair.gsd_m,
        "d0_px": pair.d0_px,
        "offset_lines": pair.offset_lines,
        "offset_samples": pair.offset_samples,
        "moving_direction": pair.params.get("moving_direction"),
        "disparity_convention": "TC1[y, x] ~= TC2[y - d, x - offset_samples]",
        "params": pair.params,
    }
    atomic.write_json(paths["scene_json"], meta)
    return paths


def catalog_scene_params(
    seed: int, index: int, n_scenes: int, **scene: Any
) -> tuple[int, dict[str, Any]]:
    """Seed and scene parameters of scene ``index`` of an ``n_scenes`` catalog.

    The pair seed is derived from ``(seed, index)``; latitude (-70..70), incidence (30..85)
    and mean DN (log 150..3000) are stratified over the catalog (shuffled from ``seed``) so
    that the scenes span them; revolutions are distinct. Given ``scene`` values win.
    """
    n = max(1, int(n_scenes))
    if not 0 <= index < n:
        raise KaguyaDemError(f"scene index {index} outside 0..{n - 1}")
    rng = np.random.default_rng(np.random.SeedSequence([int(seed), 3]))
    perms = [rng.permutation(n) for _ in range(3)]
    jitter = rng.random((3, n))
    revs = rng.choice(np.arange(500, 8000), size=n, replace=n > 7500)
    frac = [(perms[j][index] + jitter[j, index]) / n for j in range(3)]
    pair_seed = int(np.random.SeedSequence([int(seed), int(index)]).generate_state(1)[0])
    params = {
        "latitude": -70.0 + 140.0 * frac[0],
        "incidence_deg": 30.0 + 55.0 * frac[1],
        "target_mean_dn": float(math.exp(math.log(150.0) + math.log(3000.0 / 150.0) * frac[2])),
        "revolution": int(revs[index]),
    }
    params.update(scene)
    return pair_seed, params


def synthesize_scene(
    out_dir: str | os.PathLike,
    *,
    seed: int,
    index: int,
    n_scenes: int,
    shape: tuple[int, int] = (512, 512),
    **scene: Any,
) -> dict[str, Any]:
    """Generate and write scene ``index`` of an ``n_scenes`` catalog into ``out_dir``.

    Returns the scene.json content (plus ``paths``: the written files).
    """
    pair_seed, params = catalog_scene_params(seed, index, n_scenes, **scene)
    pair = make_pair(pair_seed, shape, **params)
    paths = write_pair(pair, out_dir)
    import json

    meta = json.loads(Path(paths["scene_json"]).read_text())
    meta["paths"] = {k: str(v) for k, v in paths.items()}
    return meta


def make_catalog(
    out_dir: str | os.PathLike,
    n_pairs: int,
    shape: tuple[int, int] = (512, 512),
    seed: int = 0,
    **scene: Any,
) -> list[Path]:
    """Write ``n_pairs`` synthetic pairs into ``out_dir/sceneNN/``; returns the scene.json paths.

    Scene ``i`` uses a seed derived from ``(seed, i)``; latitude and illumination are spread
    over the catalog (see :func:`catalog_scene_params`).
    """
    from tqdm.auto import tqdm

    out = Path(out_dir)
    paths = []
    for i in tqdm(range(int(n_pairs)), desc="synthetic pairs", disable=n_pairs < 2):
        meta = synthesize_scene(
            out / f"scene{i:02d}", seed=seed, index=i, n_scenes=n_pairs, shape=shape, **scene
        )
        paths.append(Path(meta["paths"]["scene_json"]))
    return paths
