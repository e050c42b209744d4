"""The per-pixel window system of the refinement: moments of ``(L, 1, G, G u, G v)`` and the
rows of its inverse that give the gain and the disparity term (slope-following windows)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np


@dataclass
class _WindowSystem:
    """Per-pixel window normal matrix of the regression of the warped right image on
    ``(left, 1, G[, G u, G v])`` (``G`` the left y gradient, ``u, v`` the line and sample
    offsets from the window centre), reduced to the rows of gain and disparity term.

    With the slope terms (``affine``) the 4 x 4 centred covariance ``[[A, B], [B^T, D]]``
    (A: left and gradient, D: the two slope terms) is solved by its Schur complement: the
    gain and disparity term are ``S^-1 ((c_l, c_g) - K (c_u, c_v))`` with ``K = B D^-1`` and
    ``S = A - K B^T``; ``s11, s12, s22`` are ``S^-1``.
    """

    mL: np.ndarray
    mG: np.ndarray
    vLL: np.ndarray
    cLG: np.ndarray
    vGG: np.ndarray
    s11: np.ndarray
    s12: np.ndarray
    s22: np.ndarray
    good: np.ndarray
    affine: bool
    Y: Any = None
    X: Any = None
    GY: Any = None
    GX: Any = None
    mGu: Any = None
    mGv: Any = None
    k11: Any = None
    k12: Any = None
    k21: Any = None
    k22: Any = None
    b13: Any = None
    b14: Any = None
    b23: Any = None
    b24: Any = None
    d11: Any = None
    d12: Any = None
    d22: Any = None


def _window_system(
    L: np.ndarray, G: np.ndarray, f: Callable[[np.ndarray], np.ndarray], affine: bool
) -> _WindowSystem:
    """Window moments and the reduced inverse normal matrix (see :class:`_WindowSystem`).

    ``L`` is the (tile-centred) left DN, ``G`` its y gradient, ``f`` the window filter. The
    slope moments use coordinates centred in the tile, ``f(G * Y) - Y * f(G)`` etc. (float32:
    they cancel by at most (tile size / window size)^2 ~ 1e3, the filter sums in float64).
    """
    f32 = np.float32
    G2 = G * G
    LG = L * G
    mL = f(L)
    mG = f(G)
    sLG = f(LG)
    sG2 = f(G2)
    vLL = f(L * L) - mL * mL
    cLG = sLG - mL * mG
    vGG = sG2 - mG * mG
    if not affine:
        det = vLL * vGG - cLG * cLG
        good = det > 1e-6 * (vLL * vGG + 1e-12)
        det[~good] = 1.0
        inv = f32(1.0) / det
        return _WindowSystem(mL, mG, vLL, cLG, vGG, vGG * inv, -cLG * inv, vLL * inv, good, False)
    hh, ww = L.shape
    Y = np.arange(hh, dtype=f32)[:, None] - f32(hh // 2)
    X = np.arange(ww, dtype=f32)[None, :] - f32(ww // 2)
    GY, GX = G * Y, G * X
    G2Y, G2X = G2 * Y, G2 * X
    mGu = f(GY) - Y * mG
    mGv = f(GX) - X * mG
    sG2Y, sG2X = f(G2Y), f(G2X)
    # covariances of L, G with the slope terms, and of the slope terms
    c13 = f(LG * Y) - Y * sLG - mL * mGu
    c14 = f(LG * X) - X * sLG - mL * mGv
    c23 = sG2Y - Y * sG2 - mG * mGu
    c24 = sG2X - X * sG2 - mG * mGv
    c33 = f(G2Y * Y) - f32(2.0) * Y * sG2Y + (Y * Y) * sG2 - mGu * mGu
    c34 = f(G2Y * X) - X * sG2Y - Y * sG2X + (X * Y) * sG2 - mGu * mGv
    c44 = f(G2X * X) - f32(2.0) * X * sG2X + (X * X) * sG2 - mGv * mGv
    det_d = c33 * c44 - c34 * c34
    good = det_d > 1e-6 * (c33 * c44 + 1e-30)
    det_d[~good] = 1.0
    inv_d = f32(1.0) / det_d
    d11, d12, d22 = c44 * inv_d, -c34 * inv_d, c33 * inv_d
    # K = B D^-1 with B = [[c13, c14], [c23, c24]]
    k11 = c13 * d11 + c14 * d12
    k12 = c13 * d12 + c14 * d22
    k21 = c23 * d11 + c24 * d12
    k22 = c23 * d12 + c24 * d22
    a11 = vLL - (k11 * c13 + k12 * c14)
    a12 = cLG - (k11 * c23 + k12 * c24)
    a22 = vGG - (k21 * c23 + k22 * c24)
    det = a11 * a22 - a12 * a12
    good &= det > 1e-6 * (np.abs(a11 * a22) + 1e-30)
    det[~good] = 1.0
    inv = f32(1.0) / det
    return _WindowSystem(
        mL,
        mG,
        vLL,
        cLG,
        vGG,
        a22 * inv,
        -a12 * inv,
        a11 * inv,
        good,
        True,
        Y=Y,
        X=X,
        GY=GY,
        GX=GX,
        mGu=mGu,
        mGv=mGv,
        k11=k11,
        k12=k12,
        k21=k21,
        k22=k22,
        b13=c13,
        b14=c14,
        b23=c23,
        b24=c24,
        d11=d11,
        d12=d12,
        d22=d22,
    )
