"""``kaguyadem dequantize`` and its stage: dequantized PDS3 products of compressed ones."""

from __future__ import annotations

import json

import numpy as np
import pytest

from kaguyadem import stereo
from kaguyadem.cli import main as cli
from kaguyadem.compression import jpeg
from kaguyadem.dequant.rematch import dequantize
from kaguyadem.io import pds
from kaguyadem.io.rewrite import NOTE_KEYWORD
from kaguyadem.stages.apply import dequantize_stage

TABLE = "SF008S_A"


@pytest.fixture(scope="module")
def dark_pair(tmp_path_factory):
    """A dark (~200 DN) synthetic pair, uncompressed and compressed with SF008S_A."""
    from kaguyadem.scene import products, synth
    from kaguyadem.stages.compress import compress_product

    root = tmp_path_factory.mktemp("dq")
    pair = synth.make_pair(
        3, (256, 256), d0_px=5.5, target_mean_dn=200.0, incidence_deg=60.0, latitude=-10.0
    )
    paths = products.write_pair(pair, root / "u")
    out = {"u": (paths["tc1_lbl"], paths["tc2_lbl"])}
    out["c"] = tuple(root / "c" / f"TC{i}.lbl" for i in (1, 2))
    for src, dst in zip(out["u"], out["c"], strict=True):
        compress_product(src, TABLE, dst)
    return root, out


def _rms(a, b):
    return float(np.sqrt(np.nanmean((a - b) ** 2)))


def test_dequantized_products_are_closer_to_the_uncompressed_ones(dark_pair, tmp_path):
    _, p = dark_pair
    info = dequantize_stage(
        tc1=str(p["c"][0]), tc2=str(p["c"][1]), out_dir=str(tmp_path), info=str(tmp_path / "i.json")
    )
    assert info["method"] == "conditional mean" and len(info["products"]) == 2
    for u, c, d in zip(p["u"], p["c"], info["products"], strict=True):
        du, _ = pds.read_image(u)
        dc, _ = pds.read_image(c)
        dd, label = pds.read_image(d)
        assert NOTE_KEYWORD in label.extra
        assert _rms(dd, du) < 0.97 * _rms(dc, du)


def test_the_product_pair_matches_as_well_as_the_in_memory_rematch(dark_pair, tmp_path):
    """The acceptance of the issue: the re-read 16-bit pair's disparity error against the
    uncompressed pair is within 5 % of the in-memory conditional-mean rematch's."""
    _, p = dark_pair
    info = dequantize_stage(
        tc1=str(p["c"][0]), tc2=str(p["c"][1]), out_dir=str(tmp_path), info=str(tmp_path / "i.json")
    )
    (u1, _), (u2, _) = (pds.read_image(x) for x in p["u"])
    (c1, _), (c2, _) = (pds.read_image(x) for x in p["c"])
    (d1, _), (d2, _) = (pds.read_image(x) for x in info["products"])
    d_u = stereo.match_pair(u1, u2).disparity_px
    q = jpeg.table(TABLE)
    err_memory = np.nanstd(stereo.match_pair(dequantize(c1, q), dequantize(c2, q)).disparity_px - d_u)
    err_products = np.nanstd(stereo.match_pair(d1, d2).disparity_px - d_u)
    err_compressed = np.nanstd(stereo.match_pair(c1, c2).disparity_px - d_u)
    assert err_products <= 1.05 * err_memory
    assert err_products < err_compressed


def test_cli_one_product_alone_and_an_unregistered_table(dark_pair, tmp_path, capsys):
    root, p = dark_pair
    src = p["c"][0]
    other = tmp_path / "in" / src.name
    other.parent.mkdir()
    other.write_text(src.read_text().replace(f'"{TABLE}"', '"XQ_UNREG"').replace(TABLE, "XQ_UNREG"))
    img = src.with_suffix(".img")
    (other.parent / img.name).write_bytes(img.read_bytes())
    assert cli(["dequantize", str(other), "--out", str(tmp_path / "out")]) == 0
    info = json.loads(capsys.readouterr().out)
    assert info["table"]["source"] == "estimated" and info["q_table_id"] == "XQ_UNREG"
    dd, label = pds.read_image(tmp_path / "out" / src.name)
    assert label.q_table_id == "XQ_UNREG" and dd.shape == (256, 256)
    # estimation off: one line naming the file, nothing written
    assert cli(["dequantize", str(other), "--out", str(tmp_path / "no"), "--no-estimate"]) == 1
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and str(other) in err and "not in the registry" in err
    assert not (tmp_path / "no").exists()


def test_a_dequantized_product_is_not_dequantized_again(dark_pair, tmp_path, capsys):
    _, p = dark_pair
    assert cli(["dequantize", str(p["c"][0]), "--out", str(tmp_path / "once")]) == 0
    capsys.readouterr()
    again = tmp_path / "once" / p["c"][0].name
    assert cli(["dequantize", str(again), "--out", str(tmp_path / "twice")]) == 1
    err = capsys.readouterr().err.strip()
    assert err.startswith(f"error: {again}: already processed by kaguyadem")


def test_float_products_keep_the_fractions(dark_pair, tmp_path):
    _, p = dark_pair
    info = dequantize_stage(
        tc1=str(p["c"][0]), out_dir=str(tmp_path), info=str(tmp_path / "i.json"), float32=True
    )
    dd, label = pds.read_image(info["products"][0])
    assert label.sample_type == "IEEE_REAL" and label.sample_bits == 32
    assert np.any(np.abs(dd - np.round(dd))[np.isfinite(dd)] > 0.01)
