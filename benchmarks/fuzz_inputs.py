"""Fuzzing campaign: broken and hostile TC products through every stage that reads them.

Seeds (``make_seeds``): the real label of TC1S2B0_01_06691S820E0465 (``tests/data/spice``,
from USGS ALE; its image made here), the two L2B0 label templates of ``tests/data`` (JAXA
dialect attached, archive dialect detached, and the archive one with a gzipped image), a
synthetic uncompressed TC1/TC2 pair and that pair compressed with ``SF008S_A``. Each input is
one seed product with one mutation of one of the ``KINDS``:

* ``keyword``: a statement removed, duplicated (with another value) or moved;
* ``value``: a value made out of range, NaN, huge, negative or of the wrong type;
* ``nesting``: OBJECT/END_OBJECT nesting broken (the ``END_OBJECT = A = B`` line included);
* ``quoting``: an unbalanced quote, parenthesis, brace, unit or comment;
* ``pointer``: ``^IMAGE`` outside the folder, absolute, negative, huge or of the wrong type;
* ``label_bytes``: the label's bytes flipped, cut or padded;
* ``image``: the image truncated, padded, replaced by random bytes, or its sample type changed;
* ``gzip``: a gzipped image cut, corrupted, with trailing garbage, or inflating past its label.

Each input goes through ``read_image``; with ``--full-every N`` (default 1) the inputs of
every Nth round of the kinds also go through ``read_label``, ``select_pairs`` (the compressed
pairing of ``pair_products`` for compressed seeds), ``compress`` and ``dequantize``, and every
10th input of the compressed pair that reads through the ``apply --method dequant`` CLI. Every call
ends as ``ok``, ``refused`` (a :class:`~kaguyadem.errors.KaguyaDemError` of one line
``<path>: <problem>``), ``crash`` (any other exception: a traceback), ``hang`` (past
``TIME_BOUND_S``) or ``partial`` (refused, but something left in its output folder). A campaign
passes with no crash, hang or partial.

Run: ``nice .venv/bin/python benchmarks/fuzz_inputs.py --inputs 5000 --seed 42 --full-every 4``
(every input through ``read_image``, every 4th round of the kinds through every stage) prints the counts by kind
and outcome as the Markdown table of ``docs/robustness.md`` (``--docs``
writes it there between the ``FUZZ`` markers). ``tests/test_fuzz.py`` runs 500 inputs.
"""

from __future__ import annotations

import argparse
import contextlib
import gzip
import io
import random
import re
import shutil
import signal
import sys
import tempfile
import time
from collections import Counter
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from string import Template

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: Seconds one stage may take on one input before it counts as a hang.
TIME_BOUND_S = 10.0
KINDS = ("keyword", "value", "nesting", "quoting", "pointer", "label_bytes", "image", "gzip")
STAGES = ("read_label", "read_image", "select_pairs", "compress", "dequantize", "apply")
OUTCOMES = ("ok", "refused", "crash", "hang", "partial")
REAL_LABEL = ROOT / "tests/data/spice/TC1S2B0_01_06691S820E0465/TC1S2B0_01_06691S820E0465_pds3.lbl"
SHAPE = (48, 48)


@dataclass
class Product:
    """A product as file contents: its label (text, and where it is), its image bytes."""

    name: str  # seed name
    label_name: str
    label: str
    image_name: str  # == label_name for an attached label
    image: bytes
    gz: bool = False
    partner: dict[str, bytes] = field(default_factory=dict)  # files copied beside it
    compressed: bool = False

    def files(self) -> dict[str, bytes]:
        """The files of the product (label and image, or the one attached file)."""
        image = gzip.compress(self.image, mtime=0) if self.gz else self.image
        if self.label_name == self.image_name:
            text = self.label.encode("latin-1", "replace")
            pad = (_attached_offset(self.label) or 0) - 1 - len(text)  # to the pointer's byte
            body = text + b" " * pad if 0 < pad < 1 << 16 else text
            return {self.label_name: body + image}
        return {self.label_name: self.label.encode("latin-1", "replace"), self.image_name: image}


def _attached_offset(label: str) -> int | None:
    match = re.search(r"\^IMAGE\s*=\s*(\d+)\s*<BYTES>", label)
    return int(match.group(1)) if match else None


def _fill(template: str, lines: int, samples: int, pointer: str, pid: str) -> str:
    fields = dict(product_id=pid, lines=lines, samples=samples, pointer=pointer, q_table="N/A",
                  huffman_table="N/A", encoding="N/A", compression_percent=100.0, scene_max=900,
                  scene_min=700, scene_mean=800.0, scene_stdev=30.0, scene_mode=800,
                  invalid_pixels="(0, 0, 0, 0)", last_pixel=samples)  # fmt: skip
    return Template(template).safe_substitute(fields)


def _scene(seed: int, shape: tuple[int, int]) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.clip(800 + 40 * rng.standard_normal(shape), 0, 1023).astype(">i2")


def make_seeds(root: Path) -> list[Product]:
    """The seed products (see module docstring), made under ``root``."""
    from kaguyadem.scene import products, synth
    from kaguyadem.stages.compress import compress_stage

    lines, samples = SHAPE
    seeds: list[Product] = []
    image = _scene(1, SHAPE).tobytes()
    real = REAL_LABEL.read_text(encoding="latin-1")
    real = re.sub(r"(?m)^(\s*LINES\s*=\s*)\d+", rf"\g<1>{lines}", real)
    real = re.sub(r"(?m)^(\s*LINE_SAMPLES\s*=\s*)\d+", rf"\g<1>{samples}", real)
    name = "TC1S2B0_01_06691S820E0465"
    seeds.append(Product("real", f"{name}.lbl", real, f"{name}.img", image))
    archive = (ROOT / "tests/data/l2b0_archive.lbl.tmpl").read_text()
    pid = "TC2S2B0_01_05678S345E3012"
    text = _fill(archive, lines, samples, f"({pid}.img, 1 <BYTES>)", pid)
    seeds.append(Product("archive", f"{pid}.lbl", text, f"{pid}.img", image))
    seeds.append(Product("archive_gz", f"{pid}.lbl", text, f"{pid}.img.gz", image, gz=True))
    jaxa = (ROOT / "tests/data/l2b0_jaxa.lbl.tmpl").read_text()
    pid = "TC1W2B0_01_01234N123E0234"
    offset = 1
    for _ in range(3):
        offset = len(_fill(jaxa, lines, samples, f"{offset} <BYTES>", pid).encode()) + 1
    text = _fill(jaxa, lines, samples, f"{offset} <BYTES>", pid)
    seeds.append(Product("jaxa", f"{pid}.img", text, f"{pid}.img", image))

    pair = products.write_pair(synth.make_pair(3, (64, 64), d0_px=4.5), root / "synth")
    comp = root / "comp"
    compress_stage(str(pair["tc1_lbl"]), str(pair["tc2_lbl"]), "SF008S_A",
                   str(comp / "TC1.lbl"), str(comp / "TC2.lbl"))  # fmt: skip
    for seed, (tc1, tc2), compressed in (
        ("synthetic", (pair["tc1_lbl"], pair["tc2_lbl"]), False),
        ("compressed", (comp / "TC1.lbl", comp / "TC2.lbl"), True),
    ):
        partner = {f.name: f.read_bytes() for f in (tc2, tc2.with_suffix(".img"))}
        seeds.append(Product(seed, tc1.name, tc1.read_text(encoding="latin-1"),
                             tc1.with_suffix(".img").name, tc1.with_suffix(".img").read_bytes(),
                             partner=partner, compressed=compressed))  # fmt: skip
    return seeds


# --- mutations: each takes (rng, product) and changes the product in place -----------------
_STATEMENT = re.compile(r"(?m)^[ \t]*(\^?[A-Za-z][A-Za-z0-9_:]*)[ \t]*=[ \t]*(.*)$")
BAD_VALUES = ("NaN", "nan <deg>", "-1", "0", "-0.0", "1e300", "-1e300", "inf", "-inf",
              "99999999999999999999", "-99999999999", "2147483648", "65536", "1.5", "1e-300",
              '"text"', "text", "(1, 2)", "()", "{A, B}", "(NaN, 1)", "N/A", "UNK", "NULL",
              "TRUE", "2 <km>", "16#FF#", "2000-01-01T00:00:00Z", '""', "''", "(-5 <BYTES>)",
              "((1, 2), (3, 4))")  # fmt: skip
KEY_WORDS = ("LINES", "LINE_SAMPLES", "SAMPLE_TYPE", "SAMPLE_BITS", "INVALID_VALUE", "^IMAGE",
             "LINE_PREFIX_BYTES", "LINE_SUFFIX_BYTES", "RECORD_BYTES", "SCALING_FACTOR",
             "OFFSET", "Q_TABLE_ID", "SATELLITE_MOVING_DIRECTION", "INSTRUMENT_ID",
             "REVOLUTION_NUMBER", "UPPER_LEFT_LATITUDE", "LOWER_RIGHT_LONGITUDE",
             "SCENE_CENTER_LATITUDE", "INCIDENCE_ANGLE", "SOLAR_AZIMUTH_ANGLE", "PRODUCT_ID",
             "SPACECRAFT_ALTITUDE", "SPACECRAFT_GROUND_SPEED", "CORRECTED_SAMPLING_INTERVAL",
             "FIRST_PIXEL_NUMBER", "SCENE_AVERAGE_DN", "SCENE_MAXIMUM_DN", "BANDS")  # fmt: skip


def _statements(p: Product) -> list[re.Match]:
    return list(_STATEMENT.finditer(p.label))


def _replace_span(p: Product, start: int, end: int, new: str) -> None:
    p.label = p.label[:start] + new + p.label[end:]


def mut_keyword(rng: random.Random, p: Product) -> str:
    """A statement removed, duplicated with another value, or moved elsewhere."""
    st = _statements(p)
    m = rng.choice(st)
    what = rng.choice(("removed", "duplicated", "moved"))
    line_end = p.label.find("\n", m.end()) + 1 or len(p.label)
    if what == "removed":
        _replace_span(p, m.start(), line_end, "")
    elif what == "duplicated":
        dup = f"{m.group(1)} = {rng.choice(BAD_VALUES + (m.group(2),))}\n"
        where = rng.choice(st).start()
        _replace_span(p, where, where, dup)
    else:
        line = p.label[m.start() : line_end]
        _replace_span(p, m.start(), line_end, "")
        where = rng.choice(_statements(p)).start()
        _replace_span(p, where, where, line if line.endswith("\n") else line + "\n")
    return f"{what} {m.group(1)}"


def mut_value(rng: random.Random, p: Product) -> str:
    """A value of a keyword the reader uses (mostly) or of any keyword made bad."""
    st = _statements(p)
    used = [m for m in st if m.group(1).upper() in KEY_WORDS]
    m = rng.choice(used if used and rng.random() < 0.8 else st)
    value = rng.choice(BAD_VALUES)
    _replace_span(p, m.start(2), m.end(2), value)
    return f"{m.group(1)} = {value}"


def mut_nesting(rng: random.Random, p: Product) -> str:
    """OBJECT/END_OBJECT nesting broken."""
    ends = list(re.finditer(r"(?mi)^[ \t]*END_OBJECT[^\n]*", p.label))
    begins = list(re.finditer(r"(?mi)^[ \t]*OBJECT[ \t]*=[^\n]*", p.label))
    what = rng.choice(("end_name_twice", "drop_end", "drop_begin", "stray_end", "wrong_name",
                       "unclosed", "deep", "end_group"))  # fmt: skip
    if what == "end_name_twice" and ends:  # the line that hung pvl.load (issue 42)
        m = ends[-1]
        _replace_span(p, m.end(), m.end(), " = IMAGE" if "=" in m.group() else " = A = IMAGE")
    elif what == "drop_end" and ends:
        m = rng.choice(ends)
        _replace_span(p, m.start(), m.end(), "")
    elif what == "drop_begin" and begins:
        m = rng.choice(begins)
        _replace_span(p, m.start(), m.end(), "")
    elif what == "wrong_name" and ends:
        m = rng.choice(ends)
        _replace_span(p, m.start(), m.end(), "END_OBJECT = NOT_THIS_ONE")
    elif what == "unclosed":
        where = rng.choice(_statements(p)).start()
        _replace_span(p, where, where, "OBJECT = DANGLING\n")
    elif what == "deep":
        where = rng.choice(_statements(p)).start()
        depth = rng.choice((5, 40, 200))
        block = "".join(f"OBJECT = O{i}\n" for i in range(depth)) + "X = 1\n"
        block += "".join(f"END_OBJECT = O{i}\n" for i in reversed(range(depth)))
        _replace_span(p, where, where, block)
    elif what == "end_group" and ends:
        m = rng.choice(ends)
        _replace_span(p, m.start(), m.end(), "END_GROUP")
    else:
        where = rng.choice(_statements(p)).start()
        _replace_span(p, where, where, "END_OBJECT\n")
        what = "stray_end"
    return what


def mut_quoting(rng: random.Random, p: Product) -> str:
    """An unbalanced quote, parenthesis, brace, unit bracket or comment in a statement."""
    m = rng.choice(_statements(p))
    char = rng.choice(('"', "'", "(", ")", "{", "}", "<", ">", "/*", "*/", "=", ","))
    at = rng.randint(m.start(2), max(m.start(2), m.end(2)))
    _replace_span(p, at, at, char)
    return f"{char} in {m.group(1)}"


def mut_pointer(rng: random.Random, p: Product) -> str:
    """``^IMAGE`` made hostile or nonsensical."""
    img = p.image_name
    value = rng.choice((f'("../{img}", 1 <BYTES>)', f'("/etc/{img}", 1 <BYTES>)',
                        f'("{Path(tempfile.gettempdir()) / img}", 1 <BYTES>)',
                        f'("sub/{img}", 1 <BYTES>)', f'("..\\\\{img}", 1 <BYTES>)',
                        '("", 1 <BYTES>)', '("..", 1 <BYTES>)', f'("{img}", -5 <BYTES>)',
                        f'("{img}", 0 <BYTES>)', f'("{img}", 1e30 <BYTES>)',
                        f'("{img}", NaN <BYTES>)', f'("{img}", "1")', f'("{img}", 3)', "-1",
                        "0", "99999999999 <BYTES>", "NaN", "1.5 <BYTES>", '"/etc/passwd"',
                        "(1, 2, 3)", f'"{img.upper()}"', "{A, B}", "()"))  # fmt: skip
    m = next((m for m in _statements(p) if m.group(1).upper() == "^IMAGE"), None)
    if m is None:
        return "no pointer"
    _replace_span(p, m.start(2), m.end(2), value)
    return value


def mut_label_bytes(rng: random.Random, p: Product) -> str:
    """The label text's bytes flipped, cut or padded."""
    what = rng.choice(("flip", "cut", "pad", "nul", "huge"))
    text = p.label
    if what == "flip":
        chars = list(text)
        for _ in range(rng.randint(1, 8)):
            i = rng.randrange(len(chars))
            chars[i] = chr(rng.randrange(256))
        p.label = "".join(chars)
    elif what == "cut":
        p.label = text[: rng.randrange(len(text))]
    elif what == "pad":
        at = rng.randrange(len(text))
        pad = "".join(chr(rng.randrange(32, 127)) for _ in range(rng.randint(1, 200)))
        p.label = text[:at] + pad + text[at:]
    elif what == "nul":
        at = rng.randrange(len(text))
        p.label = text[:at] + "\0" * rng.randint(1, 16) + text[at:]
    else:  # a label far longer than a real one
        end = text.rfind("END")
        p.label = text[:end] + "".join(f"K{i} = {i}\n" for i in range(9000)) + text[end:]
    return what


_OTHER_TYPES = (("PC_REAL", 32), ("IEEE_REAL", 32), ("LSB_INTEGER", 16), ("MSB_INTEGER", 8),
                ("MSB_UNSIGNED_INTEGER", 16), ("MSB_INTEGER", 32), ("UNSIGNED_INTEGER", 8))  # fmt: skip


def mut_image(rng: random.Random, p: Product) -> str:
    """The image truncated, padded, random, or its sample type changed (size kept or not)."""
    what = rng.choice(("truncated", "padded", "random", "random_size", "sample_type", "empty"))
    img = p.image
    if what == "truncated":
        p.image = img[: rng.randrange(len(img))]
    elif what == "padded":
        p.image = img + bytes(rng.randrange(256) for _ in range(rng.randint(1, 5000)))
    elif what == "random":
        p.image = rng.randbytes(len(img))
    elif what == "random_size":
        p.image = rng.randbytes(rng.randint(0, 3 * len(img)))
    elif what == "empty":
        p.image = b""
    else:
        stype, bits = rng.choice(_OTHER_TYPES)
        p.label = re.sub(r"(?m)(SAMPLE_TYPE\s*=\s*)\S+", rf"\g<1>{stype}", p.label)
        p.label = re.sub(r"(?m)(SAMPLE_BITS\s*=\s*)\S+", rf"\g<1>{bits}", p.label)
        n_bytes = len(img) * bits // 16
        p.image = (rng.randbytes(n_bytes) if rng.random() < 0.5 else
                   np.full(n_bytes // 4, np.inf, "<f4").tobytes().ljust(n_bytes, b"\0"))  # fmt: skip
        what = f"sample_type {stype} {bits}"
    return what


def mut_gzip(rng: random.Random, p: Product) -> str:
    """A gzipped image cut, corrupted, with garbage after it, or inflating past the label."""
    if not p.gz:  # make it a gzipped detached product first
        if p.label_name == p.image_name:
            return mut_image(rng, p)
        m = next((m for m in _statements(p) if m.group(1).upper() == "^IMAGE"), None)
        p.image_name += ".gz"
        p.gz = True
        if m is not None and rng.random() < 0.5:
            _replace_span(p, m.start(2), m.end(2), f'("{p.image_name[:-3]}", 1 <BYTES>)')
    blob = gzip.compress(p.image, mtime=0)
    what = rng.choice(("cut", "corrupt", "trailing", "bomb", "header", "not_gzip"))
    if what == "cut":
        blob = blob[: rng.randrange(len(blob))]
    elif what == "corrupt":
        b = bytearray(blob)
        for _ in range(rng.randint(1, 6)):
            b[rng.randrange(10, len(b))] ^= 1 << rng.randrange(8)
        blob = bytes(b)
    elif what == "trailing":
        blob += rng.randbytes(rng.randint(1, 64))
    elif what == "bomb":
        blob = gzip.compress(p.image + bytes(rng.choice((1, 2**20, 64 * 2**20))), mtime=0)
    elif what == "header":
        blob = b"\x1f\x8b" + rng.randbytes(rng.randint(0, 40))
    else:
        blob = rng.randbytes(len(blob))
    p.image = _Raw(blob)
    return what


class _Raw(bytes):
    """Image bytes already in their on-disk form (not gzipped again)."""


def _files(p: Product) -> dict[str, bytes]:
    if isinstance(p.image, _Raw):
        gz, p.gz = p.gz, False
        try:
            return p.files()
        finally:
            p.gz = gz
    return p.files()


MUTATIONS: dict[str, Callable[[random.Random, Product], str]] = {
    "keyword": mut_keyword, "value": mut_value, "nesting": mut_nesting, "quoting": mut_quoting,
    "pointer": mut_pointer, "label_bytes": mut_label_bytes, "image": mut_image,
    "gzip": mut_gzip,
}  # fmt: skip


# --- running an input through the stages ----------------------------------------------------
class Hang(Exception):
    """A stage ran past :data:`TIME_BOUND_S`."""


@contextlib.contextmanager
def _time_bound(seconds: float) -> Iterator[None]:
    def alarm(signum, frame):  # noqa: ARG001
        raise Hang(f"ran past {seconds} s")

    old = signal.signal(signal.SIGALRM, alarm)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, old)


@dataclass
class Result:
    kind: str
    seed: str
    mutation: str
    stage: str
    outcome: str
    message: str
    seconds: float


def _leftovers(folder: Path) -> list[str]:
    return sorted(str(f.relative_to(folder)) for f in folder.rglob("*") if f.is_file())


def _call(stage: str, fn: Callable[[], object], out: Path | None) -> tuple[str, str, float]:
    """Run one stage: its outcome, the message, seconds."""
    from kaguyadem.errors import KaguyaDemError

    start = time.perf_counter()
    try:
        with _time_bound(TIME_BOUND_S):
            fn()
        outcome, message = "ok", ""
    except Hang as exc:
        outcome, message = "hang", str(exc)
    except KaguyaDemError as exc:
        one_line = "\n" not in str(exc) and exc.path is not None and str(exc).startswith(exc.path)
        outcome, message = ("refused", str(exc)) if one_line else ("crash", f"bad message {exc!r}")
    except Exception as exc:  # a traceback: what the campaign looks for
        outcome, message = "crash", f"{type(exc).__name__}: {exc}"[:300]
    seconds = time.perf_counter() - start
    if outcome != "ok" and out is not None and out.exists() and _leftovers(out):
        outcome, message = "partial", f"{message} | left {_leftovers(out)[:3]}"
    return outcome, message, seconds


def _cli_apply(tc1: Path, tc2: Path, out: Path) -> None:
    from kaguyadem.cli import main
    from kaguyadem.errors import KaguyaDemError

    err = io.StringIO()
    with contextlib.redirect_stderr(err), contextlib.redirect_stdout(io.StringIO()):
        code = main(["apply", str(tc1), str(tc2), "--method", "dequant", "--out", str(out)])
    lines = [ln for ln in err.getvalue().splitlines() if ln.startswith("error: ")]
    if code != 0:  # the CLI caught a KaguyaDemError and printed it: raise it again to classify
        if len(lines) != 1:
            raise RuntimeError(f"exit {code} without one error line: {err.getvalue()[-300:]}")
        text = lines[0][len("error: ") :]
        path, _, problem = text.partition(": ")
        raise KaguyaDemError(problem, path)


def run_input(
    case: int, p: Product, kind: str, mutation: str, work: Path, apply: bool, full: bool = True
) -> list[Result]:
    """Write the mutated product into its own folder and run it through the stages (not
    ``full``: through ``read_image`` only, the reader every stage starts with)."""
    from kaguyadem.io import pairs, pds
    from kaguyadem.stages.apply import dequantize_stage, pair_products_stage
    from kaguyadem.stages.compress import compress_product

    folder = work / f"in{case}"
    folder.mkdir(parents=True)
    for name, data in {**_files(p), **p.partner}.items():
        (folder / name).write_bytes(data)
    target = folder / p.label_name
    partner = next((folder / n for n in p.partner if n.endswith(".lbl")), None)
    out = work / f"out{case}"
    results = []
    read_ok = False

    def rec(stage: str, fn: Callable[[], object], out_dir: Path | None) -> str:
        outcome, message, seconds = _call(stage, fn, out_dir)
        results.append(Result(kind, p.name, mutation, stage, outcome, message, seconds))
        return outcome

    if full:
        rec("read_label", lambda: pds.read_label(target), None)
    read_ok = rec("read_image", lambda: pds.read_image(target), None) == "ok"
    do_apply = apply and read_ok and partner is not None and p.compressed
    if not full:
        if do_apply:
            rec("apply", lambda: _cli_apply(target, partner, out / "ap"), out / "ap")
        shutil.rmtree(folder, ignore_errors=True)
        shutil.rmtree(out, ignore_errors=True)
        return results
    if p.compressed:
        rec("select_pairs", lambda: pair_products_stage(
            folder=str(folder), pairs=str(out / "pairs" / "pairs.csv"),
            rejected=str(out / "pairs" / "rejected.csv")), out / "pairs")  # fmt: skip
    else:
        rec("select_pairs", lambda: pairs.select_pairs(folder), None)
    rec("compress", lambda: compress_product(target, "SF008S_A", out / "c" / "c.lbl"), out / "c")
    rec("dequantize", lambda: dequantize_stage(
        tc1=str(target), out_dir=str(out / "dq"), info=str(out / "dq" / "info.json")), out / "dq")
    if do_apply:
        rec("apply", lambda: _cli_apply(target, partner, out / "ap"), out / "ap")
    shutil.rmtree(folder, ignore_errors=True)
    shutil.rmtree(out, ignore_errors=True)
    return results


def campaign(
    n_inputs: int, seed: int, work: Path, apply_every: int = 10, full_every: int = 1
) -> list[Result]:
    """``n_inputs`` fuzzed inputs (kinds in turn, seeds and mutations drawn with ``seed``);
    the inputs of every ``full_every``-th round of the kinds go through every stage, the
    others through ``read_image`` only; every ``apply_every``-th input of the compressed pair
    also runs ``apply`` when it reads."""
    import copy
    import logging

    logging.getLogger("kaguyadem").setLevel(logging.ERROR)
    rng = random.Random(seed)
    seeds = make_seeds(work / "seeds")
    results: list[Result] = []
    n_compressed = 0
    for case in range(n_inputs):
        kind = KINDS[case % len(KINDS)]
        p = copy.deepcopy(rng.choice(seeds))
        mutation = MUTATIONS[kind](rng, p)
        # whole rounds of the kinds go through every stage, so that every kind does
        full, apply = (case // len(KINDS)) % full_every == 0, False
        if p.compressed:
            n_compressed += 1
            apply = n_compressed % apply_every == 0
        results += run_input(case, p, kind, mutation, work / "cases", apply, full)
        if (case + 1) % 500 == 0:  # progress, for a run that is stopped
            counts = Counter(r.outcome for r in results)
            print(f"{case + 1} inputs: {dict(counts)}", file=sys.stderr, flush=True)
    return results


def table(results: list[Result], n_inputs: int) -> str:
    """Markdown: per kind, the inputs and the stage calls by outcome."""
    by_kind: dict[str, Counter] = {k: Counter() for k in KINDS}
    inputs: Counter = Counter()
    for r in results:
        by_kind[r.kind][r.outcome] += 1
        if r.stage == "read_image":
            inputs[r.kind] += 1
    rows = ["| kind | inputs | stage calls | " + " | ".join(OUTCOMES) + " |",
            "|---|---:|---:|" + "---:|" * len(OUTCOMES)]  # fmt: skip
    for k in KINDS:
        c = by_kind[k]
        rows.append(f"| {k} | {inputs[k]} | {sum(c.values())} | "
                    + " | ".join(str(c[o]) for o in OUTCOMES) + " |")  # fmt: skip
    total = Counter(r.outcome for r in results)
    rows.append(f"| **all** | **{n_inputs}** | **{len(results)}** | "
                + " | ".join(f"**{total[o]}**" for o in OUTCOMES) + " |")  # fmt: skip
    stages = Counter((r.stage, r.outcome) for r in results)
    rows += ["", "| stage | " + " | ".join(OUTCOMES) + " | slowest (s) |",
             "|---|" + "---:|" * (len(OUTCOMES) + 1)]  # fmt: skip
    for s in STAGES:
        slow = max((r.seconds for r in results if r.stage == s), default=0.0)
        rows.append(f"| {s} | " + " | ".join(str(stages[(s, o)]) for o in OUTCOMES)
                    + f" | {slow:.2f} |")  # fmt: skip
    return "\n".join(rows)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--inputs", type=int, default=5000)
    parser.add_argument("--seed", type=int, default=42)
    parser.add_argument("--full-every", type=int, default=1,
                        help="every Nth input through every stage, the others read_image only")
    parser.add_argument("--docs", action="store_true", help="write the table into docs/robustness.md")
    args = parser.parse_args(argv)
    start = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        results = campaign(args.inputs, args.seed, Path(tmp), full_every=args.full_every)
    seconds = time.perf_counter() - start
    text = table(results, args.inputs)
    bad = [r for r in results if r.outcome in ("crash", "hang", "partial")]
    for r in bad:
        print(f"{r.outcome}: {r.kind} {r.seed} [{r.mutation}] {r.stage}: {r.message}")
    head = (f"{args.inputs} inputs (every {args.full_every}. round of the {len(KINDS)} kinds "
            f"through every stage, the others through read_image), seed {args.seed}, {seconds:.0f} s: `benchmarks/fuzz_inputs.py "
            f"--inputs {args.inputs} --seed {args.seed} --full-every {args.full_every}`")  # fmt: skip
    print(head + "\n\n" + text)
    if args.docs:
        doc = ROOT / "docs" / "robustness.md"
        body = doc.read_text()
        new = f"<!-- FUZZ -->\n{head}\n\n{text}\n<!-- /FUZZ -->"
        doc.write_text(re.sub(r"<!-- FUZZ -->.*?<!-- /FUZZ -->", lambda _m: new, body, flags=re.S))
    return 1 if bad else 0


if __name__ == "__main__":
    sys.exit(main())
