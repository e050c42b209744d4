"""A TC product written again with new pixels: its own label text, layout and file names.

:func:`kaguyadem.io.pds.write_product` renders a label from a :class:`~kaguyadem.io.pds.TCLabel`;
this module instead keeps the input product's label **as text**, byte for byte, and changes
only the keywords that describe the new pixels, so that the tools mappers use (ISIS
``kaguyatc2isis``, which opens a detached label's image by ``FILE_NAME`` and checks
``DATA_SET_ID``; the Ames Stereo Pipeline after it) see the product they know.

What changes, and nothing else (:data:`REWRITTEN_KEYWORDS`):

- the statistics of the new image: ``SCENE_MAXIMUM_DN``, ``SCENE_MINIMUM_DN``,
  ``SCENE_AVERAGE_DN``, ``SCENE_STDEV_DN``, ``SCENE_MODE_DN`` and ``INVALID_PIXELS``, where the
  label has them, printed with the decimals the input printed;
- with ``float32``: ``SAMPLE_TYPE`` (``IEEE_REAL`` for big-endian input, ``PC_REAL`` for
  little-endian) and ``SAMPLE_BITS`` (32);
- for an attached label whose text grows past the image's first byte: the ``^IMAGE`` byte
  offset (the label is padded to a multiple of 512 bytes);
- one added keyword, :data:`NOTE_KEYWORD` (``KAGUYADEM_PROCESSING``), just before the
  ``IMAGE`` object: what was done to the pixels (``dequantized by kaguyadem ...``).

``Q_TABLE_ID``, ``COMPRESSION_TYPE`` / ``ENCODING_TYPE`` and the compression percentages are
kept: the pixels did pass through that table, and ISIS chooses the TC camera's frame (its IK)
by the compression mode. :func:`is_rewritten` tells a rewritten product by its note.

Pixels: stored DN rounded to the input's 16-bit integer type (or 32-bit reals with
``float32``), in the input's byte order; NaN pixels get the input's own invalid code at that
pixel (``codes``) or the label's first ``INVALID_VALUE``. A gzipped input image is written
gzipped. Every file is written atomically.
"""

from __future__ import annotations

import gzip
import os
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from ..errors import ImageError, LabelError
from . import atomic
from .pds import DEFAULT_INVALID_VALUES, TCLabel, locate, read_stored

#: The added keyword that says what was done to a product's pixels.
NOTE_KEYWORD: str = "KAGUYADEM_PROCESSING"

#: The keywords a rewrite may change (besides adding :data:`NOTE_KEYWORD`).
REWRITTEN_KEYWORDS: tuple[str, ...] = (
    "SCENE_MAXIMUM_DN",
    "SCENE_MINIMUM_DN",
    "SCENE_AVERAGE_DN",
    "SCENE_STDEV_DN",
    "SCENE_MODE_DN",
    "INVALID_PIXELS",
    "SAMPLE_TYPE",
    "SAMPLE_BITS",
    "^IMAGE",
)

_FLOAT_TYPE = {">": "IEEE_REAL", "<": "PC_REAL"}
_BLOCK = 512


def is_rewritten(label: TCLabel) -> bool:
    """Whether a product was written by :func:`rewrite_product` (it carries the note)."""
    return NOTE_KEYWORD in label.extra


def _keyword_re(key: str) -> re.Pattern[str]:
    """One ``KEY = value`` statement (the value up to the end of its line, or a parenthesised
    value over several lines), keeping the text before the value."""
    return re.compile(
        rf"(?m)^(?P<head>[ \t]*{re.escape(key)}[ \t]*=[ \t]*)(?P<value>\([^)]*\)|[^\r\n]*?)"
        r"(?P<tail>[ \t]*(?:/\*.*?\*/)?[ \t]*)(?=\r?$)"
    )


def _decimals(text: str) -> int:
    number = text.strip().split()[0] if text.strip() else ""
    return len(number.split(".")[1]) if "." in number and "e" not in number.lower() else 0


def _set(text: str, key: str, render: object) -> str:
    """``text`` with the value of every top-level or nested ``key`` replaced by
    ``render(old_value_text)`` (or the string ``render``)."""
    pattern = _keyword_re(key)

    def sub(m: re.Match[str]) -> str:
        value = render(m.group("value")) if callable(render) else str(render)
        return m.group("head") + value + m.group("tail")

    return pattern.sub(sub, text)


def _statistics(counts: np.ndarray, valid: np.ndarray) -> dict[str, object]:
    v = counts[valid].astype(np.float64)
    if v.size == 0:
        return {}
    r = np.round(v)
    lo, span = r.min(), r.max() - r.min()
    if span < 1 << 20:  # integer DN: a histogram (the mode: its lowest most frequent value)
        mode = lo + float(np.argmax(np.bincount((r - lo).astype(np.int64))))
    else:
        values, n = np.unique(r, return_counts=True)
        mode = float(values[np.argmax(n)])
    return {
        "SCENE_MAXIMUM_DN": float(v.max()),
        "SCENE_MINIMUM_DN": float(v.min()),
        "SCENE_AVERAGE_DN": float(v.mean()),
        "SCENE_STDEV_DN": float(v.std()),
        "SCENE_MODE_DN": float(mode),
    }


def _number(old: str, new: float) -> str:
    digits = _decimals(old)
    return f"{new:.{digits}f}" if digits else str(int(round(new)))


def _list(old: str, values: Sequence[int]) -> str:
    sep = " , " if " , " in old else ", "
    return "(" + sep.join(str(int(v)) for v in values) + ")"


def _note_statement(text: str, note: str) -> str:
    """The note as a statement aligned like the label's other top-level keywords."""
    m = re.search(r"(?m)^([A-Z][A-Z0-9_^]*)([ \t]*)=", text)
    width = len(m.group(1)) + len(m.group(2)) if m else len(NOTE_KEYWORD) + 1
    return (
        f"{NOTE_KEYWORD:<{max(width, len(NOTE_KEYWORD) + 1)}}= "
        + '"'
        + note.replace('"', "'")
        + '"'
    )


def _insert_note(text: str, note: str, newline: str) -> str:
    if re.search(rf"(?m)^[ \t]*{NOTE_KEYWORD}[ \t]*=", text):
        return _set(text, NOTE_KEYWORD, '"' + note.replace('"', "'") + '"')
    statement = _note_statement(text, note) + newline
    m = re.search(r"(?mi)^[ \t]*OBJECT[ \t]*=[ \t]*IMAGE[ \t]*\r?$", text)
    if m is None:
        m = re.search(r"(?mi)^[ \t]*END[ \t]*\r?$", text)
    if m is None:
        raise LabelError("label has no IMAGE object and no END statement")
    return text[: m.start()] + statement + newline + text[m.start() :]


def rewrite_label_text(
    text: str,
    counts: np.ndarray,
    valid: np.ndarray,
    invalid_values: Sequence[float],
    note: str,
    *,
    float32: bool = False,
    byte_order: str = ">",
) -> str:
    """The label ``text`` for the new pixels ``counts`` (``valid``: not an invalid code):
    statistics, the sample type for ``float32``, the note. ``^IMAGE`` is the caller's."""
    newline = "\r\n" if "\r\n" in text else "\n"
    stats = _statistics(counts, valid)
    for key, value in stats.items():
        text = _set(text, key, lambda old, v=value: _number(old, v))
    if re.search(r"(?m)^[ \t]*INVALID_PIXELS[ \t]*=", text):
        n = [int(np.sum(~valid & (counts == c))) for c in invalid_values]
        text = _set(text, "INVALID_PIXELS", lambda old: _list(old, n))
    if float32:
        text = _set(text, "SAMPLE_TYPE", _FLOAT_TYPE[byte_order])
        text = _set(text, "SAMPLE_BITS", "32")
    return _insert_note(text, note, newline)


def _write_image_bytes(path: Path, data: bytes, gzipped: bool) -> None:
    atomic.write_bytes(path, gzip.compress(data, mtime=0) if gzipped else data)


def _attached_pointer(text: str, image_offset: int) -> tuple[str, int]:
    """Label text padded to the image start, the ``^IMAGE`` byte pointer moved when the text
    no longer fits before it; returns ``(padded text, new image offset)``."""
    m = _keyword_re("^IMAGE").search(text)
    if m is None:
        raise LabelError("attached label has no ^IMAGE pointer")
    value = m.group("value")
    if "<BYTES>" not in value.upper():
        if len(text.encode("latin-1")) > image_offset:
            raise LabelError(
                "attached label with a record ^IMAGE pointer grew past the image; "
                "rewrite with a detached label"
            )
        return text, image_offset
    offset = image_offset
    for _ in range(3):  # the pointer's own digits may move the end of the text
        if len(text.encode("latin-1")) <= offset:
            break
        offset = -(-(len(text.encode("latin-1")) + 16) // _BLOCK) * _BLOCK
        text = _set(text, "^IMAGE", f"{offset + 1} <BYTES>")
    return text, offset


def rewrite_product(
    src: str | os.PathLike,
    out_dir: str | os.PathLike,
    dn: np.ndarray,
    *,
    note: str,
    float32: bool = False,
) -> Path:
    """Write ``dn`` (stored DN, the input's shape, NaN invalid) as a product of the same name
    and layout as ``src`` (its label or image) into ``out_dir``; returns the path of the
    written label (the ``.lbl`` of a detached product, else the image file).

    The label is the input's text with only :data:`REWRITTEN_KEYWORDS` changed and
    :data:`NOTE_KEYWORD` (``note``) added. Raises :class:`~kaguyadem.errors.ImageError` for a
    shape that is not the product's.
    """
    located = locate(src)
    label = located.label
    stored, _ = read_stored(src)
    dn = np.asarray(dn, dtype=np.float64)
    if dn.shape != stored.shape:
        raise ImageError(f"new image {dn.shape} is not the product's {stored.shape}", src)
    order = ">" if stored.dtype.byteorder in (">", "|") and stored.dtype.itemsize > 1 else "<"
    if stored.dtype.byteorder == "=":
        order = "<" if np.little_endian else ">"
    invalid = tuple(label.invalid_values) or DEFAULT_INVALID_VALUES
    keep_code = np.isin(stored, invalid)
    finite = np.isfinite(dn)
    fill = np.where(keep_code, stored, invalid[0]).astype(np.float64)
    if float32:
        counts = np.where(finite, dn, fill).astype(np.float64)
        dtype = np.dtype(order + "f4")
    else:
        info = np.iinfo(stored.dtype) if stored.dtype.kind in "iu" else np.iinfo(np.int16)
        low = min(invalid) + 1 if min(invalid) < 0 else info.min
        counts = np.where(finite, np.clip(np.round(dn), max(low, info.min), info.max), fill)
        dtype = (
            stored.dtype.newbyteorder(order)
            if stored.dtype.kind in "iu"
            else np.dtype(order + "i2")
        )
    valid = finite & ~np.isin(counts, invalid)
    pixels = counts.astype(dtype).tobytes()

    out_dir = Path(out_dir)
    image_path = located.image_path
    gzipped = image_path.suffix.lower() == ".gz"
    label_path = Path(label.path or src)
    attached = image_path.resolve() == label_path.resolve()
    opener = gzip.open if gzipped else open
    with opener(image_path, "rb") as fh:  # only what precedes the pixels: the label, or a header
        raw = fh.read(located.byte_offset)
    prefix = int(label.extra.get("LINE_PREFIX_BYTES", 0) or 0)
    suffix = int(label.extra.get("LINE_SUFFIX_BYTES", 0) or 0)
    if prefix or suffix:
        raise ImageError("products with line prefix or suffix bytes are not rewritten", src)

    if attached:
        head = raw[: located.byte_offset].decode("latin-1")
        end = re.search(r"(?mi)^[ \t]*END[ \t]*\r?$", head)
        if end is None:
            raise LabelError("attached label has no END statement", src)
        label_text = head[: end.end()] + ("\r\n" if "\r\n" in head else "\n")
        text = rewrite_label_text(
            label_text, counts, valid, invalid, note, float32=float32, byte_order=order
        )
        text, offset = _attached_pointer(text, located.byte_offset)
        body = text.encode("latin-1")
        body += b" " * (offset - len(body))
        out = out_dir / image_path.name
        _write_image_bytes(out, body + pixels, gzipped)
        return out
    text = label_path.read_bytes().decode("latin-1")
    text = rewrite_label_text(text, counts, valid, invalid, note, float32=float32, byte_order=order)
    out_img = out_dir / image_path.name
    out_lbl = out_dir / label_path.name
    head = raw[: located.byte_offset]  # a detached image may start at a byte offset too
    image = gzip.compress(head + pixels, mtime=0) if gzipped else head + pixels
    atomic.write_together([(out_img, image), (out_lbl, text.encode("latin-1"))])
    return out_lbl
