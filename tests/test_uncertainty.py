"""The DEMs' height uncertainty (``kaguyadem.dem.uncertainty``): the calibrated model, its
fit and the coverage it is judged by. The workflow's calibration against the synthetic truth
(fitted on training pairs, checked on test pairs) is measured in docs/maps.md."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from kaguyadem.compression import jpeg
from kaguyadem.dem import uncertainty as unc
from kaguyadem.errors import KaguyaDemError

TRUE = unc.KindParams(
    scale=1.8, floor_px=0.08, compression_px=0.25, q_exponent=0.6, dn_exponent=-0.8
)


def _samples(rng, n_groups=6, n=6000, params=TRUE):
    """Training groups (tables x DN levels) whose errors are drawn from ``params``: the
    matcher's part is the uncompressed DEM's error (the baseline), the compression term is
    added to it."""
    out = []
    steps = [unc.table_step_dn(jpeg.table(t)) for t in ("SF008S_A", "DRV_S050", "DRV_S100")]
    matcher = unc.KindParams(params.scale, params.floor_px, 0.0, 0.0, 0.0)
    for i in range(n_groups):
        step = steps[i % len(steps)]
        dn = rng.uniform(100, 1200, n).astype(np.float32)
        sig_px = rng.gamma(4.0, 0.02, n).astype(np.float32)
        sd_u = matcher.sigma_disparity_px(sig_px, dn, None).astype(np.float64)
        sd = params.sigma_disparity_px(sig_px, dn, step).astype(np.float64)
        err_u = rng.normal(0.0, sd_u)
        err_c = err_u + rng.normal(0.0, np.sqrt(sd**2 - sd_u**2))
        m_per_px = -3.0
        out.append(unc.Sample(err_c * m_per_px, sig_px, dn, m_per_px, step, err_u * m_per_px))
    return out


def test_fit_recovers_the_parameters_and_calibrates_new_pixels():
    rng = np.random.default_rng(1)
    params, report = unc.fit_kind(_samples(rng), compressed=True, rng=rng)
    # the matcher's scale and the floor trade off; the total sigma is what is identified
    s = _samples(np.random.default_rng(5), n_groups=3)[2]
    ratio = params.sigma_disparity_px(s.sigma_px, s.local_dn, s.table_step) / (
        TRUE.sigma_disparity_px(s.sigma_px, s.local_dn, s.table_step)
    )
    assert np.median(ratio) == pytest.approx(1.0, abs=0.05)
    assert params.compression_px == pytest.approx(TRUE.compression_px, rel=0.2)
    assert params.q_exponent == pytest.approx(TRUE.q_exponent, abs=0.15)
    assert params.dn_exponent == pytest.approx(TRUE.dn_exponent, abs=0.15)
    assert report["train_within_1sigma"] == pytest.approx(unc.COVERAGE_1, abs=0.01)
    # fresh pixels: per DN band the coverage is the Gaussian one
    for s in _samples(np.random.default_rng(2), n_groups=3):
        sigma_m = unc.height_sigma_m(
            params, s.sigma_px, s.local_dn, s.height_m_per_px, s.table_step
        )
        for row in unc.coverage_by_band(s.error_m, sigma_m, s.local_dn):
            if row["n_pixels"] > 1000:
                assert row["within_1sigma"] == pytest.approx(unc.COVERAGE_1, abs=0.03)
                assert row["within_2sigma"] == pytest.approx(unc.COVERAGE_2, abs=0.02)


def test_a_model_without_the_compression_term_misses_compressed_errors():
    """The compression term is what calibrates dark pixels: the matcher's sigma alone
    (fitted as the uncompressed kind) leaves the dark band under-covered."""
    rng = np.random.default_rng(3)
    samples = _samples(rng)
    plain, _ = unc.fit_kind(samples, compressed=False, rng=rng)
    full, _ = unc.fit_kind(samples, compressed=True, rng=rng)

    def dark_coverage(params):
        hits = []
        for s in samples:
            sig = unc.height_sigma_m(params, s.sigma_px, s.local_dn, -3.0, s.table_step)
            rows = {r["band"]: r for r in unc.coverage_by_band(s.error_m, sig, s.local_dn)}
            hits.append(rows["<155"]["within_1sigma"])
        return float(np.mean(hits))

    assert abs(dark_coverage(full) - unc.COVERAGE_1) < 0.03
    assert abs(dark_coverage(plain) - unc.COVERAGE_1) > 0.05


def test_coverage_by_band_equals_numpy():
    rng = np.random.default_rng(4)
    err = rng.normal(0, 2, (50, 60))
    sig = rng.uniform(0.5, 3, (50, 60))
    dn = np.tile(np.linspace(50, 1500, 60), (50, 1))
    err[0, :5] = np.nan
    rows = {r["band"]: r for r in unc.coverage_by_band(err, sig, dn)}
    ok = np.isfinite(err)
    sel = ok & (dn >= 155) & (dn < 388)
    assert rows["155-388"]["n_pixels"] == sel.sum()
    assert rows["155-388"]["within_1sigma"] == np.mean(np.abs(err[sel]) <= sig[sel])
    assert rows["155-388"]["within_2sigma"] == np.mean(np.abs(err[sel]) <= 2 * sig[sel])
    assert rows["all"]["n_pixels"] == ok.sum()
    assert sum(rows[b]["n_pixels"] for b in unc.BAND_NAMES) == ok.sum()


def test_height_sigma_is_metres_of_the_disparity_sigma_and_nan_outside_the_dem():
    p = unc.KindParams(2.0, 0.0, 0.0, 0.0, 0.0)
    sig_px = np.full((4, 4), 0.1, np.float32)
    valid = np.ones((4, 4), bool)
    valid[0, 0] = False
    out = unc.height_sigma_m(p, sig_px, np.full((4, 4), 300.0), -2.5, None, valid)
    assert np.isnan(out[0, 0])
    assert out[1, 1] == pytest.approx(0.5)  # |-2.5 m/px| x 2 x 0.1 px
    comp = unc.KindParams(1.0, 0.0, 0.3, 1.0, -1.0)
    with pytest.raises(KaguyaDemError, match="table"):
        unc.height_sigma_m(comp, sig_px, np.full((4, 4), 300.0), 1.0)
    # darker and coarser: larger
    dark = unc.height_sigma_m(comp, sig_px, np.full((4, 4), 100.0), 1.0, 10.0)
    coarse = unc.height_sigma_m(comp, sig_px, np.full((4, 4), 100.0), 1.0, 20.0)
    bright = unc.height_sigma_m(comp, sig_px, np.full((4, 4), 800.0), 1.0, 10.0)
    assert np.all(bright < dark) and np.all(dark < coarse)


def test_model_round_trips_through_json_and_rejects_garbage():
    model = unc.UncertaintyModel({"compressed": TRUE}, {"pairs": ["a"]})
    back = unc.UncertaintyModel.from_dict(json.loads(json.dumps(model.to_dict())))
    assert back.params("compressed") == TRUE
    with pytest.raises(KaguyaDemError, match="no uncertainty calibration"):
        back.params("dequant")
    with pytest.raises(KaguyaDemError, match="not an uncertainty model"):
        unc.UncertaintyModel.from_dict({"kinds": {"compressed": {"scale": 1}}})


def test_table_step_orders_the_tables():
    steps = [unc.table_step_dn(jpeg.table(t)) for t in ("SF008S_A", "DRV_S050", "DRV_S100")]
    assert steps == sorted(steps) and all(math.isfinite(s) for s in steps)
    with pytest.raises(KaguyaDemError):
        unc.table_step_dn(np.ones((4, 4)))
