"""B-spline tables of the sub-pixel refinement: prefilter, polynomial pieces, derivative."""

from __future__ import annotations

import math

import cv2
import numpy as np


def _bspline(order: int, x: np.ndarray) -> np.ndarray:
    """Centred B-spline of odd ``order`` (3 or 5)."""
    out = np.zeros_like(x, dtype=np.float64)
    for k in range(order + 2):
        out += (-1) ** k * math.comb(order + 1, k) * np.maximum(x + (order + 1) / 2 - k, 0) ** order
    return out / math.factorial(order)


def _spline_tables(order: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(prefilter FIR, polynomial matrix, derivative FIR) of the B-spline of ``order``.

    Interpolation at ``n + t`` (0 <= t < 1) from coefficients ``c``:
    ``v(t) = sum_m t**m * sum_i poly[m, i] * c[n - h + i]`` with ``h = (order - 1) // 2``,
    ``i = 0..order``; the derivative at an integer ``n`` is ``sum_i deriv[i] c[n - h' + i]``.
    """
    half = (order - 1) // 2
    taps = np.arange(-half, half + 2)  # k: c[n + k]
    # sampled B-spline and its inverse (the prefilter), truncated where it is below 1e-7
    n_fft = 512
    kk = np.arange(-(order // 2), order // 2 + 1)
    samples = _bspline(order, kk.astype(np.float64))
    freq = np.fft.rfftfreq(n_fft)
    resp = sum(v * np.cos(2 * np.pi * k * freq) for k, v in zip(kk, samples, strict=True))
    h = np.fft.irfft(1.0 / resp, n=n_fft)
    h = np.concatenate([h[-n_fft // 2 :], h[: n_fft // 2]])
    centre = n_fft // 2
    reach = int(np.max(np.nonzero(np.abs(h) > 2e-6)[0]) - centre)
    fir = h[centre - reach : centre + reach + 1]
    fir = fir / fir.sum()
    # polynomial coefficients of each tap's weight beta(t - k) on t in [0, 1)
    t = np.linspace(0.0, 1.0, 64, endpoint=False)
    poly = np.zeros((order + 1, taps.size))
    for i, k in enumerate(taps):
        coeffs = np.polyfit(t, _bspline(order, t - k), order)  # highest power first
        poly[:, i] = coeffs[::-1]
    poly[np.abs(poly) < 1e-12] = 0.0
    # derivative of the interpolant at integer positions: sum_j c[n + j] beta'(-j)
    eps = 1e-6
    js = np.arange(-(order // 2), order // 2 + 1)
    deriv = (_bspline(order, -js + eps) - _bspline(order, -js - eps)) / (2 * eps)
    deriv[np.abs(deriv) < 1e-9] = 0.0
    return fir.astype(np.float32), poly, deriv


_SPLINES = {order: _spline_tables(order) for order in (3, 5)}


def _bspline_coefficients(img: np.ndarray, order: int) -> np.ndarray:
    """B-spline interpolation coefficients along y (mirror boundary, FIR prefilter)."""
    fir = _SPLINES[order][0]
    return cv2.filter2D(img, cv2.CV_32F, fir.reshape(-1, 1), borderType=cv2.BORDER_REFLECT_101)
