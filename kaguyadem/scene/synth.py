"""Synthetic Kaguya Terrain Camera stereo scenes: the embedded default dataset.

No real TC data can be downloaded, so the default dataset is generated here, realistic
enough that onboard JPEG noise hurts the disparity as it does on real images, and rendered
consistently enough (~0.01 px) that the disparity error of uncompressed images can be
measured. :func:`make_pair` runs six named steps:

1. **terrain** (:mod:`.terrain`) on a ground grid ``oversample`` times finer than the image:
   fractal relief plus an equilibrium crater population down to below the pixel, scaled per
   scene type to the LOLA pixel-scale roughness;
2. **albedo** (:mod:`.albedo`): regional variation, regolith texture and bright halos of
   fresh craters - or, for a *texture scene*, a real image as the radiance (:mod:`.texture`);
3. **illumination**: the sun vector and cast shadows on the fine grid;
4. **views** (:mod:`.render`): TC1 and TC2 looking fore/aft at the emission angles of
   :mod:`kaguyadem.dem.geometry` (which one looks forward set by ``moving_direction``, the
   labels' SATELLITE_MOVING_DIRECTION), Lunar-Lambert reflectance per view, a Gaussian MTF
   and the box integration of each pixel's footprint: both views sample one band-limited
   continuous scene;
5. **sensor** (:mod:`.sensor`): exposure to a target mean DN, shot and read noise, 10-bit
   A/D, DN = counts * :data:`DN_PER_COUNT` (``noise=False``: none of these);
6. **labels** (:mod:`.labels`) and the truth in TC1 geometry.

The geometry is the labels' (:func:`kaguyadem.dem.geometry.label_geometry`): altitude, the
ground speed of a circular orbit and a line interval that makes ``m_per_line = line_aspect *
m_per_sample``. The truth disparity is in TC1 geometry, ``left[y, x] ~= right[y - d, x -
offset_samples]`` (left = TC1), ``d = d0_px + h / height_m_per_px`` (the same rays), at the
centre of each TC1 pixel; NaN where the TC2 line falls outside the image or the point is
hidden from TC2. The truth DEM (m) is the height of the ground seen at each TC1 pixel centre.
Frame: line (axis 0, +y) along the motion, southward here; samples (axis 1, +x) east.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field, replace
from typing import Any

import numpy as np

from ..constants import TC_FULL_SWATH_SAMPLES, TC_IFOV_RAD
from ..dem.geometry import (
    LOOK_DEG,
    StereoGeometry,
    altitude_for_slant_range_m,
)
from ..errors import KaguyaDemError
from ..io.pds import TCLabel
from ..io.radiometry import EXPOSURE_MS, radiometry_keywords
from . import albedo as _albedo
from . import terrain
from . import texture as _texture
from .labels import pair_labels
from .layout import Layout, make_layout, scene_geometry
from .render import (
    PSF_SIGMA_PX,
    SUPERSAMPLE,
    cast_shadow_fraction,
    hidden_from,
    phase_angle_deg,
    render_view,
    sample_rows,
    sun_vector,
    truth_rows,
    view_vector,
)
from .sensor import (
    DN_PER_COUNT,
    GAIN_E_PER_COUNT,
    READ_NOISE_E,
    calibrated_sensor_step,
    expose,
    sensor_dn,
)

#: Default spacecraft altitude (km, ~100 km): the one that makes TC1's metres per sample 10 m.
DEFAULT_ALTITUDE_KM: float = altitude_for_slant_range_m(10.0 / TC_IFOV_RAD, LOOK_DEG["TC1"]) / 1e3
#: Altitude (km) and line aspect of the catalog's low-orbit scenes (the ~50 km orbit of 2009:
#: ~5 m per sample, ~10 m per line).
LOW_ORBIT: dict[str, float] = {"altitude_km": 50.0, "line_aspect": 2}
#: Default constant disparity offset (px).
DEFAULT_D0_PX: float = 97.0
#: Images above this many pixels get a 2x (not 3x) fine grid by default (memory, time).
LARGE_IMAGE_PX: int = 4_000_000

_SCENE_TYPES = ("mare", "highland")
_TYPE_DEFAULTS: dict[str, dict[str, float | None]] = {
    # relief_m: RMS height difference (m) of the fractal relief at the 25 m LOLA baseline;
    # corner_m: corner wavelength above which the fractal flattens; crater_d_max_px None:
    # a third of the smaller image side. Set so that the slopes match terrain.LOLA_* figures.
    # Albedo, halos and the highland crater density tuned (issue 35) so that the DCT zero-level
    # fractions at SF008S_A are within 25 % of texture scenes of real images: docs/realism.md.
    "mare": {
        "relief_m": 1.4,
        "hurst": 0.8,
        "corner_m": 800.0,
        "crater_density": 1.0,
        "crater_d_max_px": 30.0,
        "albedo_variation": 0.04,
        "albedo_texture": 0.02,
        "fresh_brightening": 0.3,
    },
    "highland": {
        "relief_m": 4.3,
        "hurst": 0.95,
        "corner_m": 4000.0,
        "crater_density": 0.4,
        "crater_d_max_px": None,
        "albedo_variation": 0.05,
        "albedo_texture": 0.02,
        "fresh_brightening": 0.2,
    },
}
_PARAM_KEYS: tuple[str, ...] = tuple(
    """scene_type incidence_deg sun_azimuth_deg target_mean_dn relief_m hurst corner_m crater_density
    crater_d_min_px crater_d_max_px albedo_variation albedo_texture fresh_brightening d0_px moving_direction offset_lines
    offset_samples latitude longitude revolution altitude_km line_aspect oversample psf_sigma_px noise
    ground_calibration exposure_mode""".split()
)


@dataclass
class SyntheticPair:
    """A synthetic TC1/TC2 stereo pair with its truth, all arrays in TC1 geometry.

    ``tc1_dn``/``tc2_dn`` are float32 DN (H, W); ``disparity_px`` (float32, NaN where TC2
    does not see the point) follows ``left[y, x] ~= right[y - d, x - offset_samples]``;
    ``dem_m`` (float32) is the height (m) of the ground seen by TC1 pixel ``(y, x)``.
    ``d0_px`` is the disparity of zero height (the ``d0_px`` parameter plus
    ``offset_lines``), so ``d = d0_px + dem_m / geometry.height_m_per_px``; ``geometry`` is
    the labels' (:class:`~kaguyadem.dem.geometry.StereoGeometry`), ``m_per_line`` and
    ``m_per_sample`` its ground spacings.
    ``params`` holds every scene parameter (given or drawn) and derived quantities (JSON
    friendly, deterministic); ``timings_s`` the wall time of each generation stage.
    """

    tc1_dn: np.ndarray
    tc2_dn: np.ndarray
    disparity_px: np.ndarray
    dem_m: np.ndarray
    tc1_label: TCLabel
    tc2_label: TCLabel
    geometry: StereoGeometry
    m_per_line: float
    m_per_sample: float
    d0_px: float
    offset_lines: float = 0.0
    offset_samples: float = 0.0
    pair_id: str = ""
    params: dict[str, Any] = field(default_factory=dict)
    timings_s: dict[str, float] = field(default_factory=dict, compare=False)
    #: with ``ground_calibration``: each view's calibration, flat and raw counts (else empty)
    calibrations: dict[str, Any] = field(default_factory=dict, compare=False)
    flats: dict[str, np.ndarray] = field(default_factory=dict, compare=False)
    counts: dict[str, np.ndarray] = field(default_factory=dict, compare=False)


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
        "relief_factor": float(math.exp(rng.uniform(math.log(0.8), math.log(1.25)))),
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
    for key in ("hurst", "corner_m", "crater_density", "albedo_variation", "albedo_texture"):
        p[key] = float(scene.get(key, typ[key]))
    p["fresh_brightening"] = float(scene.get("fresh_brightening", typ["fresh_brightening"]))
    p["crater_d_min_px"] = float(scene.get("crater_d_min_px", 0.8))
    d_max = typ["crater_d_max_px"]
    p["crater_d_max_px"] = float(
        scene.get("crater_d_max_px", min(shape) / 3.0 if d_max is None else d_max)
    )
    p["d0_px"] = float(scene.get("d0_px", DEFAULT_D0_PX))
    p["moving_direction"] = int(scene.get("moving_direction", 1))
    p["offset_lines"] = float(scene.get("offset_lines", 0.0))
    p["offset_samples"] = float(scene.get("offset_samples", 0.0))
    p["latitude"] = float(scene.get("latitude", draws["latitude"]))
    p["longitude"] = float(scene.get("longitude", draws["longitude"])) % 360.0
    p["revolution"] = int(scene.get("revolution", draws["revolution"]))
    p["altitude_km"] = float(scene.get("altitude_km", DEFAULT_ALTITUDE_KM))
    p["line_aspect"] = scene.get("line_aspect", 1)
    default_s = SUPERSAMPLE if shape[0] * shape[1] <= LARGE_IMAGE_PX else 2
    p["oversample"] = scene.get("oversample", default_s)
    p["psf_sigma_px"] = float(scene.get("psf_sigma_px", PSF_SIGMA_PX))
    p["noise"] = scene.get("noise", True)
    p["ground_calibration"] = scene.get("ground_calibration", False)
    p["exposure_mode"] = str(scene.get("exposure_mode", "auto")).upper()
    if not isinstance(p["ground_calibration"], bool):
        raise KaguyaDemError(f"ground_calibration must be true or false, got {p['ground_calibration']!r}")
    if p["exposure_mode"] not in ("AUTO", *EXPOSURE_MS):
        raise KaguyaDemError(f"exposure_mode must be auto, LONG, MIDDLE or SHORT, got {p['exposure_mode']!r}")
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
    if isinstance(p["line_aspect"], bool) or p["line_aspect"] not in (1, 2, 3):
        raise KaguyaDemError(f"line_aspect must be 1, 2 or 3, got {p['line_aspect']!r}")
    if not 20.0 <= p["altitude_km"] <= 300.0:
        raise KaguyaDemError(f"altitude_km must be in [20, 300], got {p['altitude_km']}")
    p["line_aspect"] = int(p["line_aspect"])
    if isinstance(p["oversample"], bool) or p["oversample"] not in (1, 2, 3, 4):
        raise KaguyaDemError(f"oversample must be 1, 2, 3 or 4, got {p['oversample']!r}")
    if not isinstance(p["noise"], bool):
        raise KaguyaDemError(f"noise must be true or false, got {p['noise']!r}")
    if not (p["relief_m"] >= 0 and 0 < p["hurst"] < 2 and p["corner_m"] > 0):
        raise KaguyaDemError("relief_m must be >= 0, hurst in (0, 2) and corner_m > 0")
    if not 0 < p["crater_d_min_px"] < p["crater_d_max_px"]:
        raise KaguyaDemError("need 0 < crater_d_min_px < crater_d_max_px")
    if not 0.0 <= p["psf_sigma_px"] <= 3.0:
        raise KaguyaDemError(f"psf_sigma_px must be in [0, 3], got {p['psf_sigma_px']}")
    p["oversample"] = int(p["oversample"])
    return p


# --------------------------------------------------------------------------- the steps
def _terrain_step(
    p: Mapping[str, Any], lay: Layout, seeds: list[np.random.SeedSequence]
) -> tuple[np.ndarray, terrain.CraterPopulation]:
    """Height (m, float32, fine grid, median 0) and craters; grows ``lay.margin`` to fit."""
    s, fine = lay.s, lay.fine_gsd
    for _attempt in range(4):
        height = terrain.fractal_relief(
            np.random.default_rng(seeds[0]),
            lay.fine_shape,
            fine,
            p["relief_m"],
            p["hurst"],
            baseline_m=terrain.LOLA_BASELINE_M,
            corner_m=p["corner_m"],
        )
        craters = terrain.crater_population(
            np.random.default_rng(seeds[1]),
            lay.fine_shape,
            fine,
            max(1.5, p["crater_d_min_px"] * s),
            p["crater_d_max_px"] * s,
            p["crater_density"],
        )
        terrain.stamp_craters(height, craters, fine)
        height -= np.float32(np.median(height))
        blur_px = int(math.ceil(4.0 * p["psf_sigma_px"]))
        need = int(math.ceil(lay.k * float(np.abs(height).max()))) + 4 + blur_px
        if need <= lay.margin:
            return height, craters
        lay.margin = need + 8
    raise KaguyaDemError("could not size the synthetic DEM margin")  # pragma: no cover


def _albedo_step(
    p: Mapping[str, Any], lay: Layout, craters: terrain.CraterPopulation, seed: Any
) -> np.ndarray:
    """Albedo (relative, float32) on the fine grid: regional, 1-10 px texture, crater halos."""
    return _albedo.albedo_field(
        np.random.default_rng(seed),
        lay.fine_shape,
        lay.fine_gsd,
        lay.s,
        craters,
        regional=p["albedo_variation"],
        texture=p["albedo_texture"],
        fresh_brightening=p["fresh_brightening"],
    )


def _illumination_step(
    p: Mapping[str, Any], lay: Layout, height: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Unit vector toward the sun and the lit fraction (cast shadows) on the fine grid."""
    sun = sun_vector(p["incidence_deg"], p["sun_azimuth_deg"])
    lit = cast_shadow_fraction(height, lay.fine_gsd, p["incidence_deg"], p["sun_azimuth_deg"])
    return sun, lit


def _views_step(
    p: Mapping[str, Any],
    lay: Layout,
    height: np.ndarray,
    albedo_f: np.ndarray,
    sun: np.ndarray,
    lit: np.ndarray | None,
    radiance_f: np.ndarray | None = None,
) -> dict[str, dict[str, Any]]:
    """Noise-free radiance (image grid) and phase angle of TC1 and TC2 (:func:`render_view`;
    ``radiance_f``: a texture scene's radiance on the fine grid instead of the photometry)."""
    views, emissions = {}, scene_geometry(p).emission_deg
    for name, look, k, start, col0 in (
        ("TC1", lay.sign1, lay.k1, lay.start1, float(lay.mx)),
        ("TC2", lay.sign2, lay.k2, lay.start2, lay.mx + lay.dx),
    ):
        emission = emissions[name]
        radiance = render_view(
            height,
            albedo_f,
            lit,
            spacing_m=lay.fine_gsd,
            oversample=lay.s,
            sun=sun,
            incidence_deg=p["incidence_deg"],
            look_sign=look,
            k_px_per_m=k,
            start_line=start,
            n_lines=lay.n_lines,
            col0_px=col0,
            n_samples=lay.n_samples,
            psf_sigma_px=p["psf_sigma_px"],
            line_aspect=lay.aspect,
            emission_deg=emission,
            radiance_f=radiance_f,
        )
        phase = phase_angle_deg(sun, view_vector(look, emission))
        views[name] = {"radiance": radiance, "phase": phase}
    return views


def _sensor_step(
    p: Mapping[str, Any], views: Mapping[str, Mapping[str, Any]], seeds: list[Any]
) -> tuple[tuple[np.ndarray, float], tuple[np.ndarray, float], float]:
    """DN images and saturated fractions of both views (one exposure, from TC1), the exposure."""
    scale = expose(views["TC1"]["radiance"], p["target_mean_dn"])
    out = [
        sensor_dn(np.random.default_rng(seed), views[name]["radiance"], scale, p["noise"])
        for name, seed in zip(("TC1", "TC2"), seeds, strict=True)
    ]
    return out[0], out[1], scale


def _truth_step(lay: Layout, height: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Truth disparity (NaN invalid), DEM and validity in TC1 geometry (pixel centres)."""
    rows1, h_c = truth_rows(
        height,
        oversample=lay.s,
        look_sign=lay.sign1,
        k_px_per_m=lay.k1,
        start_line=lay.start1,
        n_lines=lay.n_lines,
        col0_px=float(lay.mx),
        n_samples=lay.n_samples,
        line_aspect=lay.aspect,
    )
    cols = np.arange(lay.n_samples)
    dem = sample_rows(h_c, rows1, cols)
    ground = (rows1 - (lay.sy - 1) / 2.0) / lay.sy  # ground row in image lines
    # camera line of TC2 for the ground point seen by TC1: X + sign2 k2 h(X) - start2
    y2 = ground + lay.sign2 * lay.k2 * dem.astype(np.float64) - lay.start2
    y1 = np.arange(lay.n_lines, dtype=np.float64)[:, None]
    disparity = (y1 - y2).astype(np.float32)
    hidden2 = hidden_from(h_c, lay.k2 * lay.sy, lay.sign2, rows1, cols)
    valid = ~hidden2 & (y2 >= 0.0) & (y2 <= lay.n_lines - 1)
    disparity[~valid] = np.nan
    return disparity, dem.astype(np.float32), valid


def _timer(seed: int, big: bool) -> tuple[dict[str, float], Callable[[str], None], Any]:
    from tqdm.auto import tqdm

    bar = tqdm(total=7, desc=f"synth seed {seed}", disable=not big, leave=False)
    timings: dict[str, float] = {}
    clock = [time.perf_counter()]

    def stage(name: str) -> None:
        now = time.perf_counter()
        timings[name] = round(now - clock[0], 3)
        clock[0] = now
        bar.update(1)

    return timings, stage, bar


# --------------------------------------------------------------------------- the pair
def make_pair(
    seed: int,
    shape: tuple[int, int] = (512, 512),
    *,
    texture: np.ndarray | None = None,
    texture_oversample: float | None = None,
    **scene: Any,
) -> SyntheticPair:
    """Generate a synthetic TC1/TC2 stereo pair (deterministic from ``seed``).

    ``texture`` (a 2-D array, e.g. a real lunar image): a *texture scene*, its radiance on
    the fine grid that image at ``texture_oversample`` px per TC sample instead of the
    synthetic albedo and photometry (:mod:`kaguyadem.scene.texture`); the rest is as for
    every scene, and ``params`` also hold the ``texture_*`` placement.

    ``scene`` keywords (defaults drawn from the seed where not given): ``scene_type``
    ("mare"/"highland"), ``incidence_deg`` (30-85), ``sun_azimuth_deg`` (clockwise from
    north, 0-360), ``target_mean_dn`` (log-uniform 150-3000), ``relief_m`` (RMS height
    difference of the fractal relief at the 25 m LOLA baseline; type default x 0.8-1.25),
    ``hurst`` and ``corner_m`` (its Hurst exponent and corner wavelength),
    ``crater_density`` (factor on the equilibrium SFD), ``crater_d_min_px`` (0.8: below
    the pixel), ``crater_d_max_px`` (mare 30, highland a third of the smaller side),
    ``albedo_variation`` (regional), ``albedo_texture`` (1-10 px), ``fresh_brightening``
    (fresh-crater halos), ``d0_px`` (97.0), ``moving_direction`` (+1: TC1 looks forward),
    ``offset_lines`` and ``offset_samples`` (whole-scene TC2 offsets of an unrectified
    pair, 0), ``latitude``, ``longitude`` (scene centre, deg), ``revolution``,
    ``altitude_km`` (:data:`DEFAULT_ALTITUDE_KM`, ~99.9 km: 10 m per sample; 20-300),
    ``line_aspect`` (1, 2 or 3: metres per line over metres per sample, 1 = square pixels;
    :data:`LOW_ORBIT` is the catalog's ~50 km scene), ``oversample`` (fine ground samples per
    sample and axis: 3, or 2 above 4 Mpx), ``psf_sigma_px`` (0.5: the Gaussian MTF, see
    :mod:`kaguyadem.scene.render`) and ``noise`` (True; False: no shot/read noise and no A/D
    rounding, see :func:`kaguyadem.scene.sensor.sensor_dn`).
    """
    shape = (int(shape[0]), int(shape[1]))
    n_lines, n_samples = shape
    if n_lines < 16 or n_samples < 16:
        raise KaguyaDemError(f"synthetic scenes need at least 16 x 16 pixels, got {shape}")
    if texture is None and texture_oversample is not None:
        raise KaguyaDemError("texture_oversample needs a texture")
    p = _resolve_params(seed, shape, scene)
    lay = make_layout(p, shape)
    geom, d0_total = scene_geometry(p), lay.d0_total
    seeds = np.random.SeedSequence([int(seed), 2]).spawn(5)  # fractal, craters, albedo, noise
    timings, stage, bar = _timer(seed, n_lines * n_samples >= 1_000_000)

    height, craters = _terrain_step(p, lay, seeds)
    stage("terrain")
    texture_params: dict[str, Any] = {}
    if texture is None:
        albedo_f = _albedo_step(p, lay, craters, seeds[2])
        stage("albedo")
        sun, lit = _illumination_step(p, lay, height)
        stage("illumination")
        views = _views_step(p, lay, height, albedo_f, sun, lit)
        del albedo_f, lit
    else:
        radiance_f, texture_params = _texture.texture_radiance(
            seed, lay.fine_shape, lay.s, texture, texture_oversample
        )
        stage("texture")
        sun = sun_vector(p["incidence_deg"], p["sun_azimuth_deg"])
        stage("illumination")
        views = _views_step(p, lay, height, None, sun, None, radiance_f)
        del radiance_f
    stage("views")
    disparity, dem, valid = _truth_step(lay, height)
    del height
    stage("truth")
    chain: dict[str, Any] = {}
    if p["ground_calibration"]:
        first_pixel = 1 + max(0, (TC_FULL_SWATH_SAMPLES - n_samples) // 2)
        (tc1, sat1), (tc2, sat2), scale, chain = calibrated_sensor_step(
            p, views, seeds[3:5], seed, first_pixel
        )
    else:
        (tc1, sat1), (tc2, sat2), scale = _sensor_step(p, views, seeds[3:5])
    stage("sensor")
    labels = pair_labels(
        p,
        {"TC1": tc1, "TC2": tc2},
        {name: v["phase"] for name, v in views.items()},
        geom,
        d0_total,
        lay.dx,
    )
    if chain:
        for name in labels:
            extra, units, objects = radiometry_keywords(name, p["exposure_mode"], p["revolution"])
            lbl = labels[name]
            labels[name] = replace(
                lbl,
                extra={**lbl.extra, **extra},
                units={**lbl.units, **units},
                objects={**lbl.objects, **objects},
            )
    stage("labels")
    bar.close()

    finite = disparity[np.isfinite(disparity)]
    params = dict(p)
    params.update(texture_params)
    params.update(
        {
            "seed": int(seed),
            "shape": list(shape),
            "m_per_line": geom.m_per_line,
            "m_per_sample": geom.m_per_sample,
            "height_m_per_px": geom.height_m_per_px,
            "emission_deg": geom.emission_deg,
            "d0_total_px": d0_total,
            "dem_grid_shape": [lay.ny, lay.nx],
            "fine_grid_shape": list(lay.fine_shape),
            "n_craters": len(craters),
            "counts_per_radiance": scale,
            "dn_per_count": chain["TC1"][0].mean_gain_dn_per_count if chain else DN_PER_COUNT,
            "gain_e_per_count": GAIN_E_PER_COUNT,
            "read_noise_e": READ_NOISE_E,
            "saturated_fraction": [sat1, sat2],
            "phase_deg": [views["TC1"]["phase"], views["TC2"]["phase"]],
            "mean_dn": [float(tc1.mean()), float(tc2.mean())],
            "std_over_mean": float(tc1.std() / max(float(tc1.mean()), 1e-9)),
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
        dem_m=dem,
        tc1_label=labels["TC1"],
        tc2_label=labels["TC2"],
        geometry=geom,
        m_per_line=geom.m_per_line,
        m_per_sample=geom.m_per_sample,
        d0_px=d0_total,
        offset_lines=p["offset_lines"],
        offset_samples=lay.dx,
        pair_id=labels["TC1"].product_id.split("_")[-1],
        params=params,
        timings_s=timings,
        calibrations={name: c[0] for name, c in chain.items()},
        flats={name: c[1] for name, c in chain.items()},
        counts={name: c[2] for name, c in chain.items()},
    )


def make_terrain(
    seed: int, shape: tuple[int, int] = (512, 512), **scene: Any
) -> tuple[np.ndarray, float]:
    """The fine-grid height field (m) of :func:`make_pair` for the same arguments, and its spacing.

    Runs only the parameter resolution and the terrain step (for roughness statistics).
    """
    shape = (int(shape[0]), int(shape[1]))
    p = _resolve_params(seed, shape, scene)
    lay = make_layout(p, shape)
    seeds = np.random.SeedSequence([int(seed), 2]).spawn(5)
    height, _ = _terrain_step(p, lay, seeds)
    return height, lay.fine_gsd


def terrain_latlon(pair: SyntheticPair) -> tuple[np.ndarray, np.ndarray]:
    """Where the generator put the terrain seen at each TC1 pixel centre: (lat, lon) deg.

    The generator's own ground coordinates (for checking a map projection against them):
    TC1 pixel ``(y, x)`` sees the ground row ``X`` of its first surface hit, ``X + sign1 k1
    h(X) = start1 + y`` (:func:`~kaguyadem.scene.render.truth_rows`, ``h = dem_m[y, x]``),
    and column ``mx + x``; :func:`~kaguyadem.scene.labels.ground_latlon` gives that ground
    point's latitude and longitude (0..360 east) in the TC1 footprint's frame.
    """
    from .labels import ground_latlon

    shape = pair.dem_m.shape
    lay = make_layout(pair.params, shape)
    y = np.arange(shape[0], dtype=np.float64)[:, None]
    x = np.arange(shape[1], dtype=np.float64)[None, :]
    ground = lay.start1 + y - lay.sign1 * lay.k1 * pair.dem_m.astype(np.float64)
    rows = ground - lay.start1 + 0.5  # the footprint's pixel-corner frame at height 0
    cols = np.broadcast_to(x + 0.5, shape)
    return ground_latlon(
        pair.params["latitude"],
        pair.params["longitude"],
        shape,
        pair.m_per_line,
        pair.m_per_sample,
        rows,
        cols,
    )
