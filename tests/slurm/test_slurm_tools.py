"""Tests of the helpers of tests/slurm/run.sh: the profile capping and the output comparison."""

from __future__ import annotations

import importlib.util
import json
import time
import zipfile
from pathlib import Path

import numpy as np
import yaml

HERE = Path(__file__).resolve().parent


def _load(name: str):
    spec = importlib.util.spec_from_file_location(f"slurm_{name}", HERE / f"{name}.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


compare_outputs = _load("compare_outputs")
make_test_profile = _load("make_test_profile")


def test_cap_memory_lowers_only_what_is_too_big(tmp_path):
    profile = {
        "executor": "slurm",
        "default-resources": {"mem_mb": 4000, "runtime": 60},
        "set-resources": {
            "disparity": {"mem_mb": 16000, "runtime": 60},
            "train": {"gpu": 1, "mem_mb": 32000, "runtime": 720},
            "tile": {"mem_mb": 900},
        },
    }
    capped, changes = make_test_profile.cap_memory(profile, 5000)
    assert capped["default-resources"] == {"mem_mb": 4000, "runtime": 60}
    assert capped["set-resources"]["disparity"] == {"mem_mb": 5000, "runtime": 60}
    assert capped["set-resources"]["train"] == {"gpu": 1, "mem_mb": 5000, "runtime": 720}
    assert capped["set-resources"]["tile"] == {"mem_mb": 900}
    assert len(changes) == 2 and "train.mem_mb 32000 -> 5000" in changes[1]
    assert profile["set-resources"]["train"]["mem_mb"] == 32000  # input left alone

    source = tmp_path / "in"
    source.mkdir()
    (source / "config.yaml").write_text(yaml.safe_dump(profile))
    assert make_test_profile.main([str(source), str(tmp_path / "out"), "--cap-mb", "5000"]) == 0
    written = yaml.safe_load((tmp_path / "out" / "config.yaml").read_text())
    assert written == capped


def _write_npz_at(path: Path, arrays: dict[str, np.ndarray], when: tuple[int, ...]) -> None:
    """Write an .npz whose zip members carry the timestamp ``when`` (as separate runs do)."""
    with zipfile.ZipFile(path, "w") as archive:
        for key, array in arrays.items():
            info = zipfile.ZipInfo(f"{key}.npy", date_time=when)
            with archive.open(info, "w") as member:
                np.lib.format.write_array(member, np.asanyarray(array))


def _make_run(root: Path, disparity: np.ndarray, when: tuple[int, ...], extra: str) -> None:
    results = root / "results"
    (results / "logs").mkdir(parents=True)
    _write_npz_at(results / "shard.npz", {"disparity_px": disparity}, when)
    (results / "metrics.csv").write_text("pair,rmse_px\np0,0.25\n")
    (results / "preview.png").write_bytes(extra.encode())  # excluded: differs freely
    (results / "logs" / "run.log").write_text(extra)  # excluded


def test_compare_trees_ignores_timestamps_and_excluded_files(tmp_path):
    rng = np.random.default_rng(0)
    disparity = rng.normal(size=(8, 8)).astype(np.float32)
    disparity[2, 3] = np.nan
    _make_run(tmp_path / "a", disparity, (2020, 1, 1, 0, 0, 0), "first")
    _make_run(tmp_path / "b", disparity.copy(), time.localtime()[:6], "second")
    assert (tmp_path / "a/results/shard.npz").read_bytes() != (
        tmp_path / "b/results/shard.npz"
    ).read_bytes()
    equal, problems = compare_outputs.compare_trees(tmp_path / "a/results", tmp_path / "b/results")
    assert problems == []
    assert equal == ["metrics.csv", "shard.npz"]


def test_compare_trees_reports_changed_and_missing_files(tmp_path):
    disparity = np.zeros((4, 4), np.float32)
    _make_run(tmp_path / "a", disparity, (2020, 1, 1, 0, 0, 0), "x")
    changed = disparity.copy()
    changed[0, 0] = 1e-6
    _make_run(tmp_path / "b", changed, (2020, 1, 1, 0, 0, 0), "x")
    (tmp_path / "b/results/metrics.csv").write_text("pair,rmse_px\np0,0.26\n")
    (tmp_path / "b/results/only_b.json").write_text("{}")
    equal, problems = compare_outputs.compare_trees(tmp_path / "a/results", tmp_path / "b/results")
    assert equal == []
    assert any("only in" in p and "only_b.json" in p for p in problems)
    assert "differs: metrics.csv (CSV row 2 differs in column rmse_px)" in problems
    assert "differs: shard.npz (disparity_px: values differ)" in problems
    assert compare_outputs.main([str(tmp_path / "a"), str(tmp_path / "b")]) == 1
    assert compare_outputs.main([str(tmp_path / "a"), str(tmp_path / "a")]) == 0


def test_timing_fields_are_ignored_but_other_values_are_not(tmp_path):
    a, b = tmp_path / "a.json", tmp_path / "b.json"
    a.write_text(json.dumps({"rmse_px": 0.25, "info": {"timings_s": {"terrain": 2.16}}}))
    b.write_text(json.dumps({"rmse_px": 0.25, "info": {"timings_s": {"terrain": 1.07}}}))
    assert compare_outputs.file_difference(a, b) is None
    a.write_text('{"val_loss": NaN, "log": [{"val_loss": NaN}]}')
    b.write_text('{"val_loss": NaN, "log": [{"val_loss": NaN}]}')
    assert compare_outputs.file_difference(a, b) is None
    b.write_text('{"val_loss": NaN, "log": [{"val_loss": 0.1}]}')
    assert compare_outputs.file_difference(a, b) == "JSON /log[0]/val_loss: nan vs 0.1"
    a.write_text(json.dumps({"rmse_px": 0.25, "info": {"timings_s": {"terrain": 2.16}}}))
    b.write_text(json.dumps({"rmse_px": 0.26, "info": {"timings_s": {"terrain": 2.16}}}))
    assert compare_outputs.file_difference(a, b) == "JSON /rmse_px: 0.25 vs 0.26"

    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    a.write_text("epoch,loss,seconds,images_per_s\n1,0.5,3.2,2.9\n")
    b.write_text("epoch,loss,seconds,images_per_s\n1,0.5,9.9,1.0\n")
    assert compare_outputs.file_difference(a, b) is None
    b.write_text("epoch,loss,seconds,images_per_s\n1,0.6,3.2,2.9\n")
    assert compare_outputs.file_difference(a, b) == "CSV row 2 differs in column loss"


def test_safetensors_compare_tensors_not_metadata(tmp_path):
    from safetensors.numpy import save_file

    weights = {"conv.weight": np.arange(12, dtype=np.float32).reshape(3, 4)}
    a, b = tmp_path / "a.safetensors", tmp_path / "b.safetensors"
    save_file(weights, str(a), metadata={"elapsed_s": "1.0"})
    save_file(weights, str(b), metadata={"elapsed_s": "2.0"})
    assert a.read_bytes() != b.read_bytes()
    assert compare_outputs.file_difference(a, b) is None
    save_file({"conv.weight": weights["conv.weight"] + 1}, str(b))
    assert compare_outputs.file_difference(a, b) == "conv.weight: values differ"


def test_floats_agree_within_rel_tol_and_nothing_else_is_loosened(tmp_path):
    tol = compare_outputs.REL_TOL
    a = np.array([[0.2698586, np.nan], [-1.5, 3.0]], dtype=np.float32)
    assert compare_outputs.arrays_close(a, a + np.float32(0.2 * tol))  # last-bit drift
    assert not compare_outputs.arrays_close(a, a + np.float32(20 * tol))
    moved_nan = a.copy()
    moved_nan[0, 0], moved_nan[0, 1] = np.nan, 0.5
    assert not compare_outputs.arrays_close(a, moved_nan)
    ints = np.arange(6)
    assert not compare_outputs.arrays_close(ints, ints + (ints == 5))  # integers exact
    assert not compare_outputs.arrays_close(a, a.astype(np.float64))  # dtype exact

    j1, j2 = tmp_path / "a.json", tmp_path / "b.json"
    j1.write_text(json.dumps({"train_loss": 0.26985862106084824, "tables": ["q10"]}))
    j2.write_text(json.dumps({"train_loss": 0.26985928664604825, "tables": ["q10"]}))
    assert compare_outputs.file_difference(j1, j2) is None  # the drift seen once in CI
    j2.write_text(json.dumps({"train_loss": 0.26985862106084824, "tables": ["q50"]}))
    assert compare_outputs.file_difference(j1, j2) == "JSON /tables[0]: 'q10' vs 'q50'"

    c1, c2 = tmp_path / "a.csv", tmp_path / "b.csv"
    c1.write_text("method,r\nunet,0.1118000\n")
    c2.write_text("method,r\nunet,0.1118001\n")
    assert compare_outputs.file_difference(c1, c2) is None
    c2.write_text("method,r\nlpf,0.1118000\n")
    assert compare_outputs.file_difference(c1, c2) == "CSV row 2 differs in column method"


def test_geotiffs_compare_georeferencing_exactly_and_pixels_within_tolerance(tmp_path):
    import rasterio
    from rasterio.transform import from_origin

    def write(path, data, x0=0.0):
        with rasterio.open(
            path,
            "w",
            driver="GTiff",
            width=4,
            height=3,
            count=1,
            dtype="float32",
            transform=from_origin(x0, 30.0, 10.0, 10.0),
            nodata=np.nan,
        ) as dst:
            dst.write(data[None])

    height_m = np.linspace(-5.0, 7.0, 12, dtype=np.float32).reshape(3, 4)
    a, b = tmp_path / "a.tif", tmp_path / "b.tif"
    write(a, height_m)
    write(b, height_m + np.float32(1e-6))
    assert compare_outputs.file_difference(a, b) is None
    write(b, height_m + np.float32(0.01))
    assert compare_outputs.file_difference(a, b) == "pixel values differ"
    write(b, height_m, x0=10.0)
    assert compare_outputs.file_difference(a, b).startswith("transform:")


def test_statistics_of_a_near_zero_prediction_and_rounded_markdown(tmp_path):
    # overall.csv cells of the two runs that differed in CI-like runs (r, slope, R^2)
    c1, c2 = tmp_path / "a.csv", tmp_path / "b.csv"
    c1.write_text(
        "method,r,slope,r2\nunet_tablecond,0.018788925383809184,1.0400580208708546e-05,5.206885246654078e-07\n"
    )
    c2.write_text(
        "method,r,slope,r2\nunet_tablecond,0.018790296641990514,1.0401171587028693e-05,5.207407805007689e-07\n"
    )
    assert compare_outputs.file_difference(c1, c2) is None
    c2.write_text("method,r,slope,r2\nunet_tablecond,0.0193,1.04e-05,5.2e-07\n")
    assert compare_outputs.file_difference(c1, c2) == "CSV row 2 differs in column r"

    m1, m2 = tmp_path / "a.md", tmp_path / "b.md"
    m1.write_text("| unet | 0.0081 | 0.1118 |\nresidual_sd_px=0.0008406593697145581\n")
    m2.write_text("| unet | 0.0081 | 0.1119 |\nresidual_sd_px=0.0008406593697145999\n")
    assert compare_outputs.file_difference(m1, m2) is None  # rounding flip, last-bit drift
    m2.write_text("| unet | 0.0081 | 0.1121 |\nresidual_sd_px=0.0008406593697145581\n")
    assert compare_outputs.file_difference(m1, m2) == "line 1 differs in a number"
    m2.write_text("| lpf | 0.0081 | 0.1118 |\nresidual_sd_px=0.0008406593697145581\n")
    assert compare_outputs.file_difference(m1, m2) == "line 1 differs"
