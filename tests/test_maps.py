"""Map-projected DEMs and their alignment to a reference (``kaguyadem.dem.mapproj``,
``kaguyadem.dem.align``, ``kaguyadem.stages.maps``).

Placement is judged by the synthetic generator's own ground coordinates
(:func:`kaguyadem.scene.synth.terrain_latlon`: its ground frame and the rows its renderer
hits), not by the DEM code's: at ~85 deg S and near the equator the map-projected cells lie
within 0.5 posting (median) and 1 posting (95th percentile) of where the generator put the
terrain; the corner affine of the image-geometry DEMs is measured beside them.
"""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
import rasterio
from affine import Affine

from kaguyadem.dem import mapproj
from kaguyadem.dem.align import difference_stats, fit_alignment
from kaguyadem.dem.geometry import label_geometry
from kaguyadem.dem.reference import sldem_like_reference
from kaguyadem.errors import KaguyaDemError
from kaguyadem.io.geotiff import geotransform_from_corners, read_geotiff, write_geotiff
from kaguyadem.scene import labels, synth, terrain

POSTING_M = 10.0
SHAPE = (160, 160)


@pytest.fixture(scope="module", params=[-85.0, 0.5], ids=["85S", "equator"])
def pair(request):
    return synth.make_pair(3, SHAPE, latitude=request.param, longitude=40.0)


def _offsets(pair, x, y):
    glat, glon = synth.terrain_latlon(pair)
    crs = mapproj.projection_crs(pair.tc1_label.scene_center_latitude, 40.0)
    gx, gy = mapproj.lonlat_to_map(crs, glon, glat)
    return np.hypot(x - gx, y - gy), (gx, gy), crs


def test_placement_against_the_generator(pair):
    label, geom = pair.tc1_label, label_geometry(pair.tc1_label)
    crs = mapproj.projection_crs(label.scene_center_latitude, label.scene_center_longitude)
    x, y = mapproj.pixel_centres_on_map(pair.dem_m, label.corners, geom, crs)
    off, (gx, gy), _ = _offsets(pair, x, y)
    # measured: median 0.004 m, p95 0.012 m at 85 S; 0.004 / 0.006 m at the equator
    assert np.median(off) <= 0.5 * POSTING_M and np.percentile(off, 95) <= POSTING_M
    assert np.percentile(off, 95) < 0.1
    # today's corner affine, at the pixel centres, without the height shift
    t, _ = geotransform_from_corners(label.corners, SHAPE)
    cols, rows = np.meshgrid(np.arange(SHAPE[1]) + 0.5, np.arange(SHAPE[0]) + 0.5)
    lon, lat = t @ (cols, rows)
    ax, ay = mapproj.lonlat_to_map(crs, lon, lat)
    affine_off = np.hypot(ax - gx, ay - gy)
    # measured: median 5.3 m, p95 14.5 m (85 S); 4.9 / 13.3 m (equator): the relief's shift
    assert np.median(affine_off) > 10 * np.median(off)
    # the raster: the grid sampled where the generator put each pixel's terrain gives back
    # the truth height (linear interpolation of 10 m cells; relief SD 25 m)
    grid = mapproj.map_project(pair.dem_m, label.corners, geom, crs=crs, posting_m=POSTING_M)
    ci, ri = ~grid.transform @ (gx, gy)
    z = mapproj._bilinear_valid(grid.bands[0].astype(float), ri - 0.5, ci - 0.5)
    dz = np.abs(z - pair.dem_m)
    assert np.nanmedian(dz) < 0.5 and np.nanpercentile(dz, 95) < 1.5  # measured 0.29 / 0.95
    # no holes: every cell inside the footprint (1 cell in from its edge) has a height
    inner_lon, inner_lat = mapproj.map_to_lonlat(
        crs,
        *(
            grid.transform
            @ np.meshgrid(
                np.arange(grid.bands.shape[2]) + 0.5, np.arange(grid.bands.shape[1]) + 0.5
            )
        ),
    )
    r, c = mapproj.lonlat_to_image(label.corners, SHAPE, inner_lon, inner_lat)
    margin = 2.0 + abs(np.nanmax(np.abs(pair.dem_m))) * math.tan(math.radians(20)) / geom.m_per_line
    inside = (r > margin) & (r < SHAPE[0] - margin) & (c > 2) & (c < SHAPE[1] - 2)
    assert inside.sum() > 0.5 * pair.dem_m.size / (POSTING_M / pair.m_per_sample) ** 2
    assert np.isfinite(grid.bands[0][inside]).all()


def test_the_placement_inverts():
    corners = labels.footprint_corners(-85.0, 300.0, (3208, 4656), 10.4, 5.3)
    rows = np.array([0.0, 100.5, 3208.0, 1604.0, -50.0])
    cols = np.array([0.0, 4000.25, 4656.0, 2328.0, 5000.0])
    lon, lat = mapproj.image_to_lonlat(corners, (3208, 4656), rows, cols)
    r, c = mapproj.lonlat_to_image(corners, (3208, 4656), lon, lat)
    np.testing.assert_allclose(r, rows, atol=1e-6)
    np.testing.assert_allclose(c, cols, atol=1e-6)
    # the corners themselves
    lon, lat = mapproj.image_to_lonlat(
        corners, (3208, 4656), [0, 0, 3208, 3208], [0, 4656, 0, 4656]
    )
    np.testing.assert_allclose(lat, [c[0] for c in corners], atol=1e-9)
    np.testing.assert_allclose(lon % 360, [c[1] for c in corners], atol=1e-9)


def test_full_scene_placement_against_the_corner_affine():
    """A whole 3208 x 4656 scene at 10 m / 5.3 m, flat: the generator's ground frame against
    the great-circle placement and the corner affine (the issue's table)."""
    shape = (3208, 4656)
    rows, cols = np.meshgrid(
        np.arange(0, 3208, 16) + 0.5, np.arange(0, 4656, 16) + 0.5, indexing="ij"
    )
    for lat0, want_affine in ((-85.0, 300.0), (0.0, 0.1)):
        corners = labels.footprint_corners(lat0, 40.0, shape, 10.4, 5.3)
        glat, glon = labels.ground_latlon(lat0, 40.0, shape, 10.4, 5.3, rows, cols)
        crs = mapproj.projection_crs(lat0, 40.0)
        gx, gy = mapproj.lonlat_to_map(crs, glon, glat)
        lon, lat = mapproj.image_to_lonlat(corners, shape, rows, cols)
        off = np.hypot(*(np.subtract(mapproj.lonlat_to_map(crs, lon, lat), (gx, gy))))
        assert np.percentile(off, 95) < 1.0  # measured 0.4 m (85 S), 0.0 m (equator)
        t, _ = geotransform_from_corners(corners, shape)
        ax, ay = mapproj.lonlat_to_map(crs, *(t @ (cols, rows)))
        assert np.median(np.hypot(ax - gx, ay - gy)) > want_affine


def test_projection_choice():
    assert mapproj.projection_crs(-85.0, 10.0).to_authority() == ("IAU_2015", "30135")
    assert mapproj.projection_crs(62.0, 10.0).to_authority() == ("IAU_2015", "30130")
    eqc = mapproj.projection_crs(20.4, 190.2)
    assert eqc.is_projected and "Moon (2015)" in eqc.geodetic_crs.name
    assert eqc.to_dict()["lat_ts"] == 20 and eqc.to_dict()["lon_0"] == -170
    assert mapproj.projection_crs(0, 0, "IAU_2015:30110").to_authority() == ("IAU_2015", "30110")
    for bad in ("EPSG:3857", "IAU_2015:30100", "not a crs"):
        with pytest.raises(KaguyaDemError):
            mapproj.projection_crs(0.0, 0.0, bad)


def test_map_dem_geotiff_is_an_iau_cog(tmp_path, pair):
    label, geom = pair.tc1_label, label_geometry(pair.tc1_label)
    crs = mapproj.projection_crs(label.scene_center_latitude, label.scene_center_longitude)
    grid = mapproj.map_project(pair.dem_m, label.corners, geom, crs=crs, posting_m=POSTING_M)
    out = tmp_path / "dem_map.tif"
    write_geotiff(out, grid.bands, transform=grid.transform, crs=grid.rasterio_crs, units="m")
    data, profile = read_geotiff(out)
    assert profile["layout"] == "COG" and profile["units"] == ("m",)
    assert "Moon (2015)" in profile["crs"].to_wkt()
    with rasterio.open(out) as src:
        assert src.res == (POSTING_M, POSTING_M)
        from pyproj import CRS

        # the CRS read back maps the Moon as the one written (GDAL rewrites its WKT)
        back = CRS.from_wkt(src.crs.to_wkt())
        assert "Moon (2015)" in back.ellipsoid.name
        lon, lat = (
            np.array([39.0, 40.0, 41.5]),
            np.array([-84.9, -85.0, -85.1]) + pair.tc1_label.scene_center_latitude + 85.0,
        )
        np.testing.assert_allclose(
            mapproj.lonlat_to_map(back, lon, lat),
            mapproj.lonlat_to_map(grid.crs, lon, lat),
            atol=1e-6,
        )
    np.testing.assert_array_equal(np.isfinite(data), np.isfinite(grid.bands[0]))


# --------------------------------------------------------------------------- alignment
def _truth_grid(n: int, seed: int = 1):
    rng = np.random.default_rng(seed)
    truth = terrain.fractal_relief(rng, (n, n), POSTING_M, 30.0, 0.85)
    return truth, Affine(POSTING_M, 0, 1000.0, 0, -POSTING_M, 50000.0), rng


def _reference_on_grid(ref, ref_t, dem_t, shape, pad):
    from rasterio.crs import CRS
    from rasterio.warp import Resampling, reproject

    crs = CRS.from_user_input("IAU_2015:30135")
    dst = np.full((shape[0] + 2 * pad, shape[1] + 2 * pad), np.nan, np.float32)
    reproject(
        ref,
        dst,
        src_transform=ref_t,
        src_crs=crs,
        dst_transform=dem_t @ Affine.translation(-pad, -pad),
        dst_crs=crs,
        resampling=Resampling.bilinear,
        src_nodata=np.nan,
        dst_nodata=np.nan,
    )
    return dst


@pytest.mark.parametrize("noise_m", [0.0, 3.0])
def test_alignment_recovers_a_known_shift_and_tilt(noise_m):
    n = 200 if noise_m == 0 else 600
    truth, t, rng = _truth_grid(n)
    centre = (t.c + n * POSTING_M / 2, t.f - n * POSTING_M / 2)
    shift, tilt = (30.0, -20.0, 100.0), (2e-5, -1e-5)
    ref, ref_t = sldem_like_reference(
        truth, t, shift_m=shift, tilt=tilt, tilt_centre_m=centre, noise_m=noise_m, rng=rng
    )
    dem = truth - truth.mean()  # a relative DEM
    grid = _reference_on_grid(ref, ref_t, t, dem.shape, 20)
    al = fit_alignment(
        dem, grid, posting_m=POSTING_M, pad_cells=20, x0_m=t.c, y0_m=t.f, reference_posting_m=59.0
    )
    dz_known = (
        shift[2]
        + truth.mean()
        + tilt[0] * (al.centre_x_m - centre[0])
        + tilt[1] * (al.centre_y_m - centre[1])
    )
    assert math.hypot(al.dx_m - shift[0], al.dy_m - shift[1]) <= 3.0  # measured 0.26, 1.6 m
    assert abs(al.dz_m - dz_known) <= 0.5  # measured 0.003, 0.018 m
    # the tilt: within 1e-5 without noise (measured 2.1e-6); with 3 m of noise on a 6 km
    # scene its standard error is ~1.7e-5 (3 m / sqrt(cells) / the cells' SD of position)
    tol = 1e-5 if noise_m == 0 else 3 * 1.7e-5
    assert abs(al.tilt_x - tilt[0]) <= tol and abs(al.tilt_y - tilt[1]) <= tol


def test_difference_stats_are_numpy_on_the_cells():
    rng = np.random.default_rng(4)
    d = rng.normal(1.0, 2.0, (50, 40))
    d[rng.random(d.shape) < 0.2] = np.nan
    s = difference_stats(d)
    v = d[np.isfinite(d)]
    a = np.sort(np.abs(v))
    assert s["count"] == v.size
    assert s["mean"] == pytest.approx(np.mean(v)) and s["median"] == pytest.approx(np.median(v))
    assert s["std"] == pytest.approx(np.std(v)) and s["min"] == v.min() and s["max"] == v.max()
    assert s["abs_p16"] == pytest.approx(np.percentile(np.abs(v), 16))
    assert s["abs_p84"] == pytest.approx(np.percentile(np.abs(v), 84))
    assert s["abs_mean_smallest_75"] == pytest.approx(a[: math.ceil(0.75 * a.size)].mean())
    with pytest.raises(KaguyaDemError):
        difference_stats(np.full((3, 3), np.nan))


def test_apply_map_stage_aligns_to_a_reference(tmp_path):
    """The stage end to end: a relative DEM of a pair at 85 S, map-projected and aligned to an
    SLDEM-like reference made from the truth; align.json's statistics are numpy's on the
    cells of diff.tif."""
    from kaguyadem.scene.products import write_pair
    from kaguyadem.stages.maps import apply_map_stage

    pair = synth.make_pair(3, SHAPE, latitude=-85.0, longitude=40.0)
    files = write_pair(pair, tmp_path / "pair")
    label, geom = pair.tc1_label, label_geometry(pair.tc1_label)
    crs = mapproj.projection_crs(label.scene_center_latitude, label.scene_center_longitude)
    truth = mapproj.map_project(pair.dem_m, label.corners, geom, crs=crs, posting_m=POSTING_M)
    t = truth.transform
    centre = (
        t.c + truth.bands.shape[2] * POSTING_M / 2,
        t.f - truth.bands.shape[1] * POSTING_M / 2,
    )
    ref, ref_t = sldem_like_reference(
        truth.bands[0],
        t,
        shift_m=(30.0, -20.0, 100.0),
        tilt=(0.0, 0.0),
        tilt_centre_m=centre,
        noise_m=1.0,
        rng=np.random.default_rng(0),
    )
    write_geotiff(tmp_path / "ref.tif", ref, transform=ref_t, crs=truth.rasterio_crs, units="m")
    image_dem = tmp_path / "dem.tif"
    mean = float(np.nanmean(pair.dem_m))
    write_geotiff(image_dem, pair.dem_m - mean, tags={"relative": "True"}, units="m")
    out = {k: str(tmp_path / f"{k}.tif") for k in ("dem_map", "aligned", "diff")}
    apply_map_stage(
        image_dem=str(image_dem),
        tc1=str(files["tc1_lbl"]),
        dem=out["dem_map"],
        reference=str(tmp_path / "ref.tif"),
        aligned=out["aligned"],
        diff=out["diff"],
        align=str(tmp_path / "align.json"),
    )
    info = json.loads((tmp_path / "align.json").read_text())
    d, _ = read_geotiff(out["diff"])
    v = d[np.isfinite(d)].astype(np.float64)
    after = info["after"]
    assert after["count"] == v.size
    for key, want in (
        ("mean", v.mean()),
        ("median", np.median(v)),
        ("std", v.std()),
        ("min", v.min()),
        ("max", v.max()),
        ("abs_p16", np.percentile(np.abs(v), 16)),
        ("abs_p50", np.percentile(np.abs(v), 50)),
        ("abs_p84", np.percentile(np.abs(v), 84)),
        ("abs_mean_smallest_75", np.sort(np.abs(v))[: math.ceil(0.75 * v.size)].mean()),
    ):
        assert after[key] == pytest.approx(want, rel=1e-6, abs=1e-6), key
    shift = info["shift_m"]
    assert math.hypot(shift["x"] - 30.0, shift["y"] + 20.0) <= 3.0
    assert abs(shift["z"] - (100.0 + mean)) <= 0.5
    assert abs(after["median"]) < 0.5 and after["nmad"] < info["before"]["nmad"]
    aligned, profile = read_geotiff(out["aligned"])
    assert profile["tags"]["heights"].startswith("absolute")
    _, mp = read_geotiff(out["dem_map"])
    assert mp["tags"]["heights"] == "relative" and mp["layout"] == "COG"
