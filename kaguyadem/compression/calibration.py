"""The ground calibration between raw 10-bit TC counts and stored Level-2B0 DN.

Onboard, TC digitised each pixel to a raw count ``c`` (0..1023) and, for most images, ran the
8x8 DCT coder on those counts. The ground system decompressed and then calibrated
(``docs/onboard.md``, ``docs/pds.md``): a nonlinearity correction shared by the detector's
pixels, the dark of each pixel subtracted, its flat field and efficiency divided out, and the
result scaled to radiance by ``RAD_CNV_COEF`` and the exposure, stored as integer DN of
``SCALING_FACTOR`` (0.013) radiance units. Per image column ``x`` this is

    DN = round(gain_dn_per_count[x] * (NL(c) - dark_counts[x])),
    NL(c) = c * (1 + nonlinearity * c / 1023),

with ``gain_dn_per_count[x] = 1 / (SCALING_FACTOR * RAD_CNV_COEF * t_ms * flat[x] * effic[x])``
(about 3.1, 6.2 or 12.5 DN per count at the LONG, MIDDLE and SHORT exposures).
:class:`Calibration` holds one image's terms; :meth:`Calibration.to_counts` inverts it
(exactly, for integer DN and a gain above 1 DN per count, wherever the terms are right) and
:meth:`Calibration.to_dn` applies it. A single DN-per-count scale with no dark or flat
(``compression.dn_per_count``, the earlier model) is :meth:`Calibration.scalar`.

The terms come from the generator (synthetic products write them as calibration files),
from calibration files a user gives (:func:`read_calibration_files`), or from the image
alone (:mod:`kaguyadem.compression.recover`).
"""

from __future__ import annotations

import csv
import os
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..constants import TC_ADC_BITS
from ..errors import ImageError

#: Largest raw count of the 10-bit A/D.
MAX_COUNT: int = 2**TC_ADC_BITS - 1


@dataclass(frozen=True)
class Calibration:
    """One image's ground calibration, per image column (see the module docstring).

    ``gain_dn_per_count`` and ``dark_counts`` have one value per column or a single value for
    every column; ``nonlinearity`` is the shared quadratic term ``nu`` of
    ``NL(c) = c (1 + nu c / 1023)``; ``source`` says where the terms came from
    (``"scalar"``, ``"generator"``, ``"files"``, ``"estimated"``).
    """

    gain_dn_per_count: np.ndarray
    dark_counts: np.ndarray
    nonlinearity: float = 0.0
    source: str = "scalar"

    def __post_init__(self) -> None:
        g = np.atleast_1d(np.asarray(self.gain_dn_per_count, dtype=np.float64))
        d = np.atleast_1d(np.asarray(self.dark_counts, dtype=np.float64))
        if g.ndim != 1 or d.ndim != 1 or not (g.size == d.size or 1 in (g.size, d.size)):
            raise ImageError(
                f"calibration needs 1-D per-column terms of one length, got {g.shape}, {d.shape}"
            )
        if not (np.all(np.isfinite(g)) and np.all(g > 0) and np.all(np.isfinite(d))):
            raise ImageError("calibration gains must be finite and positive, darks finite")
        if not (np.isfinite(self.nonlinearity) and abs(self.nonlinearity) < 0.5):
            raise ImageError(
                f"calibration nonlinearity must be in (-0.5, 0.5), got {self.nonlinearity}"
            )
        object.__setattr__(self, "gain_dn_per_count", g)
        object.__setattr__(self, "dark_counts", d)

    # ------------------------------------------------------------------ constructors
    @classmethod
    def scalar(cls, dn_per_count: float) -> Calibration:
        """DN = round(dn_per_count * c): one scale, no dark, flat or nonlinearity."""
        k = float(dn_per_count)
        if not k > 0:
            raise ImageError(f"dn_per_count must be positive, got {dn_per_count}")
        return cls(np.array([k]), np.array([0.0]), 0.0, "scalar")

    # ------------------------------------------------------------------ properties
    @property
    def width(self) -> int | None:
        """Number of columns the terms are for (None: one value for every column)."""
        n = max(self.gain_dn_per_count.size, self.dark_counts.size)
        return None if n == 1 else n

    @property
    def mean_gain_dn_per_count(self) -> float:
        """The mean DN per count over the columns."""
        return float(np.mean(self.gain_dn_per_count))

    def _terms(self, width: int) -> tuple[np.ndarray, np.ndarray]:
        if self.width is not None and self.width != width:
            raise ImageError(f"calibration is for {self.width} columns, the image has {width}")
        g = np.broadcast_to(self.gain_dn_per_count, (width,))
        d = np.broadcast_to(self.dark_counts, (width,))
        return g, d

    # ------------------------------------------------------------------ the maps
    def linearize(self, counts: np.ndarray) -> np.ndarray:
        """``NL(c)`` of raw counts (float64)."""
        c = np.asarray(counts, dtype=np.float64)
        return c * (1.0 + self.nonlinearity * c / MAX_COUNT)

    def delinearize(self, linear: np.ndarray) -> np.ndarray:
        """The inverse of :meth:`linearize` (float64; the root near the identity)."""
        y = np.asarray(linear, dtype=np.float64)
        a = self.nonlinearity / MAX_COUNT
        if a == 0.0:
            return y
        disc = np.maximum(1.0 + 4.0 * a * y, 0.0)
        return 2.0 * y / (1.0 + np.sqrt(disc))

    def to_dn(self, counts: np.ndarray, *, rounded: bool = False) -> np.ndarray:
        """DN of a count image (2-D, columns on axis 1; float32, NaN kept). ``rounded``: as
        L2B0 stores them (integers, negative values at 0)."""
        c = np.asarray(counts, dtype=np.float64)
        if c.ndim != 2:
            raise ImageError(f"calibration maps 2-D images, got shape {c.shape}")
        g, d = self._terms(c.shape[1])
        # the same operations as ``g (linearize(c) - d)``, on one buffer
        dn = np.multiply(c, self.nonlinearity)
        dn /= MAX_COUNT
        dn += 1.0
        dn *= c
        dn -= d[None, :]
        dn *= g[None, :]
        if rounded:
            dn += 0.5
            np.floor(dn, out=dn)
            np.maximum(dn, 0.0, out=dn)
        return dn.astype(np.float32)

    def to_counts(self, dn: np.ndarray, *, rounded: bool = True) -> np.ndarray:
        """Raw counts of a DN image (2-D; float32, NaN kept, clipped to 0..1023). ``rounded``
        (default): the nearest integer count, exact where the terms are right and the gain
        is above 1 DN per count."""
        v = np.asarray(dn, dtype=np.float64)
        if v.ndim != 2:
            raise ImageError(f"calibration maps 2-D images, got shape {v.shape}")
        g, d = self._terms(v.shape[1])
        # the same operations as ``delinearize(v / g + d)``, on one buffer (a full frame's
        # temporaries are 120 MB each)
        y = np.divide(v, g[None, :])
        y += d[None, :]
        a = self.nonlinearity / MAX_COUNT
        if a == 0.0:
            c = y
        else:
            c = np.multiply(y, 4.0 * a)
            c += 1.0
            np.maximum(c, 0.0, out=c)
            np.sqrt(c, out=c)
            c += 1.0
            np.divide(np.multiply(y, 2.0, out=y), c, out=c)
        if rounded:
            c += 0.5
            np.floor(c, out=c)
        np.clip(c, 0.0, MAX_COUNT, out=c)
        return c.astype(np.float32)

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready terms (lists)."""
        return {
            "gain_dn_per_count": [float(x) for x in self.gain_dn_per_count],
            "dark_counts": [float(x) for x in self.dark_counts],
            "nonlinearity": float(self.nonlinearity),
            "source": self.source,
        }

    def summary(self) -> dict[str, Any]:
        """A few numbers that describe the terms (for logs and info files)."""
        g, d = self.gain_dn_per_count, self.dark_counts
        return {
            "source": self.source,
            "mean_gain_dn_per_count": round(float(g.mean()), 5),
            "gain_spread_pct": round(float(100 * (g.max() - g.min()) / g.mean()), 3),
            "mean_dark_counts": round(float(d.mean()), 4),
            "nonlinearity": round(float(self.nonlinearity), 6),
        }


def as_calibration(value: Any) -> Calibration | None:
    """``None``, a :class:`Calibration`, or a DN-per-count number (:meth:`Calibration.scalar`)."""
    if value is None or isinstance(value, Calibration):
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ImageError(f"a calibration must be a Calibration or DN per count, got {value!r}")
    return Calibration.scalar(float(value))


# --------------------------------------------------------------------------- files
#: The calibration files a TC label names (PROCESSING_PARAMETERS) and what each holds.
FILE_KEYS: dict[str, str] = {
    "DARK_FILE_NAME": "dark",
    "FLAT_FILE_NAME": "flat",
    "EFFIC_FILE_NAME": "effic",
    "NONLIN_FILE_NAME": "nonlin",
}


def _read_rows(path: Path) -> dict[int, float]:
    """The ``pixel,value`` rows of a calibration CSV (header and ``#`` comments skipped)."""
    values: dict[int, float] = {}
    try:
        with path.open(newline="", encoding="utf-8") as fh:
            for row in csv.reader(fh):
                if not row or row[0].strip().startswith("#"):
                    continue
                try:
                    pixel, value = int(row[0]), float(row[1])
                except (ValueError, IndexError):
                    if values:
                        raise ImageError("rows must be 'pixel,value'", path) from None
                    continue  # a header
                values[pixel] = value
    except OSError as exc:
        raise ImageError(f"cannot read calibration file ({exc.strerror})", path) from exc
    if not values:
        raise ImageError("calibration file holds no 'pixel,value' rows", path)
    return values


def _by_pixel(values: dict[int, float]) -> np.ndarray:
    """Values by 1-based detector pixel (NaN where a pixel has none)."""
    n = max(max(values), 0)
    out = np.full(n, np.nan)
    for pixel, value in values.items():
        if pixel >= 1:
            out[pixel - 1] = value
    return out


def read_calibration_files(
    directory: str | os.PathLike,
    file_names: dict[str, str],
    *,
    dn_per_count: float,
    first_pixel: int,
    width: int,
) -> Calibration:
    """The calibration of an image from the files its label names, in ``directory``.

    ``file_names`` maps the label's keywords (:data:`FILE_KEYS`) to file names. Each file is
    a CSV of ``pixel,value`` rows by 1-based detector pixel (kaguya-dem's format; JAXA's
    own files are not public and their layout is not known here): the dark in counts, the
    flat and efficiency as relative gains, and the nonlinearity as one row ``0,nu``.
    ``dn_per_count`` is the exposure's scale (:class:`kaguyadem.io.radiometry.Radiometry`);
    ``first_pixel`` (``FIRST_PIXEL_NUMBER``) and ``width`` select the image's columns.
    """
    root = Path(directory)
    terms: dict[str, np.ndarray] = {}
    nu = 0.0
    for key, name in FILE_KEYS.items():
        fname = file_names.get(key)
        if not fname:
            raise ImageError(f"the label names no {key}", root)
        path = root / Path(str(fname)).name
        if not path.is_file():
            raise ImageError(f"calibration file {path.name} ({key}) is missing", root)
        rows = _read_rows(path)
        if name == "nonlin":
            if 0 not in rows:
                raise ImageError("the nonlinearity file needs the row '0,nu'", path)
            nu = float(rows[0])
        else:
            terms[name] = _by_pixel(rows)
    lo, hi = int(first_pixel) - 1, int(first_pixel) - 1 + int(width)
    cols = {}
    for name in ("dark", "flat", "effic"):
        arr = terms[name]
        if lo < 0 or hi > arr.size or not np.all(np.isfinite(arr[lo:hi])):
            raise ImageError(
                f"{file_names[[k for k, v in FILE_KEYS.items() if v == name][0]]}: no value for "
                f"detector pixels {lo + 1}..{hi}",
                root,
            )
        cols[name] = arr[lo:hi]
    if np.any(cols["flat"] <= 0) or np.any(cols["effic"] <= 0):
        raise ImageError("flat and efficiency must be positive", root)
    gain = float(dn_per_count) / (cols["flat"] * cols["effic"])
    return Calibration(gain, cols["dark"], nu, "files")
