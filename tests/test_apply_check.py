"""``apply`` refuses a model trained for other quantization tables; ``--force`` overrides.

The models here are untrained (random weights of a tiny network, written with
:func:`kaguyadem.learn.train_io.save_model`): only the table check and the written outputs matter.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from kaguyadem.cli import main as cli
from kaguyadem.errors import KaguyaDemError
from kaguyadem.learn.models import build_model
from kaguyadem.learn.train_io import save_model
from kaguyadem.stages.apply import apply_stage
from kaguyadem.stages.compress import compress_stage

STATS = {
    "dn_median": 900.0,
    "dn_log_mean": 6.8,
    "dn_log_std": 0.3,
    "residual_sd": 0.02,
    "tile_size": 64,
}
TINY = {"channels": [8, 16], "groups": 4}
OUTPUTS = ("disparity_corrected.tif", "dem.tif", "hillshade.png", "info.json")


@pytest.fixture(scope="module")
def compressed(tc_products, tmp_path_factory) -> tuple[Path, Path]:
    """Pair "a" compressed with SF008S_A."""
    root = tmp_path_factory.mktemp("compressed")
    c1, c2 = root / "TC1.lbl", root / "TC2.lbl"
    compress_stage(str(tc_products["a"][0]), str(tc_products["a"][1]), "SF008S_A", str(c1), str(c2))
    return c1, c2


def _model(folder: Path, method: str, tables: list[str]) -> Path:
    model = build_model(method, TINY)
    save_model(folder, model, {"stats": STATS, "tables": tables, "epoch": 0})
    return folder


def _error_lines(capsys) -> list[str]:
    return [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("error:")]


def test_apply_refuses_a_model_of_other_tables_and_force_overrides(compressed, tmp_path, capsys):
    c1, c2 = compressed
    model = _model(tmp_path / "unet_drv", "unet", ["DRV_S050", "DRV_S005"])
    out = tmp_path / "refused"
    assert cli(["apply", str(c1), str(c2), "--model", str(model), "--out", str(out)]) == 1
    err = _error_lines(capsys)
    assert err == [
        f"error: {model}: model unet was trained for table(s) DRV_S050, DRV_S005, not SF008S_A; "
        "use a table-conditioned model (unet_tablecond) or force"
    ], err
    assert not out.exists()  # nothing written

    forced = tmp_path / "forced"
    args = ["apply", str(c1), str(c2), "--model", str(model), "--out", str(forced), "--force"]
    assert cli(args) == 0
    for name in OUTPUTS:
        assert (forced / name).stat().st_size > 0, name
    info = json.loads((forced / "info.json").read_text())
    assert info["method"] == "unet" and info["q_table_id"] == "SF008S_A"


def _outputs(folder):
    """apply_stage's output paths in ``folder`` (the CLI's names)."""
    return {
        "disparity": str(folder / "disparity_corrected.tif"),
        "dem": str(folder / "dem.tif"),
        "hillshade": str(folder / "hillshade.png"),
        "hillshade_tif": str(folder / "hillshade.tif"),
        "info": str(folder / "info.json"),
    }


def test_apply_stage_check_is_the_same_without_the_cli(compressed, tmp_path):
    c1, c2 = compressed
    model = _model(tmp_path / "unet_drv", "unet", ["DRV_S050"])
    with pytest.raises(KaguyaDemError) as err:
        apply_stage(tc1=str(c1), tc2=str(c2), model_dir=str(model), **_outputs(tmp_path / "o"))
    assert err.value.path == str(model)
    assert "trained for table(s) DRV_S050, not SF008S_A" in err.value.problem
    assert not (tmp_path / "o").exists()


def test_apply_accepts_a_model_of_its_table_and_a_table_conditioned_one(compressed, tmp_path):
    c1, c2 = compressed
    for name, method, tables in (
        ("own", "unet", ["SF008S_A", "DRV_S050"]),  # trained on this table among others
        ("cond", "unet_tablecond", ["DRV_S050"]),  # conditioned on the table: any table
    ):
        model = _model(tmp_path / name, method, tables)
        out = tmp_path / f"out_{name}"
        info = apply_stage(tc1=str(c1), tc2=str(c2), model_dir=str(model), **_outputs(out))
        assert info["method"] == method
        for f in OUTPUTS:
            assert (out / f).is_file(), (name, f)


def test_apply_dequant_uses_the_weights_and_the_settings_they_name(compressed, tmp_path):
    # zero weights: nothing is corrected (the compressed match itself); the run's weights
    # and dequant settings (here 1 antithetic pair, no noise model) are recorded in info.json
    import numpy as np

    from kaguyadem import stereo
    from kaguyadem.io import pds
    from kaguyadem.stages._io import read_raster

    weights = tmp_path / "SF008S_A.json"
    settings = {"n_samples": 1, "noise": None, "seed": 3}
    weights.write_text(
        json.dumps(
            {"gain": 0.0, "gain_mean": 0.0, "gain_smooth": 0.0, "gain_mean_smooth": 0.0,
             "smooth_px": 1.5, "dequant": settings}
        )
    )  # fmt: skip
    out = tmp_path / "zero"
    args = ["apply", *map(str, compressed), "--method", "dequant", "--out", str(out)]
    assert cli([*args, "--weights", str(weights)]) == 0
    info = json.loads((out / "info.json").read_text())
    assert info["dequant"] == settings and info["weights"]["gain"] == 0.0
    d_c = stereo.match_pair(
        pds.read_image(compressed[0])[0], pds.read_image(compressed[1])[0], {}
    ).disparity_px
    corrected = read_raster(str(out / "disparity_corrected.tif"))
    ok = np.isfinite(d_c)
    np.testing.assert_allclose(corrected[ok], d_c[ok], atol=1e-6)
    # without weights: the conditional mean, gain 1 - a correction that moves the disparity
    plain = tmp_path / "plain"
    assert cli([*args[:-1], str(plain)]) == 0
    moved = read_raster(str(plain / "disparity_corrected.tif"))
    assert json.loads((plain / "info.json").read_text())["weights"]["gain"] == 1.0
    assert float(np.nanmax(np.abs(moved - d_c))) > 1e-3


# --- the matcher settings a correction was fitted with (kaguyadem.stereo.provenance) ---------


def test_matcher_settings_are_resolved_and_differences_named():
    from kaguyadem.errors import ConfigError
    from kaguyadem.stereo.params import MatchParams
    from kaguyadem.stereo.provenance import matcher_settings, settings_differences, settings_for

    default = matcher_settings(None)
    assert default == matcher_settings({}) == matcher_settings({"threads": 7})
    assert matcher_settings({"tile_lines": 64})["tile_lines"] == 64  # tile seams move d
    assert default["window"] == MatchParams().window and "threads" not in default
    w15 = matcher_settings({"window": 15, "min_zncc": 0.1})
    assert settings_differences(w15, {}) == [
        f"min_zncc 0.1 -> {MatchParams().min_zncc!r}",
        f"window 15 -> {MatchParams().window!r}",
    ]
    assert settings_differences(w15, {"window": 15, "min_zncc": 0.1, "threads": 4}) == []
    # a record of an older version: only what it holds is compared; unknown fields are ignored
    assert settings_differences({"window": 15, "gone_field": 1}, {"window": 15}) == []
    assert settings_differences({"window": 15.0}, {"window": 15}) == []  # JSON numbers

    # None adopts the record; given settings must agree unless forced
    chosen, notes = settings_for(None, [("a.json", w15), ("old.json", None)])
    assert chosen["window"] == 15 and notes == [
        "old.json: records no matcher settings; not checked"
    ]
    with pytest.raises(ConfigError) as err:
        settings_for({"window": 9}, [("a.json", w15)])
    assert err.value.path == "a.json"
    assert "fitted with other matcher settings" in err.value.problem
    assert "window 15 -> 9" in err.value.problem and "min_zncc 0.1" in err.value.problem
    chosen, notes = settings_for({"window": 9}, [("a.json", w15)], force=True)
    assert chosen == {"window": 9} and "applied anyway (force)" in notes[0]
    # two records that disagree cannot both be served
    with pytest.raises(ConfigError) as err:
        settings_for(None, [("m.json", w15), ("g.json", matcher_settings({}))])
    assert err.value.path == "g.json"
    with pytest.raises(ConfigError) as err:
        settings_for(None, [("bad.json", {"window": 4})])
    assert err.value.path == "bad.json" and "window must be an odd integer" in err.value.problem
    assert settings_for(None, []) == ({}, [])


def test_apply_adopts_the_models_matcher_settings_and_refuses_others(compressed, tmp_path, capsys):
    from kaguyadem.stereo.provenance import matcher_settings

    c1, c2 = compressed
    model = tmp_path / "unet_w11"
    save_model(
        model,
        build_model("unet", TINY),
        {"stats": {**STATS, "stereo": matcher_settings({"window": 11})}, "tables": ["SF008S_A"]},
    )
    params = tmp_path / "stereo.yaml"
    params.write_text("window: 9\n")
    refused = tmp_path / "refused"
    args = ["apply", str(c1), str(c2), "--model", str(model)]
    assert cli([*args, "--params", str(params), "--out", str(refused)]) == 1
    assert _error_lines(capsys) == [
        f"error: {model / 'model.json'}: fitted with other matcher settings (window 11 -> 9); "
        "match with the settings it records, or force"
    ]
    assert not refused.exists()
    # without --params: the model's own settings match the pair (and info.json says so)
    out = tmp_path / "adopted"
    assert cli([*args, "--out", str(out)]) == 0
    info = json.loads((out / "info.json").read_text())
    assert info["stereo"] == matcher_settings({"window": 11})


def test_apply_dequant_checks_the_weights_matcher_settings(compressed, tmp_path):
    from kaguyadem.errors import ConfigError
    from kaguyadem.stereo.params import MatchParams
    from kaguyadem.stereo.provenance import matcher_settings

    weights = tmp_path / "SF008S_A.json"
    out = tmp_path / "o"

    def apply_with(**kw):
        tc = {"tc1": str(compressed[0]), "tc2": str(compressed[1])}
        return apply_stage(**tc, method="dequant", dequant_gain=str(weights), **kw, **_outputs(out))

    weights.write_text(json.dumps({"gain": 1.0, "stereo": matcher_settings({"window": 15})}))
    with pytest.raises(ConfigError) as err:
        apply_with(stereo={})
    assert err.value.path == str(weights)
    assert f"window 15 -> {MatchParams().window}" in err.value.problem
    assert not out.exists()
    weights.write_text("{not json")
    with pytest.raises(KaguyaDemError) as err:
        apply_with()
    assert err.value.path == str(weights) and "unreadable dequant weights" in err.value.problem
    assert not out.exists()


def test_apply_dequant_runs_the_cross_view_when_its_weights_use_it(compressed, tmp_path):
    # weights on the cross-view predictor alone: the corrected disparity is d_dq_cross, the
    # pair dequantized against each other with the settings the JSON names
    import numpy as np

    from kaguyadem.dequant.prior import laplace_prior
    from kaguyadem.dequant.rematch import dequant_disparity
    from kaguyadem.io import pds
    from kaguyadem.stages._io import read_raster

    cross = {"enabled": True, "tau_scale": 0.5, "iterations": 1}
    settings = {"n_samples": 0, "noise": None, "seed": 0, "cross_view": cross}
    weights = tmp_path / "SF008S_A.json"
    weights.write_text(json.dumps({"gain": 0.0, "gain_cross": 1.0, "dequant": settings}))
    out = tmp_path / "cross"
    args = ["apply", *map(str, compressed), "--method", "dequant", "--out", str(out)]
    assert cli([*args, "--weights", str(weights)]) == 0
    info = json.loads((out / "info.json").read_text())
    assert info["dequant"]["cross_view"] == cross and info["weights"]["gain_cross"] == 1.0
    dn1, dn2 = (pds.read_image(p)[0] for p in compressed)
    # apply's prior without a fitted one: the Laplacian of 4 activity classes
    _, extra = dequant_disparity(
        dn1, dn2, "SF008S_A", prior=laplace_prior(4), cross_view=True, cross_iterations=1
    )
    expect = extra["disparity_cross_px"]
    corrected = read_raster(str(out / "disparity_corrected.tif"))
    ok = np.isfinite(expect) & np.isfinite(corrected)
    assert ok.mean() > 0.5
    np.testing.assert_allclose(corrected[ok], expect[ok], atol=1e-5)


def test_apply_cross_view_weights_without_its_settings_use_the_defaults(compressed, tmp_path):
    # a hand-written JSON that weighs the cross view but names no cross_view settings: apply
    # runs it with the library's defaults instead of failing
    weights = tmp_path / "SF008S_A.json"
    weights.write_text(json.dumps({"gain": 0.0, "gain_cross": 1.0, "dequant": {"n_samples": 0}}))
    out = tmp_path / "defaults"
    args = ["apply", *map(str, compressed), "--method", "dequant", "--out", str(out)]
    assert cli([*args, "--weights", str(weights)]) == 0
    assert json.loads((out / "info.json").read_text())["weights"]["gain_cross"] == 1.0


def test_apply_dequant_weighs_by_the_pairs_own_tc1_with_modulated_weights(compressed, tmp_path):
    # a weight that varies with TC1's local contrast: apply computes the covariates from the
    # pair's own compressed TC1 and gives what calibrated_dq gives for them
    import numpy as np

    from kaguyadem import stereo
    from kaguyadem.dequant.covariates import covariate_planes
    from kaguyadem.dequant.prior import laplace_prior
    from kaguyadem.dequant.rematch import dequant_disparity
    from kaguyadem.dequant.weights import calibrated_dq, read_weights
    from kaguyadem.io import pds
    from kaguyadem.stages._io import read_raster

    dn1, dn2 = (pds.read_image(p)[0] for p in compressed)
    z = [float(np.nanmedian(c)) for c in covariate_planes(dn1)]
    modulation = {
        "covariates": ["log_contrast", "log_dn"],
        "sigma_px": 16.0,
        "center": z,
        "lo": [v - 1.0 for v in z],
        "hi": [v + 1.0 for v in z],
        "weights": [[2.0, 0, 0, 0, 0, 0], [0, 0, 0, 0, 0, 0]],
    }
    weights = tmp_path / "SF008S_A.json"
    doc = {"gain": 0.5, "dequant": {"n_samples": 0}, "modulation": modulation}
    weights.write_text(json.dumps(doc))
    out = tmp_path / "mod"
    args = ["apply", *map(str, compressed), "--method", "dequant", "--out", str(out)]
    assert cli([*args, "--weights", str(weights)]) == 0
    info = json.loads((out / "info.json").read_text())
    assert info["modulation"]["weights"][0][0] == 2.0
    d_c = stereo.match_pair(dn1, dn2).disparity_px  # apply's match (no settings recorded)
    d_dq, _ = dequant_disparity(dn1, dn2, "SF008S_A", prior=laplace_prior(4))
    expect = calibrated_dq(d_c, d_dq, read_weights(str(weights)), tc1_dn=dn1)
    corrected = read_raster(str(out / "disparity_corrected.tif"))
    ok = np.isfinite(expect) & np.isfinite(corrected)
    assert ok.mean() > 0.5
    np.testing.assert_allclose(corrected[ok], expect[ok], atol=1e-5)
    # the contrast term moves the correction: it differs from the plain gain of 0.5
    plain = calibrated_dq(d_c, d_dq, 0.5)
    assert np.nanmax(np.abs(plain - expect)) > 1e-3
