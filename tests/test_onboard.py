"""The onboard compression chain: calibration, its recovery from the image, counts downstream."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from kaguyadem import stereo
from kaguyadem.compression import jpeg
from kaguyadem.compression.calibration import (
    Calibration,
    as_calibration,
    read_calibration_files,
)
from kaguyadem.compression.estimate import ZIGZAG, cap_column_row, estimate_table
from kaguyadem.compression.recover import column_offsets, estimate_calibration
from kaguyadem.dequant.counts import pair_count_calibrations, product_calibration
from kaguyadem.dequant.rematch import dequantize
from kaguyadem.errors import ConfigError, ImageError
from kaguyadem.io import pds
from kaguyadem.io.radiometry import EXPOSURE_MS, radiometry_of
from kaguyadem.scene.products import write_pair
from kaguyadem.scene.synth import make_pair

DATA = Path(__file__).parent / "data"


@pytest.fixture(scope="module")
def pairs() -> dict[tuple[str, str], object]:
    """Calibrated 160^2 pairs at each exposure mode, dark and bright."""
    out = {}
    for mode in EXPOSURE_MS:
        for band, dn in (("dark", 200.0), ("bright", 1500.0)):
            out[mode, band] = make_pair(
                4,
                (160, 160),
                ground_calibration=True,
                exposure_mode=mode,
                target_mean_dn=dn,
                incidence_deg=55.0,
                scene_type="highland",
            )
    return out


def test_calibration_inverts_rounded_dn_exactly():
    rng = np.random.default_rng(0)
    w = 64
    cal = Calibration(3.1 / (1 + 0.04 * rng.standard_normal(w)), 8 + rng.standard_normal(w), 0.008)
    counts = rng.integers(10, 1000, size=(40, w)).astype(np.float32)
    dn = cal.to_dn(counts, rounded=True)
    assert np.array_equal(dn, np.round(dn))
    assert np.array_equal(cal.to_counts(dn), counts)
    # a gain below 1 DN per count cannot be inverted exactly: some counts share a DN
    low = Calibration(np.full(w, 0.7), np.zeros(w))
    assert not np.array_equal(low.to_counts(low.to_dn(counts, rounded=True)), counts)


def test_calibration_checks_its_terms():
    with pytest.raises(ImageError, match="positive"):
        Calibration(np.array([1.0, -1.0]), np.array([0.0, 0.0]))
    with pytest.raises(ImageError, match="columns"):
        Calibration(np.ones(4), np.zeros(4)).to_dn(np.zeros((2, 5)))
    assert as_calibration(None) is None
    assert as_calibration(4.0).mean_gain_dn_per_count == 4.0
    with pytest.raises(ImageError):
        as_calibration("4")


@pytest.mark.parametrize(
    ("dialect", "mode", "coef"), [("jaxa", "MIDDLE", 3.790009), ("archive", "LONG", 3.817412)]
)
def test_radiometry_of_real_label_templates(tmp_path, dialect, mode, coef):
    """Both dialects of the real labels' keywords: the exposure, RAD_CNV_COEF (a number with
    a unit) and the calibration files, and the DN per raw count they give."""
    from test_pds import write_l2b0

    path, _ = write_l2b0(tmp_path, dialect)
    rad = radiometry_of(pds.read_label(path))
    assert rad.exposure_mode == mode and rad.exposure_ms == EXPOSURE_MS[mode]
    assert rad.rad_cnv_coef == pytest.approx(coef) and rad.scaling_factor == 0.013
    # MIDDLE: 1 / (0.013 x 3.790009 x 3.25) = 6.245 DN per raw count; LONG (TC2): 3.100
    assert rad.dn_per_count == pytest.approx(1 / (0.013 * coef * EXPOSURE_MS[mode]))
    assert set(rad.files) == {
        "DARK_FILE_NAME",
        "FLAT_FILE_NAME",
        "EFFIC_FILE_NAME",
        "NONLIN_FILE_NAME",
    }
    assert rad.l2a_saturation_threshold == 1023


def test_generator_chain_labels_and_counts(pairs):
    pair = pairs["LONG", "dark"]
    for name, img, label in (
        ("TC1", pair.tc1_dn, pair.tc1_label),
        ("TC2", pair.tc2_dn, pair.tc2_label),
    ):
        rad = radiometry_of(label)
        assert rad.exposure_mode == "LONG" and rad.known
        assert np.array_equal(img, np.round(img))
        cal = pair.calibrations[name]
        # the true calibration gives back the generator's own counts, every pixel
        assert np.array_equal(cal.to_counts(img), pair.counts[name])
        assert cal.mean_gain_dn_per_count == pytest.approx(rad.dn_per_count, rel=0.05)
    assert not np.array_equal(
        pair.calibrations["TC1"].dark_counts, pair.calibrations["TC2"].dark_counts
    )
    # the paper's sensor is unchanged: DN = 4 x integer counts, no radiometry keywords
    plain = make_pair(4, (64, 64), target_mean_dn=200.0)
    assert np.all(plain.tc1_dn % 4 == 0) and not radiometry_of(plain.tc1_label).known
    assert (
        make_pair(4, (64, 64), exposure_mode="SHORT", ground_calibration=True).params[
            "exposure_mode"
        ]
        == "SHORT"
    )


def test_calibration_estimate_in_column_bands_is_the_one_call(pairs, monkeypatch):
    """The per-column steps run on bands of columns (on threads): each column's gain, dark and
    the report are exactly those of one call on all columns."""
    from kaguyadem.compression import recover

    pair = pairs["LONG", "dark"]
    comp = jpeg.compress(pair.tc1_dn, "SF008S_A", calibration=pair.calibrations["TC1"])
    k = radiometry_of(pair.tc1_label).dn_per_count
    monkeypatch.setattr(recover, "BAND_COLUMNS", 48)  # 160 columns: 4 bands, the last of 16
    banded, rep_banded = estimate_calibration(comp, k, table="SF008S_A")
    monkeypatch.setattr(recover, "BAND_COLUMNS", 10**6)
    whole, rep_whole = estimate_calibration(comp, k, table="SF008S_A")
    np.testing.assert_array_equal(banded.gain_dn_per_count, whole.gain_dn_per_count)
    np.testing.assert_array_equal(banded.dark_counts, whole.dark_counts)
    assert rep_banded == rep_whole and rep_whole["columns_found"] >= 0.99


def test_auto_exposure_follows_brightness():
    dark = make_pair(5, (48, 48), ground_calibration=True, target_mean_dn=200.0)
    bright = make_pair(5, (48, 48), ground_calibration=True, target_mean_dn=3000.0)
    assert dark.params["exposure_mode"] == "LONG" and bright.params["exposure_mode"] == "SHORT"


@pytest.mark.parametrize("mode", list(EXPOSURE_MS))
@pytest.mark.parametrize("band", ["dark", "bright"])
def test_counts_recovered_from_the_image(pairs, mode, band):
    """Up to one integer per column (the dark's integer part, which DN cannot show), every
    count comes back from the compressed image alone; with the table, the top-row DCT
    lattice pins the offsets within each block column (but not those it cannot see)."""
    pair = pairs[mode, band]
    cal = pair.calibrations["TC1"]
    comp = jpeg.compress(pair.tc1_dn, "SF008S_A", calibration=cal)
    k = radiometry_of(pair.tc1_label).dn_per_count
    est, report = estimate_calibration(comp, k, table="SF008S_A")
    diff = est.to_counts(comp) - cal.to_counts(comp)
    per_column = diff - np.median(diff, axis=0)[None, :]
    assert np.mean(per_column == 0) >= 0.999
    assert report["columns_found"] >= 0.99
    # the per-column gains are the flat field's, to 0.5 %
    assert np.max(np.abs(est.gain_dn_per_count / cal.gain_dn_per_count - 1)) < 0.005
    # table estimation in the recovered counts: the 15 lowest entries confident and right
    te = estimate_table(est.to_counts(comp), max_dn=1023)
    q = jpeg.table("SF008S_A")
    conf = te.confidence >= 0.9
    assert int((conf & (te.table == q)).reshape(64)[ZIGZAG[:15]].sum()) >= 12
    assert not np.any(conf & (te.table != q))
    # on the DN, as the paper's chain assumes, the estimator finds no lattice
    assert not np.any(estimate_table(comp).confidence >= 0.9)


def test_column_offsets_find_a_planted_pattern(pairs):
    pair = pairs["LONG", "dark"]
    cal = pair.calibrations["TC1"]
    counts = cal.to_counts(jpeg.compress(pair.tc1_dn, "SF008S_A", calibration=cal))
    assert not column_offsets(counts, "SF008S_A").any()
    pattern = np.zeros(counts.shape[1], np.float32)
    pattern[8:16] = [1, 0, 0, 0, 0, 0, 0, 0]  # visible: not a lattice vector
    found = column_offsets(counts + pattern[None, :], "SF008S_A")
    assert np.array_equal(found, -pattern)


def test_no_table_top_row_capped(pairs):
    pair = pairs["MIDDLE", "bright"]
    cal = pair.calibrations["TC1"]
    comp = jpeg.compress(pair.tc1_dn, "SF008S_A", calibration=cal)
    est, _ = estimate_calibration(comp, radiometry_of(pair.tc1_label).dn_per_count)
    te = cap_column_row(estimate_table(est.to_counts(comp), max_dn=1023))
    q = jpeg.table("SF008S_A")
    conf = te.confidence >= 0.9
    assert not np.any(conf & (te.table != q))
    assert int((conf & (te.table == q)).reshape(64)[ZIGZAG[:15]].sum()) >= 8


def test_dequant_in_counts_beats_dequant_on_dn(pairs):
    """On an onboard pair, dequantizing in the recovered counts cuts the compression residual
    of the disparity; on the DN (the paper's assumption) it cuts far less."""
    pair = pairs["LONG", "bright"]
    views = {"TC1": pair.tc1_dn, "TC2": pair.tc2_dn}
    params = stereo.MatchParams(threads=1)
    comp = {
        n: jpeg.compress(v, "SF008S_A", calibration=pair.calibrations[n]) for n, v in views.items()
    }
    d_u = stereo.match_pair(views["TC1"], views["TC2"], params).disparity_px
    d_c = stereo.match_pair(comp["TC1"], comp["TC2"], params).disparity_px
    labels = (pair.tc1_label, pair.tc2_label)
    cals, info = pair_count_calibrations(comp["TC1"], comp["TC2"], labels, jpeg.table("SF008S_A"))
    assert info["tc1"]["calibration"] == "estimated"
    # the pair's two estimates (made at once, on two threads) are each image's own
    for i, name in enumerate(views):
        alone, alone_info = product_calibration(comp[name], labels[i], jpeg.table("SF008S_A"))
        np.testing.assert_array_equal(cals[i].gain_dn_per_count, alone.gain_dn_per_count)
        np.testing.assert_array_equal(cals[i].dark_counts, alone.dark_counts)
        assert info[f"tc{i + 1}"] == alone_info

    def sd(cal):
        dq = [
            dequantize(comp[n], "SF008S_A", calibration=c) for n, c in zip(views, cal, strict=True)
        ]
        d = stereo.match_pair(dq[0], dq[1], params).disparity_px
        m = np.isfinite(d) & np.isfinite(d_c) & np.isfinite(d_u)
        return np.std((d - d_u)[m]) / np.std((d_c - d_u)[m])

    est, oracle = sd(cals), sd((pair.calibrations["TC1"], pair.calibrations["TC2"]))
    on_dn = sd((None, None))
    assert est < 0.96 and est < on_dn - 0.02
    assert (1 - est) >= 0.8 * (1 - oracle)
    dq1 = dequantize(comp["TC1"], "SF008S_A", calibration=cals[0])
    rms = lambda a: float(np.sqrt(np.mean((a - views["TC1"]) ** 2)))  # noqa: E731
    assert rms(dq1) <= 0.97 * rms(comp["TC1"])


def test_calibration_files_round_trip_and_errors(pairs, tmp_path):
    pair = pairs["SHORT", "dark"]
    paths = write_pair(pair, tmp_path)
    folder = paths["tc1_calibration"].parent
    label = pds.read_label(paths["tc1_lbl"])
    dn, _ = pds.read_image(paths["tc1_lbl"])
    cal, info = product_calibration(dn, label, None, calibration_dir=folder)
    assert info["calibration"] == "files"
    assert np.array_equal(cal.to_counts(dn), pair.counts["TC1"])
    # the paper chain ignores the calibration; a label without radiometry stays on DN
    assert product_calibration(dn, label, None, chain="paper")[0] is None
    with pytest.raises(ConfigError, match="chain"):
        product_calibration(dn, label, None, chain="raw")
    (folder / label.extra["FLAT_FILE_NAME"]).unlink()
    rad = radiometry_of(label)
    with pytest.raises(ImageError, match="FLAT_FILE_NAME") as err:
        read_calibration_files(
            folder, rad.files, dn_per_count=rad.dn_per_count, first_pixel=1, width=dn.shape[1]
        )
    assert str(folder) in str(err.value)


def test_compress_stage_onboard_and_paper(pairs, tmp_path, capsys):
    """The compress rule's stage on a synthetic product: the onboard chain through the
    product's own calibration files (labelled so), the paper chain as before; then the CLI's
    estimate-table reads the onboard product's lattice in its counts."""
    from kaguyadem.cli import main as cli_main
    from kaguyadem.stages.compress import compress_product

    pair = pairs["LONG", "bright"]
    paths = write_pair(pair, tmp_path / "scene")
    out = tmp_path / "onboard" / "TC1.lbl"
    info = compress_product(paths["tc1_lbl"], "SF008S_A", out, chain="onboard")
    assert info["chain"] == "onboard" and info["calibration"] == "files"
    dn, label = pds.read_image(out)
    assert label.extra["KAGUYADEM_CHAIN"] == "onboard"
    assert Path(label.extra["KAGUYADEM_CALIBRATION_DIR"]) == paths["tc1_calibration"].parent
    np.testing.assert_array_equal(
        dn, jpeg.compress(pair.tc1_dn, "SF008S_A", calibration=pair.calibrations["TC1"])
    )
    paper = tmp_path / "paper" / "TC1.lbl"
    assert compress_product(paths["tc1_lbl"], "SF008S_A", paper, chain="paper")["chain"] == "paper"
    np.testing.assert_array_equal(
        pds.read_image(paper)[0], np.round(jpeg.compress(pair.tc1_dn, "SF008S_A"))
    )
    assert cli_main(["estimate-table", str(out), "--name", "X"]) == 0
    err = capsys.readouterr().err
    assert "X:" in err and "/64 entries" in err
    n_conf = int(err.split("X: ")[1].split("/64")[0])
    assert 8 <= n_conf  # the lattice of the counts, top row capped (on the DN: none)
    assert cli_main(["estimate-table", str(out), "--name", "X", "--chain", "paper"]) == 0
    assert "X: 0/64" in capsys.readouterr().err


def test_dequant_calibration_source(tmp_path):
    """dequant.calibration: estimated -> None (from the image); files -> calibration_dir, else
    the folder the simulated product names; refused (naming the product) when it names none."""
    from kaguyadem.stages.dequant import calibration_source

    label = pds.TCLabel("X", "TC1", 8, 8, extra={"KAGUYADEM_CALIBRATION_DIR": "a/calibration"})
    assert calibration_source("p.lbl", label, "estimated", "d") is None
    assert calibration_source("p.lbl", label, "files", "d") == "d"
    assert calibration_source("p.lbl", label, "files", None) == "a/calibration"
    with pytest.raises(ConfigError, match="calibration_dir") as err:
        calibration_source("p.lbl", pds.TCLabel("X", "TC1", 8, 8), "files", None)
    assert "p.lbl" in str(err.value)
    with pytest.raises(ConfigError):
        calibration_source("p.lbl", label, "guess", None)


def test_unregistered_table_calibrations_made_once(pairs, monkeypatch):
    """Estimating an unregistered table recovers each image's counts; the stage then uses
    those calibrations instead of estimating them again (the same, as a fresh call shows)."""
    from dataclasses import replace

    from kaguyadem.compression import recover
    from kaguyadem.stages._io import apply_table

    pair = pairs["LONG", "bright"]
    comp = [
        jpeg.compress(dn, "SF008S_A", calibration=pair.calibrations[n])
        for n, dn in (("TC1", pair.tc1_dn), ("TC2", pair.tc2_dn))
    ]
    labels = tuple(replace(lbl, q_table_id="XQ_UNREG") for lbl in (pair.tc1_label, pair.tc2_label))
    calls, estimate = [], recover.estimate_calibration
    monkeypatch.setattr(
        recover, "estimate_calibration", lambda *a, **k: calls.append(k) or estimate(*a, **k)
    )
    _, info, made = apply_table(labels[0], comp[0], comp[1], True, "onboard", labels[1])
    assert info["source"] == "estimated" and len(calls) == 2
    cals, cinfo = pair_count_calibrations(comp[0], comp[1], labels, None, made=made)
    assert len(calls) == 2  # not made again
    fresh, finfo = pair_count_calibrations(comp[0], comp[1], labels, None)
    assert len(calls) == 4 and finfo == cinfo and cinfo["tc1"]["calibration"] == "estimated"
    for a, b in zip(cals, fresh, strict=True):
        np.testing.assert_array_equal(a.gain_dn_per_count, b.gain_dn_per_count)
        np.testing.assert_array_equal(a.dark_counts, b.dark_counts)
    # with a table the estimate asks something else: made anew
    pair_count_calibrations(comp[0], comp[1], labels, jpeg.table("SF008S_A"), made=made)
    assert len(calls) == 6 and all(k["table"] is not None for k in calls[4:])


def test_column_levels_hold_every_pixel_once():
    """Each column's distinct DN (ascending) and their counts add up to its usable pixels,
    and a column's median from them is ``np.median`` of its pixels (the lattice fits start
    there)."""
    from kaguyadem.compression import recover

    rng = np.random.default_rng(3)
    dn = np.round(rng.normal(300, 40, (301, 37))).astype(np.float64)
    ok = rng.random(dn.shape) > 0.1
    ok[:, 5] = False  # a column with nothing usable
    values, counts = recover.column_levels(dn, ok)
    assert values.shape[0] == 37
    np.testing.assert_array_equal(counts.sum(axis=1), ok.sum(axis=0))
    med = recover._weighted_median(values, counts)
    for x in range(37):
        have = counts[x] > 0
        assert np.all(np.diff(values[x, have]) > 0)
        np.testing.assert_array_equal(
            np.repeat(values[x, have], counts[x, have].astype(int)), np.sort(dn[ok[:, x], x])
        )
        assert med[x] == (np.median(dn[ok[:, x], x]) if ok[:, x].any() else 0.0)


def test_calibration_estimate_refuses_non_integer_dn():
    """The lattice is one of integer DN: a float image (not L2B0) is refused, not misread."""
    pair = make_pair(2, (64, 64), exposure_mode="LONG", ground_calibration=True)
    with pytest.raises(ImageError, match="integer DN"):
        estimate_calibration(pair.tc1_dn + 0.25, radiometry_of(pair.tc1_label).dn_per_count)
