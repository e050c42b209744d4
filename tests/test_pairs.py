"""Pair selection: footprint overlap, stereo/mono rules, spread selection, rejections."""

from __future__ import annotations

import numpy as np
import pandas as pd
import pytest

from kaguyadem.errors import PairError
from kaguyadem.io import pds
from kaguyadem.io.pairs import (
    PairLimits,
    footprint_overlap,
    read_pairs,
    select_pairs,
    spread_select,
)


def _label(inst, lat, lon, rev=100, mode="W", q=None, inc=50.0, az=90.0, half=0.5):
    pid = f"{inst}{mode}2B0_01_{rev:05d}{'N' if lat >= 0 else 'S'}{abs(round(lat * 10)):03d}E{round(lon * 10) % 3600:04d}"
    return pds.TCLabel(
        product_id=pid,
        instrument_id=inst,
        lines=0,
        line_samples=0,
        revolution_number=rev,
        corners=[
            (lat + half, lon - 0.2),
            (lat + half, lon + 0.2),
            (lat - half, lon - 0.2),
            (lat - half, lon + 0.2),
        ],
        scene_center_latitude=lat,
        scene_center_longitude=lon,
        incidence_angle=inc,
        solar_azimuth_angle=az,
        q_table_id=q,
        compression_type="DCT_DECOMPRESSED" if q else "N/A",
    )


def _write(folder, label, name=None):
    dn = np.full((8, 8), 500.0, np.float32)
    return pds.write_product(folder / f"{name or label.product_id}.lbl", dn, label)


def test_overlap_geometry():
    a = _label("TC1", 10.0, 20.0)
    assert footprint_overlap(a, _label("TC2", 10.0, 20.0)) == pytest.approx(1.0)
    assert footprint_overlap(a, _label("TC2", 10.5, 20.0)) == pytest.approx(0.5, abs=1e-12)
    assert footprint_overlap(a, _label("TC2", 12.0, 20.0)) == 0.0
    # across the 0/360 meridian
    b, c = _label("TC1", 0.0, 359.9), _label("TC2", 0.0, 0.1)
    assert footprint_overlap(b, c) == pytest.approx(0.5, abs=1e-12)  # measured: exact


def test_select_pairs_stereo_and_rejections(tmp_path):
    _write(tmp_path, _label("TC1", 10.0, 20.0, rev=100))
    _write(tmp_path, _label("TC2", 10.1, 20.0, rev=100))  # partner (overlap 0.9)
    _write(tmp_path, _label("TC2", 10.0, 20.0, rev=101))  # full overlap, other revolution
    _write(tmp_path, _label("TC1", -30.0, 50.0, rev=200))
    _write(tmp_path, _label("TC2", -30.0, 50.0, rev=200, q="SF008S_A"))  # compressed
    _write(tmp_path, _label("TC1", 40.0, 10.0, rev=300))
    _write(tmp_path, _label("TC2", 40.8, 10.0, rev=300))  # overlap 0.2 < 0.5
    (tmp_path / "junk.lbl").write_text("not a label\n")
    pairs, rejected = select_pairs(tmp_path, PairLimits(min_overlap=0.5))
    assert list(pairs["pair_id"]) == ["00100N100E0200"]
    row = pairs.iloc[0]
    assert row["overlap_fraction"] == pytest.approx(0.9, abs=1e-12)  # measured: exact
    assert "00100" in row["tc2_path"]
    reasons = " | ".join(rejected["reason"])
    assert "compressed (Q_TABLE_ID=SF008S_A)" in reasons
    assert "below min_overlap" in reasons
    assert "not a PDS3 label" in reasons
    assert len(rejected) == 6  # compressed, junk, 2 unpaired TC1, 2 unpaired TC2


def test_mono_mode_limits(tmp_path):
    _write(tmp_path, _label("TC1", 5.0, 5.0, rev=10, mode="S", inc=40.0))
    _write(tmp_path, _label("TC2", 5.0, 5.0, rev=20, mode="S", inc=70.0))  # incidence too far
    with pytest.raises(PairError, match="no valid stereo pair"):
        select_pairs(tmp_path, PairLimits(max_incidence_diff_deg=10))
    pairs, _ = select_pairs(tmp_path, PairLimits(max_incidence_diff_deg=40))
    assert pairs.iloc[0]["pair_id"].endswith("_r00020")


def test_empty_catalog_is_an_error(tmp_path):
    with pytest.raises(PairError, match="holds no TC product") as err:
        select_pairs(tmp_path)
    assert str(tmp_path) in str(err.value)


def test_spread_select_covers_latitudes():
    frame = pd.DataFrame(
        {
            "latitude": [-60, -59, -58, 0, 1, 2, 60, 61],
            "incidence_deg": [50] * 8,
            "overlap_fraction": [0.9] * 8,
        }
    )
    chosen = spread_select(frame, 3)
    bands = sorted(np.digitize(chosen["latitude"], [-30, 30]).tolist())
    assert bands == [0, 1, 2]  # one pair from each latitude band


def test_read_pairs_checks(tmp_path):
    good = tmp_path / "p.csv"
    pd.DataFrame({"pair_id": ["a", "b"], "tc1_path": ["x", "y"], "tc2_path": ["u", "v"]}).to_csv(
        good, index=False
    )
    assert list(read_pairs(good)["pair_id"]) == ["a", "b"]
    bad = tmp_path / "bad.csv"
    pd.DataFrame({"pair_id": ["a", "a"], "tc1_path": ["x", "y"], "tc2_path": ["u", "v"]}).to_csv(
        bad, index=False
    )
    with pytest.raises(PairError, match="duplicate"):
        read_pairs(bad)
    with pytest.raises(PairError, match="not found"):
        read_pairs(tmp_path / "none.csv")
