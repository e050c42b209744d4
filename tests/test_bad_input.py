"""The bad-input sweep: each bad input gives one line naming the file and the problem, a
non-zero exit, and no partial output."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, subprocess_env

from kaguyadem.cli import main as cli
from kaguyadem.compression import jpeg
from kaguyadem.errors import KaguyaDemError
from kaguyadem.io import pds
from kaguyadem.io.geotiff import write_geotiff
from kaguyadem.stages.compress import compress_stage
from kaguyadem.stages.dem import dem_stage


@pytest.fixture(scope="module")
def products(tc_products):
    """Two small synthetic uncompressed pairs (PDS3 products), see ``conftest.tc_products``."""
    return tc_products


def _one_line_error(capsys, *must_contain: str) -> str:
    err = [ln for ln in capsys.readouterr().err.splitlines() if ln.startswith("error:")]
    assert len(err) == 1, err
    for text in must_contain:
        assert text in err[0], err[0]
    return err[0]


def _copy_product(src: Path, folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for f in (src, src.with_suffix(".img")):
        shutil.copy(f, folder / f.name)
    return folder / src.name


def _edit_label(lbl: Path, old: str, new: str) -> None:
    text = lbl.read_text()
    assert old in text
    lbl.write_text(text.replace(old, new))


def test_truncated_img(products, tmp_path, capsys):
    lbl = _copy_product(products["a"][0], tmp_path / "in")
    img = lbl.with_suffix(".img")
    img.write_bytes(img.read_bytes()[:-100])
    out = tmp_path / "out" / "c.lbl"
    assert cli(["compress", str(lbl), "--table", "SF008S_A", "--out", str(out)]) == 1
    _one_line_error(capsys, f"{img}: image is truncated: 32668 bytes, label needs 32768")
    assert not out.exists() and not out.with_suffix(".img").exists()


def test_label_image_size_mismatch(products, tmp_path, capsys):
    lbl = _copy_product(products["a"][0], tmp_path / "in")
    _edit_label(
        lbl, "LINE_SAMPLES                     = 128", "LINE_SAMPLES                     = 120"
    )
    out = tmp_path / "out" / "c.lbl"
    assert cli(["compress", str(lbl), "--table", "SF008S_A", "--out", str(out)]) == 1
    _one_line_error(capsys, f"{lbl.with_suffix('.img')}: image size does not match its label")
    assert not out.exists()


def test_label_without_lines(products, tmp_path, capsys):
    lbl = _copy_product(products["a"][0], tmp_path / "in")
    text = "\n".join(
        ln for ln in lbl.read_text().splitlines() if not ln.strip().startswith("LINES ")
    )
    lbl.write_text(text)
    assert cli(["label", str(lbl)]) == 1
    _one_line_error(capsys, f"{lbl}: label has no LINES")


def test_unknown_sample_type(products, tmp_path, capsys):
    lbl = _copy_product(products["a"][0], tmp_path / "in")
    _edit_label(lbl, "= MSB_INTEGER", "= VAX_INTEGER")
    assert cli(["compress", str(lbl), "--table", "SF008S_A", "--out", str(tmp_path / "o.lbl")]) == 1
    _one_line_error(capsys, f"{lbl}: unknown SAMPLE_TYPE VAX_INTEGER with SAMPLE_BITS 16")
    assert not (tmp_path / "o.lbl").exists()


def test_unknown_table(products, tmp_path, capsys):
    lbl = products["a"][0]
    assert cli(["compress", str(lbl), "--table", "NO_SUCH", "--out", str(tmp_path / "o.lbl")]) == 1
    line = _one_line_error(
        capsys, "qtables.yaml: unknown quantization table 'NO_SUCH'; known tables: SF008S_A"
    )
    assert "DRV_S050" in line  # lists the known names
    assert not (tmp_path / "o.lbl").exists()
    # a compressed product whose Q_TABLE_ID is not in the registry
    t1 = _copy_product(lbl, tmp_path / "q")
    t2 = _copy_product(products["a"][1], tmp_path / "q")
    for f in (t1, t2):
        _edit_label(
            f, "Q_TABLE_ID                       = N/A", "Q_TABLE_ID                       = XQ_99"
        )
    assert (
        cli(
            [
                "apply",
                str(t1),
                str(t2),
                "--model",
                str(tmp_path / "nomodel"),
                "--no-estimate",
                "--out",
                str(tmp_path / "ap"),
            ]
        )
        == 1
    )
    # (without --no-estimate apply estimates the table: tests/test_qtable_estimate.py)
    _one_line_error(
        capsys,
        f"{t1}: quantization table 'XQ_99' is not in the registry and estimation is off",
    )
    assert not (tmp_path / "ap").exists()


def test_pair_that_does_not_overlap(products, tmp_path, capsys):
    tc1 = products["a"][0]
    tc2 = products["b"][1]  # another scene
    out = tmp_path / "m"
    assert cli(["match", str(tc1), str(tc2), "--out", str(out)]) == 1
    # which check stops it depends on the two scenes' texture: too few matches, or a global
    # offset beyond the search (both one line naming the TC1 product)
    err = _one_line_error(capsys, f"{tc1}: ")
    assert (
        "% of pixels matched: texture-less or all-shadow scene, or the images do not overlap" in err
        or "exceeds max_cross_track_px" in err
    ), err
    assert not (out / "disparity.tif").exists()


def test_all_shadow_scene(products, tmp_path, capsys):
    folder = tmp_path / "dark"
    t1 = _copy_product(products["a"][0], folder)
    t2 = _copy_product(products["a"][1], folder)
    for lbl in (t1, t2):
        dn, label = pds.read_image(lbl)
        pds.write_product(lbl, np.full_like(dn, 12.0), label)  # flat shadow fill, no texture
    out = tmp_path / "m"
    assert cli(["match", str(t1), str(t2), "--out", str(out)]) == 1
    _one_line_error(
        capsys, f"{t1}: the left image has no texture (constant DN) (pair with {t2.name})"
    )
    assert not out.exists() or not any(out.iterdir())


def test_empty_catalog_folder(tmp_path):
    empty = tmp_path / "catalog"
    empty.mkdir()
    cfg = tmp_path / "c.yaml"
    cfg.write_text(
        (ROOT / "config" / "test.yaml")
        .read_text()
        .replace("catalog:\n  source: synthetic", f"catalog:\n  source: folder\n  folder: {empty}")
    )
    cmd = [
        sys.executable,
        "-m",
        "snakemake",
        "--snakefile",
        str(ROOT / "Snakefile"),
        "--directory",
        str(tmp_path / "run"),
        "--configfile",
        str(cfg),
        "--cores",
        "1",
        "select_all",
    ]
    out = subprocess.run(cmd, capture_output=True, text=True, timeout=300, env=subprocess_env())
    assert out.returncode != 0
    lines = [ln for ln in out.stderr.splitlines() if ln.startswith("error:")]
    assert lines == [f"error: {empty}: catalog folder holds no TC product (.lbl, .img, .img.gz)"], (
        out.stderr[-2000:]
    )
    assert not (tmp_path / "run" / "results" / "pairs.csv").exists()


def test_corrupt_model_checkpoint(products, tmp_path, capsys):
    c1, c2 = tmp_path / "c" / "TC1.lbl", tmp_path / "c" / "TC2.lbl"
    compress_stage(str(products["a"][0]), str(products["a"][1]), "SF008S_A", str(c1), str(c2))
    assert jpeg.table_names()
    model = tmp_path / "model"
    model.mkdir()
    (model / "model.json").write_text(json.dumps({"format": "kaguyadem-model-1", "method": "unet"}))
    (model / "model.safetensors").write_bytes(b"\x00garbage" * 10)
    out = tmp_path / "ap"
    assert cli(["apply", str(c1), str(c2), "--model", str(model), "--out", str(out)]) == 1
    # the temporary path contains "model": the message must name the weights file and the
    # problem, as docs/usage.md documents
    _one_line_error(
        capsys,
        f"{model / 'model.safetensors'}: corrupt or unreadable weights file (SafetensorError",
    )
    assert not out.exists() or not any(out.iterdir())


def test_dem_output_folder_not_writable(products, tmp_path):
    blocker = tmp_path / "not_a_folder"
    blocker.write_text("a file where the DEM folder should be")
    disp = tmp_path / "d.tif"
    write_geotiff(disp, np.full((128, 128), 5.5, np.float32))
    with pytest.raises(KaguyaDemError) as err:
        dem_stage(
            tc1=str(products["a"][0]), disparity=str(disp), dem=str(blocker / "dem" / "x.tif")
        )
    dem = blocker / "dem" / "x.tif"
    assert str(err.value) == f"{dem}: cannot create output folder (Not a directory)"


@pytest.mark.parametrize("value", ["N/A", "0"])
def test_a_label_without_a_valid_moving_direction(products, tmp_path, capsys, value):
    """The sign of heights is unknown: one line naming the product, nothing written."""
    t1 = _copy_product(products["a"][0], tmp_path / "in")
    t2 = _copy_product(products["a"][1], tmp_path / "in")
    _edit_label(
        t1,
        "SATELLITE_MOVING_DIRECTION       = 1",
        f"SATELLITE_MOVING_DIRECTION       = {value}",
    )
    out = tmp_path / "m"
    assert cli(["match", str(t1), str(t2), "--out", str(out)]) == 1
    _one_line_error(
        capsys,
        f"{t1}: no valid SATELLITE_MOVING_DIRECTION (+1 or -1): the sign of heights is unknown",
    )
    assert not out.exists() or not any(out.iterdir())
    # a pair of two directions is refused too, naming the TC2 product
    _edit_label(t1, f"SATELLITE_MOVING_DIRECTION       = {value}", "SATELLITE_MOVING_DIRECTION       = -1")
    assert cli(["match", str(t1), str(t2), "--out", str(out)]) == 1
    _one_line_error(capsys, f"{t2}: mismatched pair: SATELLITE_MOVING_DIRECTION -1 vs 1")
