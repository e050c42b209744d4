"""kaguyadem.io.rewrite: a product written again with new pixels keeps its label text, layout
and names; only the documented keywords change."""

from __future__ import annotations

import gzip
import re

import numpy as np
import pvl
import pytest
from test_pds import L2B0, write_l2b0

from kaguyadem.errors import ImageError
from kaguyadem.io import pds
from kaguyadem.io.rewrite import NOTE_KEYWORD, REWRITTEN_KEYWORDS, is_rewritten, rewrite_product

NOTE = "dequantized by a test"


def _flat(module, prefix=""):
    """Every keyword of a parsed label as ``{"OBJECT/KEY": value}``."""
    out = {}
    for key, value in module.items():
        if isinstance(value, pvl.collections.PVLObject | pvl.collections.PVLGroup):
            out.update(_flat(value, f"{prefix}{key}/"))
        else:
            out[prefix + key] = value
    return out


def _label_text(path):
    raw = path.read_bytes()
    end = re.search(rb"(?mi)^[ \t]*END[ \t]*\r?$", raw)
    return raw[: end.end()].decode("latin-1")


def _differences(before, after):
    a, b = _flat(pvl.loads(before)), _flat(pvl.loads(after))
    changed = {k.split("/")[-1] for k in a.keys() | b.keys() if a.get(k) != b.get(k)}
    return changed


def _new_pixels(stored, seed=3):
    """A new float image: the stored DN moved by a fraction, NaN where the codes are."""
    rng = np.random.default_rng(seed)
    dn = stored.astype(np.float64) + rng.uniform(-0.7, 0.7, stored.shape)
    dn[np.isin(stored, (-20000, -21000, -22000, -23000))] = np.nan
    return dn


@pytest.mark.parametrize("dialect", sorted(L2B0))
@pytest.mark.parametrize("float32", [False, True])
def test_only_the_documented_keywords_change_and_the_pixels_read_back(tmp_path, dialect, float32):
    src, stored = write_l2b0(tmp_path / "in", dialect, "dct")
    dn = _new_pixels(stored)
    out = rewrite_product(src, tmp_path / "out", dn, note=NOTE, float32=float32)
    assert out.name == src.name  # same name, same layout (attached stays attached)
    changed = _differences(_label_text(src), _label_text(out))
    assert changed <= set(REWRITTEN_KEYWORDS) | {NOTE_KEYWORD}, changed
    assert NOTE_KEYWORD in changed
    assert ("SAMPLE_TYPE" in changed) == float32
    back, label = pds.read_image(out)
    assert is_rewritten(label) and label.extra[NOTE_KEYWORD] == NOTE
    assert label.q_table_id == pds.read_label(src).q_table_id  # the pixels did pass the table
    finite = np.isfinite(dn)
    assert np.array_equal(np.isfinite(back), finite)
    expect = dn.astype(np.float32) if float32 else np.round(dn)
    np.testing.assert_array_equal(back[finite], expect[finite])
    codes, _ = pds.read_stored(out)
    np.testing.assert_array_equal(codes[~finite], stored[~finite])  # each pixel's own code
    assert label.scene_stdev_dn == pytest.approx(float(np.std(back[finite])), abs=0.06)
    if float32:  # both templates store big-endian integers
        assert label.sample_type == "IEEE_REAL" and label.sample_bits == 32


def test_an_attached_label_that_grows_moves_its_image_pointer(tmp_path):
    src, stored = write_l2b0(tmp_path / "in", "jaxa", "dct")
    start = pds.locate(src).byte_offset
    out = rewrite_product(src, tmp_path / "out", _new_pixels(stored), note="x" * 600)
    moved = pds.locate(out).byte_offset
    assert moved > start and moved % 512 == 0
    back, _ = pds.read_image(out)
    assert back.shape == stored.shape


def test_a_crlf_label_and_a_gzipped_image_are_kept(tmp_path):
    src, stored = write_l2b0(tmp_path / "in", "archive", "dct")
    src.write_bytes(src.read_bytes().replace(b"\n", b"\r\n"))
    img = src.with_suffix(".img")
    gz = img.with_name(img.name + ".gz")
    gz.write_bytes(gzip.compress(img.read_bytes()))
    img.unlink()
    out = rewrite_product(src, tmp_path / "out", _new_pixels(stored), note=NOTE)
    text = out.read_bytes()
    assert b"\r\n" in text and b"\n" not in text.replace(b"\r\n", b"")
    assert (tmp_path / "out" / gz.name).is_file() and not (tmp_path / "out" / img.name).exists()
    back, label = pds.read_image(out)
    assert is_rewritten(label) and back.shape == stored.shape


def test_a_wrong_shape_is_refused_and_nothing_is_written(tmp_path):
    src, stored = write_l2b0(tmp_path / "in", "archive", "dct")
    with pytest.raises(ImageError, match="is not the product's"):
        rewrite_product(src, tmp_path / "out", np.zeros((3, 3)), note=NOTE)
    assert not (tmp_path / "out").exists() or not any((tmp_path / "out").iterdir())
