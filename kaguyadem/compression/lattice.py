"""Per-frequency likelihood of every quantization step (the lattice model).

Used by :mod:`kaguyadem.compression.estimate`. One frequency's orthonormal DCT coefficients ``c``
(DN, one per 8x8 block) are modelled as: an unquantized coefficient from a smooth prior
(Laplacian around 0 for AC, its scale fitted by maximum likelihood for each step; a normal of
the observed mean and spread for DC), quantized to the cells of step ``q``, plus Gaussian
noise of RMS ``sigma`` (profiled over :data:`SIGMA_GRID_DN`; the floor is the rounding of
decompressed DN to integers, sqrt(1/12) DN) and an :data:`OUTLIER` floor.

The smooth prior separates a step from its divisors: ``q/2`` and ``q/3`` fit every point as
well as ``q`` but predict points between the lattice nodes that are not there; a multiple
``2q`` leaves the odd levels off its lattice. For steps < 12 each coefficient may come from
its nearest cell or either neighbour; from 12 on the nearest cell alone, which makes the
likelihood separable into level counts and a histogram of residuals (screened on a
subsample, the best steps recomputed on all coefficients). Steps above twice the largest
coefficient (every level zero) share one likelihood.
"""

from __future__ import annotations

import math

import numpy as np
from scipy.special import ndtr

#: Rounding floor of the coefficient noise for integer DN: sqrt(1/12) DN.
SIGMA_FLOOR_DN: float = math.sqrt(1.0 / 12.0)
#: Noise RMS values (DN) the likelihood is profiled over.
SIGMA_GRID_DN: tuple[float, ...] = (0.27, 0.3, 0.34, 0.4, 0.5, 0.65, 0.85, 1.1, 1.6, 2.4)
#: Weight of the uniform outlier component.
OUTLIER: float = 1e-3


def _laplace_fit(k: np.ndarray) -> float:
    """ML ``t = exp(-q / 2b)`` of a Laplacian of scale ``b`` quantized to the levels ``k``.

    Cells of step ``q``: ``P(0) = 1 - t``, ``P(+-a) = (1 - t^2) t^(2a - 1) / 2``; the
    likelihood of the observed levels is maximised in closed form (a quadratic in ``t``).
    """
    a = np.abs(k)
    n0 = float(np.count_nonzero(a == 0))
    nnz = float(a.size) - n0
    s = float(a.sum()) - 0.5 * nnz
    if s <= 0.0:
        return 0.0
    big_a = n0 + 2.0 * nnz + 2.0 * s
    t = (-n0 + math.sqrt(n0 * n0 + 8.0 * s * big_a)) / (2.0 * big_a)
    return min(max(t, 1e-300), 1.0 - 1e-12)


def _laplace_lp(levels: np.ndarray, t: float) -> np.ndarray:
    """Log cell probabilities of ``levels`` under the quantized Laplacian ``t``."""
    a = np.abs(levels)
    if t <= 0.0:
        return np.where(a == 0, 0.0, -745.0)
    lognz = math.log((1.0 - t * t) / 2.0)
    return np.where(a == 0, math.log1p(-t), lognz + (2.0 * a - 1.0) * math.log(t))


def _normal_logp(k: np.ndarray, q: int, mean: float, sd: float) -> np.ndarray:
    """Log probabilities of the cells ``k`` of step ``q`` under a normal(mean, sd)."""
    zlo = (q * (k - 0.5) - mean) / sd
    zhi = (q * (k + 0.5) - mean) / sd
    p = np.where(zlo > 0, ndtr(-zlo) - ndtr(-zhi), ndtr(zhi) - ndtr(zlo))
    return np.log(np.maximum(p, 1e-300))


_SIGMAS = np.asarray(SIGMA_GRID_DN)
_CHUNK = 24  # steps evaluated together in the separable path
_SCREEN = 2500  # large coefficients above which steps >= 12 are screened on a subsample
_EXACT_TOP = 8  # screened steps recomputed exactly
_SIGMA_SAMPLE = 1200  # coefficients on which the noise RMS of a small step is chosen
_HIST_BIN = 0.02  # DN, residual histogram of the separable path
_HIST_MAX = 16.0  # DN; beyond, every noise model of the grid is ~0


_SEPARABLE_FROM = 12  # steps from which neighbouring cells are negligible (noise <= 2.4 DN)
_NBINS = int(_HIST_MAX / _HIST_BIN) + 1
_CENTRES = (np.arange(_NBINS) + 0.5) * _HIST_BIN
_DENS = np.exp(-0.5 * (_CENTRES[None, :] / _SIGMAS[:, None]) ** 2) / (
    _SIGMAS[:, None] * math.sqrt(2.0 * math.pi)
)
_DENS[:, -1] = 0.0  # the overflow bin: far from the lattice


def _separable_ll(
    c: np.ndarray,
    qs: np.ndarray,
    prior: tuple[bool, float, float],
    small: tuple[int, np.ndarray],
    weight: float = 1.0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Log-likelihood, noise RMS and non-zero levels for steps ``qs`` (all >= 12).

    The nearest cell alone explains each coefficient, so the likelihood splits into the
    prior's cell probabilities (from level counts) and the residuals' noise term (from a
    histogram of ``|residual|``). ``c`` are the coefficients with ``|c| >= 6`` DN, each
    counted ``weight`` times (a subsample when screening); ``small = (n, histogram of
    |c|)`` summarises the others, which sit in cell 0 for every step >= 12.
    """
    dc, mean, sd = prior
    n_small, hist_small = small
    q = qs.astype(np.float64)[:, None]
    k = np.rint(c[None, :] / q)
    r = np.abs(c[None, :] - q * k)
    a = np.abs(k)
    nnz = weight * np.count_nonzero(a, axis=1)
    if dc:
        logp_sum = weight * _normal_logp(k, q, mean, sd).sum(axis=1)
        logp_sum += n_small * _normal_logp(np.zeros((len(qs), 1)), q, mean, sd)[:, 0]
    else:
        n0 = n_small + weight * c.size - nnz
        s = weight * a.sum(axis=1) - 0.5 * nnz
        big_a = n0 + 2.0 * nnz + 2.0 * s
        with np.errstate(invalid="ignore", divide="ignore"):
            t = (-n0 + np.sqrt(n0 * n0 + 8.0 * s * big_a)) / (2.0 * big_a)
            t = np.clip(np.where(s > 0, t, 0.0), 0.0, 1.0 - 1e-12)
            logt = np.log(np.maximum(t, 1e-300))
            logp_sum = np.where(
                s > 0,
                n0 * np.log1p(-t) + nnz * np.log((1.0 - t * t) / 2.0) + 2.0 * s * logt,
                0.0,
            )
    idx = np.minimum(r / _HIST_BIN, _NBINS - 1).astype(np.int64)
    idx += (np.arange(len(qs)) * _NBINS)[:, None]
    hist = np.bincount(idx.ravel(), minlength=len(qs) * _NBINS).reshape(len(qs), _NBINS)
    term = _noise_term(weight * hist + hist_small[None, :], qs)
    best = np.argmax(term, axis=1)
    rows = np.arange(len(qs))
    return logp_sum + term[rows, best], _SIGMAS[best], np.rint(nnz).astype(np.int64)


_LOG_NOISE: dict[int, np.ndarray] = {}


def _noise_term(hist: np.ndarray, qs: np.ndarray) -> np.ndarray:
    """(n_steps, n_sigmas) noise log-likelihood of residual histograms ``hist``."""
    key = int(qs[0]) * 1000 + len(qs)
    table = _LOG_NOISE.get(key)
    if table is None:  # log((1 - eps) N(r; sigma) + eps / q) per step, sigma and bin
        table = np.log(
            (1.0 - OUTLIER) * _DENS[None, :, :] + OUTLIER / qs.astype(np.float64)[:, None, None]
        )
        _LOG_NOISE[key] = table
    return np.einsum("qb,qsb->qs", hist, table)


def _lattice_ll(
    c: np.ndarray, q: int, dc: bool, mean: float, sd: float
) -> tuple[float, float, int]:
    """Log-likelihood of a small step ``q`` (profiled over noise), noise RMS, non-zero levels.

    Each coefficient may come from its nearest cell or either neighbour (the noise is not
    small against the step).
    """
    k = np.rint(c / q)
    r = c - q * k
    nnz = int(np.count_nonzero(k))
    if dc:
        logp = _normal_logp(k, q, mean, sd)
        lp_lo, lp_hi = _normal_logp(k - 1, q, mean, sd), _normal_logp(k + 1, q, mean, sd)
    else:
        t = _laplace_fit(k)
        logp, lp_lo, lp_hi = _laplace_lp(k, t), _laplace_lp(k - 1, t), _laplace_lp(k + 1, t)
    terms = (logp, lp_lo, lp_hi, r)
    sigmas = _SIGMAS
    if c.size > _SIGMA_SAMPLE:  # choose the noise RMS on a subsample
        pick = np.linspace(0, c.size - 1, _SIGMA_SAMPLE).astype(np.int64)
        j = int(np.argmax(_mixture_ll(tuple(x[pick] for x in terms), q, sigmas)))
        sigmas = _SIGMAS[j : j + 1]
    ll = _mixture_ll(terms, q, sigmas)
    best = int(np.argmax(ll))
    return float(ll[best]), float(sigmas[best]), nnz


def _mixture_ll(
    terms: tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray], q: int, sigmas: np.ndarray
) -> np.ndarray:
    """Log-likelihood per noise RMS of the three-cell mixture (nearest cell, neighbours)."""
    logp, lp_lo, lp_hi, r = terms
    s = sigmas[:, None]
    norm = 1.0 / (s * math.sqrt(2.0 * math.pi))
    f = (
        np.exp(logp - 0.5 * (r / s) ** 2)
        + np.exp(lp_lo - 0.5 * ((r + q) / s) ** 2)
        + np.exp(lp_hi - 0.5 * ((r - q) / s) ** 2)
    ) * norm
    return np.log((1.0 - OUTLIER) * f + OUTLIER * np.exp(logp) / q).sum(axis=1)


def _separable_steps(
    c: np.ndarray,
    qs: np.ndarray,
    prior: tuple[bool, float, float],
    ll: np.ndarray,
    sig: np.ndarray,
    nnz: np.ndarray,
) -> None:
    """Fill ``ll``, ``sig``, ``nnz`` at the steps ``qs`` (>= 12).

    With more than :data:`_SCREEN` large coefficients, all steps are first screened on an
    evenly spaced subsample and the best :data:`_EXACT_TOP` recomputed on all of them.
    """
    is_small = np.abs(c) < 0.5 * _SEPARABLE_FROM
    small_abs = np.abs(c[is_small])
    hist_small = np.bincount(
        np.minimum(small_abs / _HIST_BIN, _NBINS - 1).astype(np.int64), minlength=_NBINS
    ).astype(np.float64)
    small = (int(is_small.sum()), hist_small)
    large = c[~is_small]
    sample, weight = large, 1.0
    if large.size > _SCREEN:
        sample = large[np.linspace(0, large.size - 1, _SCREEN).astype(np.int64)]
        weight = large.size / _SCREEN
    for q0 in range(0, len(qs), _CHUNK):
        part = qs[q0 : q0 + _CHUNK]
        ll[part], sig[part], nnz[part] = _separable_ll(sample, part, prior, small, weight)
    if weight > 1.0:
        top = qs[np.argsort(ll[qs])[::-1][:_EXACT_TOP]]
        ll[top], sig[top], nnz[top] = _separable_ll(large, top, prior, small, 1.0)


def frequency_evidence(
    c: np.ndarray, *, dc: bool, max_step: int = 255
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Log-likelihood of every step for one frequency's coefficients ``c`` (DN).

    Returns ``(ll, sigma_dn, n_nonzero)``, each of length ``max_step + 1``: index 0 is "no
    lattice" (the smooth prior alone), index ``q`` the step ``q``.
    """
    c = np.asarray(c, dtype=np.float64)
    ll = np.zeros(max_step + 1)
    sig = np.zeros(max_step + 1)
    nnz = np.zeros(max_step + 1, dtype=np.int64)
    if c.size == 0:
        return ll, sig, nnz
    mean, sd = float(c.mean()), max(float(c.std()), SIGMA_FLOOR_DN)
    if dc:
        ll[0] = float((-0.5 * ((c - mean) / sd) ** 2 - math.log(sd * math.sqrt(2 * math.pi))).sum())
    else:
        b = max(float(np.abs(c).mean()), SIGMA_FLOOR_DN)
        ll[0] = float((-np.abs(c) / b - math.log(2.0 * b)).sum())
    sig[0] = float(c.std())
    zero_from = int(2.0 * float(np.abs(c).max())) + 2  # every level is 0 from this step on
    last = min(max_step, zero_from)
    for q in range(1, min(last, _SEPARABLE_FROM - 1) + 1):
        ll[q], sig[q], nnz[q] = _lattice_ll(c, q, dc, mean, sd)
    if last >= _SEPARABLE_FROM:
        _separable_steps(c, np.arange(_SEPARABLE_FROM, last + 1), (dc, mean, sd), ll, sig, nnz)
    if last < max_step:  # every level zero: the same likelihood for all larger steps
        ll[last + 1 :], sig[last + 1 :], nnz[last + 1 :] = ll[last], sig[last], nnz[last]
    return ll, sig, nnz


def dc_offset_gain(c: np.ndarray, step: int, max_step: int) -> float:
    """Log-likelihood gained on DC by letting its lattice sit off the level shift.

    An offset (or gain) applied after decompression moves the DC lattice ``q k`` to
    ``q k + o``; anchored at 0 it then looks like a divisor of ``q``. Multiples ``m * step``
    of the anchored best step are tried with their circular-mean offset (nearest cell,
    normal prior, noise profiled) on up to :data:`_SCREEN` coefficients. Offsets below 0.5
    are ignored: rounding half up biases DC by a few hundredths (flat blocks), while an
    offset of ``d`` DN moves it by ``8 d``.
    """
    c = c[np.linspace(0, c.size - 1, min(c.size, _SCREEN)).astype(np.int64)]
    mean, sd = float(c.mean()), max(float(c.std()), SIGMA_FLOOR_DN)

    def ll(q: int, o: float) -> float:
        k = np.rint((c - o) / q)
        r = np.abs(c - o - q * k)
        logp = _normal_logp(k, q, mean - o, sd)[None, :]
        dens = np.exp(-0.5 * (r[None, :] / _SIGMAS[:, None]) ** 2) / (
            _SIGMAS[:, None] * math.sqrt(2.0 * math.pi)
        )
        return float(np.max((logp + np.log((1.0 - OUTLIER) * dens + OUTLIER / q)).sum(axis=1)))

    anchored = ll(step, 0.0)
    best = anchored
    for q in range(step, max_step + 1, step):
        o = q * float(np.angle(np.exp(2j * np.pi * c / q).mean())) / (2.0 * np.pi)
        if abs(o) >= 0.5:  # a DN offset moves DC by 8x its value; sub-DN biases are rounding
            best = max(best, ll(q, o))
    return best - anchored
