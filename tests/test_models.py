"""Tests of kaguyadem.learn.models: LPF baseline, features, U-Nets, registry, tile sampling."""

from __future__ import annotations

import numpy as np
import pytest
import torch
from scipy import ndimage

from kaguyadem.errors import ConfigError
from kaguyadem.learn.models import build_model, predict_residual_px
from kaguyadem.learn.models.base import masked_loss, pad_to_multiple, select_aux
from kaguyadem.learn.models.features import (
    AUX_ALWAYS,
    aux_channel_slices,
    feature_halo_px,
    make_inputs,
    make_target,
    phase_planes,
)
from kaguyadem.learn.models.lpf import lpf_residual
from kaguyadem.learn.models.tiledata import crop_of_sample, tile_sample
from kaguyadem.learn.tiles import clean_mask
from kaguyadem.methods import METHODS
from kaguyadem.smoothing import nan_gaussian

STATS = {"dn_median": 300.0, "dn_log_mean": 5.6, "dn_log_std": 0.6, "residual_sd": 0.2}
TINY = {"channels": [8, 16, 32], "groups": 4}


def _scene(rng: np.random.Generator, h: int = 64, w: int = 64) -> dict[str, np.ndarray]:
    tex = ndimage.gaussian_filter(rng.normal(size=(h, w)), 1.5)
    tc1 = (300 + 600 * tex).astype(np.float32).clip(5, None)
    return {
        "tc1": tc1,
        "tc2r": (tc1 + rng.normal(0, 3, tc1.shape)).astype(np.float32),
        "disp_c": (ndimage.gaussian_filter(rng.normal(size=(h, w)), 2) * 5 + 2).astype(np.float32),
    }


def test_lpf_equals_direct_gaussian_on_nan_free_map():
    rng = np.random.default_rng(1)
    d = ndimage.gaussian_filter(rng.normal(size=(80, 70)), 1.0).astype(np.float32) * 3
    got = lpf_residual(d, sigma=3.0)
    ref = d - ndimage.gaussian_filter(d.astype(np.float64), 3.0, mode="nearest", truncate=4.0)
    r = int(4.0 * 3.0 + 0.5)
    np.testing.assert_allclose(got[r:-r, r:-r], ref[r:-r, r:-r], atol=2e-6)
    # with zero padding renormalised, the border equals a normalised constant-mode filter
    num = ndimage.gaussian_filter(d.astype(np.float64), 3.0, mode="constant", truncate=4.0)
    den = ndimage.gaussian_filter(np.ones_like(d, np.float64), 3.0, mode="constant", truncate=4.0)
    np.testing.assert_allclose(got, d - num / den, atol=2e-6)
    assert got.dtype == np.float32 and got.shape == d.shape


def test_lpf_is_nan_aware():
    # a planar disparity has zero high-pass residual in the interior even around NaN holes
    yy, xx = np.mgrid[0:60, 0:60].astype(np.float32)
    d = 0.1 * yy + 0.05 * xx + 4.0
    d[20:26, 30:35] = np.nan
    d[40, 10] = np.nan
    res = lpf_residual(d)
    assert np.isnan(res[22, 32]) and np.isnan(res[40, 10])
    r = 13
    inner = res[r:-r, r:-r]
    # a plane is not preserved exactly next to holes (asymmetric support), but it stays small
    assert np.nanmax(np.abs(inner)) < 0.3
    # a constant map with holes must give exactly zero (a naive NaN->0 filter would not)
    c = np.full((40, 40), 7.0, np.float32)
    c[10:15, 10:15] = np.nan
    assert np.nanmax(np.abs(lpf_residual(c))) < 1e-5
    assert np.array_equal(np.isnan(predict_residual_px("none", c)), np.isnan(c))
    assert np.nanmax(np.abs(predict_residual_px("none", c))) == 0.0


def test_nan_gaussian_matches_normalised_convolution():
    rng = np.random.default_rng(2)
    x = rng.normal(size=(2, 30, 40)).astype(np.float32)
    x[0, 5:9, 5:9] = np.nan
    m = np.isfinite(x)
    sig = (0, 2.5, 2.5)
    num = ndimage.gaussian_filter(np.where(m, x, 0.0), sig, mode="constant", truncate=4.0)
    den = ndimage.gaussian_filter(m.astype(float), sig, mode="constant", truncate=4.0)
    np.testing.assert_allclose(nan_gaussian(x, 2.5), num / den, atol=1e-5)


def test_make_inputs_shapes_and_invalid_pixels():
    rng = np.random.default_rng(3)
    s = _scene(rng, 40, 52)
    s["disp_c"][3, 4] = np.nan
    mask = np.ones((40, 52), np.uint8)
    mask[10, 11] = 0
    f = make_inputs(s["tc1"], s["tc2r"], s["disp_c"], mask, STATS, np.arange(1, 65))
    assert f["cond"].shape == (1, 4, 40, 52) and f["cond"].dtype == torch.float32
    assert f["mask"].shape == (1, 1, 40, 52)
    assert f["table"].shape == (1, 64)
    np.testing.assert_allclose(f["table"][0].numpy(), np.log(np.arange(1, 65)), rtol=1e-6)
    assert f["mask"][0, 0, 3, 4] == 0 and f["mask"][0, 0, 10, 11] == 0
    assert torch.all(f["cond"][0, :, 3, 4] == 0) and torch.all(f["cond"][0, :, 10, 11] == 0)
    assert torch.isfinite(f["cond"]).all()
    # disparity channel = (d - local mean) / residual_sd: removing a constant changes nothing
    g = make_inputs(s["tc1"], s["tc2r"], s["disp_c"] + 10.0, mask, STATS)
    assert g["table"] is None
    np.testing.assert_allclose(g["cond"][:, 2].numpy(), f["cond"][:, 2].numpy(), atol=1e-4)
    # DN-level plane rises with the image level
    h = make_inputs(s["tc1"] * 2, s["tc2r"] * 2, s["disp_c"], mask, STATS)
    assert float(h["cond"][0, 3].mean()) > float(f["cond"][0, 3].mean()) + 0.5
    t = make_target(np.full((2, 5, 5), 0.4, np.float32), np.ones((2, 5, 5)), STATS)
    assert t.shape == (2, 1, 5, 5)
    np.testing.assert_allclose(t.numpy(), 2.0)


def test_tile_sample_crop_features_equal_full_tile_and_flip_negates():
    rng = np.random.default_rng(4)
    s = _scene(rng, 64, 64)
    arrays = {k: v[None] for k, v in s.items()}
    arrays["residual"] = (0.1 * rng.normal(size=(1, 64, 64))).astype(np.float32)
    arrays["mask"] = np.ones((1, 64, 64), np.uint8)
    arrays["table_q"] = np.arange(1, 65, dtype=np.int32)
    full = tile_sample(arrays, 0, STATS)
    assert feature_halo_px(STATS) >= 20
    crop = tile_sample(arrays, 0, STATS, y0=16, x0=24, crop=32)
    np.testing.assert_allclose(crop["cond"], full["cond"][:, 16:48, 24:56], atol=1e-5)
    np.testing.assert_allclose(crop["target"], full["target"][:, 16:48, 24:56])
    flipped = tile_sample(arrays, 0, STATS, y0=16, x0=24, crop=32, flip_lines=True)
    np.testing.assert_allclose(flipped["cond"][2], -crop["cond"][2].flip(-2), atol=1e-6)
    np.testing.assert_allclose(flipped["cond"][0], crop["cond"][0].flip(-2), atol=1e-6)
    np.testing.assert_allclose(flipped["target"], -crop["target"].flip(-2))
    side = tile_sample(arrays, 0, STATS, y0=16, x0=24, crop=32, flip_samples=True)
    # mirrored before the Gaussians: equal up to float32 summation order (measured 5e-6)
    np.testing.assert_allclose(side["cond"], crop["cond"].flip(-1), atol=2e-5)
    np.testing.assert_allclose(side["target"], crop["target"].flip(-1))


def _aux(sample_or_batch, name, batch_axis=False):
    sl = aux_channel_slices(sample_or_batch["aux_names"])[name]
    aux = sample_or_batch["aux"]
    return aux[:, sl] if batch_axis else aux[sl]


def test_phase_planes_follow_the_scene_grid_and_the_disparity():
    rng = np.random.default_rng(5)
    s = _scene(rng, 24, 16)
    s["disp_c"] = np.full((24, 16), 3.0, np.float32)  # integer disparity: TC2 phase = y - 3
    f = make_inputs(s["tc1"], s["tc2r"], s["disp_c"], None, STATS, origin_yx=(13, 6))
    assert f["aux_names"] == AUX_ALWAYS
    y = np.arange(24)[:, None] * np.ones((1, 16))
    x = np.ones((24, 1)) * np.arange(16)[None]
    np.testing.assert_allclose(
        _aux(f, "phase1_y", True)[0], phase_planes(((13 + y) % 8)[None])[0], atol=1e-6
    )
    np.testing.assert_allclose(
        _aux(f, "phase1_x", True)[0], phase_planes(((6 + x) % 8)[None])[0], atol=1e-6
    )
    np.testing.assert_allclose(
        _aux(f, "phase2_y", True)[0], phase_planes(((13 + y - 3) % 8)[None])[0], atol=1e-5
    )
    # the basis separates the 8 block positions; a shift by a whole block changes nothing
    enc = phase_planes(np.arange(8.0)[None, :, None])[0, :, :, 0]
    assert np.linalg.matrix_rank(enc.T) == 7 and len({tuple(np.round(c, 6)) for c in enc.T}) == 8
    g = make_inputs(s["tc1"], s["tc2r"], s["disp_c"], None, STATS, origin_yx=(21, 14))
    np.testing.assert_allclose(g["aux"].numpy(), f["aux"].numpy(), atol=1e-5)


def test_tile_sample_phase_uses_the_tile_origin_and_mirrors_about_a_block_edge():
    rng = np.random.default_rng(6)
    s = _scene(rng, 64, 64)
    arrays = {k: v[None] for k, v in s.items()}
    arrays["residual"] = (0.1 * rng.normal(size=(1, 64, 64))).astype(np.float32)
    arrays["mask"] = np.ones((1, 64, 64), np.uint8)
    arrays["table_q"] = np.arange(1, 65, dtype=np.int32)
    arrays["rows"], arrays["cols"] = np.array([13]), np.array([5])
    arrays["quality"] = np.full((1, 64, 64), 0.9, np.float32)
    arrays["disp_dq"] = (arrays["disp_c"] - 0.5 * arrays["residual"]).astype(np.float32)
    crop = tile_sample(arrays, 0, STATS, y0=16, x0=24, crop=32)
    assert crop["aux_names"] == (*AUX_ALWAYS, "quality", "disp_dq")
    p_y = (13 + 16 + np.arange(32)) % 8
    want = phase_planes(np.repeat(p_y[None, :, None], 32, axis=2))[0]
    np.testing.assert_allclose(_aux(crop, "phase1_y"), want, atol=1e-6)
    # disp_dq plane = (disp_c - disp_dq) / residual_sd, the dequant correction
    np.testing.assert_allclose(
        _aux(crop, "disp_dq")[0], 0.5 * crop["target"][0], rtol=1e-4, atol=1e-5
    )
    flipped = tile_sample(arrays, 0, STATS, y0=16, x0=24, crop=32, flip_lines=True)
    # the pixel at block position p lands at 7 - p (a mirror about a block edge)
    want_f = phase_planes(np.repeat((7 - p_y[::-1])[None, :, None], 32, axis=2))[0]
    np.testing.assert_allclose(_aux(flipped, "phase1_y"), want_f, atol=1e-6)
    np.testing.assert_allclose(_aux(flipped, "disp_dq"), -_aux(crop, "disp_dq").flip(-2), atol=1e-5)
    np.testing.assert_allclose(_aux(flipped, "quality"), _aux(crop, "quality"))
    # a crop sliced from the whole mirrored tile's sample equals the mirrored crop's sample
    for fl, fs in [(False, False), (True, False), (False, True), (True, True)]:
        whole = tile_sample(arrays, 0, STATS, flip_lines=fl, flip_samples=fs)
        want = tile_sample(arrays, 0, STATS, 16, 24, 32, fl, fs)
        got = crop_of_sample(whole, 16, 24, 32, fl, fs)
        assert got["aux_names"] == want["aux_names"]
        for key in ("cond", "aux", "mask", "target", "loss_mask"):
            np.testing.assert_allclose(got[key], want[key], atol=2e-5, err_msg=key)


def test_clean_mask_drops_outliers_and_low_quality_and_the_loss_ignores_them():
    rng = np.random.default_rng(7)
    r = rng.normal(0, 0.05, (40, 40))
    r[5, 5], r[6, 7] = 2.0, np.nan
    q = np.full(r.shape, 0.9)
    q[10, 10] = 0.3
    m = clean_mask(r, q)
    assert not m[5, 5] and not m[6, 7] and not m[10, 10]
    assert 0.99 < m.mean() < 1.0  # 5 x 1.4826 MAD of a normal keeps ~all the rest
    assert clean_mask(r, q, min_quality=None)[10, 10]
    assert clean_mask(r, None, max_mad=np.inf)[5, 5]
    s = _scene(rng, 32, 32)
    arrays = {k: v[None] for k, v in s.items()}
    arrays["residual"] = r[None, :32, :32].astype(np.float32)
    arrays["mask"] = np.ones((1, 32, 32), np.uint8)
    arrays["table_q"] = np.arange(1, 65, dtype=np.int32)
    arrays["quality"] = q[None, :32, :32].astype(np.float32)
    smp = tile_sample(arrays, 0, STATS)
    assert smp["loss_mask"][0, 5, 5] == 0 and smp["loss_mask"][0, 10, 10] == 0
    assert smp["mask"][0, 5, 5] == 1 and smp["mask"][0, 10, 10] == 1  # inputs keep them


def test_aux_unet_uses_the_planes_and_dequant_base_and_legacy_configs():
    rng = np.random.default_rng(8)
    s = _scene(rng, 32, 40)
    dq = (s["disp_c"] - 0.05 * rng.normal(size=s["disp_c"].shape)).astype(np.float32)
    f = make_inputs(s["tc1"], s["tc2r"], s["disp_c"], None, STATS, planes={"disp_dq": dq})
    torch.manual_seed(0)
    model = build_model("unet", {"channels": [8, 16], "groups": 4, "aux": list(AUX_ALWAYS)})
    assert model.stem.in_channels == 4 + 1 + sum(
        sl.stop - sl.start for sl in aux_channel_slices(AUX_ALWAYS).values()
    )
    with pytest.raises(ValueError, match="aux"):
        model.predict({"cond": f["cond"], "mask": f["mask"], "table": None})
    with torch.no_grad():
        for p in model.parameters():
            p.add_(0.05 * torch.randn_like(p))
    a = model.predict(f)["residual"]
    g = make_inputs(s["tc1"], s["tc2r"], s["disp_c"], None, STATS, origin_yx=(3, 0))
    assert float((a - model.predict(g)["residual"]).abs().mean()) > 1e-4  # the phase matters
    # base="disp_dq": the untrained model is exactly the dequant correction
    based = build_model(
        "unet", {"channels": [8, 16], "groups": 4, "aux": ["disp_dq"], "base": "disp_dq"}
    )
    want = (s["disp_c"] - dq) / STATS["residual_sd"]
    np.testing.assert_allclose(based.predict(f)["residual"][0, 0], want, atol=1e-5)
    with pytest.raises(ValueError, match="disp_dq"):
        based.predict(g)
    with pytest.raises(ValueError, match="base"):
        build_model("unet", {"aux": [], "base": "disp_dq"})
    assert select_aux(f, []) is None
    # a model file from before the aux planes (no "aux" key) builds the 5-channel network
    old = {"channels": [8, 16], "blocks": 1, "groups": 4, "loss": "charbonnier"}
    legacy = build_model("unet", old)
    assert legacy.stem.in_channels == 5 and legacy.config["aux"] == []


@pytest.mark.parametrize("method", ["unet", "unet_tablecond"])
def test_unet_shapes_dtypes_any_size(method):
    torch.manual_seed(0)
    model = build_model(method, TINY)
    assert model.method == method and model.uses_table == (method == "unet_tablecond")
    for h, w in [(32, 32), (37, 45), (5, 9)]:
        batch = {
            "cond": torch.randn(2, 4, h, w),
            "mask": torch.ones(2, 1, h, w),
            "table": torch.log(torch.arange(1, 65).float()).expand(2, 64),
            "target": torch.randn(2, 1, h, w),
        }
        out = model.predict(batch)
        assert out["residual"].shape == (2, 1, h, w)
        assert out["residual"].dtype == torch.float32
        assert out["uncertainty"] is None
        loss = model.training_loss(batch)
        assert loss.ndim == 0 and torch.isfinite(loss)
    # zero-initialised output: an untrained model predicts "no correction"
    assert torch.count_nonzero(out["residual"]) == 0
    # the config recreates the same architecture
    again = build_model(method, model.config)
    assert again.n_parameters() == model.n_parameters()


def test_table_conditioning_changes_output():
    torch.manual_seed(0)
    model = build_model("unet_tablecond", TINY)
    with torch.no_grad():
        for p in model.parameters():  # move off the identity initialisation
            p.add_(0.05 * torch.randn_like(p))
    cond = torch.randn(1, 4, 32, 32)
    mask = torch.ones(1, 1, 32, 32)
    fine = torch.log(torch.full((1, 64), 2.0))
    coarse = torch.log(torch.arange(1, 65).float()[None] * 3)
    a = model.predict({"cond": cond, "mask": mask, "table": fine})["residual"]
    b = model.predict({"cond": cond, "mask": mask, "table": coarse})["residual"]
    assert float((a - b).abs().mean()) > 1e-3
    with pytest.raises(ValueError, match="table"):
        model.predict({"cond": cond, "mask": mask, "table": None})
    # the plain unet ignores the table
    plain = build_model("unet", TINY)
    with torch.no_grad():
        for p in plain.parameters():
            p.add_(0.05 * torch.randn_like(p))
    pa = plain.predict({"cond": cond, "mask": mask, "table": fine})["residual"]
    pb = plain.predict({"cond": cond, "mask": mask, "table": coarse})["residual"]
    assert torch.equal(pa, pb)


def test_masked_loss_and_padding():
    pred = torch.tensor([[[[1.0, 2.0], [3.0, 100.0]]]])
    target = torch.zeros_like(pred)
    mask = torch.tensor([[[[1.0, 1.0], [1.0, 0.0]]]])
    assert float(masked_loss(pred, target, mask, "l1")) == pytest.approx(2.0)
    assert float(masked_loss(pred, target, mask, "l2")) == pytest.approx(14.0 / 3)
    assert float(masked_loss(pred, target, mask, "charbonnier")) == pytest.approx(2.0, abs=3e-3)
    with pytest.raises(ValueError):
        masked_loss(pred, target, mask, "huber?")
    x = torch.arange(2 * 3 * 10 * 13, dtype=torch.float32).reshape(2, 3, 10, 13)
    y, (h, w) = pad_to_multiple(x, 8)
    assert y.shape == (2, 3, 16, 16) and (h, w) == (10, 13)
    assert torch.equal(y[..., :h, :w], x)


def test_registry():
    assert set(METHODS) == {
        "none",
        "lpf",
        "dequant",
        "unet",
        "unet_tablecond",
        "diffusion",
        "stereonet",
    }
    with pytest.raises(ConfigError, match="unknown"):
        build_model("nope", {})
    with pytest.raises(ConfigError):
        predict_residual_px("unet", np.zeros((4, 4), np.float32))
