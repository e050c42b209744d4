"""Tests of kaguyadem.learn.infer: tile predictions and seam-free full-scene blending."""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
import pandas as pd
import pytest
import torch
from _images import smooth_noise
from _toy_tiles import write_toy_dataset

from kaguyadem.errors import ConfigError
from kaguyadem.learn.infer import (
    blend_window,
    load_tile_predictions,
    predict_scene,
    predict_tiles,
    tile_spans,
)
from kaguyadem.learn.models import build_model
from kaguyadem.learn.models.base import ResidualModel
from kaguyadem.learn.models.features import make_inputs
from kaguyadem.learn.models.lpf import lpf_residual

STATS = {"dn_median": 300.0, "dn_log_mean": 5.6, "dn_log_std": 0.6, "residual_sd": 0.25}


class ConstantModel(ResidualModel):
    """Predicts the same normalised value everywhere, plus an uncertainty of 1."""

    method: ClassVar[str] = "constant"

    def __init__(self, value: float = 0.7) -> None:
        super().__init__(value=value)

    def predict(self, batch: dict[str, Any], **kw: Any) -> dict[str, torch.Tensor]:
        v = torch.full_like(batch["mask"], self.config["value"])
        return {"residual": v, "uncertainty": torch.ones_like(v)}


class Echo(ResidualModel):
    """Returns its disparity channel: a spatially varying deterministic function of the input."""

    method: ClassVar[str] = "echo"

    def predict(self, batch: dict[str, Any], **kw: Any) -> dict[str, torch.Tensor]:
        return {"residual": batch["cond"][:, 2:3].clone(), "uncertainty": None}


def _scene(h=150, w=170, seed=0):
    rng = np.random.default_rng(seed)
    tex = smooth_noise((h, w), 1.5, rng)
    tc1 = np.clip(300 + 500 * tex, 5, None).astype(np.float32)
    tc2r = (tc1 + rng.normal(0, 2, (h, w))).astype(np.float32)
    disp = (smooth_noise((h, w), 1.0, rng) + 3).astype(np.float32)
    disp[20:24, 40:45] = np.nan
    return tc1, tc2r, disp


def test_blend_window_is_positive_and_complementary():
    w = blend_window(64, 16, True, True)
    assert (w > 0).all() and w.max() == 1.0
    # consecutive tiles 48 px apart: the ramps of the overlap add up to one
    np.testing.assert_allclose(w[48:] + w[:16], 1.0, atol=1e-12)
    assert (blend_window(10, 4, False, False) == 1).all()


def test_tile_spans_cover_and_align():
    for length, tile, stride in [(150, 64, 48), (170, 64, 40), (64, 64, 48), (30, 64, 48)]:
        spans = tile_spans(length, tile, stride, align=8)
        cover = np.zeros(length, int)
        for s, n in spans:
            cover[s : s + n] += 1
            assert s % 8 == 0 and tile <= n + (tile - min(tile, length)) and n < tile + 8
        assert (cover >= 1).all() and spans[-1][0] + spans[-1][1] == length


def test_constant_model_gives_exactly_the_constant():
    tc1, tc2r, disp = _scene()
    out = predict_scene(
        ConstantModel(0.7), tc1, tc2r, disp, None, STATS, tile=64, overlap=16, progress=False
    )
    res = out["residual_px"]
    assert res.shape == disp.shape and res.dtype == np.float32
    valid = np.isfinite(disp)
    # measured 2.98e-9 px off (0.175 in float32)
    np.testing.assert_allclose(res[valid], 0.7 * STATS["residual_sd"], rtol=0, atol=9e-9)
    assert np.isnan(res[~valid]).all()
    np.testing.assert_array_equal(out["uncertainty_px"][valid], STATS["residual_sd"])  # measured


def test_spatially_varying_function_is_reproduced_without_seams():
    tc1, tc2r, disp = _scene()
    expect = make_inputs(tc1, tc2r, disp, None, STATS)["cond"][0, 2].numpy() * STATS["residual_sd"]
    expect[~np.isfinite(disp)] = np.nan
    # tiles carry feature context (halo), so each tile's features equal the full-scene ones and
    # the normalised blend reproduces the full-scene function everywhere, across tile seams
    for tile, overlap in [(64, 16), (48, 24), (100, 8)]:
        out = predict_scene(
            Echo(), tc1, tc2r, disp, None, STATS, tile=tile, overlap=overlap, progress=False
        )
        # measured: equal for every tiling
        np.testing.assert_array_equal(out["residual_px"], expect)
    assert np.nanstd(expect) > 0.05  # the function really varies


def test_predict_scene_non_learned_and_table_required():
    tc1, tc2r, disp = _scene(60, 70)
    out = predict_scene("lpf", tc1, tc2r, disp, None, STATS, progress=False)
    np.testing.assert_allclose(out["residual_px"], lpf_residual(disp), equal_nan=True)
    assert out["uncertainty_px"] is None
    zero = predict_scene("none", tc1, tc2r, disp, None, STATS, progress=False)["residual_px"]
    assert np.nanmax(np.abs(zero)) == 0
    model = build_model("unet_tablecond", {"channels": [8, 16], "groups": 4})
    with pytest.raises(ConfigError, match="table"):
        predict_scene(model, tc1, tc2r, disp, None, STATS, progress=False)
    res = predict_scene(
        model, tc1, tc2r, disp, None, STATS, np.arange(1, 65), tile=32, overlap=8, progress=False
    )
    assert res["residual_px"].shape == disp.shape


def test_predict_tiles_per_shard_files(tmp_path):
    toy = write_toy_dataset(tmp_path / "toy", pairs=("pA", "pB"), test_pairs=("pB",))
    out = predict_tiles(
        ConstantModel(0.5),
        toy["index_csv"],
        toy["tiles_dir"],
        toy["stats_json"],
        out_dir=tmp_path / "pred",
        batch=4,
        progress=False,
    )
    pidx = pd.read_csv(out / "index.csv")
    test = toy["index"][toy["index"]["split"] == "test"]
    assert sorted(pidx["tile_id"]) == sorted(test["tile_id"])
    shard = test["shard"].iloc[0]
    data = load_tile_predictions(out, shard)
    assert data["residual_px"].shape == (int((test["shard"] == shard).sum()), 32, 32)
    with np.load(toy["tiles_dir"] / shard) as tiles:
        mask = tiles["mask"][data["shard_index"]].astype(bool)
    sd = toy["stats"]["residual_sd"]
    np.testing.assert_allclose(data["residual_px"][mask], 0.5 * sd, rtol=1e-7)  # measured: equal
    assert np.isnan(data["residual_px"][~mask]).all()
    assert "uncertainty_px" in data
    lp = predict_tiles(
        "lpf",
        toy["index_csv"],
        toy["tiles_dir"],
        toy["stats"],
        out_dir=tmp_path / "lpf",
        progress=False,
    )
    assert "uncertainty_px" not in load_tile_predictions(lp, shard)
