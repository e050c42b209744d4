"""A compressed image decoded once: what every dequantization of it reads.

:func:`compressed_image` checks a decompressed DN image once (as
:func:`~kaguyadem.dequant.blocks.as_dn_image` does), with its table, its 8x8 grid phase, its
prior and the coder's clip range and level shift; on the onboard chain (a ground
calibration, or the paper chain's scalar ``dn_per_count``) it maps the image to the raw
counts the coder quantized (:meth:`~kaguyadem.compression.calibration.Calibration.to_counts`),
once. :class:`CompressedImage` holds all of it, and the quantization levels of the coded
image (its counts, else its DN), made on first use and kept.

``rematch`` (:func:`kaguyadem.dequant.rematch.dequant_disparity`), the cross view
(:mod:`kaguyadem.dequant.cross`), the posterior draws (:mod:`kaguyadem.dequant.sample`) and
the dequantized products (:func:`kaguyadem.dequant.pipeline.dequantized_images`) take one in
place of an array; each function given an array makes one at its entry, and passes it down.
Given a :class:`CompressedImage`, a function takes the table, phase, prior, calibration and
conventions from it: what the call also says of them must agree (ImageError otherwise).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property
from typing import Any

import numpy as np

from ..compression import jpeg
from ..errors import ImageError
from .blocks import (
    BlockGrid,
    as_dn_image,
    as_qtable,
    block_grid,
    count_calibration,
    count_level_shift,
    level_shift_for,
)
from .prior import DequantPrior

__all__ = ["CompressedImage", "compressed_image", "compressed_pair"]


@dataclass(frozen=True, eq=False)
class CompressedImage:
    """One decompressed DCT image as ``dequant`` reads it (make it with
    :func:`compressed_image`).

    ``dn``: float32 2-D DN in its own compression geometry (NaN invalid); ``table_q``: the
    float64 8x8 table; ``grid``: its whole blocks for its phase; ``prior``: its
    :class:`~kaguyadem.dequant.prior.DequantPrior` (None: the plain Laplacian);
    ``calibration``: what maps its raw counts to DN on the onboard chain (None: the coder ran
    on DN), ``dn_per_count`` the scalar it was made from, if so; ``counts``: ``dn`` in raw
    counts (None on DN); ``max_dn``, ``level_shift``: as given to
    :func:`kaguyadem.compression.jpeg.compress`. The arrays are shared, not copied: do not
    write into them.
    """

    dn: np.ndarray
    table_q: np.ndarray
    grid: BlockGrid
    prior: DequantPrior | None = None
    calibration: Any = None
    counts: np.ndarray | None = None
    dn_per_count: float | None = None
    max_dn: float | None = None
    level_shift: float | None = None

    @property
    def phase_yx(self) -> tuple[int, int]:
        """The grid phase ``(py, px)``."""
        return (self.grid.y0, self.grid.x0)

    @property
    def coded(self) -> np.ndarray:
        """The image the coder quantized: its raw counts on the onboard chain, else its DN."""
        return self.dn if self.counts is None else self.counts

    @property
    def coded_max(self) -> float | None:
        """The clip limit given for the coded image (counts: 1023; DN: ``max_dn``)."""
        return self.max_dn if self.calibration is None else float(jpeg.MAX_COUNT)

    @property
    def coded_level_shift(self) -> float | None:
        """The level shift given for the coded image (counts: 512 unless set)."""
        if self.calibration is None:
            return self.level_shift
        return count_level_shift(self.level_shift)

    @property
    def shift(self) -> float:
        """The level shift the coder subtracted from the coded image."""
        return level_shift_for(self.coded_max, self.coded_level_shift)

    @property
    def hi(self) -> float:
        """The coded image's clip limit (65535 DN by default, 1023 counts)."""
        return jpeg.DEFAULT_MAX_DN if self.coded_max is None else float(self.coded_max)

    @property
    def hi_dn(self) -> float:
        """The DN clip limit (``max_dn``, 65535 by default)."""
        return jpeg.DEFAULT_MAX_DN if self.max_dn is None else float(self.max_dn)

    @cached_property
    def _quantized(self) -> tuple[np.ndarray, np.ndarray]:
        levels, usable = self.grid.levels(
            self.coded, self.table_q, max_dn=self.coded_max, level_shift=self.coded_level_shift
        )
        levels.flags.writeable = False
        usable.flags.writeable = False
        return levels, usable

    @property
    def levels(self) -> np.ndarray:
        """int64 ``(nby, nbx, 8, 8)`` quantization levels of the coded image (0 in unusable
        blocks; :func:`~kaguyadem.dequant.blocks.quantization_levels`), made once."""
        return self._quantized[0]

    @property
    def usable(self) -> np.ndarray:
        """bool ``(nby, nbx)``: block fully finite and no pixel at the clip limits."""
        return self._quantized[1]


def compressed_image(
    dn: np.ndarray | CompressedImage,
    table: str | np.ndarray,
    *,
    phase_yx: Sequence[int] = (0, 0),
    prior: DequantPrior | None = None,
    max_dn: float | None = None,
    level_shift: float | None = None,
    dn_per_count: float | None = None,
    calibration: Any = None,
    name: str = "dn",
) -> CompressedImage:
    """``dn`` (a 2-D decompressed DN image) decoded once, as every dequantization reads it.

    The arguments are :func:`kaguyadem.dequant.rematch.dequantize`'s (``calibration``: a
    :class:`~kaguyadem.compression.calibration.Calibration` or a DN-per-count number;
    ``dn_per_count`` the scalar instead); ``name`` names the image in errors. ImageError for
    an image that is no non-empty real 2-D array, a phase outside 0..7 or without a whole
    block, a prior that is no DequantPrior, a calibration of another width; TableError for a
    table that is none. Given a :class:`CompressedImage`, returns it as it is, once what the
    call says agrees with it (the defaults, None and phase ``(0, 0)``, say nothing).
    """
    if isinstance(dn, CompressedImage):
        _check_agrees(dn, name, table, phase_yx, prior, calibration, dn_per_count, max_dn,
                      level_shift)  # fmt: skip
        return dn
    image = as_dn_image(dn, name)
    if prior is not None and not isinstance(prior, DequantPrior):
        raise ImageError(f"prior must be a DequantPrior or None, got {type(prior).__name__}")
    q = as_qtable(table)
    cal = count_calibration(calibration, dn_per_count)
    counts = None
    if cal is not None:
        counts = cal.to_counts(image)
        counts.flags.writeable = False
    grid = block_grid(image, phase_yx)
    return CompressedImage(
        image, q, grid, prior, cal, counts, dn_per_count, max_dn, level_shift
    )  # fmt: skip


def compressed_pair(
    tc1_c_dn: np.ndarray | CompressedImage,
    tc2_c_dn: np.ndarray | CompressedImage,
    table: str | np.ndarray,
    *,
    phases: tuple[Sequence[int], Sequence[int]] = ((0, 0), (0, 0)),
    priors: tuple[DequantPrior | None, DequantPrior | None] = (None, None),
    calibration: Any = None,
    dn_per_count: float | None = None,
    max_dn: float | None = None,
    level_shift: float | None = None,
) -> tuple[CompressedImage, CompressedImage]:
    """Both images of a pair through :func:`compressed_image` (``calibration``: one for
    both, or ``(tc1, tc2)``)."""
    if isinstance(calibration, (tuple, list)):
        if len(calibration) != 2:
            raise ImageError("a pair's calibration must be one calibration or (tc1, tc2)")
        cals = (calibration[0], calibration[1])
    else:
        cals = (calibration, calibration)
    kw = {"max_dn": max_dn, "level_shift": level_shift, "dn_per_count": dn_per_count}
    return (
        compressed_image(tc1_c_dn, table, phase_yx=phases[0], prior=priors[0],
                         calibration=cals[0], name="tc1_c_dn", **kw),
        compressed_image(tc2_c_dn, table, phase_yx=phases[1], prior=priors[1],
                         calibration=cals[1], name="tc2_c_dn", **kw),
    )  # fmt: skip


def _check_agrees(
    image: CompressedImage,
    name: str,
    table: str | np.ndarray | None,
    phase_yx: Sequence[int],
    prior: Any,
    calibration: Any,
    dn_per_count: float | None,
    max_dn: float | None,
    level_shift: float | None,
) -> None:
    """ImageError naming what a call says of ``image`` that is not so."""
    differ = []
    if table is not None and table is not image.table_q:
        if not np.array_equal(as_qtable(table), image.table_q):
            differ.append("table")
    if tuple(int(v) for v in phase_yx) not in ((0, 0), image.phase_yx):
        differ.append("phase_yx")
    if prior is not None and prior is not image.prior:
        differ.append("prior")
    if calibration is not None and calibration is not image.calibration:
        differ.append("calibration")
    for what, given, own in (
        ("dn_per_count", dn_per_count, image.dn_per_count),
        ("max_dn", max_dn, image.max_dn),
        ("level_shift", level_shift, image.level_shift),
    ):
        if given is not None and given != own:
            differ.append(what)
    if differ:
        raise ImageError(
            f"{name} is a CompressedImage of another {', '.join(differ)} than the call's"
        )
