"""PDS3 label/image I/O: both label dialects, attached/detached/gzipped, bad inputs."""

from __future__ import annotations

import gzip
import json
from pathlib import Path
from string import Template

import numpy as np
import pytest

from kaguyadem.cli import main as cli_main
from kaguyadem.errors import ImageError, LabelError
from kaguyadem.io import pds, pvl_text

JAXA_LABEL = """PDS_VERSION_ID = "PDS3"
/* JAXA product-search style label (attached) */
RECORD_TYPE = "UNDEFINED"
^IMAGE = {offset} <BYTES>
PRODUCT_ID = "TC1W2B0_01_02936N034E0938"
INSTRUMENT_ID = "TC1"
REVOLUTION_NUMBER = 2936
SWATH_MODE_ID = "NOMINAL"
FIRST_PIXEL_NUMBER = 1
SENSOR_ON_OFF = {{"TC1:ON","TC2:ON"}}
CORRECTED_START_TIME = 2008-05-01T12:34:56.789
SPACECRAFT_ALTITUDE = 101.2 <km>
ILLUMINATION_CONDITION = "MORNING"
SATELLITE_MOVING_DIRECTION = -1
SCENE_CENTER_LATITUDE = 3.4 <deg>
SCENE_CENTER_LONGITUDE = 93.8 <deg>
UPPER_LEFT_LATITUDE = 3.9 <deg>
UPPER_LEFT_LONGITUDE = 93.6 <deg>
UPPER_RIGHT_LATITUDE = 3.9 <deg>
UPPER_RIGHT_LONGITUDE = 94.0 <deg>
LOWER_LEFT_LATITUDE = 2.9 <deg>
LOWER_LEFT_LONGITUDE = 93.6 <deg>
LOWER_RIGHT_LATITUDE = 2.9 <deg>
LOWER_RIGHT_LONGITUDE = 94.0 <deg>
INCIDENCE_ANGLE = 62.5 <deg>
EMISSION_ANGLE = 15.1 <deg>
PHASE_ANGLE = 70.2 <deg>
SOLAR_AZIMUTH_ANGLE = 101.0 <deg>
SCENE_AVERAGE_DN = 812.5
SCENE_STDEV_DN = 120.25
OBJECT = IMAGE
  ENCODING_TYPE = "DCT_DECOMPRESSED"
  LINES = {lines}
  LINE_SAMPLES = {samples}
  SAMPLE_TYPE = {sample_type}
  SAMPLE_BITS = 16
  SCALING_FACTOR = 1.0
  OFFSET = 0.0
  INVALID_VALUE = (-20000, -21000, -22000, -23000)
  Q_TABLE_ID = "SF008S_A"
  HUFFMAN_TABLE_ID = "HF008S_A"
  DATA_COMPRESSION_PERCENT_MEAN = 28.6
END_OBJECT = IMAGE
END
"""

ARCHIVE_LABEL = """PDS_VERSION_ID = PDS3
RECORD_TYPE = UNDEFINED
^IMAGE = ({image}, 1 <BYTES>)
PRODUCT_ID = TC2S2B0_01_06001S105E3450
INSTRUMENT_ID = TC2
REVOLUTION_NUMBER = 6001
LINE_EXPOSURE_DURATION = (3.25 <msec>)
UPPER_LEFT_LATITUDE = -10.0 <deg>
UPPER_LEFT_LONGITUDE = 344.8 <deg>
UPPER_RIGHT_LATITUDE = -10.0 <deg>
UPPER_RIGHT_LONGITUDE = 345.2 <deg>
LOWER_LEFT_LATITUDE = -11.0 <deg>
LOWER_LEFT_LONGITUDE = 344.8 <deg>
LOWER_RIGHT_LATITUDE = -11.0 <deg>
LOWER_RIGHT_LONGITUDE = 345.2 <deg>
INCIDENCE_ANGLE = (45.0 <deg>)
Object = IMAGE
  LINES = {lines}
  LINE_SAMPLES = {samples}
  SAMPLE_TYPE = MSB_INTEGER
  SAMPLE_BITS = 16
  SCALING_FACTOR = 2.0
  OFFSET = 10.0
  INVALID_VALUE = (-20000, -21000)
  COMPRESSION_TYPE = N/A
  Q_TABLE_ID = N/A
  DATA_COMPRESSION_PERCENT_MEAN = 100.0
End_Object
End
"""


def _counts(lines: int = 12, samples: int = 10) -> np.ndarray:
    rng = np.random.default_rng(3)
    counts = rng.integers(0, 3000, size=(lines, samples)).astype(np.int16)
    counts[1, 2] = -20000
    counts[5, 7] = -21000
    return counts


def _attached(path, counts, sample_type="MSB_INTEGER", truncate=0):
    lines, samples = counts.shape
    offset = 1
    for _ in range(3):  # the offset's own digits change the label length
        text = JAXA_LABEL.format(
            offset=offset, lines=lines, samples=samples, sample_type=sample_type
        )
        offset = len(text.encode()) + 1
    text = JAXA_LABEL.format(offset=offset, lines=lines, samples=samples, sample_type=sample_type)
    assert len(text.encode()) + 1 == offset
    dtype = ">i2" if sample_type == "MSB_INTEGER" else "<i2"
    data = text.encode() + counts.astype(dtype).tobytes()
    path.write_bytes(data[: len(data) - truncate])
    return path


def _detached(folder, counts, gz=False):
    img = folder / "tc2.img"
    raw = counts.astype(">i2").tobytes()
    if gz:
        with gzip.open(str(img) + ".gz", "wb") as fh:
            fh.write(raw)
    else:
        img.write_bytes(raw)
    lbl = folder / "tc2.lbl"
    lbl.write_text(
        ARCHIVE_LABEL.format(image="tc2.img", lines=counts.shape[0], samples=counts.shape[1])
    )
    return lbl


def test_jaxa_dialect_attached_label(tmp_path):
    counts = _counts()
    path = _attached(tmp_path / "TC1W2B0_01_02936N034E0938.img", counts)
    label = pds.read_label(path)
    assert label.product_id == "TC1W2B0_01_02936N034E0938"
    assert label.instrument_id == "TC1"
    assert label.revolution_number == 2936
    assert label.compressed and label.q_table_id == "SF008S_A"
    assert label.compression_type == "DCT_DECOMPRESSED"
    assert label.huffman_table_id == "HF008S_A"
    assert label.data_compression_percent_mean == pytest.approx(28.6)
    assert label.satellite_moving_direction == -1
    assert label.spacecraft_altitude_km == pytest.approx(101.2)
    assert label.corners[0] == (3.9, 93.6) and label.corners[3] == (2.9, 94.0)
    assert label.incidence_angle == pytest.approx(62.5)
    assert label.illumination_condition == "MORNING"
    assert label.corrected_start_time.startswith("2008-05-01T12:34:56")
    assert label.extra["SENSOR_ON_OFF"] == ["TC1:ON", "TC2:ON"]
    assert label.stereo_mode

    dn, label2 = pds.read_image(path)
    assert dn.dtype == np.float32 and dn.shape == counts.shape
    assert np.isnan(dn[1, 2]) and np.isnan(dn[5, 7])
    ok = np.isfinite(dn)
    np.testing.assert_array_equal(dn[ok], counts[ok].astype(np.float32))


def test_archive_dialect_detached_scaling_and_units(tmp_path):
    counts = _counts(9, 8)
    lbl = _detached(tmp_path, counts)
    label = pds.read_label(lbl)
    assert label.instrument_id == "TC2"
    assert not label.compressed and label.q_table_id is None
    assert label.compression_type == "N/A"
    assert label.data_compression_percent_mean == 100.0
    assert label.incidence_angle == 45.0  # one-element list with units
    assert label.extra["LINE_EXPOSURE_DURATION"] == 3.25
    assert label.units["LINE_EXPOSURE_DURATION"] == "msec"
    assert label.scaling_factor == 2.0 and label.offset == 10.0
    assert not label.stereo_mode
    for path in (lbl, tmp_path / "tc2.img"):  # the label or the image
        dn, _ = pds.read_image(path)
        ok = np.isfinite(dn)
        assert (~ok).sum() == 2
        np.testing.assert_array_equal(dn[ok], counts[ok])  # stored DN, not scaled
        radiance = pds.to_radiance(dn, label)
        assert radiance.dtype == np.float32 and np.isnan(radiance[~ok]).all()
        np.testing.assert_allclose(radiance[ok], counts[ok] * 2.0 + 10.0)


def test_gzipped_detached_image(tmp_path):
    counts = _counts()
    lbl = _detached(tmp_path, counts, gz=True)
    dn, _ = pds.read_image(lbl)
    dn2, _ = pds.read_image(tmp_path / "tc2.img.gz")
    np.testing.assert_array_equal(np.nan_to_num(dn), np.nan_to_num(dn2))
    assert np.nanmax(dn) == counts.max()


def test_lsb_samples(tmp_path):
    counts = _counts()
    path = _attached(tmp_path / "lsb.img", counts, sample_type="LSB_INTEGER")
    dn, _ = pds.read_image(path)
    ok = np.isfinite(dn)
    np.testing.assert_array_equal(dn[ok], counts[ok])


def test_write_product_round_trip_and_gdal(tmp_path):
    import rasterio

    rng = np.random.default_rng(0)
    dn = rng.uniform(100, 3000, size=(33, 17)).astype(np.float32)
    dn[4, 4] = np.nan
    label = pds.TCLabel(
        product_id="TC1W2B0_01_00100N123E0456",
        instrument_id="TC1",
        lines=0,
        line_samples=0,
        corners=[(12.4, 45.5), (12.4, 45.7), (12.2, 45.5), (12.2, 45.7)],
        incidence_angle=55.0,
        satellite_moving_direction=-1,
        revolution_number=100,
    )
    written = pds.write_product(tmp_path / "p.lbl", dn, label)
    assert written.lines == 33 and written.line_samples == 17
    back, lab = pds.read_image(tmp_path / "p.lbl")
    assert np.isnan(back[4, 4])
    np.testing.assert_array_equal(back[np.isfinite(dn)], np.round(dn[np.isfinite(dn)]))
    assert lab.corners == label.corners
    assert lab.satellite_moving_direction == -1 and lab.revolution_number == 100
    stored = np.round(dn[np.isfinite(dn)]).astype(np.float64)  # statistics of what is stored
    assert lab.scene_average_dn == round(float(stored.mean()), 3)
    assert (lab.scene_minimum_dn, lab.scene_maximum_dn) == (stored.min(), stored.max())
    with rasterio.open(tmp_path / "p.lbl") as ds:  # GDAL's PDS driver
        assert (ds.height, ds.width) == (33, 17)
        assert ds.read(1)[0, 0] == round(float(dn[0, 0]))
    assert not list(tmp_path.glob(".*tmp*"))  # no temporary files left behind


def test_truncated_image_is_one_line_error(tmp_path):
    path = _attached(tmp_path / "cut.img", _counts(), truncate=50)
    with pytest.raises(ImageError) as err:
        pds.read_image(path)
    msg = str(err.value)
    assert "\n" not in msg and str(path) in msg and "truncated" in msg


def test_label_without_lines(tmp_path):
    lbl = _detached(tmp_path, _counts())
    lbl.write_text("\n".join(ln for ln in lbl.read_text().splitlines() if "  LINES" not in ln))
    with pytest.raises(LabelError, match="no LINES") as err:
        pds.read_label(lbl)
    assert str(lbl) in str(err.value)


def test_unknown_sample_type(tmp_path):
    path = _attached(tmp_path / "x.img", _counts(), sample_type="VAX_REAL")
    with pytest.raises(LabelError, match="unknown SAMPLE_TYPE VAX_REAL"):
        pds.read_image(path)


def test_garbled_and_missing_label(tmp_path):
    bad = tmp_path / "bad.lbl"
    bad.write_text("PDS_VERSION_ID = PDS3\nOBJECT = IMAGE\n  LINES = = 3\nEND\n")
    with pytest.raises(LabelError) as err:
        pds.read_label(bad)
    assert str(bad) in str(err.value) and "\n" not in str(err.value)
    orphan = tmp_path / "orphan.img"
    orphan.write_bytes(b"\x00" * 64)
    with pytest.raises(LabelError, match="no PDS3 label"):
        pds.read_image(orphan)
    with pytest.raises(LabelError, match="file not found"):
        pds.read_label(tmp_path / "nope.lbl")


def test_cli_label_prints_json(tmp_path, capsys):
    lbl = _detached(tmp_path, _counts())
    assert cli_main(["label", str(lbl)]) == 0
    fields = json.loads(capsys.readouterr().out)
    assert fields["product_id"] == "TC2S2B0_01_06001S105E3450"
    assert fields["compressed"] is False and fields["lines"] == 12
    assert cli_main(["label", str(tmp_path / "missing.lbl")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "missing.lbl" in err


# --- real-like Level-2B0 products (SCALING_FACTOR = 0.013), both dialects -------------------
DATA = Path(__file__).parent / "data"
#: dialect -> (label template in tests/data, product id, attached label?)
L2B0 = {
    "jaxa": ("l2b0_jaxa.lbl.tmpl", "TC1W2B0_01_01234N123E0234", True),
    "archive": ("l2b0_archive.lbl.tmpl", "TC2S2B0_01_05678S345E3012", False),
}
#: Compressed products: Q_TABLE_ID as reported for a real DCT product in issue 12; the real
#: HUFFMAN_TABLE_ID / ENCODING_TYPE values were not found in any source (docs/pds.md).
COMPRESSION = {
    "uncompressed": {"q_table": "N/A", "huffman_table": "N/A", "encoding": "N/A", "percent": 100.0},
    "dct": {"q_table": "SP_SPT_A", "huffman_table": "UNVERIFIED", "encoding": "UNVERIFIED",
            "percent": 31.4},
}  # fmt: skip
SATURATED, MINUS = -20000, -21000


def scene_dn(shape=(256, 256), mean_dn=820.0, seed=12, contrast=0.1) -> np.ndarray:
    """A textured scene of stored DN in the 10-bit range: slope-shaded fractal relief + noise."""
    rng = np.random.default_rng(seed)
    f = np.hypot(np.fft.fftfreq(shape[0])[:, None], np.fft.fftfreq(shape[1])[None, :])
    f[0, 0] = 1.0
    height = np.fft.ifft2(np.fft.fft2(rng.standard_normal(shape)) / f**1.6).real
    shade = np.gradient(height, axis=0)  # sun along the image lines
    dn = mean_dn * (1.0 + contrast * shade / shade.std()) + rng.normal(0.0, 3.0, shape)
    return np.clip(np.round(dn), 0, 1023)


def write_l2b0(folder, dialect="archive", compression="uncompressed", stored=None):
    """Write a real-like L2B0 product; return (path to read, stored int16 values)."""
    template, product_id, attached = L2B0[dialect]
    if stored is None:
        stored = scene_dn().astype(np.int16)
        stored[10:12, 200:203] = SATURATED
        stored[100, 7] = MINUS
    valid = stored[~np.isin(stored, (SATURATED, MINUS, -22000, -23000))]
    values, n = np.unique(valid, return_counts=True)
    comp = COMPRESSION[compression]
    fields = {
        "product_id": product_id, "lines": stored.shape[0], "samples": stored.shape[1],
        "last_pixel": 296 + stored.shape[1], "q_table": comp["q_table"],
        "huffman_table": comp["huffman_table"], "encoding": comp["encoding"],
        "compression_percent": f"{comp['percent']:.1f}", "scene_max": int(valid.max()),
        "scene_min": int(valid.min()), "scene_mean": f"{valid.mean():.1f}",
        "scene_stdev": f"{valid.std():.1f}", "scene_mode": int(values[np.argmax(n)]),
        "invalid_pixels": ", ".join(str(int((stored == c).sum())) for c in
                                    (SATURATED, MINUS, -22000, -23000)),
    }  # fmt: skip
    text = Template((DATA / template).read_text())
    image = stored.astype(">i2").tobytes()
    folder.mkdir(parents=True, exist_ok=True)
    if attached:
        offset = 1
        for _ in range(3):  # the offset's own digits change the label length
            label = text.substitute(fields, pointer=f"{offset} <BYTES>").encode()
            offset = len(label) + 1
        path = folder / f"{product_id}.img"
        path.write_bytes(label + image)
        assert pds.read_label(path).product_id == product_id
        return path, stored
    (folder / f"{product_id}.img").write_bytes(image)
    path = folder / f"{product_id}.lbl"
    path.write_text(text.substitute(fields, pointer=f"({product_id}.img, 1 <BYTES>)"))
    return path, stored


@pytest.mark.parametrize("compression", sorted(COMPRESSION))
@pytest.mark.parametrize("dialect", sorted(L2B0))
def test_l2b0_stored_dn_read_exactly(tmp_path, dialect, compression):
    path, stored = write_l2b0(tmp_path, dialect, compression)
    dn, label = pds.read_image(path)
    invalid = np.isin(stored, (SATURATED, MINUS))
    assert dn.dtype == np.float32 and np.isnan(dn).sum() == invalid.sum() == 7
    np.testing.assert_array_equal(dn[~invalid], stored[~invalid])  # stored DN, not 0.013 x DN
    assert np.nanmean(dn) == pytest.approx(820.0, rel=0.01)
    assert (label.scaling_factor, label.offset) == (0.013, 0.0)
    assert label.extra["IMAGE_VALUE_TYPE"] == "RADIANCE"
    assert label.extra["UNIT"] == "W/m**2/micron/sr" and label.objects["UNIT"] == "IMAGE"
    radiance = pds.to_radiance(dn, label)
    assert radiance.dtype == np.float32 and np.isnan(radiance[invalid]).all()
    np.testing.assert_allclose(radiance[~invalid], stored[~invalid] * 0.013, rtol=1e-6)
    assert label.compressed == (compression == "dct")
    assert label.q_table_id == (None if compression == "uncompressed" else "SP_SPT_A")
    assert label.data_compression_percent_mean == COMPRESSION[compression]["percent"]
    raw, _ = pds.read_stored(path)
    assert raw.dtype == np.dtype(">i2")
    np.testing.assert_array_equal(raw, stored)


@pytest.mark.parametrize("compression", sorted(COMPRESSION))
@pytest.mark.parametrize("dialect", sorted(L2B0))
def test_l2b0_write_product_round_trip(tmp_path, dialect, compression):
    path, stored = write_l2b0(tmp_path / "in", dialect, compression)
    dn, label = pds.read_image(path)
    codes, _ = pds.read_stored(path)
    out = tmp_path / "out" / f"{label.product_id}.lbl"
    out.parent.mkdir()
    written = pds.write_product(out, dn, label, codes=codes)
    back, again = pds.read_stored(out)
    np.testing.assert_array_equal(back, stored)  # identical stored values, codes included
    ignore = {"path"}
    assert {k: v for k, v in again.to_dict().items() if k not in ignore} == {
        k: v for k, v in label.to_dict().items() if k not in ignore
    }
    assert again.to_dict() == {**written.to_dict(), "path": str(out)}
    assert "SCALING_FACTOR                   = 0.013" in out.read_text()
    assert again.units["RAD_CNV_COEF"] == "W/m**2/micron/sr"
    assert again.objects["DARK_VALID_MINIMUM"] == "PROCESSING_PARAMETERS"
    # without the codes every invalid pixel is written as the first code (SATURATION)
    pds.write_product(out, dn, label)
    back, plain = pds.read_stored(out)
    assert (back == SATURATED).sum() == 7 and plain.extra["INVALID_PIXELS"] == [7, 0, 0, 0]


def test_write_product_statistics_describe_the_written_image(tmp_path):
    path, stored = write_l2b0(tmp_path / "in")
    dn, label = pds.read_image(path)
    written = pds.write_product(tmp_path / "half.lbl", dn / 2, label)
    valid = np.round(dn[np.isfinite(dn)] / 2)
    assert written.scene_average_dn == round(float(valid.mean()), 3) != label.scene_average_dn
    assert (written.scene_minimum_dn, written.scene_maximum_dn) == (valid.min(), valid.max())
    values, n = np.unique(valid, return_counts=True)
    assert written.extra["SCENE_MODE_DN"] == values[np.argmax(n)]
    assert written.extra["FILE_NAME"] == "half.img"
    assert written.scaling_factor == 0.013  # kept, not re-derived from the values
    with pytest.raises(ImageError, match="codes shape"):
        pds.write_product(tmp_path / "bad.lbl", dn, label, codes=stored[:5])


@pytest.mark.parametrize("mean_dn", [400.0, 820.0])
def test_cli_compress_l2b0_changes_stored_dn_little(tmp_path, mean_dn):
    stored = scene_dn(mean_dn=mean_dn).astype(np.int16)
    path, _ = write_l2b0(tmp_path / "in", "archive", "uncompressed", stored=stored)
    out = tmp_path / "out" / "compressed.lbl"
    assert cli_main(["compress", str(path), "--table", "SF008S_A", "--out", str(out)]) == 0
    after, label = pds.read_image(out)
    assert label.q_table_id == "SF008S_A" and label.scaling_factor == 0.013
    before = stored.astype(np.float64)
    rms_pct = 100 * np.sqrt(np.mean((after - before) ** 2)) / before.mean()
    # measured 0.78 % at mean 400 DN and 0.38 % at 820 DN (SF008S_A steps 2-20 DN); issue 12's
    # acceptance: <= 1 % at mean DN >= 400 (reading 0.013 x DN gave 102 % on a real product)
    assert 0.1 < rms_pct <= 1.0
    assert np.nanmean(after) == pytest.approx(mean_dn, rel=0.01)


def test_l2b0_tiles_and_dn_bands_see_stored_dn(tmp_path):
    from kaguyadem.constants import dn_band
    from kaguyadem.learn.tiles import make_tiles, tile_rows

    path, _ = write_l2b0(tmp_path)
    dn, _ = pds.read_image(path)
    zero = np.zeros_like(dn)
    arrays, _ = make_tiles(dn, dn, zero, zero, size=64, stride=64, pair="p", table="SF008S_A")
    rows = tile_rows(arrays, "p.npz")
    assert len(rows) == 16
    for row in rows.itertuples():
        tile = dn[row.row : row.row + 64, row.col : row.col + 64]
        assert row.mean_dn == pytest.approx(float(np.nanmean(tile)), rel=1e-6)
    bands = {dn_band(m) for m in rows.mean_dn}
    assert bands <= {"388-776", ">=776"} and ">=776" in bands  # 0.013 x DN would be "<155"
    assert dn_band(float(np.nanmean(pds.to_radiance(dn, pds.read_label(path))))) == "<155"


def test_cli_label_shows_scaling_factor(tmp_path, capsys):
    path, _ = write_l2b0(tmp_path, "jaxa", "dct")
    assert cli_main(["label", str(path)]) == 0
    fields = json.loads(capsys.readouterr().out)
    assert fields["scaling_factor"] == 0.013 and fields["offset"] == 0.0
    assert fields["compressed"] is True and fields["q_table_id"] == "SP_SPT_A"
    assert fields["units"]["LINE_EXPOSURE_DURATION"] == "msec"


#: Keyword values written in the two templates (tests/data), as the pipeline must read them.
AUDIT = {
    "jaxa": {
        "corners": [(12.30125, 23.4025), (12.30075, 23.48175), (12.3845, 23.403), (12.384, 23.48225)],
        "centre": (12.342625, 23.442375), "altitude_km": 104.382, "moving": -1,
        "angles": (41.25, 97.41), "exposure": ("MIDDLE", 3.25), "revolution": 1234,
        "timing": (1.541, 6.499981),
    },
    "archive": {
        "corners": [(-34.51225, 301.118), (-34.513, 301.2125), (-34.58975, 301.11725),
                    (-34.5905, 301.21175)],
        "centre": (-34.551375, 301.164875), "altitude_km": 83.617, "moving": 1,
        "angles": (58.73, 262.519), "exposure": ("LONG", 6.5), "revolution": 5678,
        "timing": (1.572, 6.5),
    },
}  # fmt: skip


@pytest.mark.parametrize("dialect", sorted(L2B0))
def test_l2b0_keywords_the_pipeline_uses(tmp_path, dialect):
    """Each label keyword the pipeline turns into a number, with its unit (docs/pds.md)."""
    from kaguyadem.constants import TC_ADC_BITS, TC_IFOV_RAD, TC_LOOK_ANGLE_DEG
    from kaguyadem.dem.geometry import label_geometry
    from kaguyadem.io.geotiff import geotransform_from_corners

    path, stored = write_l2b0(tmp_path, dialect, "uncompressed")
    label, want = pds.read_label(path), AUDIT[dialect]
    # corners (deg, UL UR LL LR as (lat, lon), east longitude 0..360) -> pairs, GeoTIFF georef
    assert label.corners == want["corners"]
    transform, misfit = geotransform_from_corners(label.corners, label.shape)
    x0, y0 = transform @ (0, 0)  # GeoTIFF longitudes in -180..180 (the label: 0..360)
    lat_ul, lon_ul = want["corners"][0]
    assert -180.0 <= x0 <= 180.0
    assert (x0 - lon_ul + 180.0) % 360.0 - 180.0 == pytest.approx(0.0, abs=misfit + 1e-9)
    assert y0 == pytest.approx(lat_ul, abs=misfit + 1e-9)
    assert (label.scene_center_latitude, label.scene_center_longitude) == want["centre"]
    # SPACECRAFT_ALTITUDE (km) -> emission angles, metres per sample (IFOV x slant range);
    # SPACECRAFT_GROUND_SPEED (km/s) x CORRECTED_SAMPLING_INTERVAL (ms) -> metres per line
    assert label.spacecraft_altitude_km == want["altitude_km"]
    speed, interval = want["timing"]
    assert label.spacecraft_ground_speed_km_s == speed
    assert label.corrected_sampling_interval_ms == interval
    geom = label_geometry(label)
    assert geom.m_per_line == pytest.approx(speed * interval)
    assert geom.m_per_sample == pytest.approx(want["altitude_km"] * 0.0966 * 1.035, rel=5e-3)
    # SATELLITE_MOVING_DIRECTION: "-1" (quoted, JAXA) / +1 (archive) -> the height sign
    assert label.satellite_moving_direction == want["moving"]
    assert (label.incidence_angle, label.solar_azimuth_angle) == want["angles"]  # deg
    assert label.revolution_number == want["revolution"]
    # INVALID_VALUE codes in INVALID_TYPE order; DARK_VALID_MINIMUM kept, unused
    assert label.invalid_values == (-20000, -21000, -22000, -23000)
    assert label.extra["INVALID_TYPE"] == ["SATURATION", "MINUS", "DUMMY_DEFECT", "OTHER"]
    assert label.extra["DARK_VALID_MINIMUM"] == -5
    assert label.objects["DARK_VALID_MINIMUM"] == "PROCESSING_PARAMETERS"
    # scene statistics are of the stored DN (what read_image returns)
    valid = stored[~np.isin(stored, label.invalid_values)].astype(np.float64)
    assert (label.scene_minimum_dn, label.scene_maximum_dn) == (valid.min(), valid.max())
    assert label.scene_average_dn == round(valid.mean(), 1)
    assert label.scene_stdev_dn == round(valid.std(), 1)
    # exposure keywords (msec): kept with units, used by no stage
    mode, exposure_ms = want["exposure"]
    assert label.extra["EXPOSURE_MODE_ID"] == mode
    assert label.extra["LINE_EXPOSURE_DURATION"] == exposure_ms
    assert label.units["LINE_EXPOSURE_DURATION"] == label.units["LINE_SAMPLING_INTERVAL"] == "msec"
    # SCALING_FACTOR maps the int16 maximum to the label's radiance saturation threshold
    saturation = pds.to_radiance(np.array([32767.0]), label)[0]
    assert saturation == pytest.approx(label.extra["RADIANCE_SATURATION_THRESHOLD"], rel=1e-6)
    assert label.units["RADIANCE_SATURATION_THRESHOLD"] == label.extra["UNIT"]
    # the camera constants agree with the label's sensor description (7 um pixels, 72.45 /
    # 72.63 mm focal lengths, +/-15 deg slant, 10-bit A/D)
    text = " ".join(str(label.extra["SENSOR_DESCRIPTION2"]).split())
    assert "Pixel size:7x7[micron^2]" in text and "Slant angle:+/-15[degree]" in text
    assert "Focal length:72.45/72.63[mm]" in text and "A/D rate:10[bit]" in text
    for focal_mm in (72.45, 72.63):
        assert TC_IFOV_RAD == pytest.approx(7e-3 / focal_mm, rel=3e-3)
    assert TC_LOOK_ANGLE_DEG == 15.0
    assert label.extra["L2A_SATURATION_THRESHOLD"] == 2**TC_ADC_BITS - 1


def test_a_label_is_parsed_once_and_a_changed_one_again(tmp_path, monkeypatch):
    """A stage reads one label several times: pvl parses its text once per process, every
    reader gets its own copy, and a label changed in place (same size, same name) is read
    as it now is."""
    import pvl

    path = _attached(tmp_path / "TC1W2B0_01_02936N034E0938.img", _counts())
    calls = []
    real = pvl.loads
    monkeypatch.setattr(pvl, "loads", lambda text: calls.append(1) or real(text))
    pvl_text.PARSED.clear()
    first = pds.read_label(path)
    again = pds.read_stored(path)[1]
    assert len(calls) == 1 and again == first and again is not first
    first.extra["SENSOR_ON_OFF"].append("changed by a caller")
    assert pds.read_label(path).extra["SENSOR_ON_OFF"] == ["TC1:ON", "TC2:ON"]
    raw = path.read_bytes()
    path.write_bytes(raw.replace(b"101.2", b"101.7"))  # the altitude, in place
    assert pds.read_label(path).spacecraft_altitude_km == pytest.approx(101.7)
    assert len(calls) == 2
