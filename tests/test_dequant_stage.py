"""The dequant rules' stage functions: the per-table gain and its use."""

from __future__ import annotations

import json

import numpy as np
import pytest

from kaguyadem.geotiff import write_geotiff
from kaguyadem.stages.dequant import calibrated_dq, dequant_gain_stage, read_weights
from kaguyadem.stereo import matcher_settings


def _raster(path, array):
    write_geotiff(path, np.asarray(array, np.float32))
    return str(path)


def test_gain_is_the_least_squares_scale_of_the_dequant_residual(tmp_path):
    rng = np.random.default_rng(0)
    files = {"disp_c": [], "disp_dq": [], "disp_u": []}
    for i in range(2):
        d_u = rng.normal(10.0, 1.0, (64, 64))
        r = rng.normal(0.0, 0.05, (64, 64))  # true residual d_c - d_u
        d_c = d_u + r
        d_dq = d_c - 2.0 * r  # the dequant residual over-shoots by 2x
        d_dq[0, :5] = np.nan  # invalid pixels are left out
        for name, arr in (("disp_c", d_c), ("disp_dq", d_dq), ("disp_u", d_u)):
            files[name].append(_raster(tmp_path / f"{name}{i}.tif", arr))
    out = tmp_path / "gain.json"
    info = dequant_gain_stage(**files, table="SF008S_A", gain=str(out))
    assert info["gain"] == pytest.approx(0.5, abs=1e-5)  # float32 rasters: exact to ~1e-7
    assert info["r"] == pytest.approx(1.0, abs=1e-6)
    assert info["n_pixels"] == 2 * (64 * 64 - 5)
    assert json.loads(out.read_text())["gain"] == pytest.approx(0.5, abs=1e-5)
    assert read_weights(str(out)).mc == pytest.approx(0.5, abs=1e-5)


def test_no_training_pair_gives_gain_one(tmp_path):
    out = tmp_path / "gain.json"
    info = dequant_gain_stage(disp_c=[], disp_dq=[], disp_u=[], table="T", gain=str(out))
    assert info["gain"] == 1.0 and info["n_pairs"] == 0
    assert read_weights(None).weights == (1.0, 0.0, 0.0, 0.0, 0.0, 0.0)


def test_calibrated_dq_rescales_the_residual():
    d_c = np.array([1.0, 2.0, np.nan])
    d_dq = np.array([0.0, 1.0, 1.0])
    out = calibrated_dq(d_c, d_dq, 0.25)
    np.testing.assert_allclose(out[:2], [0.75, 1.75])
    assert np.isnan(out[2]) and out.dtype == np.float32
    np.testing.assert_allclose(d_c[:2] - out[:2], 0.25 * (d_c[:2] - d_dq[:2]))


def test_weights_blend_the_monte_carlo_and_conditional_mean_predictors(tmp_path):
    # r = 0.6 p_mc + 0.3 p_mean exactly: the fit recovers both weights, and the JSON's weights
    # and settings come back through read_weights and calibrated_dq
    rng = np.random.default_rng(1)
    files = {"disp_c": [], "disp_dq": [], "disp_dq_mean": [], "disp_u": []}
    arrays = []
    for i in range(2):
        d_c = rng.normal(10.0, 1.0, (48, 48))
        p_mc, p_mean = rng.normal(0, 0.05, (2, 48, 48))
        d_u = d_c - (0.6 * p_mc + 0.3 * p_mean)
        planes = {"disp_c": d_c, "disp_dq": d_c - p_mc, "disp_dq_mean": d_c - p_mean, "disp_u": d_u}
        for name, arr in planes.items():
            files[name].append(_raster(tmp_path / f"{name}{i}.tif", arr))
        arrays.append(planes)
    out = tmp_path / "gain.json"
    settings = {"n_samples": 8, "noise": None, "seed": 0}
    info = dequant_gain_stage(
        **files, table="T", gain=str(out), dequant=settings, stereo={"window": 11}
    )
    assert info["stereo"] == matcher_settings({"window": 11})  # the fitted disparities' matcher
    assert info["gain"] == pytest.approx(0.6, abs=1e-4)
    assert info["gain_mean"] == pytest.approx(0.3, abs=1e-4)
    # the smoothed copies add nothing to an exact blend of the raw predictors
    assert abs(info["gain_smooth"]) < 1e-3 and abs(info["gain_mean_smooth"]) < 1e-3
    assert info["r"] == pytest.approx(1.0, abs=1e-6) and info["cut_pct_train"] > 99.9
    assert 0.7 < info["r_mc"] < 0.95 and 0.3 < info["r_mean"] < 0.6
    w = read_weights(str(out))
    np.testing.assert_allclose(w.weights, [0.6, 0.3, 0.0, 0.0, 0.0, 0.0], atol=1e-3)
    assert not w.blends_cross  # no cross-view disparities: their weights stay 0
    assert w.mc == pytest.approx(0.6, abs=1e-4) and w.blends_mean
    assert w.stereo == matcher_settings({"window": 11})
    assert dict(w.settings) == settings
    a = arrays[0]
    corrected = calibrated_dq(a["disp_c"], a["disp_dq"], w, a["disp_dq_mean"])
    np.testing.assert_allclose(corrected, a["disp_u"], atol=1e-3)
    with pytest.raises(ValueError, match="d_dq_mean"):
        calibrated_dq(a["disp_c"], a["disp_dq"], w)


def test_weights_blend_the_cross_view_predictor(tmp_path):
    # r = 0.5 p_mc + 0.4 p_cross: the cross-view plane gets its weight, calibrated_dq needs
    # the cross-view disparity for it, and an older weights JSON without its keys reads as 0
    rng = np.random.default_rng(4)
    names = ("disp_c", "disp_dq", "disp_dq_mean", "disp_dq_cross", "disp_u")
    files = {k: [] for k in names}
    arrays = []
    for i in range(2):
        d_c = rng.normal(10.0, 1.0, (48, 48))
        p_mc, p_mean, p_x = rng.normal(0, 0.05, (3, 48, 48))
        d_u = d_c - (0.5 * p_mc + 0.4 * p_x)
        planes = dict(zip(names, (d_c, d_c - p_mc, d_c - p_mean, d_c - p_x, d_u), strict=True))
        for name, arr in planes.items():
            files[name].append(_raster(tmp_path / f"{name}{i}.tif", arr))
        arrays.append(planes)
    out = tmp_path / "gain.json"
    info = dequant_gain_stage(**files, table="T", gain=str(out))
    assert info["gain"] == pytest.approx(0.5, abs=1e-4)
    assert info["gain_cross"] == pytest.approx(0.4, abs=1e-4)
    assert abs(info["gain_mean"]) < 1e-3 and abs(info["gain_cross_smooth"]) < 1e-3
    assert 0.5 < info["r_cross"] < 0.8 and info["r"] == pytest.approx(1.0, abs=1e-6)
    w = read_weights(str(out))
    assert w.blends_cross
    a = arrays[1]
    corrected = calibrated_dq(a["disp_c"], a["disp_dq"], w, a["disp_dq_mean"], a["disp_dq_cross"])
    np.testing.assert_allclose(corrected, a["disp_u"], atol=1e-3)
    with pytest.raises(ValueError, match="d_dq_cross"):
        calibrated_dq(a["disp_c"], a["disp_dq"], w, a["disp_dq_mean"])
    legacy = json.loads(out.read_text())
    del legacy["gain_cross"], legacy["gain_cross_smooth"]
    (tmp_path / "old.json").write_text(json.dumps(legacy))
    old = read_weights(str(tmp_path / "old.json"))
    assert old.weights[4:] == (0.0, 0.0) and not old.blends_cross


def test_cross_view_plane_equal_to_the_conditional_mean_gets_no_weight(tmp_path):
    # cross_view off: disparity_cross.tif holds the conditional-mean disparity again
    rng = np.random.default_rng(5)
    d_c = rng.normal(10.0, 1.0, (32, 32))
    p_mc, p_mean = rng.normal(0, 0.05, (2, 32, 32))
    files = {
        "disp_c": [_raster(tmp_path / "c.tif", d_c)],
        "disp_dq": [_raster(tmp_path / "q.tif", d_c - p_mc)],
        "disp_dq_mean": [_raster(tmp_path / "m.tif", d_c - p_mean)],
        "disp_dq_cross": [_raster(tmp_path / "x.tif", d_c - p_mean)],
        "disp_u": [_raster(tmp_path / "u.tif", d_c - 0.7 * p_mean)],
    }
    info = dequant_gain_stage(**files, table="T", gain=str(tmp_path / "g.json"))
    assert info["gain_mean"] == pytest.approx(0.7, abs=1e-3)
    assert info["gain_cross"] == 0.0 and info["gain_cross_smooth"] == 0.0


def test_identical_predictors_fit_one_gain(tmp_path):
    # n_samples = 0: disparity_mean.tif is disparity.tif; the fit must not split the gain
    rng = np.random.default_rng(2)
    d_c = rng.normal(10.0, 1.0, (32, 32))
    p = rng.normal(0, 0.05, (32, 32))
    files = {
        "disp_c": [_raster(tmp_path / "c.tif", d_c)],
        "disp_dq": [_raster(tmp_path / "q.tif", d_c - p)],
        "disp_dq_mean": [_raster(tmp_path / "m.tif", d_c - p)],
        "disp_u": [_raster(tmp_path / "u.tif", d_c - 0.8 * p)],
    }
    info = dequant_gain_stage(**files, table="T", gain=str(tmp_path / "g.json"))
    assert info["gain"] == pytest.approx(0.8, abs=1e-4) and info["gain_mean"] == 0.0
    assert info["gain_mean_smooth"] == 0.0 and abs(info["gain_smooth"]) < 1e-3


def test_smoothed_predictor_is_weighted_when_it_predicts_better(tmp_path):
    # the residual is the smooth part of a noisy predictor: the blend puts its weight on the
    # smoothed copy, and calibrated_dq reproduces the fitted prediction
    from kaguyadem.smoothing import nan_gaussian

    rng = np.random.default_rng(3)
    d_c = rng.normal(10.0, 1.0, (64, 64)).astype(np.float32)
    smooth = nan_gaussian(rng.normal(0, 0.3, (64, 64)).astype(np.float32), 1.5)
    p = smooth + rng.normal(0, 0.05, (64, 64)).astype(np.float32)  # predictor = signal + noise
    files = {
        "disp_c": [_raster(tmp_path / "c.tif", d_c)],
        "disp_dq": [_raster(tmp_path / "q.tif", d_c - p)],
        "disp_u": [_raster(tmp_path / "u.tif", d_c - smooth)],
    }
    info = dequant_gain_stage(**files, table="T", gain=str(tmp_path / "g.json"))
    assert info["gain_smooth"] > 0.5 > abs(info["gain"])
    w = read_weights(str(tmp_path / "g.json"))
    corrected = calibrated_dq(d_c, d_c - p, w)
    inner = (slice(8, -8), slice(8, -8))
    err = (corrected - (d_c - smooth))[inner]
    assert np.std(err) < 0.5 * np.std(p - smooth)


def test_nan_box_is_the_window_mean_of_the_valid_pixels():
    from kaguyadem.smoothing import nan_box

    rng = np.random.default_rng(0)
    x = rng.normal(size=(20, 24)).astype(np.float32)
    x[5, 7] = np.nan
    out = nan_box(x, 3)
    block = x[9:12, 10:13]  # interior, all valid
    assert out[10, 11] == pytest.approx(float(block.mean()), abs=1e-6)
    around = x[4:7, 6:9]  # holds the NaN: the mean of the other 8
    assert out[5, 7] == pytest.approx(float(np.nanmean(around)), abs=1e-6)
    strict = nan_box(x, 3, min_valid_fraction=0.999)
    assert np.isnan(strict[5, 7]) and np.isnan(strict[4, 6]) and np.isfinite(strict[10, 11])
    assert np.isnan(nan_box(np.full((5, 5), np.nan, np.float32), 3)).all()
    with pytest.raises(ValueError):
        nan_box(x[None], 3)


def test_cross_view_config_becomes_dequant_disparity_keywords():
    from kaguyadem.stages.dequant import cross_view_kwargs

    assert cross_view_kwargs(None) == {"cross_view": False}
    assert cross_view_kwargs({"enabled": False, "tau_scale": 0.5}) == {"cross_view": False}
    got = cross_view_kwargs({"enabled": True, "tau_scale": 0.4, "iterations": 3})
    assert got == {"cross_view": True, "cross_tau_scale": 0.4, "cross_iterations": 3}
