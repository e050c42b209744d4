"""benchmarks/against_truth.py: the corrected error against the truth, on rasters of known errors."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import load_benchmark

from kaguyadem.io.geotiff import write_geotiff


def _module():
    return load_benchmark("against_truth")


def test_a_perfect_correction_is_as_good_as_d_u_and_none_removes_nothing(tmp_path):
    rng = np.random.default_rng(0)
    shape = (96, 96)
    t = rng.normal(5.0, 1.0, shape).astype(np.float32)
    e_u = rng.normal(0.3, 0.1, shape).astype(np.float32)  # d_u's own error, with an offset
    r = rng.normal(0.0, 0.05, shape).astype(np.float32)  # the compression residual
    res = tmp_path / "results"
    pair, table = "P1", "SF008S_A"
    d = res / "disparity" / pair
    (d / "uncompressed").mkdir(parents=True)
    (d / table).mkdir()
    write_geotiff(d / "uncompressed" / "disparity.tif", t + e_u)
    write_geotiff(d / table / "disparity.tif", t + e_u + r)
    truth = tmp_path / "truth.tif"
    write_geotiff(truth, t)
    half = r.copy()
    half[:, :48] = np.nan  # no answer there: counts as no correction
    for method, r_hat in (("perfect", r), ("zero", np.zeros_like(r)), ("half", half)):
        out = res / "predictions" / method / "scenes" / pair
        out.mkdir(parents=True)
        write_geotiff(out / f"{table}.tif", r_hat)
    row = _module().score_pair(res, pair, table, truth, ["perfect", "zero", "half", "absent"])
    inner = np.s_[16:-16, 16:-16]
    assert row["n_pixels"] == 64 * 64
    assert row["sd_e_u_px"] == pytest.approx(float(np.std(e_u[inner])), rel=1e-5)
    assert row["sd_none_px"] == pytest.approx(float(np.std((e_u + r)[inner])), rel=1e-5)
    assert row["sd_perfect_px"] == pytest.approx(row["sd_e_u_px"], rel=1e-5)
    assert row["excess_removed_perfect"] == pytest.approx(1.0, abs=1e-4)
    assert row["excess_removed_zero"] == pytest.approx(0.0, abs=1e-6)
    assert 0.3 < row["excess_removed_half"] < 0.7
    assert "sd_absent_px" not in row  # a method without a prediction file is left out


def test_the_planes_table_names_which_predictor_follows_d_u_s_error(tmp_path):
    rng = np.random.default_rng(1)
    shape = (80, 80)
    t = rng.normal(5.0, 1.0, shape).astype(np.float32)
    e_u = rng.normal(0.0, 0.1, shape).astype(np.float32)
    r = rng.normal(0.0, 0.05, shape).astype(np.float32)
    res = tmp_path / "results"
    pair, table = "P1", "DRV_S100"
    d = res / "disparity" / pair
    (d / "uncompressed").mkdir(parents=True)
    (d / table).mkdir()
    d_c = t + e_u + r
    write_geotiff(d / "uncompressed" / "disparity.tif", t + e_u)
    write_geotiff(d / table / "disparity.tif", d_c)
    dq = res / "dequant" / pair / table
    dq.mkdir(parents=True)
    write_geotiff(dq / "disparity.tif", d_c + 0.5 * e_u)  # p = -e_u / 2
    write_geotiff(dq / "disparity_mean.tif", d_c - r)  # p_m = r
    truth = tmp_path / "truth.tif"
    write_geotiff(truth, t)
    mod = _module()
    rows = {row["plane"]: row for row in mod.plane_rows(res, pair, table, truth)}
    assert list(rows) == list(mod.PLANE_NAMES)
    assert rows["p"]["corr_e_u"] == pytest.approx(-1.0, abs=1e-4)
    assert rows["p_m"]["corr_r"] == pytest.approx(1.0, abs=1e-4)
    assert abs(rows["p_m"]["corr_e_u"]) < 0.1
    assert rows["p_x"]["corr_r"] == pytest.approx(1.0, abs=1e-4)  # no cross view: p_m again
    assert mod.plane_rows(res, "P2", table, truth) == []  # no dequant products: no rows
