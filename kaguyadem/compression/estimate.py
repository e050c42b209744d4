"""Estimate a DCT quantization table from a decompressed image (its own 8x8 lattice).

A decompressed DCT image still carries its quantization lattice: in the image's own 8x8 block
grid the orthonormal DCT coefficient of frequency ``(u, v)`` of every block is
``F = q[u, v] * k + e`` with an integer level ``k``. ``e`` is the rounding of the
decompressed DN to integers (uniform, variance 1/12 per pixel, so ~0.29 DN RMS per
coefficient in the orthonormal DCT) plus the decoder's own arithmetic. This module reads the
table back from the coefficients.

Method (:func:`estimate_table`):

1. **Grid phase.** For each of the 64 phases ``(dy, dx)`` blocks are transformed and the DC
   and four lowest AC frequencies tested for periodicity (Rayleigh statistic
   ``N |mean exp(2 pi i F / q)|^2`` for steps ``q`` well below the coefficients' spread, so
   that a smooth unquantized distribution scores ~1). The best phase wins; a wrong phase
   mixes blocks and shows no lattice. Crops and shifted products are thus handled.
2. **Blocks** touching an invalid pixel (NaN or ``valid == False``) or holding a pixel at a
   clip value (``<= min_dn`` or ``>= max_dn``) are dropped: clipping moves a block off its
   lattice.
3. **Per frequency, a likelihood for every integer step** ``q = 1 .. max_step`` and for "no
   lattice" (:mod:`kaguyadem.compression.lattice`: smooth prior, quantization cells, rounding
   noise). A step and its divisors (``q/2``, ``q/3`` fit every point too) are told apart by
   the prior, which expects points between the nodes of a too-fine lattice.
4. **Confidence** is the posterior probability of the best step (uniform prior over the steps
   and "no lattice", log-likelihood divided by :data:`TEMPER`), capped at :data:`WEAK_CAP`
   where the evidence is thin (fewer than :data:`MIN_NONZERO` non-zero levels) or blurred
   (fitted noise above :data:`SIGMA_INFLATION` x sqrt(1/12) DN), and capped for *every*
   entry when DC does not show its lattice anchored at the level shift (below).

Limits (the estimator says so with low confidence; it does not guess):

* **Per-pixel calibration after decompression** (flat field, gain, dark offset, resampling)
  blurs or rescales the lattice. A rescaled lattice can fit a *wrong* integer step exactly
  (a gain of 1.02 turns step 50 into 51), so blur alone is no guard. DC is the check: its
  lattice is anchored at the level shift (512 for TC DN), and any gain or offset moves or
  smears it. When DC is not identified with confidence >= 0.9 at the level shift, or fits an
  offset lattice much better (``dc_offset``), or the DN are not integers, every entry is
  capped at 0.5 (``dc_anchored``/``integer_dn`` False). Measured on DRV_S100 (tests):
  per-pixel gains uniform in 1.01-1.03 (float or re-rounded), a smooth 1-3 % flat field, a
  constant gain of 1.02 and an offset of -7 DN leave no entry at >= 0.9. Not caught: a DN
  offset that leaves DC on a lattice anchored at one of the tried level shifts (e.g. -7 DN
  with SF008S_A's DC step 3; every step then stays right, an offset does not touch AC), and
  a gain whose rescaled DC lattice lands exactly on an anchored integer lattice.
* **Small steps (1-3)** are resolved only where many blocks carry non-zero levels: with
  0.29 DN noise a step of 1 is a weak periodicity, and a step of 2 or 3 must be told from 1.
* **All-zero frequencies** (every level zero, typical at high frequencies of strong tables
  and dark scenes) are not identifiable: the image only says that each unquantized
  coefficient was below half the step, and it does not show those coefficients, so the
  implied lower bound is 1; the entry is NaN with ``all_zero`` True. A dequantization that
  keeps zero coefficients at zero does not depend on the value filled in there.
* The level shift must be the coder's: a wrong one leaves DC unanchored and so caps
  everything. By default 512 (TC DN) is tried first, then 0, 128, 256, 1024 and 2048.

Several products compressed with the same table are combined by adding their per-frequency
log-likelihoods over the steps (:func:`combine_estimates`), which resolves steps that no
single product does. :func:`resolve_table` serves ``apply``: the registered table when the
label names one, otherwise the combined estimate of both images. :func:`estimate_yaml`
writes an entry in the registry's YAML format (``source: estimated``).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..errors import TableError
from .lattice import SIGMA_FLOOR_DN, dc_offset_gain, frequency_evidence

#: Natural-order (row-major) index of each zig-zag position 0..63 (JPEG order).
ZIGZAG: np.ndarray = np.array(
    sorted(range(64), key=lambda i: (i // 8 + i % 8, (i // 8) if (i // 8 + i % 8) % 2 else (i % 8)))
)

#: Fitted noise above this multiple of :data:`SIGMA_FLOOR_DN` caps an entry's confidence.
SIGMA_INFLATION: float = 1.4
#: Fewer non-zero levels than this cap an entry's confidence.
MIN_NONZERO: int = 12
#: Confidence cap for thin, blurred or non-integer evidence.
WEAK_CAP: float = 0.5
#: The log-likelihood is divided by this before the posterior (model misfit, dependence).
TEMPER: float = 4.0
#: Confidence at and above which an entry counts as identified.
CONFIDENT: float = 0.9

_PHASE_BLOCKS_COARSE = 400  # blocks per phase when ranking all 64 phases
_PHASE_BLOCKS = 4000  # blocks per phase when re-scoring the best four
_OTHER_SHIFTS = (0.0, 128.0, 256.0, 1024.0, 2048.0)  # tried when 512 does not anchor DC
_OFFSET_PENALTY = 30.0  # nats on DC an off-anchor lattice must gain to count as an offset
_PHASE_FREQS = (0, 1, 8, 9, 2)  # DC, (0,1), (1,0), (1,1), (0,2) in natural order


@dataclass
class TableEstimate:
    """A quantization table estimated from one or more decompressed images.

    Attributes:
        table: 8x8 float, natural order; the most probable step where the coefficients show
            a lattice, NaN where they do not (all-zero frequencies, blurred lattices).
        confidence: 8x8 in [0, 1], the (capped) posterior probability of ``table``'s step;
            0 where ``table`` is NaN. Trust entries with ``confidence >= 0.9``.
        lower_bound: 8x8, the smallest step with a posterior >= 1 % of the best step's
            (at most ``table``; ~1 for all-zero frequencies: the image implies no more).
        all_zero: 8x8 bool, every block's level was zero (step not identifiable).
        phase: block-grid phase ``(dy, dx)`` of each image: the first whole block starts at
            row ``dy``, column ``dx``.
        n_blocks: blocks used per image (not touching invalid or clipped pixels).
        integer_dn: whether every image held integer DN (False caps confidence).
        dc_anchored: whether DC showed its lattice at the level shift (False caps
            confidence: the DN were rescaled or offset after decompression).
        dc_offset: DC fits a lattice off the level shift much better (an offset was added).
        level_shift: the level shift DC was anchored at (one image; None when combined).
        sources: where each image came from (paths, for the registry entry).
        log_likelihood: (64, max_step + 1) per frequency (natural order); column 0 is "no
            lattice", column q the step q. Summed by :func:`combine_estimates`.
        sigma_dn: (64, max_step + 1) fitted noise RMS (DN) for each hypothesis.
        n_nonzero: (64, max_step + 1) non-zero levels for each step.
    """

    table: np.ndarray
    confidence: np.ndarray
    lower_bound: np.ndarray
    all_zero: np.ndarray
    phase: list[tuple[int, int]]
    n_blocks: list[int]
    integer_dn: bool
    dc_anchored: bool = True
    dc_offset: bool = False
    level_shift: float | None = None
    sources: list[str] = field(default_factory=list)
    log_likelihood: np.ndarray = field(default_factory=lambda: np.zeros((64, 1)), repr=False)
    sigma_dn: np.ndarray = field(default_factory=lambda: np.zeros((64, 1)), repr=False)
    n_nonzero: np.ndarray = field(default_factory=lambda: np.zeros((64, 1)), repr=False)

    def identified(self, min_confidence: float = CONFIDENT) -> np.ndarray:
        """8x8 bool: entries reported with at least ``min_confidence``."""
        return np.isfinite(self.table) & (self.confidence >= min_confidence)

    def filled_table(self) -> np.ndarray:
        """A full 8x8 int table for the registry: every gap filled, see :func:`fill_table`."""
        return fill_table(self.table)


# --------------------------------------------------------------------------- helpers


def _dct_basis() -> np.ndarray:
    from .jpeg import dct_matrix

    c = dct_matrix()
    return np.kron(c, c)  # F.ravel() = kron(C, C) @ block.ravel()


def _blocks(image: np.ndarray, ok: np.ndarray, dy: int, dx: int, limit: int | None) -> np.ndarray:
    """(n, 64) pixel blocks of ``image`` at phase (dy, dx) whose pixels are all ``ok``."""
    h, w = image.shape
    hb, wb = (h - dy) // 8, (w - dx) // 8
    if hb <= 0 or wb <= 0:
        return np.zeros((0, 64))
    sub = image[dy : dy + 8 * hb, dx : dx + 8 * wb]
    good = ok[dy : dy + 8 * hb, dx : dx + 8 * wb].reshape(hb, 8, wb, 8).all(axis=(1, 3))
    blocks = sub.reshape(hb, 8, wb, 8).transpose(0, 2, 1, 3).reshape(hb * wb, 64)
    blocks = blocks[good.ravel()]
    if limit is not None and len(blocks) > limit:
        blocks = blocks[np.linspace(0, len(blocks) - 1, limit).astype(np.int64)]
    return blocks.astype(np.float64)


def find_phase(image: np.ndarray, ok: np.ndarray) -> tuple[tuple[int, int], float, float]:
    """Block-grid phase ``(dy, dx)`` of ``image``, its score and the runner-up's score.

    ``ok`` marks usable pixels. The score is the summed Rayleigh periodicity of the DC and
    four lowest AC frequencies (see the module docstring); a level shift does not change it.
    All 64 phases are ranked on a few hundred blocks, the best four re-scored on more.
    """
    basis = _dct_basis()[list(_PHASE_FREQS)].T

    def score(phases: list[int], limit: int) -> np.ndarray:
        out = np.zeros(len(phases))
        for i, ph in enumerate(phases):
            blocks = _blocks(image, ok, ph // 8, ph % 8, limit)
            if len(blocks) >= 16:
                out[i] = _phase_score(blocks @ basis)
        return out

    coarse = score(list(range(64)), _PHASE_BLOCKS_COARSE)
    top = [int(i) for i in np.argsort(coarse)[::-1][:4]]
    fine = score(top, _PHASE_BLOCKS)
    order = np.argsort(fine)[::-1]
    return (top[order[0]] // 8, top[order[0]] % 8), float(fine[order[0]]), float(fine[order[1]])


def _phase_score(coeff: np.ndarray) -> float:
    """Summed best Rayleigh periodicity of a few low frequencies (steps << their spread)."""
    score = 0.0
    n = len(coeff)
    for f in range(coeff.shape[1]):
        c = coeff[:, f]
        spread = float(np.std(c))
        qs = np.arange(1, min(64, int(spread / 4.0)) + 1)
        if qs.size:
            z = np.exp((2j * np.pi / qs)[:, None] * c[None, :]).mean(axis=1)
            score += n * float(np.max(np.abs(z) ** 2))
    return score


def _summarise(
    ll: np.ndarray,
    sig: np.ndarray,
    nnz: np.ndarray,
    *,
    phase: list[tuple[int, int]],
    n_blocks: list[int],
    integer_dn: bool,
    sources: list[str],
    dc_offset: bool = False,
) -> TableEstimate:
    """Posterior over the steps of every frequency -> table, confidence, bounds."""
    logpost = ll / TEMPER
    logpost = logpost - logpost.max(axis=1, keepdims=True)
    post = np.exp(logpost)
    post /= post.sum(axis=1, keepdims=True)
    best = np.argmax(post, axis=1)
    rows = np.arange(64)
    conf = post[rows, best].copy()
    best_nnz = nnz[rows, best]
    all_zero = (best > 0) & (best_nnz == 0)
    table = np.where((best > 0) & ~all_zero, best, np.nan).astype(np.float64)
    weak = (best_nnz < MIN_NONZERO) | (sig[rows, best] > SIGMA_INFLATION * SIGMA_FLOOR_DN)
    conf = np.where(weak, np.minimum(conf, WEAK_CAP), conf)
    conf = np.where(np.isnan(table), 0.0, conf)
    # DC is anchored at the level shift: a lattice there proves the DN scale and offset are
    # those of the decoder. Without it (a gain or offset after decompression) nothing is sure.
    dc_anchored = bool(conf[0] >= CONFIDENT) and not dc_offset
    if not (integer_dn and dc_anchored):
        conf = np.minimum(conf, WEAK_CAP)
    support = post[:, 1:] >= 0.01 * post[rows, best][:, None]
    lower = np.argmax(support, axis=1) + 1.0
    lower = np.where(support.any(axis=1), lower, 1.0)
    return TableEstimate(
        table=table.reshape(8, 8),
        confidence=np.clip(conf, 0.0, 1.0).reshape(8, 8),
        lower_bound=lower.reshape(8, 8),
        all_zero=all_zero.reshape(8, 8),
        phase=list(phase),
        n_blocks=list(n_blocks),
        integer_dn=integer_dn,
        dc_anchored=dc_anchored,
        dc_offset=dc_offset,
        sources=list(sources),
        log_likelihood=ll,
        sigma_dn=sig,
        n_nonzero=nnz,
    )


def estimate_table(
    dn: np.ndarray,
    *,
    max_dn: float | None = None,
    min_dn: float = 0.0,
    level_shift: float | None = None,
    valid: np.ndarray | None = None,
    phase: tuple[int, int] | None = None,
    max_step: int = 255,
    max_blocks: int | None = 20000,
    source: str = "",
) -> TableEstimate:
    """Estimate the quantization table of a decompressed DCT image.

    Args:
        dn: 2-D image of decompressed DN as stored (integers; NaN = invalid), any crop.
        max_dn: upper clip of the decoder (default :data:`kaguyadem.compression.jpeg.DEFAULT_MAX_DN`);
            blocks with a pixel at or above it are dropped, as are blocks with a pixel at or
            below ``min_dn``.
        min_dn: lower clip of the decoder (0).
        level_shift: the coder's level shift; only DC depends on it. Default: 512
            (:data:`kaguyadem.compression.jpeg.DEFAULT_LEVEL_SHIFT`), and if DC is not anchored there,
            the first of 0, 128, 256, 1024, 2048 that anchors it.
        valid: optional bool mask of usable pixels (in addition to finite DN).
        phase: block-grid phase ``(dy, dx)`` if known; found from the image by default.
        max_step: the largest step considered (255: baseline JPEG).
        max_blocks: use at most this many usable blocks, evenly spaced (bounds the time on
            full 3208 x 4656 products, ~233k blocks; ``None``: all).
        source: where the image came from (kept in the result for the registry entry).

    Returns:
        A :class:`TableEstimate` (``table``, ``confidence``, ``lower_bound``, ``all_zero``,
        ``phase``, the per-frequency evidence). Entries with ``confidence >= 0.9`` are the
        ones to trust; see the module docstring for what lowers confidence.
    """
    from ..errors import ImageError
    from .jpeg import DEFAULT_LEVEL_SHIFT, DEFAULT_MAX_DN

    image = np.asarray(dn, dtype=np.float64)
    if image.ndim != 2 or min(image.shape) < 16:
        raise ImageError(f"estimate_table needs a 2-D image of at least 16 x 16, got {image.shape}")
    hi = DEFAULT_MAX_DN if max_dn is None else float(max_dn)
    shift = DEFAULT_LEVEL_SHIFT if level_shift is None else float(level_shift)
    finite = np.isfinite(image)
    ok = finite & (image > min_dn) & (image < hi)
    if valid is not None:
        mask = np.asarray(valid, dtype=bool)
        if mask.shape != image.shape:
            raise ImageError(f"valid mask shape {mask.shape} differs from image {image.shape}")
        ok &= mask
    values = image[finite]
    integer_dn = bool(np.array_equal(values, np.rint(values)))
    if phase is None:
        phase, _, _ = find_phase(np.where(finite, image, 0.0), ok)
    dy, dx = int(phase[0]) % 8, int(phase[1]) % 8
    blocks = _blocks(np.where(finite, image, 0.0), ok, dy, dx, max_blocks)
    coeff = (blocks - shift) @ _dct_basis().T
    ll = np.zeros((64, max_step + 1))
    sig = np.zeros((64, max_step + 1))
    nnz = np.zeros((64, max_step + 1), dtype=np.int64)
    for f in range(64):
        ll[f], sig[f], nnz[f] = frequency_evidence(coeff[:, f], dc=f == 0, max_step=max_step)
    summary = dict(
        phase=[(dy, dx)],
        n_blocks=[len(blocks)],
        integer_dn=integer_dn,
        sources=[source] if source else [],
    )
    est = _summarise(ll, sig, nnz, dc_offset=_dc_offset(coeff[:, 0], ll[0], max_step), **summary)
    # the default level shift did not anchor DC: try the other shifts a coder may have used
    for other in () if level_shift is not None or est.dc_anchored else _OTHER_SHIFTS:
        dc = coeff[:, 0] + 8.0 * (shift - other)
        ll[0], sig[0], nnz[0] = frequency_evidence(dc, dc=True, max_step=max_step)
        trial = _summarise(ll, sig, nnz, dc_offset=_dc_offset(dc, ll[0], max_step), **summary)
        if trial.dc_anchored:
            trial.level_shift = other
            return trial
    est.level_shift = shift
    return est


def _dc_offset(dc: np.ndarray, ll_dc: np.ndarray, max_step: int) -> bool:
    """Whether DC fits a lattice off the level shift much better than one on it."""
    step = int(np.argmax(ll_dc))
    return bool(step and dc.size and dc_offset_gain(dc, step, max_step) > _OFFSET_PENALTY)


def combine_estimates(estimates: list[TableEstimate]) -> TableEstimate:
    """One estimate from several images compressed with the same table.

    The per-frequency log-likelihoods over the steps are added (the images are independent
    evidence), non-zero level counts added, noise RMS pooled by block count; the posterior,
    caps and table are then recomputed as for one image.
    """
    if not estimates:
        raise TableError("combine_estimates needs at least one estimate")
    widths = {e.log_likelihood.shape for e in estimates}
    if len(widths) != 1:
        raise TableError(f"estimates made with different max_step: {sorted(widths)}")
    ll = np.sum([e.log_likelihood for e in estimates], axis=0)
    nnz = np.sum([e.n_nonzero for e in estimates], axis=0)
    weights = np.array([max(sum(e.n_blocks), 1) for e in estimates], dtype=np.float64)
    var = np.sum([w * e.sigma_dn**2 for w, e in zip(weights, estimates, strict=True)], axis=0)
    return _summarise(
        ll,
        np.sqrt(var / weights.sum()),
        nnz,
        phase=[p for e in estimates for p in e.phase],
        n_blocks=[n for e in estimates for n in e.n_blocks],
        integer_dn=all(e.integer_dn for e in estimates),
        sources=[s for e in estimates for s in e.sources],
        dc_offset=any(e.dc_offset for e in estimates),
    )


def fill_table(table: np.ndarray) -> np.ndarray:
    """A full 8x8 int table: NaN entries filled by a neighbour-based guess.

    In zig-zag order each gap takes the larger of its filled upper and left neighbours
    (steps tend to grow with frequency); a gap at DC takes the median of the known entries
    (1 if none). Fills are guesses: their confidence stays 0. For an all-zero frequency
    the value does not change a dequantization that keeps zero coefficients at zero.
    """
    known = np.asarray(table, dtype=np.float64).ravel()
    out = known.copy()
    finite = known[np.isfinite(known)]
    for i in ZIGZAG:
        if np.isfinite(out[i]):
            continue
        u, v = divmod(int(i), 8)
        near = [
            out[j] for j in ((u - 1) * 8 + v if u else -1, u * 8 + v - 1 if v else -1) if j >= 0
        ]
        out[i] = max(near) if near else (float(np.median(finite)) if finite.size else 1.0)
    return np.clip(np.rint(out), 1, 65535).astype(np.int64).reshape(8, 8)


def estimate_yaml(est: TableEstimate, name: str, description: str = "") -> str:
    """The estimate as a registry YAML file (one entry, ``source: estimated``).

    ``values`` is :meth:`TableEstimate.filled_table` (the registry needs 64 positive
    integers); ``confidence`` (8 rows) is 0 where a value is a fill, ``all_zero`` marks
    frequencies whose levels were all zero, ``estimated_from`` names the products.
    """
    import json

    values = est.filled_table()
    n_conf = int(est.identified().sum())
    text = description or (
        f"Estimated from {len(est.sources) or len(est.n_blocks)} decompressed product(s) by "
        f"kaguyadem.compression.estimate: {n_conf} of 64 entries with confidence >= {CONFIDENT}; "
        "the others are the most probable step or, where no step shows, a neighbour-based "
        "fill (confidence 0). Check the confidence before relying on an entry."
    )
    lines = [
        "# Quantization table estimated from decompressed images (kaguyadem estimate-table).",
        "# Format of kaguyadem/data/qtables.yaml; usable as compression.table_file.",
        "tables:",
        f"  - name: {json.dumps(name)}",
        "    source: estimated",
        f"    description: {json.dumps(' '.join(text.split()))}",
        f"    estimated_from: {json.dumps(list(est.sources))}",
        f"    phase: {json.dumps([list(p) for p in est.phase])}",
        "    values:",
        *(f"      - [{', '.join(f'{int(v):3d}' for v in row)}]" for row in values),
        "    confidence:",
        *(f"      - [{', '.join(f'{v:.3f}' for v in row)}]" for row in est.confidence),
        "    all_zero:",
        *(f"      - [{', '.join(str(int(v)) for v in row)}]" for row in est.all_zero),
    ]
    return "\n".join(lines) + "\n"


def cap_column_row(estimate: TableEstimate, cap: float = WEAK_CAP) -> TableEstimate:
    """``estimate`` (of raw counts recovered *without* the table,
    :func:`kaguyadem.compression.recover.estimate_calibration`) with its top row ``(0, v)``
    capped at ``cap`` confidence.

    Those coefficients carry the per-column count offsets that only the table resolves
    (:func:`kaguyadem.compression.recover.column_offsets`): on synthetic onboard products
    two of them (DC and ``(0, 4)``) came out confident and wrong (``docs/onboard.md``). The
    other rows are untouched."""
    from dataclasses import replace

    conf = np.array(estimate.confidence, dtype=np.float64, copy=True)
    conf[0, :] = np.minimum(conf[0, :], float(cap))
    return replace(estimate, confidence=conf)


def resolve_table(
    label: Any,
    dn_tc1: np.ndarray,
    dn_tc2: np.ndarray | None,
    *,
    allow_estimate: bool = True,
    max_dn: float | None = None,
    column_row_unresolved: bool = False,
) -> tuple[str | np.ndarray, dict[str, Any]]:
    """The quantization table for ``apply``: registered if known, else estimated.

    Args:
        label: the TC1 product's :class:`~kaguyadem.io.pds.TCLabel` (its ``q_table_id``).
        dn_tc1, dn_tc2: the two decompressed images (stored DN, NaN invalid; ``dn_tc2`` None:
            one product alone).
        allow_estimate: if False, an unregistered table raises :class:`TableError`.
        max_dn: the decoder's upper clip (see :func:`estimate_table`).
        column_row_unresolved: the images are raw counts recovered without the table (the
            onboard chain): the top row's confidence is capped (:func:`cap_column_row`).

    Returns:
        ``(table, info)``: the registry name and ``{"table", "source": "registry", ...}``,
        or a full 8x8 int array (:func:`fill_table` of the combined estimate of both images)
        and ``info`` with ``source: "estimated"``, the confidence, the phases and a
        one-line ``message`` for the log and info.json.
    """
    from .jpeg import registry, table_source

    name = getattr(label, "q_table_id", None)
    path = getattr(label, "path", None)
    if not name:
        raise TableError("not a compressed product (Q_TABLE_ID = N/A): no table to resolve", path)
    if name in registry():
        return name, {"table": name, "source": "registry", "table_source": table_source(name)}
    if not allow_estimate:
        raise TableError(
            f"quantization table {name!r} is not in the registry and estimation is off; "
            "give a table file (compression.table_file / --table-file) that holds it",
            path,
        )
    images = {"tc1": dn_tc1} if dn_tc2 is None else {"tc1": dn_tc1, "tc2": dn_tc2}
    est = combine_estimates(
        [estimate_table(dn, max_dn=max_dn, source=name) for name, dn in images.items()]
    )
    if column_row_unresolved:
        est = cap_column_row(est)
    filled = est.filled_table()
    n_conf = int(est.identified().sum())
    info = {
        "table": name,
        "source": "estimated",
        "values": filled.tolist(),
        "confidence": np.round(est.confidence, 3).tolist(),
        "all_zero": est.all_zero.astype(int).tolist(),
        "n_confident": n_conf,
        "phase": [list(p) for p in est.phase],
        "message": (
            f"quantization table {name!r} is not registered: estimated from both images "
            f"({n_conf}/64 entries with confidence >= {CONFIDENT}, the rest guessed)"
        ),
    }
    return filled, info
