"""The archive as a map: product footprints as lon/lat polygons (``kaguyadem.dem.footprint``),
``footprints.geojson`` (``kaguyadem.stages.maps.footprints_stage``) read by GDAL/OGR
(pyogrio) and geopandas, and the alignment columns of ``apply_all``'s summary."""

from __future__ import annotations

import json

import numpy as np
import pandas as pd
import pytest
from shapely.geometry import Point, shape

from kaguyadem.dem.align import ALIGNMENT_COLUMNS, alignment_columns
from kaguyadem.dem.footprint import footprint_geometry, footprint_lonlat
from kaguyadem.dem.mapproj import image_to_lonlat
from kaguyadem.errors import KaguyaDemError
from kaguyadem.io import pds
from kaguyadem.scene import products, synth


def _corners(lat0, lon0, dlat, dlon):
    """(lat, lon) of UL, UR, LL, LR of a small north-up box."""
    return [
        (lat0 + dlat, lon0 - dlon),
        (lat0 + dlat, lon0 + dlon),
        (lat0 - dlat, lon0 - dlon),
        (lat0 - dlat, lon0 + dlon),
    ]


def test_the_outline_runs_through_the_corners_on_the_placement_of_the_dem():
    corners = _corners(-40.0, 20.0, 0.4, 0.3)
    lon, lat = footprint_lonlat(corners, (300, 200), points_per_edge=10)
    assert lon.size == 40
    for i, (r, c) in zip((0, 10, 20, 30), ((0, 0), (0, 200), (300, 200), (300, 0)), strict=True):
        want = image_to_lonlat(corners, (300, 200), np.array(r), np.array(c))
        assert (lon[i], lat[i]) == pytest.approx((float(want[0]), float(want[1])))


def test_a_plain_footprint_is_one_counter_clockwise_polygon():
    geom = footprint_geometry(*footprint_lonlat(_corners(5.0, 40.0, 0.3, 0.2), (100, 100)))
    poly = shape(geom)
    assert geom["type"] == "Polygon" and poly.is_valid
    assert poly.exterior.is_ccw
    assert poly.bounds == pytest.approx((39.8, 4.7, 40.2, 5.3), abs=1e-3)


def test_an_antimeridian_footprint_is_cut_into_two_valid_parts():
    lon, lat = footprint_lonlat(_corners(-30.0, 179.95, 0.2, 0.1), (100, 100))
    geom = footprint_geometry(lon, lat)
    multi = shape(geom)
    assert geom["type"] == "MultiPolygon" and multi.is_valid and len(multi.geoms) == 2
    for part in multi.geoms:
        x0, _, x1, _ = part.bounds
        assert -180.0 <= x0 and x1 <= 180.0 and part.exterior.is_ccw
    # the parts together are the footprint: its area on the unwrapped plane
    assert multi.area == pytest.approx(0.2 * 0.4, rel=1e-3)


@pytest.mark.parametrize("pole", [-1, 1])
def test_a_footprint_around_a_pole_is_one_valid_polygon_holding_the_pole(pole):
    lat = pole * 89.9
    corners = [(lat, -45.0), (lat, 45.0), (lat, -135.0), (lat, 135.0)]
    if pole > 0:  # viewed from the north, UL -> UR runs the other way round
        corners = [(lat, 45.0), (lat, -45.0), (lat, 135.0), (lat, -135.0)]
    geom = footprint_geometry(*footprint_lonlat(corners, (100, 100)))
    poly = shape(geom)
    assert geom["type"] == "Polygon" and poly.is_valid
    assert poly.bounds[0] == -180.0 and poly.bounds[2] == 180.0
    assert poly.intersects(Point(0.0, pole * 90.0))
    assert poly.contains(Point(10.0, pole * 89.99))


def test_bad_rings_are_refused():
    with pytest.raises(KaguyaDemError):
        footprint_geometry(np.array([0.0, 1.0]), np.array([0.0, 1.0]))
    with pytest.raises(KaguyaDemError):
        footprint_lonlat([(0, 0)] * 3, (10, 10))


ALIGN = {
    "shift_m": {"x": 30.1, "y": -19.8, "z": 99.7},
    "tilt_m_per_m": {"x": 2e-5, "y": -1e-5},
    "cells": 1234,
    "before": {"nmad": 12.0},
    "after": {"mean": 0.1, "median": 0.05, "std": 3.1, "nmad": 2.9, "rmse": 3.2, "abs_p84": 4.4},
}


def test_alignment_columns_are_the_records_values():
    row = alignment_columns(ALIGN)
    assert list(row) == list(ALIGNMENT_COLUMNS)
    assert row["align_dx_m"] == 30.1 and row["align_dz_m"] == 99.7
    assert row["after_nmad_m"] == 2.9 and row["before_nmad_m"] == 12.0
    with pytest.raises(KaguyaDemError, match="not an alignment record"):
        alignment_columns({"shift_m": {}})


def test_footprints_geojson_reads_with_pyogrio_and_geopandas(tmp_path):
    pyogrio = pytest.importorskip("pyogrio")
    gpd = pytest.importorskip("geopandas")
    from kaguyadem.dem.geometry import label_geometry
    from kaguyadem.stages.maps import footprints_stage

    rows, pair_rows = [], []
    for i, (lat, lon) in enumerate(((-30.0, 179.99), (10.0, 40.0))):
        pair = synth.make_pair(20 + i, (64, 64), latitude=lat, longitude=lon)
        paths = products.write_pair(pair, tmp_path / f"p{i}")
        pid = f"pair{i}"
        (tmp_path / pid).mkdir()
        (tmp_path / pid / "info.json").write_text("{}")
        (tmp_path / pid / "align.json").write_text(json.dumps(ALIGN))
        pair_rows.append({"pair_id": pid, "tc1_path": str(paths["tc1_lbl"])})
        rows.append(
            {
                "pair_id": pid,
                "q_table_id": "SF008S_A",
                "table_source": ["registry", "estimated"][i],
                "valid_fraction": 0.9,
                "residual_sd_px": 0.05,
                **alignment_columns(ALIGN),
            }
        )
    pd.DataFrame(rows).to_csv(tmp_path / "summary.csv", index=False)
    pd.DataFrame(pair_rows).to_csv(tmp_path / "pairs.csv", index=False)
    out = tmp_path / "footprints.geojson"
    footprints_stage(
        summary=str(tmp_path / "summary.csv"),
        pairs=str(tmp_path / "pairs.csv"),
        infos=[str(tmp_path / f"pair{i}" / "info.json") for i in range(2)],
        aligns=[str(tmp_path / f"pair{i}" / "align.json") for i in range(2)],
        out=str(out),
    )
    info = pyogrio.read_info(out)
    assert info["features"] == 2
    frame = gpd.read_file(out)
    assert frame.geometry.is_valid.all()
    assert list(frame.geometry.geom_type) == ["MultiPolygon", "Polygon"]
    assert list(frame["table_source"]) == ["registry", "estimated"]
    label = pds.read_label(pair_rows[0]["tc1_path"])
    m_per_px = abs(label_geometry(label).height_m_per_px)
    assert frame["predicted_noise_m"].iloc[0] == pytest.approx(0.05 * m_per_px)
    assert frame["after_nmad_m"].tolist() == [2.9, 2.9]
