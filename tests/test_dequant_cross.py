"""Cross-view dequantization (kaguyadem.dequant.cross) and the geometry transfer it uses."""

from __future__ import annotations

import numpy as np
import pytest

from kaguyadem import stereo
from kaguyadem.compression import jpeg
from kaguyadem.dequant.blocks import quantization_levels
from kaguyadem.dequant.cross import cross_view_disparity, local_gain_match, observed_posterior_mean
from kaguyadem.dequant.rematch import dequant_disparity, dequantize
from kaguyadem.errors import ImageError
from kaguyadem.scene import synth
from kaguyadem.stereo.transfer import fill_disparity, to_left_geometry, to_right_geometry


def _texture(h: int, w: int) -> np.ndarray:
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    return 300.0 + 40.0 * np.sin(0.31 * y + 0.17 * x) + 25.0 * np.cos(0.13 * y - 0.29 * x)


def test_transfer_follows_the_matcher_convention_and_inverts():
    h, w = 160, 64
    left = _texture(h, w)
    y, x = np.mgrid[0:h, 0:w].astype(np.float64)
    d = 3.4 + 0.6 * np.sin(y / 17.0) * np.cos(x / 23.0)  # |dd/dy| < 0.04
    right = to_right_geometry(left, d, order=5)
    # left[y, x] = right[y - d(y, x), x]: TC2 transferred back gives TC1
    back = to_left_geometry(right, d, order=5)
    inner = (slice(12, -12), slice(6, -6))
    assert np.nanmax(np.abs(back - left)[inner]) < 0.05  # DN, of +-65 DN texture
    assert np.isfinite(back[inner]).all()
    # a constant shift with a cross-track offset: right(u, v) = left(u + 2, v + 1.5)
    shifted = to_left_geometry(left, np.full((h, w), 2.0), cross_track_px=1.5)
    expect = 300.0 + 40.0 * np.sin(0.31 * (y - 2) + 0.17 * (x - 1.5))
    expect += 25.0 * np.cos(0.13 * (y - 2) - 0.29 * (x - 1.5))
    assert np.nanmax(np.abs(shifted - expect)[inner]) < 0.05
    # TC1 pixels whose source lies outside TC2 are NaN, as are those of unknown disparity
    assert np.isnan(shifted[:2]).all()
    d_nan = d.copy()
    d_nan[40:50, 10:20] = np.nan
    out = to_left_geometry(right, d_nan)
    assert np.isnan(out[40:50, 10:20]).all() and np.isfinite(out[60:70, 10:20]).all()
    # TC2 pixels that land in a hole of the disparity are NaN too
    assert np.isnan(to_right_geometry(left, d_nan)[40:46, 10:20]).any()


def test_fill_disparity_and_bad_inputs():
    d = np.full((40, 40), 2.0, np.float32)
    d[10:30, 10:30] = np.nan
    filled, known = fill_disparity(d)
    assert np.isfinite(filled).all() and np.allclose(filled, 2.0) and not known[20, 20]
    with pytest.raises(ImageError, match="no valid pixel"):
        fill_disparity(np.full((8, 8), np.nan))
    with pytest.raises(ImageError, match="TC1's shape"):
        to_right_geometry(np.zeros((10, 10)), np.zeros((10, 12)))
    with pytest.raises(ImageError, match="2-D"):
        to_left_geometry(np.zeros(10), np.zeros((10, 10)))


def test_local_gain_match_removes_a_brightness_difference():
    rng = np.random.default_rng(0)
    ref = rng.normal(200.0, 20.0, (96, 96)).astype(np.float32)
    obs = 0.8 * ref + 30.0
    obs[0, 0] = np.nan
    out = local_gain_match(obs, ref, window=15)
    assert np.isnan(out[0, 0])
    assert np.nanmax(np.abs(out - ref)[8:-8, 8:-8]) < 1e-2


def test_a_good_observation_puts_each_coefficient_near_its_true_value_inside_its_bin():
    rng = np.random.default_rng(1)
    true = (_texture(128, 128) + rng.normal(0.0, 6.0, (128, 128))).astype(np.float32)
    comp = jpeg.compress(true, "DRV_S100")
    observed = true + rng.normal(0.0, 2.0, true.shape).astype(np.float32)  # a close view
    out, tau = observed_posterior_mean(comp, "DRV_S100", observed)
    err_plain = np.std(dequantize(comp, "DRV_S100") - true)
    err_cross = np.std(out - true)
    assert err_cross < 0.6 * err_plain
    assert tau.shape == (8, 8) and np.all(tau > 0)
    # every coefficient stays in the bin the compressed image says it was in
    levels_c, _, _ = quantization_levels(comp, "DRV_S100")
    levels_x, _, _ = quantization_levels(np.round(out), "DRV_S100")
    assert np.mean(levels_c == levels_x) > 0.999
    # an unknown observation (NaN): the image itself stands in, so it comes back unchanged
    # (to the integer rounding of the decompressed DN, which moves its coefficients slightly)
    blank, _ = observed_posterior_mean(comp, "DRV_S100", np.full(comp.shape, np.nan))
    np.testing.assert_allclose(blank, comp, atol=0.1)
    with pytest.raises(ImageError, match="tau_scale"):
        observed_posterior_mean(comp, "DRV_S100", observed, tau_scale=0.0)
    with pytest.raises(ImageError, match="shape"):
        observed_posterior_mean(comp, "DRV_S100", observed[:64])


def test_cross_view_predicts_the_coarse_table_residual_better_than_the_conditional_mean():
    # dark mare, DRV_S100 (most high-frequency levels 0): measured r 0.27 -> 0.63 (320^2)
    pair = synth.make_pair(
        3, shape=(256, 256), target_mean_dn=200, incidence_deg=45, scene_type="mare"
    )
    d_u = stereo.match(pair.tc1_dn, pair.tc2_dn)
    c1, c2 = (jpeg.compress(x, "DRV_S100") for x in (pair.tc1_dn, pair.tc2_dn))
    d_c = stereo.match(c1, c2)
    d_m, extra = dequant_disparity(c1, c2, "DRV_S100", cross_view=True)
    d_x = extra["disparity_cross_px"]
    assert extra["n_matches"] == 3 and extra["cross_view"]["iterations"] == 2
    assert extra["cross_view"]["tau_scale"] == 0.5
    inner = np.zeros(d_c.shape, bool)
    inner[16:-16, 16:-16] = True

    def corr(pred: np.ndarray) -> float:
        ok = inner & np.isfinite(d_c) & np.isfinite(d_u) & np.isfinite(pred)
        return float(np.corrcoef(pred[ok], (d_c - d_u)[ok])[0, 1])

    r_mean, r_cross = corr(d_c - d_m), corr(d_c - d_x)
    assert r_cross > r_mean + 0.15, (r_mean, r_cross)
    assert r_cross > 0.45


def test_cross_view_on_counts_and_with_bad_iterations():
    pair = synth.make_pair(2, shape=(160, 160), target_mean_dn=300, incidence_deg=45, d0_px=12.4)
    c1, c2 = (jpeg.compress(x, "DRV_S050", dn_per_count=4.0) for x in (pair.tc1_dn, pair.tc2_dn))
    m1, m2 = (dequantize(c, "DRV_S050", dn_per_count=4.0) for c in (c1, c2))
    res = stereo.match_pair(m1, m2)
    start = {"tc1_start_dn": m1, "tc2_start_dn": m2, "disparity_px": res.disparity_px}
    d_x, extra = cross_view_disparity(c1, c2, "DRV_S050", **start, iterations=1, dn_per_count=4.0)
    assert np.isfinite(d_x).mean() > 0.5 and extra["n_matches"] == 1
    # on the count scale every coefficient stays in its count bin
    counts = np.rint(c1 / 4.0)
    lv_c, _, _ = quantization_levels(counts, "DRV_S050", max_dn=1023)
    lv_x, _, _ = quantization_levels(np.rint(extra["tc1_x_dn"] / 4.0), "DRV_S050", max_dn=1023)
    assert np.mean(lv_c == lv_x) > 0.99
    with pytest.raises(ImageError, match="iterations"):
        cross_view_disparity(c1, c2, "DRV_S050", **start, iterations=0)
