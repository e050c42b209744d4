"""The least-squares blend of the ``dequant`` predictor planes (rule ``dequant_gain``'s fit).

A table's blend predicts the residual ``r = d_c - d_u`` as ``sum_k (w_k + sum_j u_jk z_j) P_k``:
the predictor planes ``P_k`` (:func:`kaguyadem.dequant.weights.predictor_planes`) with weights
``w_k`` that may vary linearly with standardised covariates ``z_j``
(:mod:`kaguyadem.dequant.covariates`). The fit runs on pixel samples: :func:`sample_pixels`
keeps a pair's pixels where every plane is finite (a seeded random subset of them above a
cap, so that full-size scenes fit in bounded memory), and :func:`blend_weights` solves the
normal equations in float64, accumulated over chunks of rows, so the design matrix of
``K (1 + J)`` columns is never held whole.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np

__all__ = ["blend_predict", "blend_weights", "sample_pixels"]

#: Rows of the design matrix built at once (float64: 8 MB per column).
CHUNK_ROWS: int = 1_000_000


def sample_pixels(
    planes: Sequence[np.ndarray],
    target: np.ndarray,
    covariates: Sequence[np.ndarray] = (),
    max_pixels: int | None = None,
    seed: int = 0,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One pair's fit samples: ``(P (K, n) float32, r (n,) float32, Z (J, n) float32)``.

    The pixels where the target, every plane and every covariate are finite, in raster order;
    with more than ``max_pixels`` of them, a random subset of ``max_pixels`` (``seed``), still
    in raster order.
    """
    t = np.asarray(target, np.float32).ravel()
    p = [np.asarray(x, np.float32).ravel() for x in planes]
    z = [np.asarray(x, np.float32).ravel() for x in covariates]
    ok = np.isfinite(t)
    for x in p + z:
        ok &= np.isfinite(x)
    idx = np.flatnonzero(ok)
    if max_pixels is not None and idx.size > max_pixels:
        idx = np.sort(np.random.default_rng(seed).choice(idx, int(max_pixels), replace=False))

    def stack(xs: list[np.ndarray]) -> np.ndarray:
        return np.stack([x[idx] for x in xs]) if xs else np.zeros((0, idx.size), np.float32)

    return stack(p).astype(np.float32), t[idx], stack(z).astype(np.float32)


def _design(x: Sequence[np.ndarray], zs: Sequence[np.ndarray], rows: slice) -> np.ndarray:
    """Rows ``rows`` of the design matrix ``[x_1 .. x_K, x_1 z_1 .. x_K z_1, .., x_K z_J]``."""
    base = np.stack([np.asarray(c[rows], np.float64) for c in x], axis=1)
    parts = [base] + [base * np.asarray(z[rows], np.float64)[:, None] for z in zs]
    return np.concatenate(parts, axis=1)


def _chunks(n: int) -> Iterator[slice]:
    for start in range(0, n, CHUNK_ROWS):
        yield slice(start, min(n, start + CHUNK_ROWS))


def blend_weights(
    x: Sequence[np.ndarray], target: np.ndarray, zs: Sequence[np.ndarray] = ()
) -> np.ndarray:
    """Least-squares weights of the design ``[x, x z_1, .., x z_J]`` against ``target``:
    ``(K (1 + J),)`` float64, the ``K`` base weights first, then ``K`` per covariate.

    ``x`` and ``zs`` are equal-length sample vectors (:func:`sample_pixels`); the normal
    equations are accumulated in float64 over :data:`CHUNK_ROWS` rows and solved by
    ``numpy.linalg.lstsq`` (a column that repeats another gets a minimum-norm share).
    """
    t = np.asarray(target)
    m = len(x) * (1 + len(zs))
    xtx = np.zeros((m, m))
    xtt = np.zeros(m)
    for rows in _chunks(t.size):
        d = _design(x, zs, rows)
        xtx += d.T @ d
        xtt += d.T @ np.asarray(t[rows], np.float64)
    return np.linalg.lstsq(xtx, xtt, rcond=None)[0]


def blend_predict(
    x: Sequence[np.ndarray], weights: np.ndarray, zs: Sequence[np.ndarray] = ()
) -> np.ndarray:
    """The blend's prediction at the samples (float64), for weights of :func:`blend_weights`."""
    n = len(x[0]) if len(x) else 0
    out = np.empty(n)
    for rows in _chunks(n):
        out[rows] = _design(x, zs, rows) @ np.asarray(weights, np.float64)
    return out
