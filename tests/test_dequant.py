"""Tests of the training-free dequantization (kaguyadem.dequant.rematch, kaguyadem.dequant.prior)."""

from __future__ import annotations

import json

import numpy as np
import pytest

from kaguyadem import stereo
from kaguyadem.compression import jpeg
from kaguyadem.dequant import rematch
from kaguyadem.dequant.prior import (
    DequantPrior,
    laplace_lambda,
    laplace_offset,
    laplace_prior,
    read_prior,
    write_prior,
)
from kaguyadem.dequant.sample import lambda_from_offset, posterior_pair, sensor_noise_var
from kaguyadem.errors import ConfigError, ImageError, KaguyaDemError, TableError
from kaguyadem.scene import synth

TABLE = "SF008S_A"


@pytest.fixture(scope="module")
def dark_pair() -> synth.SyntheticPair:
    """A small dark highland pair (the paper's regime: DN 200, incidence 45)."""
    return synth.make_pair(
        3, (256, 256), scene_type="highland", target_mean_dn=200, incidence_deg=45.0
    )


@pytest.fixture(scope="module")
def fitted() -> DequantPrior:
    train = synth.make_pair(
        11, (128, 128), scene_type="highland", target_mean_dn=200, incidence_deg=45.0
    )
    return rematch.fit_prior([train.tc1_dn, train.tc2_dn], TABLE, n_activity_classes=3)


def _ac_error(coeff: np.ndarray, truth: np.ndarray) -> float:
    err = np.abs(coeff - truth)
    err[..., 0, 0] = np.nan
    return float(np.nanmean(err))


@pytest.mark.parametrize("table", ["SF008S_A", "DRV_S100"])
def test_coefficients_move_toward_truth(dark_pair, fitted, table):
    truth = dark_pair.tc1_dn
    comp = jpeg.compress(truth, table)
    f_true = rematch.block_dct(truth)
    before = _ac_error(rematch.block_dct(comp), f_true)
    after = _ac_error(rematch.block_dct(rematch.dequantize(comp, table)), f_true)
    # mean |AC error| measured: SF008S_A 2.274 -> 2.027 (-10.9 %), DRV_S100 5.109 -> 4.965
    # (-2.8 %)
    gain = 1 - after / before
    assert gain > {"SF008S_A": 0.109, "DRV_S100": 0.028}[table] / 3
    if table == TABLE:  # the fitted prior too (measured 2.274 -> 2.020, -11.2 %)
        fit = _ac_error(rematch.block_dct(rematch.dequantize(comp, table, prior=fitted)), f_true)
        assert 1 - fit / before > 0.112 / 3
        # pixel RMS error too (measured 3.007 -> 2.688 DN, -10.6 %)
        rms = lambda a: float(np.sqrt(np.mean((a - truth) ** 2)))  # noqa: E731
        assert rms(rematch.dequantize(comp, table)) < rms(comp) * (1 - 0.106 / 3)


@pytest.mark.parametrize("prior_kind", ["laplace", "laplace4", "fitted"])
def test_output_stays_in_its_quantization_bins(dark_pair, fitted, prior_kind):
    prior = {"laplace": None, "laplace4": laplace_prior(4), "fitted": fitted}[prior_kind]
    comp = jpeg.compress(dark_pair.tc2_dn, TABLE)
    out = rematch.dequantize(comp, TABLE, prior=prior)
    q = jpeg.table(TABLE).astype(float)
    levels, usable, _ = rematch.quantization_levels(comp, TABLE)
    pos = rematch.block_dct(out) / q - levels  # position inside the bin, units of q
    assert usable.mean() > 0.9
    assert np.abs(pos[usable]).max() <= 0.5 + 1e-4
    # zero levels and DC stay at the bin centre; non-zero levels move toward zero
    assert np.abs(pos[usable][levels[usable] == 0]).max() < 1e-4
    assert np.abs(pos[usable][..., 0, 0]).max() < 1e-4
    moved = (pos * np.sign(levels))[usable][levels[usable] != 0]
    assert np.mean(moved) < -0.076 / 3  # measured -0.079 (Laplacian), -0.076 (fitted)
    assert not np.array_equal(out, comp)


@pytest.mark.parametrize("crop", [(0, 0), (1, 0), (3, 5), (7, 7), (0, 6)])
def test_phase_of_a_crop(dark_pair, fitted, crop):
    comp = jpeg.compress(dark_pair.tc1_dn, TABLE)
    full = rematch.dequantize(comp, TABLE, prior=fitted)
    cy, cx = crop
    phase = ((-cy) % 8, (-cx) % 8)
    sub = rematch.dequantize(comp[cy:, cx:], TABLE, phase_yx=phase, prior=fitted)
    py, px = phase
    # whole blocks of the crop are the same pixels as in the full image
    np.testing.assert_allclose(
        sub[py : py + 200, px : px + 200],
        full[cy + py : cy + py + 200, cx + px : cx + px + 200],
        atol=1e-3,
    )
    # leading partial blocks are returned unchanged
    np.testing.assert_array_equal(sub[:py], comp[cy : cy + py, cx:])
    np.testing.assert_array_equal(sub[:, :px], comp[cy:, cx : cx + px])
    if crop != (0, 0):  # a wrong phase gives something else
        wrong = rematch.dequantize(comp[cy:, cx:], TABLE, prior=fitted)
        assert np.abs(wrong - sub).max() > 1.0


def test_trailing_partial_blocks_and_per_image_laplace_on_a_crop(dark_pair):
    comp = jpeg.compress(dark_pair.tc1_dn[:203, :197], TABLE)
    out = rematch.dequantize(comp, TABLE)
    np.testing.assert_array_equal(out[200:], comp[200:])
    np.testing.assert_array_equal(out[:, 192:], comp[:, 192:])
    assert np.abs(out[:200, :192] - comp[:200, :192]).max() > 0.5
    # the Laplacian's lambda comes from the blocks seen: a crop changes it only slightly
    full = rematch.dequantize(jpeg.compress(dark_pair.tc1_dn, TABLE), TABLE)
    sub = rematch.dequantize(jpeg.compress(dark_pair.tc1_dn, TABLE)[5:, 2:], TABLE, phase_yx=(3, 6))
    assert np.abs(sub[3:195, 6:198] - full[8:200, 8:200]).mean() < 0.014  # measured 0.0047


def test_nan_pixels(dark_pair, fitted):
    comp = jpeg.compress(dark_pair.tc1_dn, TABLE)
    holed = comp.copy()
    holed[10, 20] = np.nan  # block (1, 2)
    holed[100:117, 50:60] = np.nan  # blocks (12..14, 6..7)
    out = rematch.dequantize(holed, TABLE, prior=fitted)
    ref = rematch.dequantize(comp, TABLE, prior=fitted)
    assert np.array_equal(np.isnan(out), np.isnan(holed))
    # a block with a NaN is left as it is; every other block is as without NaN
    np.testing.assert_array_equal(
        out[8:16, 16:24][~np.isnan(holed[8:16, 16:24])],
        comp[8:16, 16:24][~np.isnan(holed[8:16, 16:24])],
    )
    bad = np.zeros(comp.shape, bool)
    bad[8:16, 16:24] = True
    bad[96:120, 48:64] = True
    np.testing.assert_allclose(out[~bad], ref[~bad], atol=1e-4)
    all_nan = rematch.dequantize(np.full((16, 16), np.nan, np.float32), TABLE)
    assert np.isnan(all_nan).all()


def test_clipped_blocks_are_left_alone():
    img = np.full((16, 16), 3.0, np.float32)
    img[:8, :8] = 0.0
    img[3, 3] = 9.0
    comp = jpeg.compress(img, "DRV_S100")
    out = rematch.dequantize(comp, "DRV_S100")
    _, usable, _ = rematch.quantization_levels(comp, "DRV_S100")
    assert not usable[0, 0]
    np.testing.assert_array_equal(out[:8, :8], comp[:8, :8])
    assert out.min() >= 0.0


def test_max_dn_and_dn_per_count_follow_compress(dark_pair):
    img8 = np.clip(dark_pair.tc1_dn[:64, :64] / 4.0, 0, 255).round().astype(np.float32)
    comp = jpeg.compress(img8, "DRV_S050", max_dn=255)
    out = rematch.dequantize(comp, "DRV_S050", max_dn=255)
    assert rematch.level_shift_for(255) == 128.0 and rematch.level_shift_for(None) == 512.0
    q = jpeg.table("DRV_S050").astype(float)
    levels, usable, _ = rematch.quantization_levels(comp, q, max_dn=255)
    pos = rematch.block_dct(out, level_shift=128) / q - levels
    assert usable.any() and np.abs(pos[usable]).max() <= 0.5 + 1e-4
    assert np.abs(pos[usable][..., 0, 0]).max() < 1e-3  # DC on its lattice: shift is right
    assert out.max() <= 255.0
    # raw counts: compress divided by dn_per_count; dequantize does the same
    comp_c = jpeg.compress(dark_pair.tc1_dn, TABLE, dn_per_count=4.0)
    out_c = rematch.dequantize(comp_c, TABLE, dn_per_count=4.0)
    counts = np.rint(comp_c / 4.0)
    levels, usable, _ = rematch.quantization_levels(counts, TABLE, max_dn=1023)
    pos = rematch.block_dct(out_c / 4.0) / jpeg.table(TABLE) - levels
    assert np.abs(pos[usable]).max() <= 0.5 + 1e-4
    assert not np.allclose(out_c, comp_c)


def test_laplace_lambda_recovers_a_known_laplacian():
    rng = np.random.default_rng(0)
    for lam_true, q in ((0.2, 5.0), (0.05, 16.0), (1.0, 2.0)):
        f = rng.laplace(0.0, 1.0 / lam_true, 200_000)
        k = np.sign(f) * np.floor(np.abs(f) / q + 0.5)
        lam = laplace_lambda(np.sum(k == 0), np.sum(k != 0), np.abs(k).sum(), q)
        assert abs(lam / lam_true - 1) < 0.008  # measured <= 0.27 %
        # the closed-form conditional mean inside bin 1 matches the samples
        inside = f[k == 1] / q - 1
        assert abs(laplace_offset(lam, q) - inside.mean()) < 0.0065  # measured <= 0.0022
    assert laplace_lambda(10, 0, 0, 4.0) == np.inf
    assert laplace_offset(np.inf, 4.0) == -0.5 and laplace_offset(0.0, 4.0) == 0.0


def test_prior_round_trip(fitted, tmp_path):
    doc = json.loads(json.dumps(fitted.to_dict()))
    back = DequantPrior.from_dict(doc)
    np.testing.assert_array_equal(back.offsets, fitted.offsets)
    np.testing.assert_array_equal(back.counts, fitted.counts)
    assert back.activity_edges == fitted.activity_edges and back.table_name == TABLE
    write_prior(fitted, tmp_path / "prior.json")
    again = read_prior(tmp_path / "prior.json")
    img = jpeg.compress(synth.make_pair(5, (64, 64)).tc1_dn, TABLE)
    np.testing.assert_array_equal(
        rematch.dequantize(img, TABLE, prior=again), rematch.dequantize(img, TABLE, prior=fitted)
    )
    lap = laplace_prior(4)
    assert DequantPrior.from_dict(json.loads(json.dumps(lap.to_dict()))) == lap
    assert fitted.counts.sum() > 1000 and np.all(fitted.offsets <= 0.5)


def test_bad_input_errors(dark_pair, fitted, tmp_path):
    comp = jpeg.compress(dark_pair.tc1_dn[:64, :64], TABLE)
    with pytest.raises(ImageError, match="2-D"):
        rematch.dequantize(comp[None], TABLE)
    with pytest.raises(ImageError, match="real-valued"):
        rematch.dequantize(comp.astype(complex), TABLE)
    with pytest.raises(ImageError, match="phase_yx"):
        rematch.dequantize(comp, TABLE, phase_yx=(8, 0))
    with pytest.raises(ImageError, match="no whole 8x8 block"):
        rematch.dequantize(comp[:7], TABLE)
    with pytest.raises(TableError, match="8x8"):
        rematch.dequantize(comp, np.ones((4, 4)))
    with pytest.raises(TableError, match="unknown quantization table"):
        rematch.dequantize(comp, "NO_SUCH")
    with pytest.raises(TableError, match="fitted for table SF008S_A"):
        rematch.dequantize(comp, "DRV_S100", prior=fitted)
    with pytest.raises(ImageError, match="dn_per_count"):
        rematch.dequantize(comp, TABLE, dn_per_count=0)
    with pytest.raises(ImageError, match="prior must be"):
        rematch.dequantize(comp, TABLE, prior={"kind": "laplace"})
    with pytest.raises(ConfigError, match="kind"):
        DequantPrior(kind="gauss")
    bad = fitted.to_dict()
    bad["offsets"] = bad["offsets"][:1]
    with pytest.raises(ConfigError, match="offsets must have shape"):
        DequantPrior.from_dict(bad, "p.json")
    (tmp_path / "x.json").write_text("{not json")
    with pytest.raises(ConfigError) as err:
        read_prior(tmp_path / "x.json")
    assert str(err.value).startswith(str(tmp_path / "x.json") + ": ")
    assert "\n" not in str(err.value) and isinstance(err.value, KaguyaDemError)
    with pytest.raises(ConfigError, match="not a dequant prior"):
        DequantPrior.from_dict({"format": "other"})
    with pytest.raises(ImageError, match="at least one training image"):
        rematch.fit_prior([], TABLE)


def test_dequant_disparity_cuts_the_compression_error(dark_pair):
    mp = stereo.make_params(converge_px=1.0, min_texture_snr=0.0, threads=1)
    c1 = jpeg.compress(dark_pair.tc1_dn, TABLE)
    c2 = jpeg.compress(dark_pair.tc2_dn, TABLE)
    d_u = stereo.match(dark_pair.tc1_dn, dark_pair.tc2_dn, mp)
    d_c = stereo.match(c1, c2, mp)
    d_dq, extra = rematch.dequant_disparity(c1, c2, TABLE, match_params=mp)
    assert d_dq.shape == d_c.shape and extra["quality"].shape == d_c.shape
    assert set(extra) >= {"quality", "sigma_px", "tc1_dq_dn", "tc2_dq_dn", "info"}
    m = np.isfinite(d_c) & np.isfinite(d_u) & np.isfinite(d_dq)
    assert m.mean() > 0.3  # measured 0.52
    before = np.std((d_c - d_u)[m])
    after = np.std((d_dq - d_u)[m])
    r = np.corrcoef((d_c - d_u)[m], (d_c - d_dq)[m])[0, 1]
    # measured: SD 0.0406 -> 0.0334 px (-17.6 %), r = 0.571
    assert after < before * (1 - 0.176 / 3)
    assert r > 0.571 / 3


def test_posterior_draws(dark_pair, fitted):
    comp = jpeg.compress(dark_pair.tc1_dn, "DRV_S100")
    q = jpeg.table("DRV_S100").astype(float)
    levels, usable, _ = rematch.quantization_levels(comp, q)
    mean, dev = posterior_pair(comp, "DRV_S100", np.random.default_rng(1))
    # the mean is the Laplacian conditional mean of dequantize (measured: identical)
    np.testing.assert_allclose(mean, rematch.dequantize(comp, "DRV_S100"), atol=1e-3)
    pos = rematch.block_dct(mean + dev) / q - levels
    assert np.abs(pos[usable]).max() <= 0.5 + 1e-4  # a draw lies in every bin
    zero = usable[..., None, None] & (levels == 0)
    zero[..., 0, 0] = False
    assert np.std(pos[zero]) > 0.02  # zero bins are drawn too
    again, dev2 = posterior_pair(comp, "DRV_S100", np.random.default_rng(1))
    np.testing.assert_array_equal(dev, dev2)  # deterministic for a seed
    _, dev_nz = posterior_pair(comp, "DRV_S100", np.random.default_rng(1), zero_bins=False)
    pos_nz = rematch.block_dct(mean + dev_nz) / q - levels
    assert np.abs(pos_nz[zero]).max() < 1e-4
    holed = comp.copy()
    holed[5, 5] = np.nan
    m_h, d_h = posterior_pair(holed, "DRV_S100", np.random.default_rng(0))
    assert np.isnan(m_h[5, 5]) and np.isnan(d_h[5, 5])
    np.testing.assert_array_equal(d_h[:8, :8][~np.isnan(holed[:8, :8])], 0.0)
    comp_s = jpeg.compress(dark_pair.tc1_dn, TABLE)
    m_f, d_f = posterior_pair(comp_s, TABLE, np.random.default_rng(0), prior=fitted)
    lv_s, us_s, _ = rematch.quantization_levels(comp_s, TABLE)
    pos_f = rematch.block_dct(m_f + d_f) / jpeg.table(TABLE) - lv_s
    assert np.abs(pos_f[us_s]).max() <= 0.5 + 1e-4


def test_lambda_from_offset_inverts_laplace_offset():
    q = np.array([2.0, 5.0, 16.0, 40.0])
    lam = np.array([0.01, 0.2, 0.05, 0.3])
    np.testing.assert_allclose(lambda_from_offset(laplace_offset(lam, q), q), lam, rtol=1e-6)
    assert lambda_from_offset(np.array(0.0), 4.0) == 0.0
    assert lambda_from_offset(np.array(-0.5), 4.0) == np.inf


def test_monte_carlo_disparity_where_the_mean_fails(dark_pair):
    # DRV_S100: the posterior mean of the disparity correlates with the residual, over-shoots
    # it, and with a gain fitted on another scene (as the workflow's dequant_gain does) cuts
    # the error
    mp = stereo.make_params(converge_px=1.0, min_texture_snr=0.0, threads=1)

    def residuals(pair):
        c1 = jpeg.compress(pair.tc1_dn, "DRV_S100")
        c2 = jpeg.compress(pair.tc2_dn, "DRV_S100")
        d_u = stereo.match(pair.tc1_dn, pair.tc2_dn, mp)
        d_c = stereo.match(c1, c2, mp)
        d_mc, extra = rematch.dequant_disparity(c1, c2, "DRV_S100", match_params=mp, n_samples=2)
        assert extra["n_matches"] == 5 and np.nanmax(extra["sigma_px"]) > 0
        m = np.isfinite(d_c) & np.isfinite(d_u) & np.isfinite(d_mc)
        return (d_c - d_u)[m], (d_c - d_mc)[m]

    r_true, r_hat = residuals(dark_pair)
    other = synth.make_pair(
        4, (256, 256), scene_type="highland", target_mean_dn=200, incidence_deg=45.0
    )
    t4, p4 = residuals(other)
    gain = float(np.dot(p4, t4) / np.dot(p4, p4))
    r = np.corrcoef(r_true, r_hat)[0, 1]
    cut = 1.0 - np.std(r_true - gain * r_hat) / np.std(r_true)
    # measured (consistent renderer, slope-following matcher): r 0.264, raw cut -3.7 %,
    # gain 0.47 from seed 4, cut with the gain 3.5 %
    assert r > 0.264 / 3
    assert 0.0 < gain < 1.0
    assert cut > 0.035 / 3
    with pytest.raises(ImageError, match="n_samples"):
        rematch.dequant_disparity(dark_pair.tc1_dn, dark_pair.tc2_dn, "DRV_S100", n_samples=-1)


def test_fit_residual_weights():
    rng = np.random.default_rng(0)
    f1, f2 = rng.standard_normal((2, 3, 40, 40))
    truth = [
        1.3 * a - 0.4 * b + 0.01 * rng.standard_normal(a.shape) for a, b in zip(f1, f2, strict=True)
    ]
    truth[0][0, 0] = np.nan
    w = rematch.fit_residual_weights(list(zip(f1, f2, strict=True)), truth)
    np.testing.assert_allclose(w, [1.3, -0.4], atol=0.0008)  # measured error <= 0.00027
    with pytest.raises(ImageError, match="one feature list"):
        rematch.fit_residual_weights([(f1[0],)], truth)


def test_noise_aware_zero_bin_draws(dark_pair):
    a, b = sensor_noise_var(4.0, 30.0, 20.0)
    assert a == pytest.approx(4 / 30) and b == pytest.approx((80 / 30) ** 2 + 16 / 12)
    comp = jpeg.compress(dark_pair.tc1_dn, "DRV_S100")
    q = jpeg.table("DRV_S100").astype(float)
    levels, usable, _ = rematch.quantization_levels(comp, q)
    zero77 = usable & (levels[..., 7, 7] == 0)
    spread = {}
    for key, noise in (("laplace", None), ("noise", (a, b))):
        mean, dev = posterior_pair(comp, "DRV_S100", np.random.default_rng(1), noise_var_dn=noise)
        pos = rematch.block_dct(mean + dev) / q - levels
        assert np.abs(pos[usable]).max() <= 0.5 + 1e-4
        spread[key] = float(np.std(pos[..., 7, 7][zero77]))
    # all (7, 7) levels are 0: lambda = inf, the Laplacian draws nothing (measured 6e-8); the
    # noise model draws sigma ~ 5.9 DN of q = 99 (measured 0.0597)
    assert spread["laplace"] < 1e-3 and spread["noise"] > 0.0597 / 3
    assert spread["noise"] < 0.0597 * 3
    with pytest.raises(ConfigError, match="gain > 0"):
        sensor_noise_var(4.0, 0.0, 20.0)
