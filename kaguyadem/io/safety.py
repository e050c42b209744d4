"""Bounds on what a product may make the reader do: label size, label syntax, pointers, reads.

A product is data from outside; its label decides what the reader opens, how much it reads
and how much memory it takes. These checks run before each of those steps
(:func:`kaguyadem.io.pds.locate` and :func:`kaguyadem.io.pds.read_stored` call them), so a
hostile or broken product is refused with one line ``<path>: <problem>``:

* **Label size.** A label longer than :data:`MAX_LABEL_BYTES` is refused unparsed (the ``pvl``
  parser takes about 1.6 s for 64 KiB and grows faster than linearly; real TC labels are
  about 8 KiB).
* **Label syntax** (:func:`check_label_syntax`). One pass over the label that consumes at
  least one character per step, so it ends on any input. It refuses what ``pvl`` could loop
  on: a statement that does not start with a keyword (``END_OBJECT = A = B`` hangs
  ``pvl.load`` forever), unbalanced quotes, comments, units, parentheses or braces,
  ``END_OBJECT`` names that do not close the open OBJECT, and a missing END. Refused as
  ``label could not be parsed (<what>, line N)``.
* **Pointers** (:func:`image_file_name`). ``^IMAGE`` must name a file in the label's own folder:
  a plain file name, no folder part, not ``..``. Anything else is ``^IMAGE points outside the
  product's folder``. No setting relaxes this: TC archives keep each label beside its image.
* **Image size** (:func:`check_image_size`, :func:`check_image_bytes`). LINES x
  LINE_SAMPLES above :data:`MAX_IMAGE_PIXELS`, or a read of more than
  :data:`MAX_IMAGE_BYTES`, is refused before anything is allocated.
* **Bounded reads** (:func:`read_bounded`). An image is read (a ``.gz`` inflated as a stream)
  into an uninitialised buffer of the size the label gives plus one byte, and reading stops
  there; so a gzip bomb costs at most the image's own size in memory, and the time to
  inflate that much.

Layer 1 (part of :mod:`kaguyadem.io`): imports the standard library, numpy and
:mod:`kaguyadem.errors` only.
"""

from __future__ import annotations

import gzip
import math
import os
import re
import zlib
from collections.abc import Mapping
from pathlib import Path

import numpy as np

from ..errors import ImageError, LabelError

#: Longest label text parsed, in bytes (64 KiB; the real labels in tests/data are 7.5-7.8 KiB).
MAX_LABEL_BYTES: int = 64 * 1024

#: Most pixels (LINES x LINE_SAMPLES) of an image read: 2**28, a 4096-sample strip of 65,536
#: lines, 512 MiB of 16-bit samples (about 14x the 4096 x 4656 full product
#: TC1S2B0_01_06691S820E0465 of tests/data/spice).
MAX_IMAGE_PIXELS: int = 1 << 28

#: Most bytes read for one image: the label's offset, line prefixes and suffixes included
#: (2 GiB: :data:`MAX_IMAGE_PIXELS` 32-bit samples are 1 GiB).
MAX_IMAGE_BYTES: int = 1 << 31

#: Deepest nesting of OBJECT/GROUP blocks and of sequences/sets the syntax check accepts.
MAX_NESTING: int = 32

_AGGREGATION_BEGIN = {"OBJECT": "OBJECT", "BEGIN_OBJECT": "OBJECT", "GROUP": "GROUP",
                      "BEGIN_GROUP": "GROUP"}  # fmt: skip
_AGGREGATION_END = {"END_OBJECT": "OBJECT", "END_GROUP": "GROUP"}

# one token per match; every alternative consumes at least one character
_TOKEN_RE = re.compile(
    r"""(?P<space>\s+)
      | (?P<comment>/\*.*?\*/|\#[^\n]*)
      | (?P<string>"[^"]*"|'[^']*')
      | (?P<unit><[^<>]*>)
      | (?P<punct>[=(){},;])
      | (?P<word>(?:[^\s=(){},;"'<>#/]|/(?!\*))+)
    """,
    re.VERBOSE | re.DOTALL,
)
_OPENERS = {'"': "quoted string", "'": "quoted string", "<": "unit", "/": "comment"}
_DASH_WRAP_RE = re.compile(r"-[\n\r\f]\s*")  # pvl joins words wrapped with a trailing dash


def check_label(text: str, path: str | os.PathLike) -> None:
    """:func:`check_label_size` of ``text`` (the label up to END), then
    :func:`check_label_syntax`."""
    check_label_size(len(text), path)
    check_label_syntax(text, path)


def whole_number(number: float, key: str, value: object, path: str | os.PathLike) -> int:
    """``number`` (read from ``key = value``) rounded to an int; NaN or infinity refused."""
    if not math.isfinite(number):
        raise LabelError(f"{key} is not a finite number: {value!r}", path)
    return int(round(number))


def invalid_codes(values: list[object], path: str | os.PathLike) -> tuple[float, ...]:
    """The ``INVALID_VALUE`` codes (``N/A`` entries already dropped), each a finite number."""
    codes = []
    for value in values:
        try:
            code = float(value)  # type: ignore[arg-type]
        except (TypeError, ValueError) as exc:
            raise LabelError(f"INVALID_VALUE is not a number: {value!r}", path) from exc
        if not math.isfinite(code):
            raise LabelError(f"INVALID_VALUE is not a finite number: {value!r}", path)
        codes.append(code)
    return tuple(codes)


def check_label_size(n_bytes: int, path: str | os.PathLike) -> None:
    """Refuse a label text of more than :data:`MAX_LABEL_BYTES` bytes."""
    if n_bytes > MAX_LABEL_BYTES:
        raise LabelError(
            f"label could not be parsed (label is {n_bytes} bytes, more than the "
            f"{MAX_LABEL_BYTES} read)",
            path,
        )


def _tokens(text: str, path: str | os.PathLike) -> list[tuple[str, str, int]]:
    """``(kind, text, line)`` of every token that is not space or a comment."""
    out: list[tuple[str, str, int]] = []
    pos, line, n = 0, 1, len(text)
    while pos < n:
        match = _TOKEN_RE.match(text, pos)
        if match is None:
            what = _OPENERS.get(text[pos], f"character {text[pos]!r}")
            if text[pos] == "/" and not text.startswith("/*", pos):
                what = "character '/'"
            problem = f"unterminated {what}" if text[pos] in _OPENERS else f"unexpected {what}"
            raise LabelError(f"label could not be parsed ({problem}, line {line})", path)
        kind = match.lastgroup or ""
        if kind not in ("space", "comment"):
            out.append((kind, match.group(), line))
        line += match.group().count("\n")
        pos = match.end()
    return out


def check_label_syntax(text: str, path: str | os.PathLike) -> None:
    """Check that ``text`` is a well-formed PVL label, in one pass that always ends.

    Statements are ``NAME = value``, ``OBJECT = NAME`` / ``GROUP = NAME`` (``BEGIN_`` forms
    too), ``END_OBJECT`` / ``END_GROUP`` (``= NAME`` optional, and then it must be the open
    block's name) and a final ``END``; a value is a word or quoted string, or a sequence
    ``( )`` / set ``{ }`` of values separated by commas, each optionally with a ``<unit>``,
    or nothing when the next line starts a statement (an empty value, which ``pvl`` reads as
    empty and the label reader then refuses where it needs the keyword).
    Raises :class:`~kaguyadem.errors.LabelError`, ``label could not be parsed (<what>, line
    N)``, at the first departure.
    """
    tokens = _tokens(_DASH_WRAP_RE.sub("", text), path)
    n = len(tokens)
    pos = 0
    stack: list[tuple[str, str]] = []  # (OBJECT|GROUP, name)

    def fail(problem: str, at: int) -> LabelError:
        line = tokens[min(at, n - 1)][2] if n else 1
        return LabelError(f"label could not be parsed ({problem}, line {line})", path)

    def peek(at: int) -> tuple[str, str, int] | None:
        return tokens[at] if at < n else None

    def expect_equals(at: int, after: str) -> int:
        token = peek(at)
        if token is None or token[1] != "=":
            raise fail(f"no '=' after {after}", at)
        return at + 1

    def word(at: int, after: str) -> int:
        token = peek(at)
        if token is None or token[0] not in ("word", "string"):
            raise fail(f"no name after {after}", at)
        return at + 1

    def empty(at: int) -> bool:
        """An empty value (pvl reads it as one): ``KEY =`` at the end of its line, the next
        line a statement (``NAME =``, END_OBJECT/END_GROUP or END)."""
        token, after = peek(at), peek(at + 1)
        if token is None or token[0] != "word" or token[2] == tokens[at - 1][2]:
            return False
        upper = token[1].upper()
        return (
            upper in _AGGREGATION_END or upper == "END" or (after is not None and after[1] == "=")
        )

    def value(at: int, depth: int) -> int:
        token = peek(at)
        if token is None:
            raise fail("a value is missing at the end", at)
        kind, lexeme, _ = token
        if depth == 0 and empty(at):
            return at
        if kind in ("word", "string"):
            at += 1
        elif lexeme in ("(", "{"):
            if depth >= MAX_NESTING:
                raise fail(f"values nested deeper than {MAX_NESTING}", at)
            close = ")" if lexeme == "(" else "}"
            at += 1
            if peek(at) is not None and peek(at)[1] == close:  # type: ignore[index]
                at += 1
            else:
                while True:
                    at = value(at, depth + 1)
                    token = peek(at)
                    if token is not None and token[1] == ",":
                        at += 1
                        continue
                    if token is not None and token[1] == close:
                        at += 1
                        break
                    raise fail(f"{lexeme} is not closed by {close}", at)
        else:
            raise fail(f"expected a value, found {lexeme!r}", at)
        token = peek(at)
        if token is not None and token[0] == "unit":
            at += 1
        return at

    while True:
        token = peek(pos)
        if token is None:
            raise fail("no END statement", pos)
        kind, lexeme, _ = token
        if kind != "word":
            raise fail(f"a statement starts with {lexeme!r}, not a keyword", pos)
        key = lexeme.upper()
        if key == "END":
            if stack:
                raise fail(f"END inside {stack[-1][0]} = {stack[-1][1]}", pos)
            return
        if key in _AGGREGATION_BEGIN:
            if len(stack) >= MAX_NESTING:
                raise fail(f"blocks nested deeper than {MAX_NESTING}", pos)
            pos = expect_equals(pos + 1, lexeme)
            name = tokens[word(pos, f"{lexeme} =") - 1][1]
            stack.append((_AGGREGATION_BEGIN[key], name.strip("\"'").upper()))
            pos += 1
        elif key in _AGGREGATION_END:
            if not stack or stack[-1][0] != _AGGREGATION_END[key]:
                raise fail(f"{lexeme} without an open {_AGGREGATION_END[key]}", pos)
            pos += 1
            token = peek(pos)
            if token is not None and token[1] == "=":
                pos = word(pos + 1, f"{lexeme} =")
                name = tokens[pos - 1][1].strip("\"'").upper()
                if name != stack[-1][1]:
                    raise fail(f"{lexeme} = {name} closes {stack[-1][0]} = {stack[-1][1]}", pos - 1)
            stack.pop()
        else:
            pos = value(expect_equals(pos + 1, lexeme), 0)
        token = peek(pos)
        if token is not None and token[1] == ";":
            pos += 1


def image_file_name(name: str, label_path: str | os.PathLike) -> str:
    """``name`` (the file named by ``^IMAGE``) if it is a plain file name, else refused.

    A plain file name has no folder part (no ``/``, no ``\\``), is not ``.`` or ``..`` and
    holds no NUL or line break: it names a file in the label's own folder.
    """
    plain = (
        name
        and name not in (".", "..")
        and not any(c in name for c in "/\\\0\n\r")
        and not Path(name).is_absolute()
    )
    if not plain:
        raise LabelError("^IMAGE points outside the product's folder", label_path)
    return name


def check_image_size(lines: int, samples: int, path: str | os.PathLike) -> None:
    """Refuse LINES x LINE_SAMPLES above :data:`MAX_IMAGE_PIXELS` (before any allocation)."""
    if lines * samples > MAX_IMAGE_PIXELS:
        raise LabelError(
            f"image too large: LINES={lines} x LINE_SAMPLES={samples} is more than "
            f"{MAX_IMAGE_PIXELS} pixels",
            path,
        )


def check_image_bytes(n_bytes: int, path: str | os.PathLike) -> None:
    """Refuse a read of more than :data:`MAX_IMAGE_BYTES` bytes (offset, prefixes and
    suffixes included) before anything is allocated."""
    if n_bytes > MAX_IMAGE_BYTES:
        raise LabelError(
            f"image too large: the label asks for {n_bytes} bytes, more than {MAX_IMAGE_BYTES}",
            path,
        )


def read_bounded(path: str | os.PathLike, limit: int) -> np.ndarray:
    """At most ``limit`` bytes from the start of ``path`` (a ``.gz`` inflated as a stream), as
    a uint8 array.

    The buffer is allocated once, ``limit`` bytes (or the file's size, if smaller, for a plain
    file), uninitialised, so the memory used is what was read; reading stops when the buffer
    is full. A shorter result means the file (or the inflated stream) ended. Raises
    :class:`~kaguyadem.errors.ImageError` for a file that cannot be read or a corrupt gzip
    stream, and :class:`~kaguyadem.errors.LabelError` for ``limit`` above
    :data:`MAX_IMAGE_BYTES` + 1.
    """
    path = Path(path)
    check_image_bytes(limit - 1, path)
    got = 0
    try:
        if path.suffix.lower() == ".gz":
            fh = gzip.open(path, "rb")
            size = limit
        else:
            fh = open(path, "rb")  # noqa: SIM115 - closed below
            size = min(limit, os.fstat(fh.fileno()).st_size)
        with fh:
            buf = np.empty(size, np.uint8)
            view = memoryview(buf)
            while got < size:
                n = fh.readinto(view[got : got + (1 << 20)])
                if not n:
                    break
                got += n
            view.release()
    except FileNotFoundError as exc:
        raise ImageError("file not found", path) from exc
    except (OSError, EOFError, zlib.error) as exc:
        raise ImageError(f"cannot read file ({type(exc).__name__}: {exc})", path) from exc
    return buf[:got]


def image_pointer(pointer: object, label_path: str | os.PathLike) -> tuple[str | None, int]:
    """``(file name, start)`` of a ``^IMAGE`` value (units stripped): ``(FILE, start)``,
    ``FILE`` (start 1) or ``start`` (file name None: this file). The name is checked by
    :func:`image_file_name` and the start by :func:`pointer_start`."""
    if isinstance(pointer, list):
        if not pointer or not isinstance(pointer[0], str):
            raise LabelError(f"^IMAGE is not (FILE, start): {pointer!r}", label_path)
        start = pointer_start(pointer[1], label_path) if len(pointer) > 1 else 1
        return image_file_name(pointer[0], label_path), start
    if isinstance(pointer, str):
        return image_file_name(pointer, label_path), 1
    return None, pointer_start(pointer, label_path)


def pointer_start(value: object, label_path: str | os.PathLike) -> int:
    """The 1-based start of ``^IMAGE`` (bytes or records): a whole number >= 1, else refused."""
    number = value if isinstance(value, (int, float)) and not isinstance(value, bool) else None
    if number is None or number != number or number in (float("inf"), float("-inf")):
        raise LabelError(f"^IMAGE start is not a number: {value!r}", label_path)
    if number < 1 or number != int(number) or number > MAX_IMAGE_BYTES:
        raise LabelError(f"^IMAGE start {value!r} is not a byte or record from 1 to "
                         f"{MAX_IMAGE_BYTES}", label_path)  # fmt: skip
    return int(number)


def check_byte_offset(offset: int, label_path: str | os.PathLike) -> None:
    """Refuse a first image byte before the file's start or past :data:`MAX_IMAGE_BYTES`."""
    if not 0 <= offset <= MAX_IMAGE_BYTES:
        raise LabelError(f"^IMAGE points at byte {offset + 1}, outside 1 to {MAX_IMAGE_BYTES}",
                         label_path)  # fmt: skip


def line_paddings(extra: Mapping[str, object], label_path: str | os.PathLike) -> tuple[int, int]:
    """``LINE_PREFIX_BYTES`` and ``LINE_SUFFIX_BYTES`` of a label's ``extra`` keywords, each
    checked by :func:`line_padding`."""
    return tuple(  # type: ignore[return-value]
        line_padding(extra.get(key), key, label_path)
        for key in ("LINE_PREFIX_BYTES", "LINE_SUFFIX_BYTES")
    )


def line_padding(value: object, key: str, label_path: str | os.PathLike) -> int:
    """``LINE_PREFIX_BYTES`` / ``LINE_SUFFIX_BYTES``: a whole number from 0 to 2**20, else
    refused (missing: 0)."""
    if value is None or value == "":
        return 0
    number = value if isinstance(value, (int, float)) and not isinstance(value, bool) else None
    if number is None or number != number or not 0 <= number <= 1 << 20 or number != int(number):
        raise LabelError(f"{key} is not a byte count from 0 to {1 << 20}: {value!r}", label_path)
    return int(number)
