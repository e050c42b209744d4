"""8x8 block transforms of decompressed DCT images in their own compression grid.

Shared by :mod:`kaguyadem.dequant.rematch` and :mod:`kaguyadem.dequant.sample`: the grid of whole
blocks for a phase (:class:`BlockGrid`), the orthonormal block DCT and its inverse, the
quantization levels a decompressed image holds, and the level shift / clip conventions of
:func:`kaguyadem.compression.jpeg.compress`. See :mod:`kaguyadem.dequant.rematch` for the conventions.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..compression import jpeg
from ..errors import ImageError, TableError

__all__ = [
    "MIN_STEP",
    "BlockGrid",
    "as_dn_image",
    "as_qtable",
    "block_dct",
    "block_grid",
    "block_idct",
    "check_dn_per_count",
    "count_calibration",
    "pair_calibrations",
    "count_level_shift",
    "level_shift_for",
    "quantization_levels",
]

#: Steps below this are not dequantized (pixel rounding makes their level ambiguous).
MIN_STEP: float = 2.0


def level_shift_for(max_dn: float | None = None, level_shift: float | None = None) -> float:
    """The level shift :func:`kaguyadem.compression.jpeg.compress` uses for these arguments.

    ``level_shift`` if given; else ``2**(bit_length(ceil(max_dn)) - 1)`` when ``max_dn`` is
    given; else :data:`kaguyadem.compression.jpeg.DEFAULT_LEVEL_SHIFT` (512).
    """
    if level_shift is not None:
        return float(level_shift)
    if max_dn is not None:
        return float(2 ** (max(int(np.ceil(float(max_dn))), 1).bit_length() - 1))
    return float(jpeg.DEFAULT_LEVEL_SHIFT)


@dataclass(frozen=True)
class BlockGrid:
    """Where the whole 8x8 blocks of a ``(height, width)`` image lie for a grid phase.

    Block ``(i, j)`` covers lines ``y0 + 8 i .. y0 + 8 i + 7`` and samples
    ``x0 + 8 j .. x0 + 8 j + 7`` (``y0, x0`` = the phase); only blocks wholly inside the image
    are listed (partial blocks at any edge are not: their unseen pixels, or the coder's
    padding of them, are unknown). :meth:`dct` and :meth:`levels` transform an image already
    checked in this grid (what :mod:`kaguyadem.dequant.image` decodes once).
    """

    height: int
    width: int
    y0: int
    x0: int

    @property
    def shape(self) -> tuple[int, int]:
        """Number of whole block rows and columns."""
        return ((self.height - self.y0) // 8, (self.width - self.x0) // 8)

    def _window(self) -> tuple[slice, slice]:
        nby, nbx = self.shape
        return slice(self.y0, self.y0 + 8 * nby), slice(self.x0, self.x0 + 8 * nbx)

    def blocks(self, image: np.ndarray) -> np.ndarray:
        """(nby, nbx, 8, 8) float64 blocks of ``image``."""
        nby, nbx = self.shape
        part = np.asarray(image, dtype=np.float64)[self._window()]
        return part.reshape(nby, 8, nbx, 8).transpose(0, 2, 1, 3)

    def paste(self, image: np.ndarray, blocks: np.ndarray) -> np.ndarray:
        """A float32 copy of ``image`` with the block pixels replaced by ``blocks``."""
        nby, nbx = self.shape
        out = np.array(image, dtype=np.float32, copy=True)
        out[self._window()] = blocks.transpose(0, 2, 1, 3).reshape(8 * nby, 8 * nbx)
        return out

    def dct(self, image: np.ndarray, level_shift: float) -> np.ndarray:
        """:func:`block_dct` of an image already checked (:func:`as_dn_image`) in this grid."""
        return _dct2(self.blocks(image) - float(level_shift))

    def levels(
        self,
        image: np.ndarray,
        q: np.ndarray,
        *,
        max_dn: float | None = None,
        level_shift: float | None = None,
    ) -> tuple[np.ndarray, np.ndarray]:
        """:func:`quantization_levels` (levels, usable) of an image already checked
        (:func:`as_dn_image`) with a table already checked (:func:`as_qtable`) in this grid."""
        shift = level_shift_for(max_dn, level_shift)
        hi = jpeg.DEFAULT_MAX_DN if max_dn is None else float(max_dn)
        blocks = self.blocks(image)
        finite = np.isfinite(blocks).all(axis=(2, 3))
        with np.errstate(invalid="ignore"):
            clipped = ((blocks <= 0.0) | (blocks >= hi)).any(axis=(2, 3))
        usable = finite & ~clipped
        coeff = _dct2(np.where(usable[..., None, None], blocks - shift, 0.0))
        ratio = coeff / q
        levels = (np.sign(ratio) * np.floor(np.abs(ratio) + 0.5)).astype(np.int64)
        return levels, usable


def block_grid(image: np.ndarray, phase_yx: Sequence[int]) -> BlockGrid:
    """The :class:`BlockGrid` of a 2-D image for ``phase_yx`` (ImageError if invalid)."""
    try:
        py, px = (int(v) for v in phase_yx)
    except (TypeError, ValueError):
        raise ImageError(f"phase_yx must be two integers, got {phase_yx!r}") from None
    if not (0 <= py < 8 and 0 <= px < 8):
        raise ImageError(f"phase_yx must be in 0..7, got {(py, px)}")
    h, w = image.shape
    if h - py < 8 or w - px < 8:
        raise ImageError(
            f"image of shape {image.shape} holds no whole 8x8 block for phase {(py, px)}"
        )
    return BlockGrid(h, w, py, px)


def as_dn_image(dn: Any, name: str = "image") -> np.ndarray:
    """``dn`` as a float32 2-D array; ImageError for other shapes or non-real dtypes."""
    a = np.asarray(dn)
    if a.ndim != 2 or a.size == 0:
        raise ImageError(f"{name} must be a non-empty 2-D array, got shape {a.shape}")
    if not np.issubdtype(a.dtype, np.number) or np.iscomplexobj(a):
        raise ImageError(f"{name} must be real-valued, got dtype {a.dtype}")
    return a.astype(np.float32, copy=False)


def as_qtable(table: str | np.ndarray) -> np.ndarray:
    """A registry name or an 8x8 array as a float64 8x8 table (TableError otherwise)."""
    if isinstance(table, str):
        return jpeg.table(table).astype(np.float64)
    q = np.asarray(table)
    if q.shape != (8, 8) or not np.all(np.isfinite(q)) or np.any(q <= 0):
        raise TableError(f"a quantization table must be 8x8 positive values, got shape {q.shape}")
    return q.astype(np.float64)


#: ``kron(C, C)`` in float64 (entries of exactly +-1/8 snapped: exact DC sums).
_KRON = jpeg.dct_kron()


def _dct2(blocks: np.ndarray) -> np.ndarray:
    """``C @ b @ C.T`` of every ``(..., 8, 8)`` block, as one 64 x 64 float64 GEMM.

    (The row-major vector of ``C X C^T`` is ``kron(C, C) vec(X)``; a GEMM over all blocks is
    ~30x faster than ``einsum`` on a full frame.)
    """
    b = np.asarray(blocks, np.float64)
    return (b.reshape(-1, 64) @ _KRON.T).reshape(b.shape)


def _idct2(coeff: np.ndarray) -> np.ndarray:
    """``C.T @ F @ C`` of every ``(..., 8, 8)`` block (the inverse of :func:`_dct2`)."""
    f = np.asarray(coeff, np.float64)
    return (f.reshape(-1, 64) @ _KRON).reshape(f.shape)


def block_dct(
    dn: np.ndarray, phase_yx: Sequence[int] = (0, 0), *, level_shift: float | None = None
) -> np.ndarray:
    """Orthonormal 8x8 DCT-II (JPEG's FDCT) of every whole block of ``dn`` in its grid.

    Parameters
    ----------
    dn : numpy.ndarray
        2-D DN image (NaN allowed; a block holding NaN gives NaN coefficients).
    phase_yx : (int, int)
        Grid phase (see the module docstring).
    level_shift : float, optional
        Subtracted before the transform (default 512, as :func:`kaguyadem.compression.jpeg.compress`).

    Returns
    -------
    numpy.ndarray
        float64 ``(nby, nbx, 8, 8)``: ``coeff[i, j, u, v]``, ``u`` vertical frequency.
    """
    image = as_dn_image(dn)
    return block_grid(image, phase_yx).dct(image, level_shift_for(None, level_shift))


def block_idct(coeff: np.ndarray, *, level_shift: float | None = None) -> np.ndarray:
    """Inverse of :func:`block_dct` on ``(..., 8, 8)`` coefficients (plus the level shift)."""
    shift = level_shift_for(None, level_shift)
    return _idct2(coeff) + shift


def quantization_levels(
    dn: np.ndarray,
    table: str | np.ndarray,
    phase_yx: Sequence[int] = (0, 0),
    *,
    max_dn: float | None = None,
    level_shift: float | None = None,
) -> tuple[np.ndarray, np.ndarray, BlockGrid]:
    """Quantization levels ``k = round(F / q)`` of a decompressed image and usable blocks.

    Returns
    -------
    levels : numpy.ndarray
        int64 ``(nby, nbx, 8, 8)`` (0 in unusable blocks).
    usable : numpy.ndarray
        bool ``(nby, nbx)``: block fully finite and no pixel at the clip limits.
    grid : BlockGrid
        Where the blocks lie.
    """
    image = as_dn_image(dn)
    q = as_qtable(table)
    grid = block_grid(image, phase_yx)
    levels, usable = grid.levels(image, q, max_dn=max_dn, level_shift=level_shift)
    return levels, usable, grid


def check_dn_per_count(dn_per_count: float) -> float:
    """``dn_per_count`` as a positive float (ImageError otherwise)."""
    if not float(dn_per_count) > 0:
        raise ImageError(f"dn_per_count must be positive, got {dn_per_count}")
    return float(dn_per_count)


def count_calibration(calibration: Any = None, dn_per_count: float | None = None) -> Any:
    """The :class:`~kaguyadem.compression.calibration.Calibration` the coder's counts are
    mapped through: ``calibration`` (a Calibration or a DN-per-count number), else the scalar
    ``dn_per_count``, else None (the coder ran on DN)."""
    from ..compression.calibration import as_calibration

    if calibration is not None and dn_per_count is not None:
        raise ImageError("give calibration or dn_per_count, not both")
    if dn_per_count is not None:
        check_dn_per_count(dn_per_count)
    return as_calibration(calibration if calibration is not None else dn_per_count)


def pair_calibrations(
    calibration: Any = None, dn_per_count: float | None = None
) -> tuple[Any, Any]:
    """Each view's calibration: ``calibration`` is one for both or a ``(tc1, tc2)`` pair."""
    if isinstance(calibration, (tuple, list)):
        if len(calibration) != 2:
            raise ImageError("a pair's calibration must be one calibration or (tc1, tc2)")
        return count_calibration(calibration[0], dn_per_count), count_calibration(
            calibration[1], dn_per_count
        )
    one = count_calibration(calibration, dn_per_count)
    return one, one


def count_level_shift(level_shift: float | None) -> float:
    """The level shift of the raw-count coder (``compress(dn_per_count=...)``): 512 by default."""
    return jpeg.DEFAULT_LEVEL_SHIFT if level_shift is None else float(level_shift)
