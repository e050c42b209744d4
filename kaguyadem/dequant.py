"""Training-free ``dequant`` correction: dequantize DCT-compressed images with a coefficient prior.

A decompressed image (:func:`kaguyadem.jpeg.compress`) holds, in every 8x8 block of its own
compression grid, DCT coefficients on the lattice ``k q`` (``q`` the quantization table). The
true coefficient lay anywhere in ``[(k - 1/2) q, (k + 1/2) q)``; since AC coefficients are
peaked at zero its conditional mean is closer to zero than ``k q``. :func:`dequantize` moves
every AC coefficient to the conditional mean under a prior
(:class:`~kaguyadem.dequant_prior.DequantPrior`) and inverts the DCT, which removes part of the
compression error's bias (the part that the stereo matcher turns into disparity error).
:func:`dequant_disparity` does it for both images of a pair and rematches; the predicted
residual of the compressed disparity is ``d_c - d_dq``. The method, its variants and their
measured effect are in ``docs/dequant.md``.

Conventions (the same as :func:`kaguyadem.jpeg.compress`):

* The grid phase ``phase_yx = (py, px)`` says where block rows/columns start: ``y = py + 8 i``.
  An image compressed by ``compress`` has phase ``(0, 0)``; a crop that drops ``c`` leading
  lines of it has ``py = (-c) % 8``. Only whole blocks are dequantized: partial blocks at
  any edge (before ``py``/``px``, or the image's last lines/samples when its size is not
  ``phase + 8 n``; ``compress`` padded those by edge replication, and the padding's
  decompressed values are gone) are returned unchanged.
* Level shift and clip range follow ``compress``'s ``max_dn`` / ``level_shift`` arguments
  (default: shift 512, clip ``[0, 65535]``). With ``dn_per_count`` (``compress`` quantized raw
  10-bit counts) the image is divided into counts, dequantized on the count scale (shift 512,
  clip ``[0, 1023]``) and multiplied back.
* Blocks holding a NaN, or a pixel at the clip limits (whose pre-clip value is lost), are
  returned unchanged. The decompressed DN were rounded to integers: the rounding error
  (<= 1/2 DN per pixel) moves coefficients off the lattice by far less than half a step for
  ``q >= 2``, so the level is recovered by rounding ``F / q``; steps ``q < 2`` are left as
  they are.
* The output is float32 (not rounded), clipped to ``[0, max_dn]``, NaN where the input is.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from . import jpeg
from .dequant_prior import (
    DequantPrior,
    activity_class,
    block_activity,
    laplace_lambda,
    laplace_offset,
    laplace_prior,
    quantile_edges,
)
from .errors import ImageError, TableError

__all__ = [
    "BlockGrid",
    "block_dct",
    "block_idct",
    "dequant_disparity",
    "dequantize",
    "fit_prior",
    "level_shift_for",
    "quantization_levels",
]

#: Steps below this are not dequantized (pixel rounding makes their level ambiguous).
MIN_STEP: float = 2.0


def level_shift_for(max_dn: float | None = None, level_shift: float | None = None) -> float:
    """The level shift :func:`kaguyadem.jpeg.compress` uses for these arguments.

    ``level_shift`` if given; else ``2**(bit_length(ceil(max_dn)) - 1)`` when ``max_dn`` is
    given; else :data:`kaguyadem.jpeg.DEFAULT_LEVEL_SHIFT` (512).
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
    padding of them, are unknown).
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


def _grid(image: np.ndarray, phase_yx: Sequence[int]) -> BlockGrid:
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


def _as_dn(dn: Any, name: str = "image") -> np.ndarray:
    a = np.asarray(dn)
    if a.ndim != 2 or a.size == 0:
        raise ImageError(f"{name} must be a non-empty 2-D array, got shape {a.shape}")
    if not np.issubdtype(a.dtype, np.number) or np.iscomplexobj(a):
        raise ImageError(f"{name} must be real-valued, got dtype {a.dtype}")
    return a.astype(np.float32, copy=False)


def _as_table(table: str | np.ndarray) -> np.ndarray:
    if isinstance(table, str):
        return jpeg.table(table).astype(np.float64)
    q = np.asarray(table)
    if q.shape != (8, 8) or not np.all(np.isfinite(q)) or np.any(q <= 0):
        raise TableError(f"a quantization table must be 8x8 positive values, got shape {q.shape}")
    return q.astype(np.float64)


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
        Subtracted before the transform (default 512, as :func:`kaguyadem.jpeg.compress`).

    Returns
    -------
    numpy.ndarray
        float64 ``(nby, nbx, 8, 8)``: ``coeff[i, j, u, v]``, ``u`` vertical frequency.
    """
    image = _as_dn(dn)
    grid = _grid(image, phase_yx)
    shift = level_shift_for(None, level_shift)
    c = jpeg.dct_matrix()
    return np.einsum("ua,ijab,vb->ijuv", c, grid.blocks(image) - shift, c, optimize=True)


def block_idct(coeff: np.ndarray, *, level_shift: float | None = None) -> np.ndarray:
    """Inverse of :func:`block_dct` on ``(..., 8, 8)`` coefficients (plus the level shift)."""
    c = jpeg.dct_matrix()
    shift = level_shift_for(None, level_shift)
    return (
        np.einsum("ua,...uv,vb->...ab", c, np.asarray(coeff, np.float64), c, optimize=True) + shift
    )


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
    image = _as_dn(dn)
    q = _as_table(table)
    grid = _grid(image, phase_yx)
    shift = level_shift_for(max_dn, level_shift)
    hi = jpeg.DEFAULT_MAX_DN if max_dn is None else float(max_dn)
    blocks = grid.blocks(image)
    finite = np.isfinite(blocks).all(axis=(2, 3))
    with np.errstate(invalid="ignore"):
        clipped = ((blocks <= 0.0) | (blocks >= hi)).any(axis=(2, 3))
    usable = finite & ~clipped
    c = jpeg.dct_matrix()
    coeff = np.einsum(
        "ua,ijab,vb->ijuv",
        c,
        np.where(usable[..., None, None], blocks - shift, 0.0),
        c,
        optimize=True,
    )
    ratio = coeff / q
    levels = (np.sign(ratio) * np.floor(np.abs(ratio) + 0.5)).astype(np.int64)
    return levels, usable, grid


def _classes(prior: DequantPrior, activity: np.ndarray, usable: np.ndarray) -> np.ndarray:
    if prior.n_activity_classes <= 1:
        return np.zeros(activity.shape, dtype=np.int64)
    if prior.activity_edges is not None:
        edges = np.asarray(prior.activity_edges)
    else:
        edges = quantile_edges(activity[usable], prior.n_activity_classes)
    return np.minimum(activity_class(activity, edges), prior.n_activity_classes - 1)


def _laplace_offsets(
    levels: np.ndarray, cls: np.ndarray, usable: np.ndarray, q: np.ndarray, n_classes: int
) -> np.ndarray:
    """Per (class, u, v) offset from the image's own levels: (n_classes, 8, 8)."""
    out = np.zeros((n_classes, 8, 8))
    absk = np.abs(levels)
    for c in range(n_classes):
        sel = usable & (cls == c)
        if not sel.any():
            continue
        a = absk[sel]  # (n, 8, 8)
        n0 = np.count_nonzero(a == 0, axis=0)
        n1 = a.shape[0] - n0
        lam = laplace_lambda(n0, n1, a.sum(axis=0), q)
        out[c] = laplace_offset(lam, q)
    return out


def coefficient_offsets(
    levels: np.ndarray, usable: np.ndarray, table: str | np.ndarray, prior: DequantPrior | None
) -> np.ndarray:
    """Sign-relative offset (units of q) of every coefficient, float64 like ``levels``.

    0 for zero levels, the DC coefficient, steps below :data:`MIN_STEP` and unusable blocks.
    """
    q = _as_table(table)
    prior = laplace_prior() if prior is None else prior
    activity = block_activity(levels)
    cls = _classes(prior, activity, usable)
    if prior.kind == "laplace":
        per = _laplace_offsets(levels, cls, usable, q, prior.n_activity_classes)
        off = per[cls]  # (nby, nbx, 8, 8)
    else:
        if not np.allclose(np.asarray(prior.table_q, np.float64), q):
            raise TableError(
                f"dequant prior was fitted for table {prior.table_name or '(array)'}, not this one"
            )
        lv = np.clip(np.abs(levels), 1, prior.max_level) - 1
        u, v = np.meshgrid(np.arange(8), np.arange(8), indexing="ij")
        off = np.asarray(prior.offsets)[cls[..., None, None], u, v, lv]
    off = np.where(levels != 0, off, 0.0)
    off[..., 0, 0] = 0.0
    off = np.where(q >= MIN_STEP, off, 0.0)
    return np.where(usable[..., None, None], off, 0.0)


def _check_dpc(dn_per_count: float) -> float:
    if not float(dn_per_count) > 0:
        raise ImageError(f"dn_per_count must be positive, got {dn_per_count}")
    return float(dn_per_count)


def _count_shift(level_shift: float | None) -> float:
    return jpeg.DEFAULT_LEVEL_SHIFT if level_shift is None else float(level_shift)


def dequantize(
    dn: np.ndarray,
    table: str | np.ndarray,
    *,
    phase_yx: Sequence[int] = (0, 0),
    prior: DequantPrior | None = None,
    max_dn: float | None = None,
    level_shift: float | None = None,
    dn_per_count: float | None = None,
) -> np.ndarray:
    """Dequantize a decompressed DCT image: every AC coefficient to its bin's conditional mean.

    Parameters
    ----------
    dn : numpy.ndarray
        2-D decompressed DN image in its own compression geometry (NaN invalid).
    table : str or numpy.ndarray
        The quantization table it was compressed with (registry name or 8x8 array).
    phase_yx : (int, int)
        Grid phase; ``(0, 0)`` for an image as :func:`kaguyadem.jpeg.compress` returns it.
    prior : DequantPrior, optional
        Default: plain Laplacian, lambda per frequency from this image's levels.
    max_dn, level_shift, dn_per_count : float, optional
        As given to :func:`kaguyadem.jpeg.compress` (clip range, level shift, DN per raw
        count).

    Returns
    -------
    numpy.ndarray
        float32 image of the same shape; unusable blocks (NaN, clipped) and partial edge
        blocks unchanged, NaN where ``dn`` is NaN.
    """
    image = _as_dn(dn, "dn")
    if prior is not None and not isinstance(prior, DequantPrior):
        raise ImageError(f"prior must be a DequantPrior or None, got {type(prior).__name__}")
    q = _as_table(table)
    if dn_per_count is not None:
        dpc = _check_dpc(dn_per_count)
        counts = dequantize(
            np.rint(image / np.float32(dpc)),
            q,
            phase_yx=phase_yx,
            prior=prior,
            max_dn=float(jpeg.MAX_COUNT),
            level_shift=_count_shift(level_shift),
        )
        hi_dn = jpeg.DEFAULT_MAX_DN if max_dn is None else float(max_dn)
        return np.clip(counts * np.float32(dpc), 0.0, hi_dn).astype(np.float32)
    levels, usable, grid = quantization_levels(
        image, q, phase_yx, max_dn=max_dn, level_shift=level_shift
    )
    off = coefficient_offsets(levels, usable, q, prior)
    coeff = q * (levels + np.sign(levels) * off)
    shift = level_shift_for(max_dn, level_shift)
    hi = jpeg.DEFAULT_MAX_DN if max_dn is None else float(max_dn)
    recon = np.clip(block_idct(coeff, level_shift=shift), 0.0, hi)
    recon = np.where(usable[..., None, None], recon, grid.blocks(image))
    out = grid.paste(image, recon)
    out[np.isnan(image)] = np.nan
    return out


def fit_prior(
    images: Iterable[np.ndarray],
    table: str | np.ndarray,
    *,
    n_activity_classes: int = 4,
    max_level: int = 4,
    max_dn: float | None = None,
    level_shift: float | None = None,
    dn_per_count: float | None = None,
    shrink_count: float = 20.0,
    table_name: str | None = None,
) -> DequantPrior:
    """Fit a ``"fitted"`` prior from TRUE (uncompressed) training images for one table.

    Each image is compressed with :func:`kaguyadem.jpeg.compress` (``max_dn``,
    ``level_shift``, ``dn_per_count``: use the workflow's compression settings), its levels
    are read back as :func:`dequantize` reads them, and for every
    non-zero AC level the sign-relative position of the true coefficient in its bin,
    ``(F / q - k) sign(k)``, is averaged per activity class (quantile edges of the training
    blocks' non-zero AC count), frequency and ``|k|`` (``1 .. max_level``, the last bin
    pooling larger levels). Sparse cells are shrunk toward their class-and-frequency mean
    (which is shrunk toward 0) with weight ``shrink_count`` samples.

    Parameters
    ----------
    images : iterable of numpy.ndarray
        Uncompressed DN images (NaN allowed: blocks with NaN are skipped).
    table : str or numpy.ndarray
        The quantization table (registry name or 8x8 array).

    Returns
    -------
    DequantPrior
        ``kind="fitted"``, with ``meta`` holding the number of images and blocks.
    """
    q = _as_table(table)
    if int(n_activity_classes) < 1 or int(max_level) < 1:
        raise ImageError("n_activity_classes and max_level must be >= 1")
    if dn_per_count is None:
        shift, work_max = level_shift_for(max_dn, level_shift), max_dn
    else:
        dpc = _check_dpc(dn_per_count)
        shift, work_max = _count_shift(level_shift), float(jpeg.MAX_COUNT)
    acts, samples = [], []
    n_images = 0
    for img in images:
        truth = _as_dn(img, "training image")
        comp = jpeg.compress(
            truth, q, max_dn=max_dn, level_shift=level_shift, dn_per_count=dn_per_count
        )
        if dn_per_count is not None:  # the coder's domain: raw counts
            truth = np.clip(np.rint(truth / np.float32(dpc)), 0, jpeg.MAX_COUNT)
            comp = np.rint(comp / np.float32(dpc))
        levels, usable, _ = quantization_levels(comp, q, max_dn=work_max, level_shift=shift)
        f_true = block_dct(truth, level_shift=shift)
        ok = usable & np.isfinite(f_true).all(axis=(2, 3))
        acts.append(block_activity(levels)[ok])
        samples.append((levels[ok], f_true[ok] / q - levels[ok]))
        n_images += 1
    if n_images == 0 or sum(a.size for a in acts) == 0:
        raise ImageError("fit_prior needs at least one training image with usable blocks")
    activity = np.concatenate(acts)
    edges = quantile_edges(activity, int(n_activity_classes))
    n_cls = edges.size + 1
    levels = np.concatenate([s[0] for s in samples])
    delta = np.concatenate([s[1] for s in samples])
    cls = activity_class(activity, edges)
    lv = np.clip(np.abs(levels), 1, max_level) - 1
    signed = delta * np.sign(levels)
    nz = levels != 0
    sums = np.zeros((n_cls, 8, 8, max_level))
    counts = np.zeros((n_cls, 8, 8, max_level), dtype=np.int64)
    u, v = np.meshgrid(np.arange(8), np.arange(8), indexing="ij")
    idx_c = np.broadcast_to(cls[:, None, None], levels.shape)[nz]
    idx_u = np.broadcast_to(u, levels.shape)[nz]
    idx_v = np.broadcast_to(v, levels.shape)[nz]
    np.add.at(sums, (idx_c, idx_u, idx_v, lv[nz]), signed[nz])
    np.add.at(counts, (idx_c, idx_u, idx_v, lv[nz]), 1)
    pooled_n = counts.sum(axis=3, keepdims=True)
    pooled = sums.sum(axis=3, keepdims=True) / (pooled_n + shrink_count)
    offsets = (sums + shrink_count * pooled) / (counts + shrink_count)
    offsets[:, 0, 0, :] = 0.0
    name = table_name if table_name is not None else (table if isinstance(table, str) else "")
    return DequantPrior(
        kind="fitted",
        n_activity_classes=n_cls,
        activity_edges=tuple(float(e) for e in edges),
        offsets=np.clip(offsets, -0.5, 0.5),
        counts=counts,
        table_q=q,
        table_name=name,
        meta={
            "n_images": n_images,
            "n_blocks": int(activity.size),
            "max_dn": max_dn,
            "level_shift": shift,
            "dn_per_count": dn_per_count,
            "shrink_count": float(shrink_count),
        },
    )


def dequant_disparity(
    tc1_c_dn: np.ndarray,
    tc2_c_dn: np.ndarray,
    table: str | np.ndarray,
    *,
    match_params: Any = None,
    prior: DequantPrior | None = None,
    prior_tc2: DequantPrior | None = None,
    phase1_yx: Sequence[int] = (0, 0),
    phase2_yx: Sequence[int] = (0, 0),
    max_dn: float | None = None,
    level_shift: float | None = None,
    dn_per_count: float | None = None,
) -> tuple[np.ndarray, dict[str, Any]]:
    """Dequantize both compressed images of a pair (each in its own grid) and rematch.

    Parameters
    ----------
    tc1_c_dn, tc2_c_dn : numpy.ndarray
        The decompressed TC1 and TC2 DN images, each in its own compression geometry.
    table : str or numpy.ndarray
        Their quantization table.
    match_params : MatchParams or mapping, optional
        Passed to :func:`kaguyadem.stereo.match_pair` (use the same as for ``d_c``).
    prior, prior_tc2 : DequantPrior, optional
        Prior of TC1 and of TC2 (``prior_tc2`` defaults to ``prior``; default plain Laplacian).
    phase1_yx, phase2_yx : (int, int)
        Grid phases of the two images.
    max_dn, level_shift, dn_per_count : float, optional
        As given to :func:`kaguyadem.jpeg.compress`.

    Returns
    -------
    disparity_px : numpy.ndarray
        float32 disparity ``d_dq`` of the dequantized pair in TC1 geometry (NaN invalid);
        the predicted residual of the compressed disparity ``d_c`` is ``d_c - d_dq``.
    extra : dict
        ``quality`` (ZNCC, float32), ``sigma_px``, ``tc1_dq_dn`` and ``tc2_dq_dn`` (the
        dequantized images) and ``info`` (the matcher's info dict).
    """
    from . import stereo

    p2 = prior if prior_tc2 is None else prior_tc2
    kw = {"max_dn": max_dn, "level_shift": level_shift, "dn_per_count": dn_per_count}
    tc1_dq = dequantize(tc1_c_dn, table, phase_yx=phase1_yx, prior=prior, **kw)
    tc2_dq = dequantize(tc2_c_dn, table, phase_yx=phase2_yx, prior=p2, **kw)
    res = stereo.match_pair(tc1_dq, tc2_dq, match_params)
    extra = {
        "quality": res.quality,
        "sigma_px": res.sigma_px,
        "tc1_dq_dn": tc1_dq,
        "tc2_dq_dn": tc2_dq,
        "info": res.info,
    }
    return res.disparity_px, extra
