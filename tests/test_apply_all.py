"""``snakemake apply_all``: every compressed pair of a folder corrected, one job per pair,
one summary; a broken or unpairable product is a row of the rejected list."""

from __future__ import annotations

import json
import subprocess

import pandas as pd
import pytest
from _archive import UNREGISTERED, make_archive
from conftest import snakemake_cmd, subprocess_env

from kaguyadem.io import pds
from kaguyadem.io.rewrite import NOTE_KEYWORD

pytestmark = pytest.mark.slow


def _run(cwd, run, config, target, *args):
    # options first: --configfile takes every word up to the next option
    cmd = snakemake_cmd(run, *args, target, configfile=config)
    return subprocess.run(
        cmd, cwd=cwd, capture_output=True, text=True, timeout=1200, env=subprocess_env()
    )


@pytest.fixture(scope="module")
def archive_run(tmp_path_factory):
    root = tmp_path_factory.mktemp("archive")
    folder = make_archive(root)
    config = root / "my.yaml"
    config.write_text(f"apply:\n  source: folder\n  folder: {folder}\n")
    elsewhere = root / "elsewhere"
    elsewhere.mkdir()
    run = root / "RUN"
    out = _run(elsewhere, run, config, "apply_all", "--cores", "2")
    assert out.returncode == 0, (out.stdout + out.stderr)[-4000:]
    return root, run, config, out.stdout + out.stderr


def test_every_good_pair_is_corrected_and_the_broken_products_are_listed(archive_run):
    _, run, _, log = archive_run
    res = run / "results" / "apply_all"
    summary = pd.read_csv(res / "summary.csv")
    assert len(summary) == 3
    assert sorted(summary["table_source"]) == ["estimated", "registry", "registry"]
    assert summary.loc[summary["table_source"] == "estimated", "q_table_id"].item() == UNREGISTERED
    assert (summary["valid_fraction"] > 0.5).all() and (summary["method"] == "dequant").all()
    rejected = pd.read_csv(res / "rejected.csv")
    names = rejected["product"].map(lambda p: p.rsplit("/", 1)[-1])
    reasons = dict(zip(names, rejected["reason"], strict=True))
    assert reasons["TC1_BROKEN.lbl"] == "label could not be parsed (END inside OBJECT = IMAGE, line 4)"
    assert any("uncompressed" in r for r in reasons.values())
    md = (res / "summary.md").read_text()
    assert "3 pairs corrected, 2 products rejected" in md and "TC1_BROKEN.lbl" in md
    for pair in summary["pair_id"]:
        d = res / pair
        for name in ("disparity_corrected.tif", "sigma.tif", "dem.tif", "info.json"):
            assert (d / name).is_file(), (pair, name)
        info = json.loads((d / "info.json").read_text())
        assert set(info["time_s"]) >= {"match", "residual", "products", "total"}
        labels = sorted((d / "dequantized").glob("*.lbl"))
        assert len(labels) == 2
        for lbl in labels:
            _, label = pds.read_image(lbl)
            assert NOTE_KEYWORD in label.extra
    # only what the correction needs: no synthesis, no training
    assert "rule synthesize" not in log and "rule train" not in log
    assert not (run / "results" / "synthetic").exists()


def test_a_rerun_has_nothing_to_do(archive_run):
    root, run, config, _ = archive_run
    out = _run(root / "elsewhere", run, config, "apply_all", "-n")
    assert out.returncode == 0, out.stderr[-2000:]
    assert "Nothing to be done" in out.stdout + out.stderr


def test_dequantize_all_writes_only_the_products(archive_run):
    root, run, config, _ = archive_run
    out = _run(root / "elsewhere", run, config, "dequantize_all", "--cores", "2")
    assert out.returncode == 0, (out.stdout + out.stderr)[-3000:]
    written = sorted((run / "results" / "dequantized").glob("*/*.lbl"))
    assert len(written) == 6
