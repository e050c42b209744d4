"""ISIS3 cubes (``.cub``): the first band as float32, special pixels as NaN (:func:`read_cube`).

An ISIS3 cube is a PVL text label (``Object = IsisCube`` ... ``End``) followed by the pixels:
``Core/StartByte`` (1-based) gives their offset, ``Format`` is ``Tile`` (``TileSamples`` x
``TileLines`` tiles, row-major, the last ones padded) or ``BandSequential``, ``Type`` is
``Real``, ``SignedWord`` or ``UnsignedByte``, ``ByteOrder`` ``Lsb`` or ``Msb``; stored values
are ``Base + Multiplier * raw``. The ISIS special pixels (Null, Lrs, Lis, His, Hrs: the
lowest values of each type, the highest of the integer ones) are returned as NaN.
"""

from __future__ import annotations

import os
import re
from pathlib import Path

import numpy as np

from ..errors import ImageError

#: numpy dtypes of the ISIS pixel types (byte order added from the label)
_TYPES = {"Real": "f4", "SignedWord": "i2", "UnsignedWord": "u2", "UnsignedByte": "u1"}


def is_cube(path: str | os.PathLike) -> bool:
    """True when the file starts with an ISIS3 cube label."""
    try:
        with open(path, "rb") as fh:
            head = fh.read(64)
    except OSError:
        return False
    return head.lstrip().startswith(b"Object = IsisCube")


def _label_value(label: str, key: str, path: Path) -> str:
    m = re.search(rf"^\s*{key}\s*=\s*(\S+)", label, re.MULTILINE)
    if m is None:
        raise ImageError(f"ISIS3 label has no {key}", path)
    return m.group(1).strip('"')


def read_cube(path: str | os.PathLike) -> np.ndarray:
    """The first band of an ISIS3 cube as float32 (``Base + Multiplier * raw``; NaN special).

    Raises :class:`~kaguyadem.errors.ImageError` naming the file for a missing or
    unsupported label entry or a truncated file.
    """
    p = Path(path)
    raw = p.read_bytes()
    end = re.search(rb"^End\s*$", raw[: 1 << 20], re.MULTILINE)
    if not raw.lstrip().startswith(b"Object = IsisCube") or end is None:
        raise ImageError("not an ISIS3 cube (no 'Object = IsisCube' ... 'End' label)", p)
    label = raw[: end.start()].decode("latin-1")
    samples = int(_label_value(label, "Samples", p))
    lines = int(_label_value(label, "Lines", p))
    start = int(_label_value(label, "StartByte", p)) - 1
    fmt = _label_value(label, "Format", p)
    kind = _label_value(label, "Type", p)
    order = _label_value(label, "ByteOrder", p)
    base = float(_label_value(label, "Base", p))
    mult = float(_label_value(label, "Multiplier", p))
    if kind not in _TYPES:
        raise ImageError(f"ISIS3 pixel type {kind} is not supported ({sorted(_TYPES)})", p)
    dtype = np.dtype(("<" if order == "Lsb" else ">") + _TYPES[kind])
    if fmt == "Tile":
        ts = int(_label_value(label, "TileSamples", p))
        tl = int(_label_value(label, "TileLines", p))
    elif fmt == "BandSequential":
        ts, tl = samples, lines
    else:
        raise ImageError(f"ISIS3 format {fmt} is not supported (Tile, BandSequential)", p)
    nx, ny = -(-samples // ts), -(-lines // tl)
    count = nx * ny * ts * tl
    if len(raw) < start + count * dtype.itemsize:
        raise ImageError(f"ISIS3 cube is truncated ({len(raw)} bytes)", p)
    tiles = np.frombuffer(raw, dtype, count=count, offset=start).reshape(ny, nx, tl, ts)
    stored = tiles.transpose(0, 2, 1, 3).reshape(ny * tl, nx * ts)[:lines, :samples]
    if kind == "Real":
        # Null, Lrs, Lis, His, Hrs are the five lowest-magnitude negative floats near -FLT_MAX
        special = stored <= np.float32(-3.4028e38)
        special |= ~np.isfinite(stored)
    elif kind == "UnsignedByte":
        special = (stored == 0) | (stored == 255)
    elif kind == "SignedWord":
        special = (stored <= -32764) | (stored == 32767)
    else:
        special = (stored <= 2) | (stored >= 65534)
    out = np.where(special, 0, stored).astype(np.float32) * np.float32(mult) + np.float32(base)
    out[special] = np.nan
    return out
