"""Tests for kaguyadem.compression.estimate: reading the quantization table back from an image.

Measured values (this machine, the scenes below) are in comments; tolerances follow them.
"""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from kaguyadem import cli
from kaguyadem.compression import estimate, jpeg
from kaguyadem.compression import estimate as qe
from kaguyadem.errors import ImageError, TableError
from kaguyadem.io import pds
from kaguyadem.scene import synth

# JPEG zig-zag order (ITU T.81 figure A.6), natural-order indices of the first 15 positions
FIRST_15 = [0, 1, 8, 16, 9, 2, 3, 10, 17, 24, 32, 25, 18, 11, 4]


@pytest.fixture(autouse=True)
def _builtin_registry():
    jpeg.set_registry_file(None)
    yield
    jpeg.set_registry_file(None)


@pytest.fixture(scope="module")
def bright() -> np.ndarray:
    return synth.make_pair(5, (384, 384), target_mean_dn=1500).tc1_dn


@pytest.fixture(scope="module")
def dark() -> np.ndarray:
    return synth.make_pair(5, (320, 320), target_mean_dn=200).tc1_dn


def _score(est: qe.TableEstimate, name: str) -> tuple[int, int, int]:
    """(confident in the first 15 zig-zag, confident of 64, confident but wrong)."""
    ok = est.identified().ravel()
    wrong = ok & (est.table.ravel() != jpeg.table(name).ravel())
    return int(ok[FIRST_15].sum()), int(ok.sum()), int(wrong.sum())


def test_zigzag_is_the_jpeg_order():
    assert qe.ZIGZAG[:15].tolist() == FIRST_15
    assert sorted(qe.ZIGZAG.tolist()) == list(range(64))
    assert qe.ZIGZAG[-1] == 63


def test_jpeg_reexports_estimate_table():
    assert estimate.estimate_table is qe.estimate_table


@pytest.mark.parametrize(
    ("name", "min_first15", "min_all"),
    # measured (384^2, DN 1500): first 15 / all 64 = 15/64, 15/49, 15/64
    [("SF008S_A", 15, 60), ("DRV_S100", 13, 40), ("DRV_S005", 15, 60)],
)
def test_bright_scene_exact(bright, name, min_first15, min_all):
    first15, n_all, wrong = _score(qe.estimate_table(jpeg.compress(bright, name)), name)
    assert wrong == 0
    assert first15 >= min_first15 and n_all >= min_all


def test_dark_scene_exact_and_zero_frequencies_flagged(dark):
    # measured (320^2, DN 200, DRV_S100): 15 of the first 15, 25 of 64, the rest all-zero
    est = qe.estimate_table(jpeg.compress(dark, "DRV_S100"))
    first15, n_all, wrong = _score(est, "DRV_S100")
    assert wrong == 0 and first15 >= 13
    assert est.all_zero.any()
    assert np.all(np.isnan(est.table[est.all_zero]))
    assert np.all(est.confidence[est.all_zero] == 0.0)
    assert np.all(est.lower_bound >= 1)
    sure = est.identified()
    assert np.all(est.lower_bound[sure] <= est.table[sure])
    assert est.dc_anchored and est.integer_dn


def test_phase_found_for_every_crop_offset(bright):
    comp = jpeg.compress(bright[:136, :136], "SF008S_A")
    for oy in range(8):
        ox = (3 * oy + 1) % 8  # every offset 0-7 on each axis
        crop = comp[oy:, ox:]
        phase, score, runner_up = qe.find_phase(crop, np.isfinite(crop))
        assert phase == ((8 - oy) % 8, (8 - ox) % 8)
        assert score > 10 * runner_up


def test_invalid_and_clipped_blocks_dropped(dark):
    img = dark.copy()
    img[100:140, 0:60] *= 0.02  # a shadowed patch: the decoder clips its blocks at 0
    comp = jpeg.compress(img, "SF008S_A")
    comp[40:60, 100:200] = np.nan
    valid = np.ones(comp.shape, bool)
    valid[250:, 250:] = False
    est = qe.estimate_table(comp, valid=valid)
    ok = np.isfinite(comp) & valid & (comp > 0)
    blocks = ok.reshape(40, 8, 40, 8).all(axis=(1, 3)).sum()
    assert est.n_blocks == [int(blocks)]
    assert est.phase == [(0, 0)]
    assert _score(est, "SF008S_A")[2] == 0
    assert np.nanmin(comp) == 0  # the patch does clip at 0: those blocks were dropped


@pytest.fixture(scope="module")
def gain_case(bright) -> tuple[np.ndarray, qe.TableEstimate]:
    comp = jpeg.compress(bright[:256, :256], "DRV_S100")
    return comp, qe.estimate_table(comp)


@pytest.mark.parametrize("kind", ["per-pixel", "per-pixel rounded", "flat field", "constant"])
def test_gain_after_decompression_lowers_confidence(gain_case, kind):
    comp, plain = gain_case
    rng = np.random.default_rng(1)
    yy, xx = np.mgrid[0:256, 0:256] / 256.0
    gain = {
        "per-pixel": rng.uniform(1.01, 1.03, comp.shape),
        "per-pixel rounded": rng.uniform(1.01, 1.03, comp.shape),
        "flat field": 1.02 + 0.01 * np.sin(3 * yy + 1) * np.cos(2 * xx),
        "constant": np.full(comp.shape, 1.02),
    }[kind]
    gained = comp * gain
    if kind != "per-pixel":
        gained = np.rint(gained)
    est = qe.estimate_table(gained)
    assert _score(est, "DRV_S100")[2] == 0
    # measured: no entry >= 0.9 after any of these gains, 48 before
    assert est.identified().sum() == 0 < plain.identified().sum()
    assert est.confidence.mean() < plain.confidence.mean()
    assert not est.dc_anchored


def test_offset_after_decompression_is_detected(gain_case):
    comp, _ = gain_case
    est = qe.estimate_table(comp - 7.0)
    assert est.dc_offset and not est.dc_anchored
    assert est.identified().sum() == 0


def test_level_shift_of_an_8_bit_coder_is_found():
    # an 8-bit coder shifts by 128; DRV_S080_FLAT's DC step 17 does not divide 8 * (512 - 128)
    img = np.clip(synth.make_pair(5, (256, 256), target_mean_dn=150).tc1_dn, 0, 255)
    est = qe.estimate_table(jpeg.compress(img, "DRV_S080_FLAT", max_dn=255), max_dn=255)
    assert est.level_shift == 128.0 and est.dc_anchored
    first15, n_all, wrong = _score(est, "DRV_S080_FLAT")
    assert wrong == 0 and first15 == 15  # measured 15 of 15, 25 of 64
    fixed = qe.estimate_table(
        jpeg.compress(img, "DRV_S080_FLAT", max_dn=255), max_dn=255, level_shift=512.0
    )
    assert not fixed.dc_anchored and fixed.identified().sum() == 0


def test_combining_products_adds_evidence():
    # measured (256^2, DN 200, DRV_S036): singles 52, 49, 49, 47 of 64; four combined 60
    name = "DRV_S036"
    ests = [
        qe.estimate_table(
            jpeg.compress(synth.make_pair(s, (256, 256), target_mean_dn=200).tc1_dn, name)
        )
        for s in (1, 2, 3, 4)
    ]
    comb = qe.combine_estimates(ests)
    singles = [_score(e, name) for e in ests]
    assert all(s[2] == 0 for s in singles) and _score(comb, name)[2] == 0
    assert _score(comb, name)[1] > max(s[1] for s in singles)
    assert comb.n_blocks == [n for e in ests for n in e.n_blocks]
    np.testing.assert_allclose(comb.log_likelihood, sum(e.log_likelihood for e in ests))
    with pytest.raises(TableError):
        qe.combine_estimates([])


def test_fill_table_guesses_from_neighbours():
    table = np.full((8, 8), np.nan)
    table[0, :2] = [3, 2]
    table[1, 0] = 4
    filled = qe.fill_table(table)
    assert filled.dtype == np.int64 and filled.shape == (8, 8)
    assert filled[0, 0] == 3 and filled[1, 1] == 4  # max of upper (2) and left (4)
    assert filled[7, 7] == 4 and filled.min() >= 1
    assert qe.fill_table(np.full((8, 8), np.nan)).tolist() == [[1] * 8] * 8


def _write_products(tmp_path, dn, name, q_table_id):
    pair = synth.make_pair(7, (256, 256), target_mean_dn=dn)
    paths = []
    for i, (img, label) in enumerate(
        [(pair.tc1_dn, pair.tc1_label), (pair.tc2_dn, pair.tc2_label)]
    ):
        out = tmp_path / f"tc{i + 1}.lbl"
        lab = replace(label, q_table_id=q_table_id, compression_type="DCT_DECOMPRESSED")
        pds.write_product(out, jpeg.compress(img, name), lab)
        paths.append(out)
    return paths


def _registry_reads(path, monkeypatch=None):
    if monkeypatch is not None:
        monkeypatch.setattr(jpeg, "_SOURCES", (*jpeg._SOURCES, "estimated"))
    return jpeg.load_registry(extra_path=path)


def test_cli_writes_a_registry_entry(tmp_path, monkeypatch, capsys):
    paths = _write_products(tmp_path, 800, "DRV_S050", "SP_SPT_A")
    out = tmp_path / "tables.yaml"
    assert cli.main(["estimate-table", *map(str, paths), "--out", str(out)]) == 0
    assert "SP_SPT_A:" in capsys.readouterr().out
    import yaml

    entry = yaml.safe_load(out.read_text())["tables"][0]
    assert entry["name"] == "SP_SPT_A" and entry["source"] == "estimated"
    assert entry["estimated_from"] == [str(p) for p in paths]
    conf = np.array(entry["confidence"])
    assert conf.shape == (8, 8) and conf.min() >= 0 and conf.max() <= 1
    truth = jpeg.table("DRV_S050")
    sure = conf >= 0.9
    assert sure.sum() >= 50  # measured 64 at DN 800, 256^2, two products
    assert np.array_equal(np.array(entry["values"])[sure], truth[sure])
    reg = _registry_reads(out, monkeypatch)  # the loader's format checks, "estimated" allowed
    assert np.array_equal(reg["SP_SPT_A"].values, np.array(entry["values"]))


def test_registry_accepts_source_estimated(tmp_path):
    est = qe.estimate_table(jpeg.compress(synth.make_pair(2, (128, 128)).tc1_dn, "SF008S_A"))
    path = tmp_path / "t.yaml"
    path.write_text(qe.estimate_yaml(est, "EST_A"))
    assert "EST_A" in _registry_reads(path)


def test_cli_refuses_bad_input(tmp_path, capsys):
    paths = _write_products(tmp_path, 800, "DRV_S050", "SP_SPT_A")
    label = pds.read_label(paths[1])
    dn, _ = pds.read_image(paths[1])
    pds.write_product(paths[1], dn, replace(label, q_table_id="OTHER_TABLE"))
    assert cli.main(["estimate-table", *map(str, paths), "--out", str(tmp_path / "t.yaml")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(paths[1]) in err and "OTHER_TABLE" in err
    assert not (tmp_path / "t.yaml").exists()
    pds.write_product(paths[1], dn, replace(label, q_table_id=None))
    assert cli.main(["estimate-table", str(paths[1])]) == 1
    assert "not a compressed product" in capsys.readouterr().err


def test_resolve_table(tmp_path):
    paths = _write_products(tmp_path, 800, "DRV_S050", "SP_SPT_A")
    (dn1, label), (dn2, _) = pds.read_image(paths[0]), pds.read_image(paths[1])
    table, info = qe.resolve_table(label, dn1, dn2)
    assert info["source"] == "estimated" and "not registered" in info["message"]
    assert isinstance(table, np.ndarray) and table.shape == (8, 8)
    sure = np.array(info["confidence"]) >= 0.9
    assert np.array_equal(table[sure], jpeg.table("DRV_S050")[sure])
    with pytest.raises(TableError, match="SP_SPT_A"):
        qe.resolve_table(label, dn1, dn2, allow_estimate=False)
    known, info = qe.resolve_table(replace(label, q_table_id="SF008S_A"), dn1, dn2)
    assert known == "SF008S_A" and info["source"] == "registry"
    with pytest.raises(TableError, match="not a compressed product"):
        qe.resolve_table(replace(label, q_table_id=None), dn1, dn2)


def test_rejects_bad_images():
    with pytest.raises(ImageError):
        qe.estimate_table(np.zeros((8, 64)))
    with pytest.raises(ImageError):
        qe.estimate_table(np.zeros((64, 64)), valid=np.ones((32, 32), bool))


def test_dequant_with_the_estimate_equals_dequant_with_the_true_table():
    """Where the estimate cannot read a step, every coefficient of that frequency is zero:
    the conditional-mean dequantization keeps zero levels at zero whatever the step, so the
    result is the same as with the true table."""
    from kaguyadem.dequant import rematch

    truth = jpeg.table("DRV_S050")
    img = jpeg.compress(synth.make_pair(3, (256, 256), target_mean_dn=800.0).tc1_dn, truth)
    est = qe.estimate_table(img)
    unread = ~est.identified()
    assert np.all(est.all_zero[unread])  # every unread step is an all-zero frequency
    a = rematch.dequantize(img, truth)
    b = rematch.dequantize(img, est.filled_table().astype(float))
    assert np.nanmax(np.abs(a - b)) < 1e-6


def test_apply_corrects_a_product_whose_table_is_not_registered(tmp_path):
    """`kaguyadem apply --method dequant` on a pair labelled with an unpublished table: the
    table is estimated from the two images and the run says so in info.json."""
    import json

    paths = _write_products(tmp_path, 800, "DRV_S050", "SP_SPT_A")
    out = tmp_path / "applied"
    assert cli.main(["apply", *map(str, paths), "--method", "dequant", "--out", str(out)]) == 0
    info = json.loads((out / "info.json").read_text())
    assert info["q_table_id"] == "SP_SPT_A" and info["method"] == "dequant"
    assert info["table"]["source"] == "estimated"
    assert info["table"]["n_confident"] >= 15
    for name in ("dem.tif", "disparity_corrected.tif", "hillshade.png", "hillshade.tif"):
        assert (out / name).stat().st_size > 0
    assert (
        cli.main(
            [
                "apply",
                *map(str, paths),
                "--method",
                "dequant",
                "--no-estimate",
                "--out",
                str(tmp_path / "refused"),
            ]
        )
        == 1
    )
    assert not (tmp_path / "refused").exists()
