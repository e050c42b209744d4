"""Hostile and broken inputs (issue 42): labels that hung the parser, pointers out of the
product's folder, gzip bombs and oversized labels, the defects the fuzzing campaign found,
and a disk that fills up during a write."""

from __future__ import annotations

import gzip
import shutil
import subprocess
import sys
import time
import tracemalloc
from pathlib import Path

import numpy as np
import pytest
from conftest import ROOT, subprocess_env

from kaguyadem.cli import main as cli
from kaguyadem.errors import KaguyaDemError, LabelError
from kaguyadem.io import pds, safety

REAL = ROOT / "tests/data/spice/TC1S2B0_01_06691S820E0465/TC1S2B0_01_06691S820E0465_pds3.lbl"


def _product(folder: Path, src: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    for f in (src, src.with_suffix(".img")):
        shutil.copy(f, folder / f.name)
    return folder / src.name


def _edit(lbl: Path, pattern: str, new: str) -> None:
    import re

    text, n = re.subn(pattern, new, lbl.read_text(), count=1, flags=re.M)
    assert n == 1, pattern
    lbl.write_text(text)


def _cli_error(capsys, argv: list[str]) -> str:
    assert cli(argv) == 1
    err = capsys.readouterr().err.strip().splitlines()
    lines = [ln for ln in err if ln.startswith("error: ")]
    assert len(lines) == 1 and not any("Traceback" in ln for ln in err), err
    return lines[0][len("error: ") :]


def test_end_object_with_two_names_is_refused_within_10_s(tc_products, tmp_path):
    """The line that kept ``pvl.load`` spinning forever (issue 42)."""
    lbl = _product(tmp_path / "in", tc_products["a"][0])
    broken = "END_OBJECT = PROCESSING_PARAMETERS = IMAGE"
    _edit(lbl, r"^END\s*$", f"OBJECT = PROCESSING_PARAMETERS\n  DARK_VALID_MINIMUM = -5\n{broken}\nEND")
    out = tmp_path / "out" / "c.lbl"
    cmd = [sys.executable, "-m", "kaguyadem.cli", "compress", str(lbl), "--table", "SF008S_A",
           "--out", str(out)]  # fmt: skip
    start = time.perf_counter()
    run = subprocess.run(cmd, capture_output=True, text=True, timeout=10, env=subprocess_env())
    assert time.perf_counter() - start < 10
    assert run.returncode == 1
    assert run.stderr.strip().splitlines() == [
        f"error: {lbl}: label could not be parsed (a statement starts with '=', not a keyword, "
        f"line {lbl.read_text().splitlines().index(broken) + 1})"
    ]
    assert not out.parent.exists() or not any(out.parent.iterdir())


@pytest.mark.parametrize(
    "text, problem",
    [
        ("A = (1, 2\nEND\n", "( is not closed by ), line 3"),
        ('A = "open\nEND\n', "unterminated quoted string, line 2"),
        ("A = 1 /* open\nEND\n", "unterminated comment, line 2"),
        ("OBJECT = IMAGE\nA = 1\nEND_OBJECT = OTHER\nEND\n", "END_OBJECT = OTHER closes OBJECT"),
        ("OBJECT = IMAGE\nA = 1\nEND\n", "END inside OBJECT = IMAGE, line 4"),
        ("A = 1\n", "no END statement"),
        ("".join(f"OBJECT = O{i}\n" for i in range(40)) + "END\n", "blocks nested deeper than 32"),
    ],
)
def test_the_syntax_check_refuses_what_pvl_could_loop_on(text, problem):
    with pytest.raises(LabelError) as err:
        safety.check_label_syntax("PDS_VERSION_ID = PDS3\n" + text, "x.lbl")
    assert str(err.value).startswith("x.lbl: label could not be parsed (")
    assert problem in str(err.value)


@pytest.mark.parametrize(
    "path",
    [REAL, ROOT / "tests/data/l2b0_jaxa.lbl.tmpl", ROOT / "tests/data/l2b0_archive.lbl.tmpl"],
)
def test_the_syntax_check_accepts_the_real_labels(path):
    safety.check_label_syntax(path.read_text(encoding="latin-1"), path)


def test_a_label_longer_than_the_limit_is_refused_unparsed(tc_products, tmp_path):
    lbl = _product(tmp_path, tc_products["a"][0])
    pad = "".join(f"PAD_{i} = {i}\n" for i in range(safety.MAX_LABEL_BYTES // 10))
    _edit(lbl, r"^END\s*$", pad + "END")
    start = time.perf_counter()
    with pytest.raises(LabelError, match="label could not be parsed \\(label is .* bytes, more"):
        pds.read_label(lbl)
    assert time.perf_counter() - start < 1.0


@pytest.mark.parametrize(
    "pointer",
    ['("../b/secret.img", 1 <BYTES>)', '("{abs}", 1 <BYTES>)', '"sub/x.img"', '("..", 1)'],
)
def test_pointers_outside_the_product_folder_are_refused(tc_products, tmp_path, capsys, pointer):
    secret = tmp_path / "b" / "secret.img"
    secret.parent.mkdir()
    shutil.copy(tc_products["a"][0].with_suffix(".img"), secret)  # the right size: was read
    lbl = _product(tmp_path / "a", tc_products["a"][0])
    _edit(lbl, r"^\^IMAGE\s*=.*$", "^IMAGE = " + pointer.replace("{abs}", str(secret)))
    with pytest.raises(LabelError) as err:
        pds.read_image(lbl)
    assert str(err.value) == f"{lbl}: ^IMAGE points outside the product's folder"
    out = tmp_path / "dq"
    assert _cli_error(capsys, ["dequantize", str(lbl), "--out", str(out)]) == str(err.value)
    assert not out.exists() or not any(out.iterdir())


def test_a_pointer_in_other_case_is_still_found(tc_products, tmp_path):
    lbl = _product(tmp_path, tc_products["a"][0])
    img = lbl.with_suffix(".img")
    img.rename(img.with_name(img.name.lower()))  # the label names it in upper case
    _edit(lbl, r"^\^IMAGE\s*=.*$", f'^IMAGE = ("{img.name.upper()}", 1 <BYTES>)')
    assert pds.read_image(lbl)[0].shape == (128, 128)


def _gz_product(folder: Path, src: Path, extra_bytes: int) -> Path:
    lbl = _product(folder, src)
    img = lbl.with_suffix(".img")
    with gzip.open(img.with_suffix(".img.gz"), "wb", compresslevel=1) as gz:
        gz.write(img.read_bytes())
        zero = bytes(1 << 22)
        for _ in range(extra_bytes // len(zero)):
            gz.write(zero)
    img.unlink()
    return lbl


def test_a_gzip_bomb_is_refused_after_the_label_size(tc_products, tmp_path):
    """256 MiB inflated from a 32 KiB label's image: reading stops one byte past it."""
    lbl = _gz_product(tmp_path, tc_products["a"][0], 256 << 20)
    gz = lbl.with_suffix(".img.gz")
    assert gz.stat().st_size < 2 << 20
    tracemalloc.start()
    start = time.perf_counter()
    with pytest.raises(KaguyaDemError) as err:
        pds.read_image(lbl)
    seconds = time.perf_counter() - start
    peak = tracemalloc.get_traced_memory()[1]
    tracemalloc.stop()
    assert str(err.value).startswith(
        f"{gz}: image size does not match its label: more than 32768 bytes, label says 32768"
    )
    assert seconds < 1.0 and peak < 8 << 20, (seconds, peak)


def test_corrupt_and_cut_gzip_streams_are_one_line_errors(tc_products, tmp_path):
    lbl = _gz_product(tmp_path, tc_products["a"][0], 0)
    gz = lbl.with_suffix(".img.gz")
    blob = gz.read_bytes()
    for broken in (blob[: len(blob) // 2], blob[:12] + bytes(len(blob) - 12), b"\x1f\x8b\x08"):
        gz.write_bytes(broken)
        with pytest.raises(KaguyaDemError) as err:
            pds.read_image(lbl)
        assert str(err.value).startswith(f"{gz}: ")


def test_an_image_too_large_is_refused_before_allocation(tc_products, tmp_path):
    lbl = _product(tmp_path, tc_products["a"][0])
    _edit(lbl, r"^(\s*)LINES(\s*)=.*$", r"\1LINES\2= 1000000")
    _edit(lbl, r"^(\s*)LINE_SAMPLES(\s*)=.*$", r"\1LINE_SAMPLES\2= 1000000")
    tracemalloc.start()
    with pytest.raises(LabelError, match="image too large: LINES=1000000 x LINE_SAMPLES=1000000"):
        pds.read_image(lbl)
    assert tracemalloc.get_traced_memory()[1] < 8 << 20
    tracemalloc.stop()


@pytest.mark.parametrize(
    "pattern, new, problem",
    [  # the defects the fuzzing campaign found (docs/robustness.md)
        (r"^\^IMAGE\s*=.*$", '^IMAGE = ("{img}", NaN <BYTES>)', "^IMAGE start is not a number"),
        (r"^\^IMAGE\s*=.*$", "^IMAGE = ()", "^IMAGE is not (FILE, start)"),
        (r"^\^IMAGE\s*=.*$", '^IMAGE = ("{img}", -5 <BYTES>)', "^IMAGE start -5 is not a byte"),
        (r"^(\s*)INVALID_VALUE(\s*)=.*$", r"\1INVALID_VALUE\2= text", "INVALID_VALUE is not a num"),
        (r"^(\s*)INVALID_VALUE(\s*)=.*$", r"\1INVALID_VALUE\2= inf", "INVALID_VALUE is not a fin"),
        (r"^SATELLITE_MOVING_DIRECTION.*$", "SATELLITE_MOVING_DIRECTION = inf",
         "SATELLITE_MOVING_DIRECTION is not a finite number"),
        (r"^(\s*)LINES(\s*)=.*$", r"\1LINES\2= -inf", "LINES is not a finite number"),
        (r"^(\s*)BANDS(\s*)=.*$", r"\1LINE_PREFIX_BYTES\2= -5", "LINE_PREFIX_BYTES is not a byte"),
    ],
)
def test_fuzzing_defects_are_one_line_errors(tc_products, tmp_path, capsys, pattern, new, problem):
    lbl = _product(tmp_path / "in", tc_products["a"][0])
    _edit(lbl, pattern, new.replace("{img}", lbl.with_suffix(".img").name))
    out = tmp_path / "out" / "c.lbl"
    line = _cli_error(capsys, ["compress", str(lbl), "--table", "SF008S_A", "--out", str(out)])
    assert line.startswith(f"{lbl}: {problem}"), line
    assert not out.parent.exists() or not any(out.parent.iterdir())


def test_a_full_disk_leaves_nothing_at_the_final_path_and_the_rerun_completes(tc_products, tmp_path):
    """``ulimit -f`` (file size limit of 16 KiB) makes the 32 KiB image write fail."""
    lbl = tc_products["a"][0]
    out = tmp_path / "out" / "c.lbl"
    cmd = (f"ulimit -f 16; exec {sys.executable} -m kaguyadem.cli compress {lbl} "
           f"--table SF008S_A --out {out}")  # fmt: skip
    run = subprocess.run(["bash", "-c", cmd], capture_output=True, text=True, timeout=120,
                         env=subprocess_env())  # fmt: skip
    assert run.returncode == 1, run.stderr
    assert run.stderr.strip().splitlines() == [
        f"error: {out.with_suffix('.img')}: cannot write (File too large)"
    ]
    assert not list(out.parent.iterdir())  # no image, no label, no temporary file
    assert cli(["compress", str(lbl), "--table", "SF008S_A", "--out", str(out)]) == 0
    assert pds.read_image(out)[0].shape == (128, 128)
    assert np.isfinite(pds.read_image(out)[0]).all()


def test_corners_far_from_the_image_size_are_refused_before_apply_writes(tc_products, tmp_path, capsys):
    """Found by the fuzzing campaign after the map projection came (issue 41): one corner
    moved to another latitude made ``apply``'s map grid span tens of km at 10 m, which ran
    past the time bound and left the DEM already written. The map extent is now checked
    from the label first: one line naming it, nothing written."""
    from kaguyadem.stages.compress import compress_product

    tc1, tc2 = tc_products["a"]
    c1, c2 = tmp_path / "c" / "TC1.lbl", tmp_path / "c" / "TC2.lbl"
    compress_product(tc1, "SF008S_A", c1)
    compress_product(tc2, "SF008S_A", c2)
    _edit(c1, r"^(\s*)UPPER_LEFT_LATITUDE(\s*)=.*$", r"\1UPPER_LEFT_LATITUDE\2= -1")
    out = tmp_path / "ap"
    start = time.perf_counter()
    line = _cli_error(capsys, ["apply", str(c1), str(c2), "--method", "dequant", "--out", str(out)])
    assert time.perf_counter() - start < 5
    assert line.startswith(f"{c1}: the label's corners span"), line
    assert not out.exists() or not any(out.iterdir())
