"""The dequant rules' stage functions: the per-table gain and its use."""

from __future__ import annotations

import json

import numpy as np
import pytest

from kaguyadem.dequant.weights import calibrated_dq, read_weights
from kaguyadem.io.geotiff import write_geotiff
from kaguyadem.stages.dequant import dequant_gain_stage
from kaguyadem.stereo.provenance import matcher_settings


def _raster(path, array):
    write_geotiff(path, np.asarray(array, np.float32))
    return str(path)


def _one_pair(tmp_path, **arrays):
    """dequant_gain_stage's inputs for one training pair: each array as a one-raster list."""
    return {name: [_raster(tmp_path / f"{name}.tif", a)] for name, a in arrays.items()}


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
    files = _one_pair(
        tmp_path, disp_c=d_c, disp_dq=d_c - p, disp_dq_mean=d_c - p, disp_u=d_c - 0.8 * p
    )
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
    from kaguyadem.dequant.pipeline import cross_view_kwargs

    assert cross_view_kwargs(None) == {"cross_view": False}
    assert cross_view_kwargs({"enabled": False, "tau_scale": 0.5}) == {"cross_view": False}
    got = cross_view_kwargs({"enabled": True, "tau_scale": 0.4, "iterations": 3})
    assert got == {"cross_view": True, "cross_tau_scale": 0.4, "cross_iterations": 3}


def _tc1(path, dn):
    from kaguyadem.io import pds

    label = pds.TCLabel(
        product_id=path.stem, instrument_id="TC1", lines=0, line_samples=0, q_table_id="SF008S_A"
    )
    pds.write_product(path, np.asarray(dn, np.float32), label)
    return str(path)


def _contrast_scene(rng, shape=(96, 96), mean=200.0):
    """A TC1 image whose left half is smooth (contrast 0.05) and right half rough (0.4)."""
    dn = np.full(shape, mean)
    half = shape[1] // 2
    dn[:, :half] *= 1.0 + 0.05 * rng.choice([-1.0, 1.0], (shape[0], half))
    dn[:, half:] *= 1.0 + 0.4 * rng.choice([-1.0, 1.0], (shape[0], shape[1] - half))
    return dn


def test_modulated_weights_follow_the_local_contrast(tmp_path):
    # the Monte Carlo predictor's weight is 0.9 on smooth ground and 0.3 on rough ground: one
    # weight per table cannot fit both, the contrast-modulated blend can, and calibrated_dq
    # applies it from the TC1 image alone
    rng = np.random.default_rng(7)
    files = {"disp_c": [], "disp_dq": [], "disp_u": [], "tc1_c": []}
    arrays = []
    for i in range(2):
        dn = _contrast_scene(rng)
        d_c = rng.normal(10.0, 1.0, dn.shape)
        p = rng.normal(0.0, 0.05, dn.shape)
        w = np.where(np.arange(dn.shape[1]) < dn.shape[1] // 2, 0.9, 0.3)[None, :]
        d_u = d_c - w * p
        for name, arr in (("disp_c", d_c), ("disp_dq", d_c - p), ("disp_u", d_u)):
            files[name].append(_raster(tmp_path / f"{name}{i}.tif", arr))
        files["tc1_c"].append(_tc1(tmp_path / f"tc1_{i}.lbl", dn))
        arrays.append((dn, d_c, d_c - p, d_u))
    out = tmp_path / "g.json"
    info = dequant_gain_stage(**files, table="T", gain=str(out), figure=str(tmp_path / "g.png"))
    assert (tmp_path / "g.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    mod = info["modulation"]
    assert mod["covariates"] == ["log_contrast", "log_dn"]
    u_contrast = mod["weights"][0][0]
    assert u_contrast < -0.2  # the weight falls as the contrast rises
    assert info["cut_pct_train"] > info["cut_pct_train_unmodulated"] + 5.0
    w = read_weights(str(out))
    assert w.modulated
    dn, d_c, d_dq, d_u = arrays[1]
    corrected = calibrated_dq(d_c, d_dq, w, tc1_dn=dn)
    inner = (slice(20, -20), slice(None))  # the covariates' window crosses the halves' edge
    cols_smooth, cols_rough = slice(4, 28), slice(68, 92)
    for cols in (cols_smooth, cols_rough):
        err = (corrected - d_u)[inner][:, cols]
        assert np.std(err) < 0.2 * np.std((d_c - d_u)[inner][:, cols])
    with pytest.raises(ValueError, match="tc1_dn"):
        calibrated_dq(d_c, d_dq, w)
    # the covariates are clipped to the training range: a far rougher scene is weighed as
    # the roughest trained ground, not extrapolated
    assert mod["lo"][0] < mod["center"][0] < mod["hi"][0] < float(np.log(0.9)) - 0.5
    yy, xx = np.indices(dn.shape)
    signs = np.where((yy + xx) % 2 == 0, 1.0, -1.0)  # a checkerboard: the local mean is 200
    rougher = calibrated_dq(d_c, d_dq, w, tc1_dn=200.0 * (1.0 + 0.7 * signs))
    roughest = calibrated_dq(d_c, d_dq, w, tc1_dn=200.0 * (1.0 + 0.9 * signs))
    assert np.all(np.isfinite(roughest))
    np.testing.assert_allclose(rougher[inner], roughest[inner], atol=1e-5)


def test_unmodulated_fit_without_tc1_and_old_weights_need_no_image(tmp_path):
    rng = np.random.default_rng(8)
    d_c = rng.normal(10.0, 1.0, (32, 32))
    p = rng.normal(0, 0.05, (32, 32))
    files = _one_pair(tmp_path, disp_c=d_c, disp_dq=d_c - p, disp_u=d_c - 0.8 * p)
    info = dequant_gain_stage(**files, table="T", gain=str(tmp_path / "g.json"))
    assert "modulation" not in info
    off = dequant_gain_stage(
        **files,
        tc1_c=[_tc1(tmp_path / "t.lbl", _contrast_scene(rng, (32, 32)))],
        modulate=False,
        table="T",
        gain=str(tmp_path / "off.json"),
    )
    assert "modulation" not in off and off["gain"] == pytest.approx(0.8, abs=1e-4)
    w = read_weights(str(tmp_path / "g.json"))
    assert w.modulation is None and not w.modulated
    np.testing.assert_allclose(calibrated_dq(d_c, d_c - p, w), d_c - 0.8 * p, atol=1e-4)


def test_a_tc1_of_another_shape_is_named_and_writes_nothing(tmp_path):
    from kaguyadem.errors import KaguyaDemError

    rng = np.random.default_rng(9)
    d_c = rng.normal(10.0, 1.0, (32, 32))
    files = _one_pair(tmp_path, disp_c=d_c, disp_dq=d_c - 0.1, disp_u=d_c - 0.05)
    tc1 = _tc1(tmp_path / "t.lbl", _contrast_scene(rng, (32, 40)))
    out = tmp_path / "g.json"
    with pytest.raises(KaguyaDemError, match=r"TC1 image \(32, 40\) is not the shape") as info:
        dequant_gain_stage(**files, tc1_c=[tc1], table="T", gain=str(out))
    assert str(info.value).startswith(tc1)
    assert not out.exists()


def test_malformed_modulation_is_named(tmp_path):
    from kaguyadem.errors import KaguyaDemError

    bad = tmp_path / "g.json"
    bad.write_text(json.dumps({"gain": 1.0, "modulation": {"covariates": ["log_contrast"]}}))
    with pytest.raises(KaguyaDemError, match="modulation") as info:
        read_weights(str(bad))
    assert str(bad) in str(info.value)


def test_covariate_planes_measure_contrast_and_brightness():
    from kaguyadem.dequant.covariates import covariate_planes, standardise

    rng = np.random.default_rng(9)
    dn = 400.0 * (1.0 + 0.2 * rng.choice([-1.0, 1.0], (128, 128)))
    lc, ldn = covariate_planes(dn)
    inner = (slice(40, -40), slice(40, -40))
    assert np.median(lc[inner]) == pytest.approx(np.log(0.2), abs=0.03)
    assert np.median(ldn[inner]) == pytest.approx(np.log(400.0), abs=0.01)
    # shadows (0 DN) and flats give finite covariates (floors, no log 0)
    zero = covariate_planes(np.zeros((32, 32)))
    assert all(np.all(np.isfinite(z)) for z in zero)
    z = standardise([np.array([-5.0, 0.0, 5.0])], [1.0], [-1.0], [2.0])[0]
    np.testing.assert_allclose(z, [-2.0, -1.0, 1.0])


def test_report_tables_each_tables_blend(tmp_path):
    from kaguyadem.stages.report import dequant_weights_table

    gains = tmp_path / "dequant" / "gains"
    gains.mkdir(parents=True)
    common = {"n_pairs": 5, "n_pixels": 1000, "r": 0.55, "cut_pct_train": 16.0}
    (gains / "DRV_S100.json").write_text(
        json.dumps(
            {
                "table": "DRV_S100",
                **common,
                "cut_pct_train_unmodulated": 14.5,
                "modulation": {"covariates": ["log_contrast", "log_dn"]},
            }
        )
    )
    (gains / "SF008S_A.json").write_text(json.dumps({"table": "SF008S_A", **common}))  # older
    frame = dequant_weights_table(tmp_path)
    assert list(frame["table"]) == ["DRV_S100", "SF008S_A"]
    assert list(frame["modulated"]) == ["yes", "no"]
    assert list(frame["cut_train_unmodulated_pct"]) == [14.5, 16.0]
    assert dequant_weights_table(tmp_path / "no_run").empty


def test_family_weights_follow_the_modulation_within_the_fitted_range():
    from kaguyadem.dequant.plots import family_weights

    modulation = {
        "covariates": ["log_contrast", "log_dn"],
        "center": [-2.0, 5.0],
        "lo": [-3.0, 4.0],
        "hi": [-1.0, 6.0],
        "weights": [[0.5, 0, 0.5, 0, 0, 0], [0, 0, 0, 0, 0, 0]],
    }
    w = [0.2, 0.3, 0.1, 0.0, 0.4, -0.1]
    z = np.array([-5.0, -2.0, -1.5, 0.0])  # below the range, the centre, inside, above
    fam = family_weights(w, modulation, 0, z)
    np.testing.assert_allclose(fam["Monte Carlo (p)"], 0.3 + 1.0 * np.array([-1.0, 0.0, 0.5, 1.0]))
    np.testing.assert_allclose(fam["conditional mean (p_m)"], 0.3)
    np.testing.assert_allclose(fam["cross view (p_x)"], 0.3)
    flat = family_weights(w, None, 0, z)
    np.testing.assert_allclose(flat["Monte Carlo (p)"], 0.3)


def test_no_training_pair_still_draws_its_figure(tmp_path):
    png = tmp_path / "g.png"
    dequant_gain_stage(
        disp_c=[], disp_dq=[], disp_u=[], table="T", gain=str(tmp_path / "g.json"), figure=str(png)
    )
    assert png.stat().st_size > 1000


def test_blend_weights_are_the_least_squares_of_the_whole_design(monkeypatch):
    from kaguyadem.dequant import blend

    monkeypatch.setattr(blend, "CHUNK_ROWS", 7)  # many chunks, one of them partial
    rng = np.random.default_rng(11)
    x = [rng.normal(size=100).astype(np.float32) for _ in range(3)]
    zs = [rng.normal(size=100).astype(np.float32)]
    t = rng.normal(size=100).astype(np.float32)
    x64, z64 = [xk.astype(np.float64) for xk in x], zs[0].astype(np.float64)
    design = np.column_stack([*x64, *(xk * z64 for xk in x64)])
    expect = np.linalg.lstsq(design, t.astype(np.float64), rcond=None)[0]
    w = blend.blend_weights(x, t, zs)
    np.testing.assert_allclose(w, expect, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(blend.blend_predict(x, w, zs), design @ expect, atol=1e-9)


def test_the_fit_samples_large_scenes_down_to_its_pixel_cap(tmp_path, monkeypatch):
    # above MAX_FIT_PIXELS each pair gives a seeded subset of its valid pixels: the count is
    # the cap, the weights are still the residual's, and a rerun gives the same JSON
    from kaguyadem.stages import dequant as stage

    monkeypatch.setattr(stage, "MAX_FIT_PIXELS", 1000)
    rng = np.random.default_rng(12)
    files = {"disp_c": [], "disp_dq": [], "disp_u": []}
    for i in range(2):
        d_c = rng.normal(10.0, 1.0, (64, 64))
        p = rng.normal(0.0, 0.05, (64, 64))
        d_dq = d_c - p
        d_dq[:4] = np.nan  # only valid pixels are sampled
        for name, arr in (("disp_c", d_c), ("disp_dq", d_dq), ("disp_u", d_c - 0.7 * p)):
            files[name].append(_raster(tmp_path / f"{name}{i}.tif", arr))
    info = dequant_gain_stage(**files, table="T", gain=str(tmp_path / "a.json"))
    assert info["n_pixels"] == 1000
    assert info["gain"] == pytest.approx(0.7, abs=1e-4)
    dequant_gain_stage(**files, table="T", gain=str(tmp_path / "b.json"))
    assert (tmp_path / "a.json").read_text() == (tmp_path / "b.json").read_text()
