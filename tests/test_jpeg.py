"""Tests for kaguyadem.compression.jpeg: quantization-table registry and the DCT-compression simulator."""

from __future__ import annotations

import io
import re

import numpy as np
import pytest
from _images import dark as _dark
from _images import textured as _textured
from PIL import Image

from kaguyadem.compression import jpeg
from kaguyadem.errors import ImageError, TableError

SF008S_A = np.array(
    [
        [3, 2, 2, 3, 4, 6, 8, 10],
        [2, 2, 2, 3, 4, 9, 10, 9],
        [2, 2, 3, 4, 6, 9, 11, 9],
        [2, 3, 4, 5, 8, 14, 13, 10],
        [3, 4, 6, 9, 11, 17, 16, 12],
        [4, 6, 9, 10, 13, 17, 18, 15],
        [8, 10, 12, 14, 16, 20, 20, 16],
        [12, 15, 15, 16, 18, 16, 16, 16],
    ]
)


@pytest.fixture(autouse=True)
def _builtin_registry():
    jpeg.set_registry_file(None)
    yield
    jpeg.set_registry_file(None)


def _pillow_roundtrip(image: np.ndarray, qtable: np.ndarray) -> np.ndarray:
    buf = io.BytesIO()
    Image.fromarray(image.astype(np.uint8), "L").save(
        buf, "JPEG", qtables=[[int(v) for v in qtable.flatten()]], subsampling=0
    )
    buf.seek(0)
    return np.asarray(Image.open(buf)).astype(np.float32)


def _rms(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.sqrt(np.mean((a.astype(np.float64) - b.astype(np.float64)) ** 2)))


# ------------------------------------------------------------------------------ registry


def test_sf008s_a_exact_and_jaxa():
    np.testing.assert_array_equal(jpeg.table("SF008S_A"), SF008S_A)
    assert jpeg.table("SF008S_A").shape == (8, 8)
    assert jpeg.table_source("SF008S_A") == "JAXA"
    # 62 of 64 entries follow the IJG formula at 16 %, row 7 (index 6) has 20 20 for 19 19
    formula = jpeg.annex_k_scaled(16)
    diff = np.argwhere(formula != SF008S_A)
    assert diff.tolist() == [[6, 5], [6, 6]]
    assert formula[6, 5] == formula[6, 6] == 19


def test_32_distinct_tables_stand_ins_labelled():
    names = jpeg.table_names()
    assert len(names) == 32 and names[0] == "SF008S_A"
    values = {jpeg.table(n).tobytes() for n in names}
    assert len(values) == 32
    for name in names[1:]:
        assert jpeg.table_source(name) == "derived"
        assert name.startswith("DRV_")
        assert "NOT a JAXA table" in jpeg.table_description(name)
        t = jpeg.table(name)
        assert t.dtype.kind == "i" and t.min() >= 1 and t.max() <= 255
        # the stand-ins are what the file header says they are
        m = re.fullmatch(r"DRV_S(\d{3})(?:_(STEEP|FLAT))?", name)
        assert m, name
        tilt = {None: 0.0, "STEEP": 0.8, "FLAT": -0.6}[m.group(2)]
        np.testing.assert_array_equal(t, jpeg.annex_k_scaled(int(m.group(1)), tilt))
    # they span mild to strong compression
    sums = [jpeg.table(n).sum() for n in names[1:]]
    assert min(sums) < jpeg.table("SF008S_A").sum() / 2 < max(sums) / 4


def test_table_returns_copy():
    t = jpeg.table("SF008S_A")
    t[0, 0] = 99
    assert jpeg.table("SF008S_A")[0, 0] == 3


def test_unknown_table_lists_known_names():
    with pytest.raises(TableError) as info:
        jpeg.table("SF999X_Z")
    msg = str(info.value)
    assert "\n" not in msg and "SF999X_Z" in msg
    assert all(n in msg for n in jpeg.table_names())
    with pytest.raises(TableError):
        jpeg.compress(np.zeros((8, 8)), "nope")


_USER_FILE = """
tables:
  - name: SF008S_A
    source: JAXA
    description: user copy with a changed DC
    values: [{sf_flat}]
  - name: SF016S_B
    source: JAXA
    description: a table from the user's file
    values:
{rows}
"""


def _user_yaml(dc: int = 7) -> str:
    flat = SF008S_A.flatten().tolist()
    flat[0] = dc
    rows = "\n".join(f"      - [{', '.join(str(v) for v in r)}]" for r in 2 * SF008S_A)
    return _USER_FILE.format(sf_flat=", ".join(map(str, flat)), rows=rows)


def test_user_file_overrides_builtins(tmp_path):
    user = tmp_path / "jaxa_tables.yaml"
    user.write_text(_user_yaml(dc=7))
    reg = jpeg.load_registry(extra_path=user)
    assert list(reg)[0] == "SF008S_A" and list(reg)[-1] == "SF016S_B" and len(reg) == 33
    assert reg["SF008S_A"].values[0, 0] == 7 and reg["SF008S_A"].path == str(user)
    assert jpeg.table("SF008S_A")[0, 0] == 3  # not active until set_registry_file
    jpeg.set_registry_file(user)
    assert jpeg.table("SF008S_A")[0, 0] == 7
    np.testing.assert_array_equal(jpeg.table("SF016S_B"), 2 * SF008S_A)
    assert jpeg.table_source("SF016S_B") == "JAXA"
    img = _textured(hi=1023, mean=400, std=120)
    np.testing.assert_array_equal(jpeg.compress(img, "SF016S_B"), jpeg.compress(img, 2 * SF008S_A))
    jpeg.set_registry_file(None)
    assert "SF016S_B" not in jpeg.table_names()


@pytest.mark.parametrize(
    "body, needle",
    [
        ("tables:\n  - {name: A, source: JAXA, values: [1, 2, 3]}\n", "64 positive"),
        (
            "tables:\n  - {name: A, source: JAXA, values: [" + ", ".join(["0"] * 64) + "]}\n",
            "64 positive",
        ),
        (
            "tables:\n  - {name: A, source: JAXA, values: [" + ", ".join(["1.5"] * 64) + "]}\n",
            "64 positive",
        ),
        (
            "tables:\n"
            + "".join(
                "  - {name: A, source: JAXA, values: [" + ", ".join(["2"] * 64) + "]}\n"
                for _ in range(2)
            ),
            "duplicate",
        ),
        (
            "tables:\n  - {name: A, source: ESA, values: [" + ", ".join(["2"] * 64) + "]}\n",
            "source",
        ),
        ("tables: [unclosed\n", "YAML"),
        ("just a string\n", "tables"),
    ],
)
def test_malformed_file_names_file(tmp_path, body, needle):
    bad = tmp_path / "bad_tables.yaml"
    bad.write_text(body)
    with pytest.raises(TableError) as info:
        jpeg.load_registry(extra_path=bad)
    msg = str(info.value)
    assert msg.startswith(str(bad)) and needle in msg and "\n" not in msg
    with pytest.raises(TableError):
        jpeg.set_registry_file(bad)
    assert jpeg.table("SF008S_A")[0, 0] == 3  # a failed set leaves the registry unchanged


# ------------------------------------------------------------------------------ codec cross-check


def test_pillow_takes_qtables_in_natural_order():
    img = _textured()
    q = jpeg.table("DRV_S050")
    buf = io.BytesIO()
    Image.fromarray(img.astype(np.uint8), "L").save(
        buf, "JPEG", qtables=[q.flatten().tolist()], subsampling=0
    )
    buf.seek(0)
    decoded = Image.open(buf)
    np.testing.assert_array_equal(np.array(decoded.quantization[0]).reshape(8, 8), q)
    pil = np.asarray(decoded).astype(np.float32)
    same = np.mean(jpeg.compress(img, q, max_dn=255) == pil)
    same_t = np.mean(jpeg.compress(img, q.T.copy(), max_dn=255) == pil)
    assert same > 0.8 and same_t < 0.5  # measured 0.878 and 0.143


@pytest.mark.parametrize("name", ["SF008S_A", "DRV_S050"])
@pytest.mark.parametrize("kind", ["textured", "dark"])
def test_float_simulator_matches_pillow(name, kind):
    img = _textured() if kind == "textured" else _dark()
    q = jpeg.table(name)
    pil = _pillow_roundtrip(img, q)
    sim = jpeg.compress(img, name, max_dn=255)
    assert sim.dtype == np.float32
    rms_pil, rms_sim = _rms(pil, img), _rms(sim, img)
    assert rms_pil > 0.3  # measured 0.78 (SF008S_A, dark) .. 3.66 (DRV_S050, textured)
    # measured: |rms_sim - rms_pil| / rms_pil at most 8.3e-4 (SF008S_A, dark)
    assert abs(rms_sim - rms_pil) <= 2.5e-3 * rms_pil
    # measured: at least 0.815 of the pixels equal (SF008S_A, textured); 0.80 allows
    # 1.08x the measured mismatch
    assert np.mean(sim == pil) >= 0.80


@pytest.mark.parametrize("name", ["SF008S_A", "DRV_S005", "DRV_S080_STEEP"])
@pytest.mark.parametrize("shape", [(256, 320), (13, 21), (37, 50)])
def test_islow_is_bit_exact_with_pillow(name, shape):
    for img in (_textured(shape), _dark(shape)):
        pil = _pillow_roundtrip(img, jpeg.table(name))
        sim = jpeg.compress(img, name, max_dn=255, dct="islow")
        np.testing.assert_array_equal(sim, pil)  # measured: every pixel equal


# ------------------------------------------------------------------------------ simulator


def test_blocks_aligned_to_origin():
    img = _textured((128, 160), hi=1023, mean=500, std=150)
    full = jpeg.compress(img, "SF008S_A")
    # a multiple-of-8 shift gives the same artifacts
    np.testing.assert_array_equal(jpeg.compress(img[8:, 16:], "SF008S_A"), full[8:, 16:])
    # a non-multiple-of-8 shift puts block boundaries elsewhere
    shifted = jpeg.compress(img[3:, 5:], "SF008S_A")
    differ = np.mean(shifted[:-8, :-8] != full[3:-8, 5:-8])
    assert differ > 0.3  # measured 0.886


def test_block_boundaries_carry_the_error():
    # a smooth ramp: the error of block-wise quantization jumps across block edges
    y, x = np.mgrid[0:64, 0:64]
    img = (200 + 3.3 * x + 2.1 * y).astype(np.float32)
    out = jpeg.compress(img, "DRV_S100")
    assert _rms(out, img) > 0.2  # measured 1.38
    step = np.abs(np.diff(out - img, axis=1))
    # measured: the error steps 4.19x more across block edges than inside blocks
    assert step[:, 7::8].mean() > 2 * np.delete(step, np.s_[7::8], axis=1).mean()


def test_odd_size_equals_edge_padded_crop():
    img = _textured((13, 21), hi=1023, mean=500, std=150)
    out = jpeg.compress(img, "SF008S_A")
    assert out.shape == (13, 21) and out.dtype == np.float32
    padded = np.pad(img, ((0, 3), (0, 3)), mode="edge")
    np.testing.assert_array_equal(out, jpeg.compress(padded, "SF008S_A")[:13, :21])
    assert np.all(np.isfinite(out)) and not np.array_equal(out, img)


def test_nan_pixels_stay_nan_and_other_blocks_unchanged():
    img = _textured((64, 64), hi=1023, mean=500, std=150)
    with_nan = img.copy()
    with_nan[16:24, 8:16] = np.nan  # one whole block
    with_nan[3, 42] = np.nan  # one pixel inside block (0, 5)
    with_nan[40:44, 0:64] = np.nan  # half of a block row
    out = jpeg.compress(with_nan, "SF008S_A")
    nan = np.isnan(with_nan)
    np.testing.assert_array_equal(np.isnan(out), nan)
    # blocks without NaN are untouched by the fill
    ref = jpeg.compress(img, "SF008S_A")
    blocks_with_nan = nan.reshape(8, 8, 8, 8).any(axis=(1, 3))
    clean = ~np.repeat(np.repeat(blocks_with_nan, 8, 0), 8, 1)
    np.testing.assert_array_equal(out[clean], ref[clean])
    # valid pixels of NaN blocks stay close to the input (the fill does not wreck them)
    partial = ~clean & ~nan
    # measured: at most 8 DN (the same image without NaN: at most 9 DN)
    assert np.max(np.abs(out[partial] - img[partial])) < 24
    assert np.all(np.isnan(jpeg.compress(np.full((9, 9), np.nan), "SF008S_A")))


def test_error_grows_with_table_strength():
    img = _textured((128, 128), hi=1023, mean=450, std=120, sigma=1.0)
    names = ["DRV_S005", "DRV_S016", "DRV_S032", "DRV_S063", "DRV_S100"]
    errors = [_rms(jpeg.compress(img, n), img) for n in names]
    assert all(a < b for a, b in zip(errors, errors[1:], strict=False)), errors
    sf = _rms(jpeg.compress(img, "SF008S_A"), img)
    assert errors[0] < sf < errors[2]


def test_dn_per_count_compresses_raw_counts():
    counts = _textured((48, 40), hi=1023, mean=700, std=200)
    dn = counts * 2.5
    out = jpeg.compress(dn, "SF008S_A", dn_per_count=2.5)
    expected = jpeg.compress(counts, "SF008S_A", max_dn=1023) * np.float32(2.5)
    np.testing.assert_array_equal(out, expected)  # measured: equal
    assert out.max() <= 1023 * 2.5 + 1e-3
    # counts are clipped to the 10-bit range before compression
    sat = jpeg.compress(np.full((8, 8), 5000.0), "SF008S_A", dn_per_count=2.5)
    np.testing.assert_allclose(sat, 1023 * 2.5)


def test_level_shift_and_clipping_defaults():
    img = _textured((32, 32), hi=1023, mean=500, std=150)
    np.testing.assert_array_equal(
        jpeg.compress(img, "DRV_S050"), jpeg.compress(img, "DRV_S050", level_shift=512)
    )
    bright = np.full((16, 16), 254.0, dtype=np.float32)
    bright[::2, ::2] = 255
    assert jpeg.compress(bright, "DRV_S100", max_dn=255).max() <= 255
    # default clip is the 16-bit container, not 1023
    high = np.full((8, 8), 1500.0)
    assert jpeg.compress(high, "SF008S_A")[0, 0] == 1500.0  # measured: exactly


def test_input_types_and_bad_inputs():
    img = _textured((16, 16), hi=1023, mean=500, std=150)
    np.testing.assert_array_equal(
        jpeg.compress(img.astype(np.uint16), "SF008S_A"), jpeg.compress(img, "SF008S_A")
    )
    np.testing.assert_array_equal(
        jpeg.compress(img, SF008S_A.astype(float)), jpeg.compress(img, "SF008S_A")
    )
    with pytest.raises(ImageError):
        jpeg.compress(np.zeros((2, 8, 8)), "SF008S_A")
    with pytest.raises(TableError):
        jpeg.compress(img, np.ones((4, 4)))
    with pytest.raises(TableError):
        jpeg.compress(img, np.full((8, 8), 2.5), dct="islow")
    with pytest.raises(ImageError):
        jpeg.compress(img, "SF008S_A", dct="fast")
