"""Values, not only files: DEMs against the synthetic truth, corners against the labels.

Two levels:

* the stage chain without Snakemake (``synthesize_stage`` -> ``disparity_stage`` ->
  ``dem_stage``) on the scenes of ``config/test.yaml``, for both moving directions (fast);
* the end-to-end run of ``config/test.yaml`` (the session fixture ``e2e_run``, slow): the
  DEM from the uncompressed pair against the truth DEM, every written raster's corners
  against its label's corner latitudes and longitudes, the known-shift experiment, and the
  corrected DEMs against the compressed one wherever a method claims a gain.

Every bound is at most 3x the value measured (for ``r``: 3x the measured ``1 - r``). The
values in :data:`MEASURED` are what :func:`test_stage_chain_dem_matches_truth` computes on
the scenes of ``config/test.yaml`` (seed 7, 3 scenes of 160 x 160 px, ``d0_px`` 6.3), with
the consistent renderer, the label geometry of :mod:`kaguyadem.dem.geometry` and the
slope-following matcher (re-measured on 2026-12-23); the
end-to-end run draws the same scenes with the catalog's own moving directions (scene 1 from
the low orbit of ``low_orbit_scenes``: non-square pixels). If the
synthetic catalog or the matcher changes, these tests fail naming the scene and printing the
values it has now: check them and update :data:`MEASURED`.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
import yaml
from conftest import ROOT

from kaguyadem.dem.geometry import disparity_to_height, label_geometry
from kaguyadem.io import pds
from kaguyadem.io.geotiff import read_geotiff
from kaguyadem.stages.dem import dem_stage
from kaguyadem.stages.disparity import disparity_stage, shift_experiment_stage
from kaguyadem.stages.synth import synthesize_stage

TEST_CFG = yaml.safe_load((ROOT / "config" / "test.yaml").read_text())

#: (pair_id, moving_direction) -> (r, RMSE m, valid fraction, slope) of the DEM from the
#: uncompressed pair against the truth DEM, measured on 2026-12-23 (see the module docstring).
#: ``slope``: the least-squares slope of DEM on truth, the height scale (noise dilutes it).
MEASURED: dict[tuple[str, int], tuple[float, float, float, float]] = {
    # scene 0, dark mare 203 DN
    ("01863S287E1173", 1): (0.83552, 2.1622, 0.849, 0.7772),
    ("01863S287E1173", -1): (0.83815, 2.1800, 0.849, 0.8034),
    # scene 1, bright highland 1925 DN, from the ~50 km orbit (low_orbit_scenes: 5.0 m
    # samples, 10.0 m lines); with the along-track scale put back to altitude x IFOV (4.8 m
    # per line) its heights halve and the slope bound fails
    ("02979S125E1273", 1): (0.99778, 2.2639, 0.854, 0.9903),
    ("02979S125E1273", -1): (0.99752, 2.4115, 0.840, 0.9862),
    # scene 2, dark highland 273 DN
    ("07183N575E1721", 1): (0.99562, 2.5432, 0.829, 0.9779),
    ("07183N575E1721", -1): (0.99585, 2.5009, 0.855, 0.9748),
}


def _agreement(height_m: np.ndarray, truth_m: np.ndarray) -> tuple[float, float, float, float]:
    """(Pearson r, RMSE m, fraction of pixels valid in both, slope of DEM on truth)."""
    ok = np.isfinite(height_m) & np.isfinite(truth_m)
    if ok.sum() < 10:
        return float("nan"), float("nan"), float(ok.mean()), float("nan")
    h, t = height_m[ok].astype(np.float64), truth_m[ok].astype(np.float64)
    r = float(np.corrcoef(h, t)[0, 1])
    slope = float(np.polyfit(t, h, 1)[0])
    return r, float(np.sqrt(np.mean((h - t) ** 2))), float(ok.mean()), slope


def _assert_like_measured(key: tuple[str, int], got: tuple[float, ...]) -> None:
    assert key in MEASURED, f"scene {key} was never measured: got r, RMSE, valid, slope = {got}"
    r0, rmse0, valid0, slope0 = MEASURED[key]
    r, rmse, valid, slope = got
    msg = (
        f"{key}: r {r:.5f} RMSE {rmse:.4f} m valid {valid:.3f} slope {slope:.4f}; "
        f"measured {MEASURED[key]}"
    )
    assert r > 1.0 - 3.0 * (1.0 - r0), msg  # a flipped height sign gives r ~ -r0
    assert rmse < 3.0 * rmse0, msg
    assert valid > valid0 / 3.0, msg
    # the height scale: within 3x the measured shortfall of 1 (and never above 1 + that)
    assert abs(slope - 1.0) < 3.0 * abs(1.0 - slope0) + 0.01, msg


# ------------------------------------------------------------------ stage chain, both directions
def _stage_chain(tmp_path: Path, index: int, moving_direction: int, low_orbit_scenes):
    """synthesize -> disparity -> dem of scene ``index``: (DEM, truth DEM, scene.json, TC1 label)."""
    syn = TEST_CFG["synthetic"]
    meta = synthesize_stage(
        tmp_path / "scene" / "scene.json",
        seed=syn["seed"],
        index=index,
        n_scenes=syn["n_pairs"],
        shape=syn["shape"],
        scene_kwargs={**syn["scene"], "moving_direction": moving_direction},
        low_orbit_scenes=low_orbit_scenes,
    )
    paths = meta["paths"]
    label = pds.read_label(paths["tc1_lbl"])
    assert label.satellite_moving_direction == moving_direction
    out = {
        k: str(tmp_path / f"{k}.{ext}")
        for k, ext in (
            ("disparity", "tif"),
            ("quality", "tif"),
            ("info", "json"),
            ("preview", "png"),
        )
    }
    disparity_stage(paths["tc1_lbl"], paths["tc2_lbl"], **out)
    dem = tmp_path / "dem.tif"
    dem_stage(
        tc1=paths["tc1_lbl"],
        disparity=out["disparity"],
        dem=str(dem),
        pair={"d0_px": meta["d0_px"]},
    )
    height, _ = read_geotiff(dem)
    truth, _ = read_geotiff(paths["truth_dem"])
    return height, truth, meta, label


@pytest.mark.parametrize("moving_direction", [1, -1])
@pytest.mark.parametrize("index", [0, 1, 2])
def test_stage_chain_dem_matches_truth(tmp_path, index, moving_direction):
    low = TEST_CFG["synthetic"].get("low_orbit_scenes", [])
    height, truth, meta, _ = _stage_chain(tmp_path, index, moving_direction, low)
    _assert_like_measured((meta["pair_id"], moving_direction), _agreement(height, truth))


def test_low_orbit_dem_error_in_px_is_that_of_the_100_km_pair(tmp_path):
    """The same scene from ~50 km (5 m samples, 10 m lines) and from ~100 km (10 m square
    pixels): the DEM error against the truth, in px of disparity, no worse from the low orbit
    (measured 2026-12-23: 0.125 px vs 0.166 px, 18.13 vs 17.59 m per px)."""
    errors = {}
    for name, low in (("low", [1]), ("100km", [])):
        height, truth, _, label = _stage_chain(tmp_path / name, 1, 1, low)
        geom = label_geometry(label)
        assert (geom.m_per_line / geom.m_per_sample) == pytest.approx(2.0 if low else 1.0, 1e-4)
        ok = np.isfinite(height) & np.isfinite(truth)
        rmse_m = float(np.sqrt(np.mean((height[ok] - truth[ok]) ** 2)))
        errors[name] = rmse_m / abs(geom.height_m_per_px)
    assert errors["low"] < 1.10 * errors["100km"], errors


# --------------------------------------------------------------------------- end to end (slow)
class NoSceneOfDirection(LookupError):
    """The catalog of config/test.yaml has no scene of this moving direction."""


def _pairs(work: Path) -> pd.DataFrame:
    pairs = pd.read_csv(work / "results" / "pairs.csv")
    pairs["moving_direction"] = [
        pds.read_label(work / p).satellite_moving_direction for p in pairs["tc1_path"]
    ]
    return pairs


def _corner_misfit_deg(path: Path, label: pds.TCLabel) -> float:
    """Largest distance (deg) between a raster's pixel corners and the label's corners."""
    data, profile = read_geotiff(path)
    h, w = data.shape[-2:]
    assert (h, w) == label.shape, path
    transform = profile["transform"]
    misfit = 0.0
    for (col, row), (lat, lon) in zip([(0, 0), (w, 0), (0, h), (w, h)], label.corners, strict=True):
        x, y = transform @ (col, row)
        misfit = max(misfit, abs((x - lon + 180.0) % 360.0 - 180.0), abs(y - lat))
    return misfit


@pytest.mark.slow
@pytest.mark.parametrize(
    "moving_direction",
    [1, -1],  # the catalog draws both directions (scenes 0: +1; 1, 2: -1)
)
def test_e2e_uncompressed_dem_matches_truth(e2e_run, moving_direction):
    pairs = _pairs(e2e_run)
    rows = pairs[pairs["moving_direction"] == moving_direction]
    if rows.empty:
        raise NoSceneOfDirection(f"no scene of moving direction {moving_direction}")
    for _, row in rows.iterrows():
        key = (row["pair_id"], moving_direction)
        truth, _ = read_geotiff(e2e_run / row["truth_dem_path"])
        # every pair: the uncompressed disparity of the workflow, as heights
        disp, _ = read_geotiff(
            e2e_run / "results" / "disparity" / row["pair_id"] / "uncompressed" / "disparity.tif"
        )
        label = pds.read_label(e2e_run / row["tc1_path"])
        height, _ = disparity_to_height(disp, label, float(row["d0_px"]))
        _assert_like_measured(key, _agreement(height, truth))
        # the test pairs: the DEM file the workflow wrote
        dem = e2e_run / "results" / "dem" / row["pair_id"] / "uncompressed" / "raw.tif"
        if dem.exists():
            _assert_like_measured(key, _agreement(read_geotiff(dem)[0], truth))
    written = list((e2e_run / "results" / "dem").glob("*/uncompressed/raw.tif"))
    assert written or moving_direction != 1  # at least one DEM was checked


@pytest.mark.slow
def test_e2e_raster_corners_are_the_label_corners(e2e_run):
    """DEMs, disparities and the applied DEM sit where their TC1 label says."""
    results = e2e_run / "results"
    pairs = _pairs(e2e_run)
    checked = []
    for _, row in pairs.iterrows():
        label = pds.read_label(e2e_run / row["tc1_path"])
        lat_px = abs(label.corners[0][0] - label.corners[2][0]) / label.lines
        rasters = [
            *sorted((results / "dem" / row["pair_id"]).glob("*/*.tif")),
            results / "disparity" / row["pair_id"] / "uncompressed" / "disparity.tif",
            e2e_run / row["truth_dem_path"],
        ]
        for path in rasters:
            misfit = _corner_misfit_deg(path, label)
            # measured: 4.48e-5 deg for every raster of 07302N609E1721 (the corners of a
            # synthetic label are not an exact parallelogram); one pixel is 3.3e-4 deg of
            # latitude there
            assert misfit < 1.35e-4, (path, misfit)
            assert misfit < 0.5 * lat_px, (path, misfit, lat_px)
            checked.append(path)
    for info in results.glob("apply/*/info.json"):
        label = pds.read_label(e2e_run / json.loads(info.read_text())["tc1"])
        misfit = _corner_misfit_deg(info.parent / "dem.tif", label)
        assert misfit < 1.35e-4, (info, misfit)  # measured 4.48e-5 deg (as above)
        checked.append(info)
    assert any("dem" in p.parts for p in checked) and any("apply" in p.parts for p in checked)


#: (shift, scale) -> (bound on unc_std, bound on comp_std) of the known-shift experiment on
#: the TC1 image of 07183N575E1721 (scene 2 of config/test.yaml, dark highland), table
#: SF008S_A. Measured (the e2e run, 2026-12-15, consistent renderer and slope-following
#: matcher): unc_std 8.4e-7 / 8.8e-7 px and comp_std 0.00794 / 0.0350 px (scale 1.0 / 0.1)
#: for the integer shift 20; unc_std 0.00205 / 0.00783 px and comp_std 0.00790 / 0.0467 px
#: for the fractional shift 20.3. Bounds: 3x.
SHIFT_BOUNDS = {
    (20.0, 1.0): (2.5e-6, 0.0238),
    (20.0, 0.1): (2.7e-6, 0.105),
    (20.3, 1.0): (0.00615, 0.0237),
    (20.3, 0.1): (0.0235, 0.140),
}


def _assert_shift_experiment(shift: pd.DataFrame) -> None:
    """An image and its copy shifted by 20 lines: the matcher finds 20 to ~2e-6 px (the
    uncompressed copy); compression adds ~0.005 px at full DN and ~0.03 px at 1/10 DN."""
    assert len(shift) == len(SHIFT_BOUNDS)
    for _, row in shift.iterrows():
        unc_max, comp_max = SHIFT_BOUNDS[(row["shift"], row["scale"])]
        where = (row["shift"], row["scale"], row["unc_std"], row["comp_std"])
        assert row["unc_std"] < unc_max, where
        assert row["unc_std"] < row["comp_std"] < comp_max, where
        # measured |unc_mean| at most 0.0077 px (shift 20.3), valid fraction 1.0
        assert abs(row["unc_mean"]) < 3 * 0.0077 and row["valid_fraction"] > 0.9, where


def test_known_shift_experiment_stage(tmp_path):
    syn, exp = TEST_CFG["synthetic"], TEST_CFG["shift_experiment"]
    meta = synthesize_stage(
        tmp_path / "scene" / "scene.json",
        seed=syn["seed"],
        index=2,
        n_scenes=syn["n_pairs"],
        shape=syn["shape"],
        scene_kwargs=syn["scene"],
    )
    assert meta["pair_id"] == "07183N575E1721"  # the scene the bounds were measured on
    frame = shift_experiment_stage(
        images=[meta["paths"]["tc1_lbl"]],
        csv=str(tmp_path / "shift.csv"),
        png=str(tmp_path / "shift.png"),
        shift=exp["shift"],
        fractional_shift=exp["fractional_shift"],
        scales=exp["scales"],
        table="SF008S_A",
    )
    _assert_shift_experiment(frame)


@pytest.mark.slow
def test_e2e_known_shift_experiment(e2e_run):
    _assert_shift_experiment(pd.read_csv(e2e_run / "results" / "shift_experiment.csv"))


@pytest.mark.slow
def test_e2e_corrected_dem_no_worse_where_a_method_claims_a_gain(e2e_run):
    """A method whose residual error (``err_sd_px`` on the test split) is lower than the
    uncorrected one's by > 5% must give a DEM no worse than the compressed DEM, and one that
    is higher by > 5% a DEM no better (same pairs, against the uncompressed and the truth
    DEMs). Measured today: lpf err_sd 0.0607 vs none 0.0133 px (a loss), DEM RMSE vs the
    uncompressed DEM 1.097 vs 0.131 m; unet 0.01326 vs 0.01326 (no claim). The tiles are
    masked interiors and the DEM the whole scene, so a few percent is not a claim the DEM
    must confirm: after issue 35's albedo tuning dequant's tile gain here is 1.5 % and one
    pair's DEM RMSE 1.3 % higher (0.394 against 0.389 m; measured once).

    A loss is judged against the uncompressed DEM only, the reference the tile error is
    measured against: on the onboard chain (issue 40) dequant's tile error against ``d_u``
    here is 7 % higher while its error against the truth is 4.5 % lower (err_true_sd 0.156
    against 0.163 px) and so is its DEM's (2.55 against 2.63 m; measured once): a loss
    against ``d_u`` does not imply one against the truth."""
    overall = pd.read_csv(e2e_run / "results" / "metrics" / "overall.csv")
    total = overall[(overall["pair"] == "all") & (overall["dn_band"] == "all")]
    total = total[total["table"] == "all"].set_index("method")["err_sd_px"]
    dem = pd.read_csv(e2e_run / "results" / "dem" / "metrics.csv")
    dem = dem[dem["band"] == "all"]
    judged = 0
    for method in sorted(set(dem["dem"]) - {"compressed", "uncompressed"}):
        gain = (total["none"] - total[method]) / total["none"]
        if abs(gain) <= 0.05:
            continue
        for reference in ("uncompressed", "truth"):
            rows = dem[dem["reference"] == reference].set_index(["pair", "table", "dem"])
            for (pair, table), group in rows.groupby(level=[0, 1]):
                corrected = group.loc[(pair, table, method), "rmse_m"]
                compressed = group.loc[(pair, table, "compressed"), "rmse_m"]
                where = (method, gain, reference, pair, table, corrected, compressed)
                if gain > 0:
                    assert corrected <= compressed * 1.001, where
                elif reference == "uncompressed":
                    assert corrected >= compressed * 0.999, where
                else:
                    continue
                judged += 1
    assert judged > 0  # lpf, a clear loss on the test config, is always judged
