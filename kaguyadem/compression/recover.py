"""The ground calibration of a TC image from the image alone: its raw counts recovered.

An L2B0 image is ``DN = round(g[x] (NL(c) - D[x]))`` of integer raw counts ``c``
(:mod:`kaguyadem.compression.calibration`). With ``g`` above 1 DN per count, each column's DN
take only the values of a lattice: one per count, ``g[x] NL'(c)`` DN apart. The lattice gives
the column's gain and the fractional part of its dark; the shared nonlinearity bends it.
:func:`estimate_calibration` reads them back (no calibration file is public beside the
products):

1. **Nominal counts.** ``u = NL^-1(DN / k + D0)`` with the label's DN per count ``k``
   (:class:`kaguyadem.io.radiometry.Radiometry`), the nominal dark ``D0`` and a trial
   nonlinearity ``nu``.
2. **Per column, the lattice** ``c = f u + phi`` (``f`` near 1: the flat): a grid search of
   ``f`` within ``1 +- search_fraction`` on the values near the column's median (the
   circular resultant ``|mean exp(2 pi i f u)|``), then least-squares refits of ``f`` and
   ``phi`` to the assigned integers on windows that widen to the whole column.
3. **The nonlinearity** is the trial ``nu`` whose lattices are the sharpest, pooled over the
   columns (the columns share it; a bright image, whose counts span hundreds of steps, pins
   it; over a dark image's few dozen counts it does not matter).
4. **Gain and dark** of each column: least squares of ``DN = g NL(c) - g D`` on its assigned
   counts. The integer part of the dark is not in the DN (``c`` and ``D`` may both move by
   one count and give the same DN): it is taken nearest ``D0``.
5. **Compressed images** (``table`` given): the DCT lattice fixes what the DN cannot. A
   per-column count offset adds a pattern to the top row ``F(0, v)`` of every block of that
   block column; the offsets within each block column (and their sum, modulo the DC step
   over 8) are chosen to put those coefficients back on the table's lattice
   (:func:`column_offsets`).

Steps 2 and 4 are sums over a column's pixels of functions of its DN: they run on each
column's distinct DN weighted by how many pixels take each (:func:`column_levels`; at most
1024 values, one per count, however long the column), on bands of columns on threads.

The result is a :class:`~kaguyadem.compression.calibration.Calibration` (``source =
"estimated"``) and a report: the lattice strength, the fraction of columns whose lattice was
found, the chosen ``nu``. Measured recovery per exposure mode: ``docs/onboard.md``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np

from ..errors import ImageError
from .calibration import MAX_COUNT, Calibration

#: Nominal dark of a TC pixel in counts (an assumption: the synthetic sensor's mean dark).
NOMINAL_DARK_COUNTS: float = 8.0
#: Trial nonlinearities (the quadratic term at full scale).
NU_GRID: tuple[float, ...] = tuple(np.round(np.linspace(-0.02, 0.02, 9), 4))
#: A column's lattice counts as found at this circular resultant or above.
MIN_STRENGTH: float = 0.6


def _nominal_counts(dn: np.ndarray, k: float, dark: float, nu: float) -> np.ndarray:
    a = nu / MAX_COUNT
    y = dn / k + dark
    if a == 0.0:
        return y
    return 2.0 * y / (1.0 + np.sqrt(np.maximum(1.0 + 4.0 * a * y, 0.0)))


def _masked_fit(u: np.ndarray, n: np.ndarray, w: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per row, weighted least squares ``n = f u + phi`` (weights ``w``: how many pixels take
    each value, 0 for none)."""
    sw = np.maximum(w.sum(axis=1), 1.0)
    mu = (w * u).sum(axis=1) / sw
    mn = (w * n).sum(axis=1) / sw
    du = np.where(w > 0, u - mu[:, None], 0.0)
    dnn = np.where(w > 0, n - mn[:, None], 0.0)
    var = (w * du * du).sum(axis=1)
    f = np.where(var > 0, (w * du * dnn).sum(axis=1) / np.maximum(var, 1e-12), 1.0)
    return f, mn - f * mu


#: Lines the grid search of :func:`column_lattice` samples per column (every ``H // 256``-th).
SAMPLE_LINES: int = 256


def column_levels(dn: np.ndarray, ok: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per column of an integer DN image (H, W; ``ok`` marks usable pixels) its distinct
    usable values, ascending, and how many pixels take each: two (W, L) arrays, padded with
    DN 0 and a count of 0 (L: the most levels of a column). A column of L2B0 DN takes one
    value per raw count, so L is at most 1024 however long the image: the per-column fits
    work on L values, not H pixels."""
    img = np.asarray(dn)
    h, w = img.shape
    valid = np.asarray(ok, dtype=bool)
    if not valid.any():
        return np.zeros((w, 1)), np.zeros((w, 1))
    lo = float(np.min(img[valid]))
    span = int(np.max(img[valid]) - lo) + 1
    # bin 0 of every column: the unusable pixels; bin r + 1: DN lo + r
    shifted = np.where(valid, img - lo + 1.0, 0.0).astype(np.int64)
    key = shifted * w + np.arange(w, dtype=np.int64)[None, :]
    hist = np.bincount(key.ravel(), minlength=(span + 1) * w).reshape(span + 1, w)[1:].T
    col, level = np.nonzero(hist)  # column-major: each column's levels ascending
    per_col = np.bincount(col, minlength=w)
    first = np.cumsum(per_col) - per_col
    rank = np.arange(col.size) - first[col]
    values = np.zeros((w, max(1, int(per_col.max()))))
    counts = np.zeros_like(values)
    values[col, rank] = lo + level
    counts[col, rank] = hist[col, level]
    return values, counts


def _weighted_median(values: np.ndarray, counts: np.ndarray) -> np.ndarray:
    """Per row, the median of the multiset ``values`` (ascending) taken ``counts`` times, as
    ``np.median`` gives it (the mean of the two middle values of an even count); 0 for none."""
    n = counts.sum(axis=1).astype(np.int64)
    cum = np.cumsum(counts, axis=1)
    rows = np.arange(values.shape[0])
    last = values.shape[1] - 1
    lo = np.minimum((cum <= ((n - 1) // 2)[:, None]).sum(axis=1), last)
    hi = np.minimum((cum <= (n // 2)[:, None]).sum(axis=1), last)
    med = (values[rows, lo] + values[rows, hi]) / 2
    return np.where(n > 0, med, 0.0)


def column_lattice(
    u: np.ndarray,
    counts: np.ndarray,
    u_sample: np.ndarray,
    *,
    search_fraction: float = 0.1,
    grid_step: float = 0.005,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per column, the lattice ``c = f u + phi`` with integer ``c`` of its nominal counts:
    returns ``f``, ``phi`` and the circular resultant (1: every pixel on the lattice).

    ``u`` (W, L): the nominal counts of each column's distinct values, ``counts`` (W, L) how
    many pixels take each (:func:`column_levels`); ``u_sample`` (W, S): the nominal counts
    of :data:`SAMPLE_LINES` lines of each column (NaN unusable), where the slope is searched.
    Columns are handled together (rows of the arrays).
    """
    u = np.asarray(u, dtype=np.float64)
    m = np.asarray(counts, dtype=np.float64)
    nvalid = m.sum(axis=1)
    med = _weighted_median(u, m)
    # 1. grid search on the sampled values near the median (a few dozen counts: the slope is
    # not yet known)
    ok_s = np.isfinite(u_sample)
    us0 = np.where(ok_s, u_sample, 0.0)
    near_s = ok_s & (np.abs(us0 - med[:, None]) <= 24.0)
    rel_s = np.where(near_s, us0 - med[:, None], 0.0)
    near_s = near_s.astype(np.float64)
    grid = np.arange(1.0 - search_fraction, 1.0 + search_fraction + 1e-12, grid_step)
    cnt = np.maximum(near_s.sum(axis=1), 1.0)
    # the grid's phasors by recurrence: exp(2 pi i (f0 + j df) x) = exp(2 pi i f0 x) step^j
    phasor = np.exp(2j * np.pi * grid[0] * rel_s) * near_s
    step = np.exp(2j * np.pi * grid_step * rel_s)
    best_r = np.full(u.shape[0], -1.0)
    best_f = np.ones(u.shape[0])
    for f_j in grid:
        r = np.abs(phasor.sum(axis=1)) / cnt
        better = r > best_r
        best_r = np.where(better, r, best_r)
        best_f = np.where(better, f_j, best_f)
        phasor *= step
    f = best_f
    near = (m > 0) & (np.abs(u - med[:, None]) <= 24.0)
    rel = np.where(near, u - med[:, None], 0.0)
    z = (np.exp(2j * np.pi * f[:, None] * rel) * (near * m)).sum(axis=1)
    phi = -np.angle(z) / (2 * np.pi) - f * med  # c = f u + phi near the median
    # 2. weighted least-squares refits on widening windows
    for half in (24.0, 64.0, 160.0, 400.0, np.inf):
        win = np.where((m > 0) & (np.abs(u - med[:, None]) <= half), m, 0.0)
        n = np.round(f[:, None] * u + phi[:, None])
        f_new, phi_new = _masked_fit(u, n, win)
        enough = win.sum(axis=1) >= 8
        f, phi = np.where(enough, f_new, f), np.where(enough, phi_new, phi)
    resid = f[:, None] * u + phi[:, None]
    strength = np.abs((np.exp(2j * np.pi * resid) * m).sum(axis=1)) / np.maximum(nvalid, 1)
    strength = np.where(nvalid >= 8, strength, 0.0)
    return f, phi, strength


def _gain_dark(
    dn_t: np.ndarray, counts_t: np.ndarray, w: np.ndarray, nu: float
) -> tuple[np.ndarray, np.ndarray]:
    """Per row, weighted least squares ``dn = g NL(c) - g D``: returns ``g`` and ``D``."""
    lin = counts_t * (1.0 + nu * counts_t / MAX_COUNT)
    g, icpt = _masked_fit(lin, dn_t, w)
    g = np.where(g > 0, g, np.nan)
    return g, -icpt / g


#: Columns per band of :func:`estimate_calibration`'s per-column steps (a band's arrays stay
#: a few MB on a full frame's 4656 lines).
BAND_COLUMNS: int = 64


def _in_column_bands(fit: Any, width: int) -> list[Any]:
    """``fit(columns)`` for each band of :data:`BAND_COLUMNS` columns of ``width``, in order,
    on as many threads as this process has CPUs (numpy releases the GIL): each column's
    result is the same as from one call on all columns."""
    import os
    from concurrent.futures import ThreadPoolExecutor

    bands = [slice(c, min(c + BAND_COLUMNS, width)) for c in range(0, width, BAND_COLUMNS)]
    affinity = getattr(os, "sched_getaffinity", None)
    workers = min(len(bands), max(1, len(affinity(0))) if affinity is not None else 1)
    if workers <= 1:
        return [fit(b) for b in bands]
    with ThreadPoolExecutor(max_workers=workers) as pool:
        return list(pool.map(fit, bands))


class _Columns:
    """Some columns of the image as :func:`column_lattice` reads them: each column's distinct
    values and their counts (:func:`column_levels`), and the sampled lines (NaN unusable)."""

    def __init__(self, img: np.ndarray, ok: np.ndarray) -> None:
        self.values, self.counts = column_levels(img, ok)
        rows = slice(None, None, max(1, img.shape[0] // SAMPLE_LINES))
        self.sample = np.where(ok[rows], img[rows], np.nan).T

    def pad_to(self, width: int) -> None:
        """Pad the levels to ``width`` (DN 0, count 0: they add nothing to a sum)."""
        extra = ((0, 0), (0, max(0, width - self.values.shape[1])))
        self.values, self.counts = np.pad(self.values, extra), np.pad(self.counts, extra)

    def lattice(
        self, k: float, dark0: float, nu: float, search_fraction: float
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """The nominal counts of the levels and the lattice ``f``, ``phi``, strength."""
        u = _nominal_counts(self.values, k, dark0, nu)
        f, phi, strength = column_lattice(
            u,
            self.counts,
            _nominal_counts(self.sample, k, dark0, nu),
            search_fraction=search_fraction,
        )
        return u, f, phi, strength


def _column_fit(
    cols: _Columns, k: float, dark0: float, nu: float, search_fraction: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Steps 2 and 4 on some columns of the image: each column's lattice strength, gain and
    dark (its integer part nearest ``dark0``)."""
    u, f, phi, strength = cols.lattice(k, dark0, nu, search_fraction)
    counts = np.round(f[:, None] * u + phi[:, None])
    g, dark = _gain_dark(cols.values, counts, cols.counts, nu)
    # the integer part of the dark: nearest the nominal dark; then refit with the moved counts
    shift = np.round(dark0 - np.nan_to_num(dark, nan=dark0))
    g, dark = _gain_dark(cols.values, counts + shift[:, None], cols.counts, nu)
    return strength, g, dark


def estimate_calibration(
    dn: np.ndarray,
    dn_per_count: float,
    *,
    table: np.ndarray | str | None = None,
    phase_yx: Sequence[int] = (0, 0),
    nominal_dark_counts: float = NOMINAL_DARK_COUNTS,
    nonlinearity: float | None = None,
    search_fraction: float = 0.1,
) -> tuple[Calibration, dict[str, Any]]:
    """The calibration of a L2B0 DN image from the image alone (see the module docstring).

    Args:
        dn: 2-D stored DN (NaN invalid), integers as L2B0 stores them.
        dn_per_count: the label's nominal DN per count (exposure and ``RAD_CNV_COEF``).
        table: the image's quantization table when it was compressed (refines the per-column
            count offsets on the DCT lattice), None for an uncompressed image.
        phase_yx: its 8x8 grid phase.
        nominal_dark_counts: the dark the integer part of each column's dark is taken near.
        nonlinearity: a known ``nu`` (None: chosen from :data:`NU_GRID`).
        search_fraction: how far a column's gain may lie from the nominal one (the flat).

    Returns:
        The calibration and a report (``lattice_strength`` median, ``columns_found``
        fraction at :data:`MIN_STRENGTH`, ``nonlinearity``, ``column_offsets_moved``).
    """
    img = np.asarray(dn, dtype=np.float64)
    if img.ndim != 2 or min(img.shape) < 8:
        raise ImageError(f"calibration estimate needs a 2-D image of >= 8x8, got {img.shape}")
    k = float(dn_per_count)
    if not k > 1.0:
        raise ImageError(f"the calibration is not recoverable at {k:g} DN per count (<= 1)")
    ok = np.isfinite(img) & (img > 0)
    if ok.any():
        ok &= img < np.nanmax(np.where(ok, img, -np.inf))  # the top value: saturation
    if ok.sum() < 64:
        raise ImageError("too few valid pixels to estimate the calibration")
    if not np.array_equal(img[ok], np.round(img[ok])):
        raise ImageError("the calibration estimate needs integer DN, as L2B0 stores them")
    cols = np.arange(img.shape[1])
    sub = cols[:: max(1, img.shape[1] // 48)]  # columns that choose the nonlinearity
    nus = (float(nonlinearity),) if nonlinearity is not None else NU_GRID
    chosen = _Columns(img[:, sub], ok[:, sub])
    scores = []
    for nu in nus:
        strength = chosen.lattice(k, nominal_dark_counts, nu, search_fraction)[3]
        scores.append(float(np.mean(strength)))
    nu = float(nus[int(np.argmax(scores))])
    # steps 2 and 4 are per column: a band of columns at a time, on threads; every band's
    # levels padded alike (to the most of any column), so that a column's sums, and so its
    # result, do not depend on the band it is in
    bands = _in_column_bands(lambda c: _Columns(img[:, c], ok[:, c]), img.shape[1])
    width = max(b.values.shape[1] for b in bands)
    for band in bands:
        band.pad_to(width)
    parts = (
        _in_column_bands(  # the same bands, in order: band i holds columns from i * BAND_COLUMNS
            lambda c: _column_fit(
                bands[c.start // BAND_COLUMNS], k, nominal_dark_counts, nu, search_fraction
            ),
            img.shape[1],
        )
    )
    strength, g, dark = (np.concatenate([part[i] for part in parts]) for i in range(3))
    found = (strength >= MIN_STRENGTH) & np.isfinite(g) & np.isfinite(dark)
    g_fill = float(np.nanmedian(g[found])) if found.any() else k
    g = np.where(found, g, g_fill)
    dark = np.where(found, dark, nominal_dark_counts)
    cal = Calibration(g, dark, nu, "estimated")
    moved = 0
    if table is not None:
        offsets = column_offsets(
            cal.to_counts(np.where(np.isfinite(img), img, np.nan)), table, phase_yx
        )
        moved = int(np.count_nonzero(offsets))
        cal = Calibration(g, dark + offsets, nu, "estimated")
    report = {
        "nonlinearity": nu,
        "nonlinearity_scores": dict(zip([float(x) for x in nus], scores, strict=True)),
        "lattice_strength": round(float(np.median(strength)), 4),
        "columns_found": round(float(np.mean(found)), 4),
        "column_offsets_moved": moved,
        **cal.summary(),
    }
    return cal, report


def column_offsets(
    counts: np.ndarray, table: np.ndarray | str, phase_yx: Sequence[int] = (0, 0)
) -> np.ndarray:
    """Integer count offsets per column that put a compressed count image back on its DCT
    lattice (0 where the lattice says nothing).

    A column offset pattern ``delta`` (constant down the lines) adds
    ``sqrt(8) (C delta)[v]`` to coefficient ``F(0, v)`` of every block of its block column.
    Per block column, the phasors ``Z_v = sum_blocks exp(2 pi i F(0, v) / q(0, v))`` score
    any ``delta`` in O(8); ``delta`` in ``{-1, 0, 1}^8`` is searched exhaustively around the
    current one until it no longer moves (at most 3 rounds), ties to the smallest change.
    Returns the offsets to *add* to the dark of each column (its counts move by as much).
    """
    from .jpeg import _as_qtable, dct_matrix

    c = np.asarray(counts, dtype=np.float64)
    q = np.asarray(table, dtype=np.float64) if not isinstance(table, str) else _as_qtable(table)
    q = np.where(np.isfinite(q) & (q > 0), q, 1.0)  # unknown entries: no evidence (step 1)
    h, w = c.shape
    py, px = int(phase_yx[0]) % 8, int(phase_yx[1]) % 8
    nby, nbx = (h - py) // 8, (w - px) // 8
    out = np.zeros(w)
    if nby < 1 or nbx < 1:
        return out
    blocks = c[py : py + 8 * nby, px : px + 8 * nbx].reshape(nby, 8, nbx, 8).transpose(2, 0, 1, 3)
    usable = np.all(np.isfinite(blocks) & (blocks > 0) & (blocks < MAX_COUNT), axis=(2, 3))
    cm = dct_matrix()
    # F(0, v) = (1 / sqrt 8) sum over the block's lines, then the 1-D DCT along the samples
    top = (np.nan_to_num(blocks) - 512.0).sum(axis=2) / np.sqrt(8.0) @ cm.T  # (nbx, nby, 8)
    qv = q[0, :]
    inform = qv >= 2
    z = (np.exp(2j * np.pi * top / qv) * usable[..., None]).sum(axis=1)  # (nbx, 8)
    cands = np.array(np.meshgrid(*([[-1, 0, 1]] * 8), indexing="ij")).reshape(8, -1).T
    # exp(2 pi i (pattern of a candidate) / q) per candidate and frequency; 0 where q says nothing
    cand_phase = np.exp(2j * np.pi * (np.sqrt(8.0) * cands @ cm.T) / qv) * inform
    active = usable.sum(axis=1) >= 4
    delta = np.zeros((nbx, 8))
    for _ in range(3):  # the exhaustive step around the current offsets, all block columns at once
        base = np.exp(2j * np.pi * (np.sqrt(8.0) * delta @ cm.T) / qv)  # (nbx, 8)
        score = np.real((z * base) @ cand_phase.T)  # (nbx, n_cand)
        score -= 1e-6 * np.abs(cands).sum(axis=1)[None, :]  # ties: the smallest step
        step = cands[np.argmax(score, axis=1)] * active[:, None]
        if not step.any():
            break
        delta += step
    out[px : px + 8 * nbx] = delta.reshape(-1)
    return out
