"""Tests for kaguyadem.dem and kaguyadem.io.geotiff: geometry, COG I/O, slopes, metrics, plots."""

from __future__ import annotations

import math
import struct

import numpy as np
import pandas as pd
import pytest
import rasterio

from kaguyadem.dem import height as dem_height
from kaguyadem.dem import metrics, plots
from kaguyadem.dem import shade as dem_shade
from kaguyadem.errors import ImageError, KaguyaDemError
from kaguyadem.io import geotiff
from kaguyadem.scene import products

#: Signed metres of height per px of disparity (~17.6 m: 10 m lines, ~15.9 deg emissions).
PER_PX = 10.0 / (2 * math.tan(math.radians(15.9)))


def _terrain(shape=(96, 128), seed=0):
    rng = np.random.default_rng(seed)
    from scipy.ndimage import gaussian_filter

    z = gaussian_filter(rng.normal(0.0, 1.0, shape), 4.0)
    return (z / z.std() * 40.0).astype(np.float32)


# ------------------------------------------------------------------------------ geometry


def test_height_disparity_round_trip_and_sign():
    h = _terrain()
    for direction in (1, -1):
        scale = direction * PER_PX
        d = dem_height.disparity_from_height(h, height_m_per_px=scale, d0_px=3.25)
        back = dem_height.height_from_disparity(d, height_m_per_px=scale, d0_px=3.25)
        np.testing.assert_allclose(back, h, atol=1e-3)
        assert back.dtype == np.float32
    # a positive scale (+1: TC1 forward): higher ground -> larger disparity; negative flips it
    hi_up = dem_height.disparity_from_height(100.0, height_m_per_px=PER_PX, d0_px=0.0)
    hi_dn = dem_height.disparity_from_height(100.0, height_m_per_px=-PER_PX, d0_px=0.0)
    assert float(hi_up) == pytest.approx(100.0 / PER_PX, rel=1e-6)
    assert float(hi_dn) == pytest.approx(-float(hi_up), rel=1e-6)
    for bad in (0.0, float("nan")):
        with pytest.raises(KaguyaDemError):
            dem_height.height_from_disparity(1.0, height_m_per_px=bad, d0_px=0.0)


def test_synthetic_disparity_of_known_surface():
    # a cone of height 200 m on a 2 m/px tilt, disparity built by hand from the stereo formula
    y, x = np.mgrid[0:80, 0:100].astype(np.float64)
    surface = 200.0 * np.clip(1 - np.hypot(y - 40, x - 50) / 30.0, 0, None) + 2.0 * x
    d0 = 5.0
    disparity = (d0 + surface / PER_PX).astype(np.float32)
    disparity[0, 0] = np.nan
    h = dem_height.height_from_disparity(disparity, height_m_per_px=PER_PX, d0_px=d0)
    assert np.isnan(h[0, 0])
    np.testing.assert_allclose(h[1:, 1:], surface[1:, 1:], atol=0.01)


def test_remove_plane_recovers_coefficients():
    y, x = np.mgrid[0:50, 0:70].astype(np.float64)
    plane = 0.3 * x - 0.7 * y + 12.0
    plane[5:9, 5:30] = np.nan
    flat, (a, b, c) = dem_height.remove_plane(plane)
    assert np.isnan(flat[6, 10]) and flat.dtype == np.float32
    assert (a, b, c) == pytest.approx((0.3, -0.7, 12.0), abs=1e-9)
    assert np.nanmax(np.abs(flat)) < 1e-4
    # with terrain on top: same coefficients as an independent lstsq on the valid pixels
    z = plane + _terrain((50, 70), seed=3)
    flat, coeffs = dem_height.remove_plane(z)
    ok = np.isfinite(z)
    design = np.column_stack([x[ok], y[ok], np.ones(ok.sum())])
    expected, *_ = np.linalg.lstsq(design, z[ok], rcond=None)
    assert coeffs == pytest.approx(tuple(expected), abs=1e-6)
    assert abs(np.nanmean(flat)) < 1e-4
    with pytest.raises(KaguyaDemError):
        dem_height.remove_plane(np.full((5, 5), np.nan))
    line = np.full((5, 5), np.nan)
    line[2, :] = 1.0
    with pytest.raises(KaguyaDemError):
        dem_height.remove_plane(line)


# ------------------------------------------------------------------------------ GeoTIFF


CORNERS = [(10.2, 30.0), (10.1, 30.6), (9.4, 29.9), (9.3, 30.5)]  # UL, UR, LL, LR (lat, lon)


def test_geotransform_from_corners_reproduces_corners():
    shape = (400, 300)
    transform, residual = geotiff.geotransform_from_corners(CORNERS, shape)
    assert residual < 1e-9  # these corners form a parallelogram
    for (lat, lon), (row, col) in zip(
        CORNERS, [(0, 0), (0, 300), (400, 0), (400, 300)], strict=True
    ):
        x, y = transform @ (col, row)
        assert x == pytest.approx(lon, abs=1e-9) and y == pytest.approx(lat, abs=1e-9)
    # a non-parallelogram leaves a residual of the right size
    skewed = list(CORNERS)
    skewed[3] = (9.3, 30.54)
    _, residual = geotiff.geotransform_from_corners(skewed, shape)
    assert 0.005 < residual < 0.02
    # across the 0/360 meridian
    wrap = [(1.0, 359.9), (1.0, 0.1), (0.0, 359.9), (0.0, 0.1)]
    t, residual = geotiff.geotransform_from_corners(wrap, (100, 100))
    assert residual < 1e-9 and t.a == pytest.approx(0.002)


def _tiff_ifds(path):
    """(offset, tags) of every IFD of a TIFF or BigTIFF, in file order of the IFD chain.

    ``tags`` maps the tag number to its tuple of integer values (only integer types read).
    """
    data = path.read_bytes()
    order = {b"II": "<", b"MM": ">"}[data[:2]]
    magic = struct.unpack(order + "H", data[2:4])[0]
    big = magic == 43
    assert magic in (42, 43), f"{path}: not a TIFF"
    sizes = {1: "B", 3: "H", 4: "I", 16: "Q"}  # BYTE, SHORT, LONG, LONG8
    offset = struct.unpack(order + ("Q" if big else "I"), data[8:16] if big else data[4:8])[0]
    ifds = []
    while offset:
        n_fmt, entry, next_fmt = ("Q", 20, "Q") if big else ("H", 12, "I")
        n = struct.unpack_from(order + n_fmt, data, offset)[0]
        head = 8 if big else 2
        tags = {}
        for i in range(n):
            pos = offset + head + i * entry
            if big:
                tag, typ, count = struct.unpack_from(order + "HHQ", data, pos)
                value_pos, inline = pos + 12, 8
            else:
                tag, typ, count = struct.unpack_from(order + "HHI", data, pos)
                value_pos, inline = pos + 8, 4
            if typ not in sizes:
                continue
            fmt = order + sizes[typ] * count
            if struct.calcsize(fmt) > inline:
                value_pos = struct.unpack_from(order + ("Q" if big else "I"), data, value_pos)[0]
            tags[tag] = struct.unpack_from(fmt, data, value_pos)
        ifds.append((offset, tags))
        offset = struct.unpack_from(order + next_fmt, data, offset + head + n * entry)[0]
    return ifds


def cog_problems(path):
    """Why ``path`` is not a Cloud-Optimized GeoTIFF (empty list: it is one).

    The checks of GDAL's ``validate_cloud_optimized_geotiff.py``, re-implemented on the
    raw IFDs: the file is tiled; the main image's IFD comes first and near the start; every
    IFD precedes every tile's data; the overviews (in IFD order, largest first) have their
    data stored from the smallest to the largest, all before the full-resolution image;
    the tiles of each level are in increasing file order. Plus GDAL's ``LAYOUT=COG`` flag.
    """
    problems = []
    ifds = _tiff_ifds(path)
    images = [(off, t) for off, t in ifds if not (t.get(254, (0,))[0] & 4)]  # no masks
    first_data = []
    for level, (off, tags) in enumerate(images):
        if 322 not in tags or 324 not in tags:
            problems.append(f"IFD {level} is not tiled")
            continue
        offsets = [o for o in tags[324] if o]
        if offsets != sorted(offsets):
            problems.append(f"IFD {level}: tiles not in increasing file order")
        first_data.append(min(offsets) if offsets else None)
        if off > min(o for o in tags[324] if o):
            problems.append(f"IFD {level} is after image data")
    if ifds[0][0] > 1024:
        problems.append(f"main IFD at byte {ifds[0][0]}, not at the start of the file")
    if [o for o, _ in ifds] != sorted(o for o, _ in ifds):
        problems.append("IFDs not in increasing file order")
    widths = [t.get(256, (0,))[0] for _, t in images]
    if widths != sorted(widths, reverse=True):
        problems.append("overviews not from the largest to the smallest")
    starts = [s for s in first_data if s is not None]
    if starts != sorted(starts, reverse=True):
        problems.append("image data not stored from the smallest overview to the main image")
    with rasterio.open(path) as src:
        if src.tags(ns="IMAGE_STRUCTURE").get("LAYOUT") != "COG":
            problems.append("GDAL does not report LAYOUT=COG")
    return problems


def _plain_tiled_geotiff(path, array):
    """A tiled GeoTIFF with overviews added afterwards (their IFDs and data at the end)."""
    from rasterio.enums import Resampling

    with rasterio.open(
        path,
        "w",
        driver="GTiff",
        width=array.shape[1],
        height=array.shape[0],
        count=1,
        dtype="float32",
        tiled=True,
        blockxsize=256,
        blockysize=256,
        compress="deflate",
    ) as dst:
        dst.write(array[None])
        dst.build_overviews([2, 4], Resampling.average)


def test_cog_validator_rejects_a_plain_tiled_geotiff(tmp_path):
    height = _terrain((600, 560))
    _plain_tiled_geotiff(tmp_path / "plain.tif", height)
    problems = cog_problems(tmp_path / "plain.tif")
    # the old writer's layout: overview IFDs and data after the main image
    assert any("smallest overview" in p for p in problems), problems
    assert any("LAYOUT=COG" in p for p in problems), problems
    geotiff.write_geotiff(tmp_path / "cog.tif", height)
    assert cog_problems(tmp_path / "cog.tif") == []


def test_geotiff_is_cog_with_crs_nan_nodata_unit_and_overviews(tmp_path):
    height = _terrain((600, 560))
    height[10:20, 30:50] = np.nan
    transform, _ = geotiff.geotransform_from_corners(CORNERS, height.shape)
    path = tmp_path / "dem.tif"
    geotiff.write_geotiff(
        path, height, transform=transform, tags={"PRODUCT": "unit-test", "units": "m"}
    )
    back, profile = geotiff.read_geotiff(path)
    assert back.dtype == np.float32 and back.shape == height.shape
    np.testing.assert_array_equal(np.isnan(back), np.isnan(height))
    np.testing.assert_array_equal(back[~np.isnan(back)], height[~np.isnan(height)])
    assert math.isnan(profile["nodata"])
    assert profile["crs"] == geotiff.lunar_crs() and profile["crs"].is_geographic
    assert "1737400" in profile["crs"].to_wkt()
    assert profile["transform"].almost_equals(transform)
    # the COG driver halves until the overview fits one 256 px tile: 300x280, 150x140
    assert profile["overviews"] == [2, 4]
    assert profile["tags"]["PRODUCT"] == "unit-test"
    assert profile["units"] == ("m",) and profile["layout"] == "COG"
    assert cog_problems(path) == []
    with rasterio.open(path) as src:
        structure = src.tags(ns="IMAGE_STRUCTURE")
        assert structure["COMPRESSION"] == "DEFLATE" and structure["PREDICTOR"] == "3"
        assert src.block_shapes == [(256, 256)] and src.dtypes == ("float32",)
        assert np.isnan(src.read(1)).sum() == 200  # NaN on disk, no sentinel
        # the 2x overview (nodata-aware average) is NaN where its source pixels all are
        ovr = src.read(1, out_shape=(300, 280))
        assert np.isfinite(ovr[6:9, 16:24]).sum() < ovr[6:9, 16:24].size
    assert [p.name for p in tmp_path.iterdir()] == ["dem.tif"]  # no temp or sidecar left
    # an explicit unit wins over the tag; a finite nodata is still possible
    geotiff.write_geotiff(path, height, units="px", nodata=-32768.0, overviews=False)
    back, profile = geotiff.read_geotiff(path)
    assert profile["units"] == ("px",) and profile["nodata"] == -32768.0
    assert profile["overviews"] == [] and np.isnan(back[15, 40]) and cog_problems(path) == []


def test_geotiff_gcps_small_and_multiband(tmp_path):
    small = _terrain((12, 30))
    gcps = geotiff.gcps_from_corners(CORNERS, small.shape)
    geotiff.write_geotiff(tmp_path / "g.tif", small, gcps=gcps)
    back, profile = geotiff.read_geotiff(tmp_path / "g.tif")
    np.testing.assert_array_equal(back, small)
    assert profile["overviews"] == []  # smaller than one tile
    assert len(profile["gcps"]) == 4 and profile["gcps_crs"] == geotiff.lunar_crs()
    lr = profile["gcps"][3]
    assert (lr.row, lr.col, lr.x, lr.y) == (12, 30, 30.5, 9.3)
    assert cog_problems(tmp_path / "g.tif") == []
    stack = np.stack([small, 2 * small])
    geotiff.write_geotiff(
        tmp_path / "m.tif", stack, overviews=False, descriptions=["residual", "uncertainty"]
    )
    back, _ = geotiff.read_geotiff(tmp_path / "m.tif")
    assert back.shape == (2, 12, 30)
    np.testing.assert_array_equal(back[1], 2 * small)
    with rasterio.open(tmp_path / "m.tif") as src:
        assert src.descriptions == ("residual", "uncertainty")
    with pytest.raises(KaguyaDemError):
        geotiff.write_geotiff(
            tmp_path / "x.tif", small, transform=rasterio.Affine.identity(), gcps=gcps
        )
    with pytest.raises(KaguyaDemError):
        geotiff.write_geotiff(tmp_path / "x.tif", small, descriptions=["a", "b"])
    with pytest.raises(ImageError):
        geotiff.write_geotiff(tmp_path / "x.tif", small, dtype="uint8")  # not integers
    assert not (tmp_path / "x.tif").exists()


def test_longitudes_are_written_in_minus_180_to_180():
    np.testing.assert_allclose(
        geotiff.wrap_longitude_deg([0.0, 179.9, 180.0, 270.0, 359.9, -190.0]),
        [0.0, 179.9, -180.0, -90.0, -0.1, 170.0],
        atol=1e-9,
    )
    east = [(lat, lon + 180.0) for lat, lon in CORNERS]  # 210.0 .. 210.6 east = -150 .. -149.4
    t, _ = geotiff.geotransform_from_corners(east, (400, 300))
    assert t.c == pytest.approx(-150.0) and (t @ (300, 400))[0] == pytest.approx(-149.5)
    gcps = geotiff.gcps_from_corners(east, (400, 300))
    assert [g.x for g in gcps] == pytest.approx([-150.0, -149.4, -150.1, -149.5])
    # across 0/360: continuous, UL in [-180, 180)
    wrap = [(1.0, 359.9), (1.0, 0.1), (0.0, 359.9), (0.0, 0.1)]
    t, _ = geotiff.geotransform_from_corners(wrap, (100, 100))
    assert t.c == pytest.approx(-0.1) and (t @ (100, 0))[0] == pytest.approx(0.1)
    # across 180: continuous past 180 rather than a jump to -180
    date_line = [(1.0, 179.9), (1.0, 180.1), (0.0, 179.9), (0.0, 180.1)]
    t, _ = geotiff.geotransform_from_corners(date_line, (100, 100))
    assert t.c == pytest.approx(179.9) and t.a == pytest.approx(0.002)


def test_hillshade_geotiff_beside_the_png(tmp_path):
    ref = _terrain((300, 270), seed=4)
    noisy = ref + np.random.default_rng(2).normal(0, 3, ref.shape).astype(np.float32)
    noisy[:5] = np.nan
    transform, _ = geotiff.geotransform_from_corners(CORNERS, ref.shape)
    path = tmp_path / "hillshade.tif"
    dem_shade.write_hillshade_geotiff(
        path, {"compressed": noisy, "reference": ref}, 10.0, transform=transform
    )
    assert cog_problems(path) == []
    with rasterio.open(path) as src:
        assert src.dtypes == ("uint8", "uint8") and src.nodata == 0
        assert src.descriptions == ("compressed", "reference")
        assert src.crs == geotiff.lunar_crs() and src.transform.almost_equals(transform)
        raw = src.read()
    expected = dem_shade.hillshade_bytes(dem_shade.hillshade(ref, 10.0))
    np.testing.assert_array_equal(raw[1], expected)
    assert raw[1].min() >= 1  # 0 is reserved for no data
    # NaN heights (and their gradient neighbours) are no data
    assert (raw[0][:5] == 0).all() and (raw[0][6:] > 0).all()
    np.testing.assert_array_equal(
        dem_shade.hillshade_bytes(np.array([0.0, 0.5, 1.0, np.nan])), [1, 128, 255, 0]
    )
    with pytest.raises(ImageError):
        dem_shade.write_hillshade_geotiff(tmp_path / "x.tif", {"a": ref, "b": ref[:10]}, 10.0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["hillshade.tif"]


def test_hillshades_made_once_for_the_png_and_the_geotiff(tmp_path, monkeypatch):
    """Shades handed in are what both files show (not made again); the figure draws a large
    DEM from every n-th pixel, n the least that fits FIGURE_PX."""
    ref = _terrain((300, 270), seed=4)
    dems = {"compressed": ref + 1.0, "reference": ref}
    shades = dem_shade.hillshades(dems, 10.0)
    np.testing.assert_array_equal(shades["reference"], dem_shade.hillshade(ref, 10.0))
    made = tmp_path / "made.tif"
    dem_shade.write_hillshade_geotiff(made, dems, 10.0)

    def refuse(*args, **kwargs):
        raise AssertionError("hillshade made again")

    monkeypatch.setattr(dem_shade, "hillshades", refuse)
    monkeypatch.setattr(plots, "hillshades", refuse)
    given = tmp_path / "given.tif"
    dem_shade.write_hillshade_geotiff(given, dems, 10.0, shades=shades)
    with rasterio.open(made) as a, rasterio.open(given) as b:
        np.testing.assert_array_equal(a.read(), b.read())
    drawn, decimate = [], plots._decimated

    def record(image, max_px):
        drawn.append(decimate(image, max_px).shape)
        return decimate(image, max_px)

    monkeypatch.setattr(plots, "_decimated", record)
    plots.plot_hillshades(tmp_path / "hs.png", dems, 10.0, shades=shades, max_px=100)
    assert drawn == [(100, 90), (100, 90)]  # 300 x 270 at every 3rd pixel
    assert _png_size(tmp_path / "hs.png")[0] > 0


def test_figure_decimation():
    image = np.arange(4656 * 3208, dtype=np.float32).reshape(4656, 3208)
    small = plots._decimated(image, plots.FIGURE_PX)
    np.testing.assert_array_equal(small, image[::5, ::5])  # 4656 / 1024 -> every 5th
    assert max(small.shape) <= plots.FIGURE_PX
    assert plots._decimated(image[:1024, :900], plots.FIGURE_PX).shape == (1024, 900)
    assert plots._decimated(image, None) is image


def test_synthetic_truth_dem_is_a_cog_in_metres(tmp_path):
    from kaguyadem.scene import synth

    pair = synth.make_pair(3, (64, 64))
    paths = products.write_pair(pair, tmp_path)
    for key, unit in (("truth_dem", "m"), ("truth_disparity", "px")):
        assert cog_problems(paths[key]) == [], key
        back, profile = geotiff.read_geotiff(paths[key])
        assert math.isnan(profile["nodata"]) and profile["units"] == (unit,)
        assert profile["crs"] == geotiff.lunar_crs() and profile["dtype"] == "float32"
        assert -180.0 <= profile["transform"].c < 180.0


def test_lunar_crs_is_moon_sphere():
    crs = geotiff.lunar_crs()
    assert crs.is_geographic
    wkt = crs.to_wkt()
    assert "1737400" in wkt and ("Moon" in wkt)


def test_write_into_unwritable_folder_names_folder(tmp_path):
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("I am a file")
    for target in (blocker / "dem.tif", blocker / "sub" / "dem.tif"):
        with pytest.raises(KaguyaDemError) as info:
            geotiff.write_geotiff(target, np.zeros((16, 16), np.float32))
        assert str(blocker) in str(info.value) and "\n" not in str(info.value)
    with pytest.raises(ImageError):
        geotiff.read_geotiff(tmp_path / "missing.tif")
    bad = tmp_path / "bad.tif"
    bad.write_bytes(b"not a tiff at all")
    with pytest.raises(ImageError) as info:
        geotiff.read_geotiff(bad)
    assert str(bad) in str(info.value)


# ------------------------------------------------------------------------------ terrain


@pytest.mark.parametrize("baseline", [None, 10.0, 30.0, 25.0])
def test_slope_on_analytic_plane(baseline):
    y, x = np.mgrid[0:40, 0:50].astype(np.float64) * 10.0
    plane = 0.1 * x
    s = dem_shade.slope_deg(plane, 10.0, baseline)
    interior = s[3:-3, 3:-3]
    np.testing.assert_allclose(interior, math.degrees(math.atan(0.1)), atol=1e-4)
    tilted = 0.1 * x - 0.2 * y
    s2 = dem_shade.slope_deg(tilted, 10.0, baseline)[3:-3, 3:-3]
    np.testing.assert_allclose(s2, math.degrees(math.atan(math.hypot(0.1, 0.2))), atol=1e-4)


def test_slope_baselines_differ_on_rough_terrain():
    z = _terrain((80, 80), seed=5) * 0.5 + np.random.default_rng(1).normal(0, 2, (80, 80))
    s10 = dem_shade.slope_deg(z, 10.0, 10.0)
    s30 = dem_shade.slope_deg(z, 10.0, 30.0)
    # border: 1 px NaN at 10 m, 2 px at 30 m
    assert np.isnan(s10[0]).all() and np.isfinite(s10[1:-1, 1:-1]).all()
    assert np.isnan(s30[1]).all() and np.isfinite(s30[2:-2, 2:-2]).all()
    # the longer baseline averages out pixel-scale roughness
    assert np.nanmean(s30) < np.nanmean(s10)
    # 30 m formula by hand at one pixel
    gy = (z[21, 30] + z[22, 30] - z[19, 30] - z[18, 30]) / 60.0
    gx = (z[20, 31] + z[20, 32] - z[20, 29] - z[20, 28]) / 60.0
    assert s30[20, 30] == pytest.approx(math.degrees(math.atan(math.hypot(gx, gy))), abs=1e-4)


def test_hillshade_orientation_and_range():
    y, x = np.mgrid[0:30, 0:30].astype(np.float64) * 10.0
    flat = dem_shade.hillshade(np.zeros((30, 30)), 10.0, azimuth_deg=315, altitude_deg=45)
    np.testing.assert_allclose(flat, math.sin(math.radians(45)), atol=1e-6)
    # ground rising to the east faces west: lit by a western (270 deg) light, dark under an
    # eastern one (normal (-0.5, 0, 1)/|.| against light (+-cos45, 0, sin45))
    rising_east = 0.5 * x
    lit = dem_shade.hillshade(rising_east, 10.0, azimuth_deg=270.0, altitude_deg=45.0)
    unlit = dem_shade.hillshade(rising_east, 10.0, azimuth_deg=90.0, altitude_deg=45.0)
    c45 = math.cos(math.radians(45))
    np.testing.assert_allclose(lit, (0.5 * c45 + c45) / math.sqrt(1.25), atol=1e-6)
    np.testing.assert_allclose(unlit, (-0.5 * c45 + c45) / math.sqrt(1.25), atol=1e-6)
    # ground rising to the north (decreasing line index) faces south
    rising_north = -0.5 * y
    south = dem_shade.hillshade(rising_north, 10.0, azimuth_deg=180.0).mean()
    north = dem_shade.hillshade(rising_north, 10.0, azimuth_deg=0.0).mean()
    assert south > 0.9 > 0.4 > north
    shade = dem_shade.hillshade(_terrain(), 10.0)
    assert shade.dtype == np.float32 and 0.0 <= shade.min() and shade.max() <= 1.0


# ------------------------------------------------------------------------------ metrics


def test_nmad_rmse_on_hand_made_arrays():
    ref = np.zeros((4, 4), np.float32)
    height = np.array(
        [[1, -1, 1, -1], [1, -1, 1, -1], [1, -1, 1, -1], [3, -1, 1, np.nan]], np.float32
    )
    m = metrics.dem_metrics(height, ref, spacing_m=10.0)
    e = height[np.isfinite(height)].astype(np.float64)
    assert m["n_pixels"] == 15
    # e: seven 1, seven -1, one 3
    assert m["rmse_m"] == pytest.approx(math.sqrt((7 + 7 + 9) / 15))
    assert m["mean_m"] == pytest.approx(e.mean()) and m["mean_m"] == pytest.approx(3 / 15)
    # median 1 (8th of 15 sorted); |e - 1| = 0 x7, 2 x8 -> median 2
    assert m["median_m"] == 1.0 and m["nmad_m"] == pytest.approx(1.4826 * 2)
    assert metrics.nmad(np.array([1.0, 2.0, 3.0, 4.0, 100.0])) == pytest.approx(1.4826 * 1.0)
    for key in ("slope_rmse_deg_10m", "slope_medae_deg_10m", "slope_rmse_deg_30m"):
        assert key in m


def test_dem_metrics_slope_error_of_known_tilt():
    y, x = np.mgrid[0:40, 0:40].astype(np.float64) * 10.0
    ref = np.zeros_like(x)
    tilted = 0.05 * x + 1.0
    m = metrics.dem_metrics(tilted, ref, spacing_m=10.0, dn=np.full(x.shape, 500.0))
    expected = math.degrees(math.atan(0.05))
    assert m["slope_rmse_deg_10m"] == pytest.approx(expected, abs=1e-6)
    assert m["slope_medae_deg_30m"] == pytest.approx(expected, abs=1e-6)
    assert m["mean_m"] == pytest.approx(np.mean(tilted))
    assert m["dn_band"] == "388-776" and m["mean_dn"] == 500.0


def test_dem_metrics_by_band():
    shape = (64, 256)
    dn = np.empty(shape, np.float32)
    dn[:, :64], dn[:, 64:128], dn[:, 128:192], dn[:, 192:] = 100, 250, 600, 900
    ref = _terrain(shape, seed=7)
    err = np.zeros(shape, np.float32)
    err[:, :64], err[:, 64:128], err[:, 128:192], err[:, 192:] = 4.0, 3.0, 2.0, 1.0
    table = metrics.dem_metrics_by_band(ref + err, ref, dn, 10.0)
    assert isinstance(table, pd.DataFrame)
    assert list(table["band"]) == ["<155", "155-388", "388-776", ">=776", "all"]
    rows = table.set_index("band")
    # box-mean of 32 px blurs band edges by 16 px: centres of each strip are pure
    for band, value in zip(["<155", "155-388", "388-776", ">=776"], [4, 3, 2, 1], strict=True):
        assert rows.loc[band, "median_m"] == pytest.approx(value, abs=1e-5)
        assert rows.loc[band, "n_pixels"] == pytest.approx(64 * 64, rel=0.3)
    assert rows.loc["all", "n_pixels"] == 64 * 256
    assert rows.loc["all", "rmse_m"] == pytest.approx(
        math.sqrt(np.mean(err.astype(float) ** 2)), rel=1e-5
    )
    assert rows["n_pixels"].iloc[:4].sum() == 64 * 256
    dark = metrics.dem_metrics_by_band(ref + err, ref, np.full(shape, 50.0), 10.0).set_index("band")
    assert dark.loc[">=776", "n_pixels"] == 0 and math.isnan(dark.loc[">=776", "rmse_m"])


def test_local_mean_dn_is_nan_aware():
    dn = np.full((40, 40), 200.0)
    dn[:, :20] = np.nan
    local = metrics.local_mean_dn(dn, 8)
    assert np.all(local[:, 20:] == pytest.approx(200.0))
    assert np.isnan(local[:, :15]).all()


# ------------------------------------------------------------------------------ plots


def _png_size(path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return int.from_bytes(data[16:20], "big"), int.from_bytes(data[20:24], "big")


def test_plots_write_pngs(tmp_path):
    ref = _terrain((64, 64), seed=2)
    noisy = ref + np.random.default_rng(0).normal(0, 3, ref.shape).astype(np.float32)
    corrected = ref + 0.3 * (noisy - ref)
    dems = {"compressed": noisy, "corrected": corrected, "reference": ref}
    plots.plot_hillshades(tmp_path / "hs.png", dems, 10.0, suptitle="test")
    w, h = _png_size(tmp_path / "hs.png")
    assert w > 2.5 * h
    errors, slopes = metrics.error_maps({"compressed": noisy, "corrected": corrected}, ref, 10.0)
    assert np.nanstd(errors["corrected"]) < np.nanstd(errors["compressed"])
    assert np.nanstd(slopes["corrected"]) < np.nanstd(slopes["compressed"])
    plots.plot_error_maps(tmp_path / "err.png", errors, slope_errors=slopes, slope_baseline_m=30)
    w2, h2 = _png_size(tmp_path / "err.png")
    assert w2 > 0 and h2 > 0.5 * w2 / 2
    assert sorted(p.name for p in tmp_path.iterdir()) == ["err.png", "hs.png"]
