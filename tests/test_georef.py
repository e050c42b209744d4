"""Heights from disparity and the georeferencing of rasters in TC1 geometry.

``disparity_to_height`` and ``georef`` turn a disparity map into a DEM GeoTIFF: the sign
(terrain that rises gives heights that rise, for either moving direction), the scale (1 px
of disparity is ``v t / (tan e_F + tan e_A)``: the metres per line of the label's ground speed
and line interval over the stereo base of the two emission angles on the curved Moon) and the
corners (the written raster's corners are the label's corner latitudes and longitudes).
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest
import rasterio

from kaguyadem.dem.geometry import disparity_to_height, georef, label_geometry
from kaguyadem.errors import KaguyaDemError, LabelError
from kaguyadem.io import pds
from kaguyadem.io.geotiff import read_geotiff
from kaguyadem.scene import products, synth
from kaguyadem.stages.dem import dem_stage

#: TC detector IFOV (rad/px), look angles (deg) of the SPICE kernels and the Moon's radius
#: (m), written out here on purpose: a changed constant in the library must fail these tests.
IFOV_RAD = 9.66e-5
LOOK_DEG = {"TC1": 14.878, "TC2": 15.088}
RADIUS_M = 1_737_400.0


def _emission(look_deg: float, altitude_km: float) -> float:
    return math.asin((RADIUS_M + altitude_km * 1e3) / RADIUS_M * math.sin(math.radians(look_deg)))


def _per_px_m(altitude_km: float, speed_km_s: float, interval_ms: float) -> float:
    base = sum(math.tan(_emission(a, altitude_km)) for a in LOOK_DEG.values())
    return speed_km_s * interval_ms / base


def _label(
    moving_direction: int | None = 1,
    altitude_km: float | None = 100.0,
    corners: list[tuple[float, float]] | None = None,
    shape: tuple[int, int] = (40, 30),
    speed_km_s: float | None = 1.55,
    interval_ms: float | None = 6.5,
) -> pds.TCLabel:
    return pds.TCLabel(
        product_id="TC1W2B0_01_00100N000E0000",
        instrument_id="TC1",
        lines=shape[0],
        line_samples=shape[1],
        spacecraft_altitude_km=altitude_km,
        spacecraft_ground_speed_km_s=speed_km_s,
        corrected_sampling_interval_ms=interval_ms,
        satellite_moving_direction=moving_direction,
        corners=list(corners or []),
        path="/data/TC1.lbl",
    )


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    """Pearson correlation over the pixels finite in both."""
    ok = np.isfinite(a) & np.isfinite(b)
    return float(np.corrcoef(a[ok], b[ok])[0, 1])


def _ramp(shape=(40, 30), d0_px=6.0, px_per_line=0.05) -> np.ndarray:
    """Disparity rising along the lines (axis 0) by ``px_per_line``."""
    lines = np.arange(shape[0], dtype=np.float32)[:, None]
    return np.broadcast_to(d0_px + px_per_line * lines, shape).astype(np.float32)


# ------------------------------------------------------------------------- disparity_to_height
def test_scale_is_the_lines_ground_step_over_the_stereo_base():
    # 100 km, 1.55 km/s x 6.5 ms = 10.075 m per line; emissions 15.75 and 15.97 deg
    per_px_m = _per_px_m(100.0, 1.55, 6.5)
    assert per_px_m == pytest.approx(17.73, abs=0.01)
    d = np.full((8, 8), 7.0, np.float32)
    h, info = disparity_to_height(d, _label(), d0_px=6.0)
    assert info["m_per_line"] == pytest.approx(10.075, rel=1e-9)
    assert info["m_per_sample"] == pytest.approx(100e3 * IFOV_RAD * 1.0363, rel=1e-3)  # slant
    assert info["relative"] is False and info["d0_px"] == 6.0
    np.testing.assert_allclose(h, per_px_m, rtol=1e-5)
    # the along-track step is the ground speed x interval, not altitude x IFOV: at 50 km and
    # 1.6 km/s lines are ~10.4 m (2x the 5 m samples); heights per px stay ~18 m
    h50, info50 = disparity_to_height(d, _label(altitude_km=50.0, speed_km_s=1.6), d0_px=6.0)
    assert info50["m_per_line"] == pytest.approx(10.4) and info50["m_per_sample"] < 5.1
    np.testing.assert_allclose(h50, _per_px_m(50.0, 1.6, 6.5), rtol=1e-5)
    assert 18.0 < float(h50[0, 0]) < 19.0


@pytest.mark.parametrize("moving_direction", [1, -1])
def test_sign_rising_disparity_is_rising_terrain_for_direction_plus_one(moving_direction):
    """+1: TC1 looks forward, higher ground gives larger d; -1: the sign flips."""
    d = _ramp()
    h, info = disparity_to_height(d, _label(moving_direction), d0_px=6.0)
    assert info["moving_direction"] == moving_direction
    step = np.diff(h, axis=0)
    np.testing.assert_allclose(step, moving_direction * 0.05 * _per_px_m(100, 1.55, 6.5), 1e-4)
    assert h[0, 0] == pytest.approx(0.0, abs=1e-4)  # d == d0 is the zero-height surface
    assert label_geometry(_label(moving_direction)).forward == (
        "TC1" if moving_direction == 1 else "TC2"
    )


@pytest.mark.parametrize("bad", [None, 0])
def test_a_label_without_a_moving_direction_is_refused_unless_one_is_assumed(bad):
    d = _ramp()
    with pytest.raises(LabelError) as err:
        disparity_to_height(d, _label(bad), d0_px=6.0)
    assert str(err.value).startswith("/data/TC1.lbl: no valid SATELLITE_MOVING_DIRECTION")
    h, info = disparity_to_height(d, _label(bad), d0_px=6.0, moving_direction=-1)
    assert info["moving_direction"] == -1 and float(h[-1, 0]) < 0.0


@pytest.mark.parametrize("moving_direction", [1, -1])
def test_heights_of_the_generators_truth_disparity_are_its_truth_dem(moving_direction):
    """The synthetic generator renders the views with its own look geometry; its truth
    disparity, turned into heights, must be its truth DEM for either moving direction."""
    pair = synth.make_pair(3, (96, 96), moving_direction=moving_direction, d0_px=6.3)
    assert pair.tc1_label.satellite_moving_direction == moving_direction
    h, _ = disparity_to_height(pair.disparity_px, pair.tc1_label, pair.d0_px)
    err = h - pair.dem_m
    # measured: RMSE 2.85e-5 m, max 7.6e-5 m (float32 round-off) for both directions
    assert float(np.sqrt(np.nanmean(err**2))) < 8.5e-5
    assert _corr(h, pair.dem_m) > 0.999999
    # the opposite direction's label gives the mirrored DEM (what a sign bug would do)
    lab = pair.tc1_label
    flipped = _label(
        -moving_direction,
        lab.spacecraft_altitude_km,
        speed_km_s=lab.spacecraft_ground_speed_km_s,
        interval_ms=lab.corrected_sampling_interval_ms,
    )
    h_wrong, _ = disparity_to_height(pair.disparity_px, flipped, pair.d0_px)
    assert _corr(h_wrong, pair.dem_m) < -0.999


def test_relative_heights_take_the_median_and_remove_the_plane():
    d = _ramp() + np.float32(0.3) * np.eye(40, 30, dtype=np.float32)  # a ridge on a tilt
    h, info = disparity_to_height(d, _label())
    assert info["relative"] is True
    assert info["d0_px"] == pytest.approx(float(np.median(d)))
    assert len(info["plane_removed"]) == 3
    # the plane-free height keeps the ridge (positive on the diagonal) and has zero mean
    assert abs(float(np.mean(h))) < 1e-3
    assert float(np.mean(h[np.eye(40, 30, dtype=bool)])) > 4.0  # 0.3 px ~ 5.6 m minus plane


def test_nan_stays_nan_and_no_valid_pixel_names_the_label():
    d = _ramp()
    d[3, 4] = np.nan
    h, _ = disparity_to_height(d, _label(), d0_px=6.0)
    assert np.isnan(h[3, 4]) and np.isfinite(np.delete(h.ravel(), 3 * 30 + 4)).all()
    with pytest.raises(KaguyaDemError) as err:
        disparity_to_height(np.full((4, 4), np.nan, np.float32), _label(), d0_px=6.0)
    assert str(err.value) == "/data/TC1.lbl: disparity map has no valid pixel"


def test_missing_altitude_assumes_100_km_and_missing_timing_square_pixels():
    h, info = disparity_to_height(np.full((4, 4), 7.0, np.float32), _label(altitude_km=None), 6.0)
    assert info["altitude_m"] == 100e3
    np.testing.assert_allclose(h, _per_px_m(100.0, 1.55, 6.5), 1e-5)
    no_timing = _label(speed_km_s=None, interval_ms=None)
    h, info = disparity_to_height(np.full((4, 4), 7.0, np.float32), no_timing, 6.0)
    assert info["m_per_line"] == info["m_per_sample"] and info["line_interval_s"] is None


# ------------------------------------------------------------------------------------ georef
CORNERS = [(10.2, 30.0), (10.2, 30.3), (10.0, 30.0), (10.0, 30.3)]  # UL, UR, LL, LR


def _pixel_corners(shape):
    h, w = shape
    return [(0, 0), (w, 0), (0, h), (w, h)]  # (col, row) of UL, UR, LL, LR


def test_georef_puts_the_label_corners_on_the_pixel_corners():
    shape = (40, 30)
    ref = georef(_label(corners=CORNERS, shape=shape), shape)
    transform = ref["transform"]
    for (col, row), (lat, lon) in zip(_pixel_corners(shape), CORNERS, strict=True):
        x, y = transform @ (col, row)
        assert (x, y) == pytest.approx((lon, lat), abs=1e-9)
    assert transform.a == pytest.approx(0.3 / 30) and transform.e == pytest.approx(-0.2 / 40)
    assert ref["crs"].is_geographic


def test_georef_across_the_meridian_and_without_corners():
    corners = [(1.0, 359.9), (1.0, 0.1), (0.0, 359.9), (0.0, 0.1)]
    ref = georef(_label(corners=corners), (10, 20))
    assert ref["transform"].a == pytest.approx(0.2 / 20)  # continuous, not -359.8 / 20
    # GeoTIFF longitudes are written in -180..180 (kaguyadem.io.geotiff), continuous across 0
    assert (ref["transform"] @ (0, 0))[0] == pytest.approx(-0.1)
    assert (ref["transform"] @ (20, 10))[0] == pytest.approx(0.1)
    assert georef(_label(), (10, 20)) == {}


@pytest.fixture(scope="module")
def product(tmp_path_factory) -> dict[str, Path]:
    pair = synth.make_pair(5, (96, 80), d0_px=6.3, latitude=-35.0, longitude=359.98)
    return products.write_pair(pair, tmp_path_factory.mktemp("georef"))


def test_written_dem_corners_are_the_label_corners(product, tmp_path):
    label = pds.read_label(product["tc1_lbl"])
    assert len(label.corners) == 4
    disp = tmp_path / "d.tif"
    from kaguyadem.io.geotiff import write_geotiff

    write_geotiff(disp, np.full(label.shape, 6.3, np.float32))
    dem = tmp_path / "dem.tif"
    dem_stage(tc1=str(product["tc1_lbl"]), disparity=str(disp), dem=str(dem), pair={"d0_px": 6.3})
    with rasterio.open(dem) as src:
        assert (src.height, src.width) == label.shape
        transform = src.transform
        assert src.crs is not None and src.crs.is_geographic
    misfit = []
    for (col, row), (lat, lon) in zip(_pixel_corners(label.shape), label.corners, strict=True):
        x, y = transform @ (col, row)
        misfit.append(max(abs((x - lon + 180) % 360 - 180), abs(y - lat)))
    # the synthetic corners are not an exact parallelogram: the least-squares affine misses
    # them by 3.5e-6 deg (measured); one pixel is 3.3e-4 deg in latitude
    assert max(misfit) < 1.05e-5, misfit
    pixel_lat = abs(label.corners[0][0] - label.corners[2][0]) / label.lines
    assert max(misfit) < 0.1 * pixel_lat


def test_a_missing_correction_keeps_the_uncorrected_disparity(product, tmp_path):
    """A NaN in the residual (a method without an answer there) leaves d_c, not a hole."""
    from kaguyadem.io.geotiff import write_geotiff

    label = pds.read_label(product["tc1_lbl"])
    disp = tmp_path / "d.tif"
    write_geotiff(disp, np.full(label.shape, 6.3, np.float32))
    res = np.full(label.shape, 0.5, np.float32)
    res[10:20, 10:30] = np.nan
    res_path = tmp_path / "r.tif"
    write_geotiff(res_path, res)
    out = {}
    for name, residual in (("plain", None), ("corrected", str(res_path))):
        out[name] = tmp_path / f"{name}.tif"
        dem_stage(
            tc1=str(product["tc1_lbl"]),
            disparity=str(disp),
            dem=str(out[name]),
            pair={"d0_px": 6.3},
            residual=residual,
        )
    plain, _ = read_geotiff(out["plain"])
    corrected, _ = read_geotiff(out["corrected"])
    assert np.isfinite(corrected).all()
    hole = np.isnan(res)
    np.testing.assert_allclose(corrected[hole], plain[hole], atol=1e-4)
    # elsewhere the 0.5-px correction moved the height (1 px is ~18.7 m at TC's geometry)
    assert np.abs(corrected[~hole] - plain[~hole]).min() > 1.0
