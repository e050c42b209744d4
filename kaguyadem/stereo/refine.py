"""Sub-pixel refinement: dense window Lucas-Kanade along y (:func:`refine_disparity`).

Per pixel, the right image warped by the current disparity field is regressed on the left
window ``(L, 1, G[, G u, G v])`` (``G`` the left y gradient, ``u, v`` the offsets from the
window centre: the slope terms of the affine-adaptive window); the disparity step is the
gradient term over the gain.

Precision (``sigma_px``): the Cramer-Rao precision of a shift between two noisy images,
``sigma^2 = var(residual) / (alpha^2 * sum_w(G_true^2))``. ``var(residual)`` is the window
residual variance (both images' noise; the part of the left noise that the attenuated gain
absorbed is added back, degrees of freedom corrected), ``alpha`` the gain corrected for
the noise in ``L`` and ``sum_w(G_true^2) = sum_w(G^2) / rho_g`` the gradient energy
without the noise that ``G`` carries: ``rho_g = var(G) / (var(G) - n h_g)`` with the left
noise variance ``n`` (a signal-dependent model ``var0 + var_per_dn * DN`` fitted on the
image, or the residual when that is smaller) and ``h_g`` the white-noise gain of the
gradient filter; the variances for ``rho`` are averaged over boxes three windows wide. With
``presmooth_sigma`` the noise is correlated within the window, and ``sigma^2`` is multiplied
by ``f(G (rho * G)) / f(G^2)`` (``rho`` the noise autocorrelation of the smoothing). On
consistent slanted pairs the RMS error (against the truth averaged over the window) is
0.92-1.06 x the RMS sigma from window SNR ~1 to bright, and 94-95 % of the errors are within
2 sigma (``tests/test_stereo.py``, 9-px window).
"""

from __future__ import annotations

import contextvars
import math
from collections.abc import Callable, Mapping
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import cv2
import numpy as np

from ..errors import ImageError
from .common import (
    _as_image,
    _fill_holes,
    _filled,
    _noise_model,
    _NumThreads,
    _presmooth,
    _robust_noise,
)
from .params import MatchParams, make_params
from .splines import _SPLINES, _bspline_coefficients
from .window import _window_system

#: rejection reasons of the refinement, in the order they are tested (a pixel counts under
#: the first that applies): window touches missing data or the image border; no texture
#: (singular window system); too little signal for ``max_signal_sigma_px`` (the precision
#: the window's signal allows with no noise but the DN rounding: flat shadow floors,
#: saturated runs, constant margins and fill); rejected by the coarse matcher's left-right / uniqueness
#: check; refinement hit +-max_refine_px (wrong start); gain outside max_gain_ratio; last
#: step over converge_px + converge_sigma * sigma; ZNCC under min_zncc or min_zncc_ratio of
#: what the noise allows; sigma over max_sigma_px; refined left-right check; sigma over
#: max_sigma_ratio x the pair's median sigma (:func:`~kaguyadem.stereo.validity.
#: relative_precision_mask`); outlier against the neighbourhood median or isolated.
REASONS: tuple[str, ...] = (
    "no_data",
    "no_texture",
    "low_signal",
    "left_right_coarse",
    "refine_limit",
    "gain",
    "not_converged",
    "low_zncc",
    "imprecise",
    "left_right",
    "imprecise_relative",
    "outlier",
)
#: cap of the errors-in-variables factors (window variance over its noise-free part)
_RHO_MAX = 25.0
#: noise variance (DN^2) of rounding to integer DN: the least noise any product carries
_ROUNDING_VAR_DN2 = 1.0 / 12.0


def _ratio(num: np.ndarray, den: np.ndarray, where: np.ndarray, fill: float) -> np.ndarray:
    """``num / den`` where ``where``, ``fill`` elsewhere (nothing divided there)."""
    return np.divide(num, den, out=np.full(num.shape, fill, np.float32), where=where)


class _Refiner:
    """Dense window Lucas-Kanade along y; see :func:`refine_disparity`."""

    def __init__(
        self,
        left: np.ndarray,
        lvalid: np.ndarray,
        right: np.ndarray,
        rvalid: np.ndarray,
        p: MatchParams,
        noise: tuple[float, float] | None = None,
    ) -> None:
        self.p = p
        self.L = left
        self.lvalid_u8 = lvalid.view(np.uint8)
        self.h, self.w = left.shape
        self.hr = right.shape[0]
        order = p.spline_order
        self.order = order
        self.half = (order - 1) // 2
        self.coef = _bspline_coefficients(right, order)
        _, self.poly, deriv = _SPLINES[order]
        # y derivative of the left image's B-spline interpolant (consistent with the warp of
        # the right image, so that Gauss-Newton steps neither over- nor undershoot)
        # (prefilter then derivative in one FIR: correlations compose by convolution)
        grad_fir = np.convolve(_SPLINES[order][0].astype(np.float64), deriv)
        self.G = cv2.filter2D(
            left,
            cv2.CV_32F,
            grad_fir.astype(np.float32).reshape(-1, 1),
            borderType=cv2.BORDER_REFLECT_101,
        )
        # a warped sample at row n uses rows n-half .. n+half+1: all of them must be valid
        self.rvalid_taps = cv2.erode(
            rvalid.astype(np.uint8),
            np.ones((order + 1, 1), np.uint8),
            anchor=(0, self.half),
            borderType=cv2.BORDER_CONSTANT,
            borderValue=0,
        )
        self.noise = _robust_noise(left, lvalid)
        #: noise variance of the (unsmoothed) left DN: var0 + var_per_dn * DN
        self.noise_var = _noise_model(left, lvalid) if noise is None else noise
        # noise variance factors of the smoothed left DN and of its gradient G (white noise
        # through the presmoothing and the gradient FIR: sums of squared impulse responses)
        delta = np.zeros((65, 65), np.float32)
        delta[32, 32] = 1.0
        ds = _presmooth(delta, p.presmooth_sigma)
        self.h_l2 = float(np.sum(ds.astype(np.float64) ** 2))
        dg = cv2.filter2D(ds, cv2.CV_32F, grad_fir.astype(np.float32).reshape(-1, 1))
        self.h_g2 = float(np.sum(dg.astype(np.float64) ** 2))
        lv = left[lvalid] if not lvalid.all() else left.ravel()
        rvv = right[rvalid] if not rvalid.all() else right.ravel()
        sl = float(np.std(lv[:: max(1, lv.size // 200_000)])) if lv.size else 1.0
        sr = float(np.std(rvv[:: max(1, rvv.size // 200_000)])) if rvv.size else 1.0
        #: global gain of right over left (std ratio); used in the first-order window term
        self.gain0 = sr / sl if sl > 0 and sr > 0 else 1.0
        r = p.window // 2
        self.r = r
        self.margin = r + 2 if p.tile_margin is None else p.tile_margin
        if p.weighting == "box":
            self.n_eff = float(p.window * p.window)
        else:
            sig = p.window / 5.0
            self.n_eff = 4.0 * math.pi * sig * sig

    def _correlated_noise_factor(
        self, G: np.ndarray, f: Callable[[np.ndarray], np.ndarray], mean_g2: np.ndarray
    ) -> np.ndarray:
        """Variance factor of the shift estimate for pre-smoothed (spatially correlated) noise.

        The precision formula takes the window's noise as white: ``var(sum_w G n) = var(n)
        sum_w G^2``. Smoothing with ``h`` correlates the noise with ``rho = (h * h) / sum h^2``,
        so that ``var(sum_w G n) = var(n) sum_w G (rho * G)``; the factor is
        ``f(G (rho * G)) / f(G^2)`` (1 for white noise; ``mean_g2`` is ``f(G^2)``, which the
        window system already holds). ``h * h`` of a Gaussian of sigma s is the Gaussian of
        sigma ``s sqrt(2)``.
        """
        s2 = self.p.presmooth_sigma * math.sqrt(2.0)
        g_rho = cv2.GaussianBlur(G, (0, 0), s2, borderType=cv2.BORDER_REFLECT_101)
        g_rho *= np.float32(1.0 / self.h_l2)
        factor = _ratio(f(G * g_rho), mean_g2, mean_g2 > 0, 1.0)
        return np.maximum(factor, np.float32(0.0))

    def _filt(self, a: np.ndarray) -> np.ndarray:
        k = self.p.window
        if self.p.weighting == "box":
            return cv2.blur(a, (k, k), borderType=cv2.BORDER_REFLECT_101)
        return cv2.GaussianBlur(a, (k, k), k / 5.0, borderType=cv2.BORDER_REFLECT_101)

    def tile(
        self,
        y0: int,
        y1: int,
        x0: int,
        x1: int,
        d0_full: np.ndarray,
        cvalid_full: np.ndarray | None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Refine the tile [y0:y1, x0:x1], computed with ``self.margin`` px of context.

        Nothing is divided by zero and nothing overflows (flat windows of shadow floors,
        saturation or fill included); float32 products of the tiny moments of such windows
        may underflow to 0, which is their value, so underflow alone is not reported.
        """
        with np.errstate(under="ignore"):
            return self._tile(y0, y1, x0, x1, d0_full, cvalid_full)

    def _tile(
        self,
        y0: int,
        y1: int,
        x0: int,
        x1: int,
        d0_full: np.ndarray,
        cvalid_full: np.ndarray | None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        p = self.p
        m = self.margin
        ys, ye = max(0, y0 - m), min(self.h, y1 + m)
        xs, xe = max(0, x0 - m), min(self.w, x1 + m)
        hh, ww = ye - ys, xe - xs
        f = self._filt
        f32 = np.float32
        # --- left: centred DN, y gradient and the (constant) window normal matrix
        L = self.L[ys:ye, xs:xe]
        l_mean = f32(np.mean(L))
        L = L - l_mean
        G = self.G[ys:ye, xs:xe]
        sysm = _window_system(L, G, f, p.affine)
        mL, mG, vLL, cLG, vGG = sysm.mL, sysm.mG, sysm.vLL, sysm.cLG, sysm.vGG
        good_det = sysm.good
        # errors in variables: the left DN and its gradient carry the image noise, which
        # inflates their window variances by factors rho >= 1 (and shrinks the fitted gain
        # by rho_l). sigma is the Cramer-Rao precision of the shift with the noise-free
        # gradient energy: sigma^2 = var(residual) / (alpha^2 * sum(G^2) / rho_g), where
        # var(residual) holds both images' noise and alpha = gain * rho_l
        var0, var1 = self.noise_var
        nvar_model = mL + l_mean
        nvar_model *= f32(var1)
        nvar_model += f32(var0)  # noise variance of the left DN at each window's mean DN
        np.maximum(nvar_model, f32(var0), out=nvar_model)  # mean DN < 0 by rounding: var0
        rho_max = f32(_RHO_MAX)
        h_l2, h_g2 = f32(self.h_l2), f32(self.h_g2)

        k3 = 3 * p.window

        def smooth(a: np.ndarray) -> np.ndarray:
            return cv2.blur(a, (k3, k3), borderType=cv2.BORDER_REFLECT_101)

        def rhos(nvar: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
            # window variances over their noise-free parts, from 3x-window averages (the
            # difference of two noisy variances is too noisy in a single window)
            v_g, v_l, nv = smooth(vGG), smooth(vLL), np.maximum(smooth(nvar), f32(0.0))
            # flat boxes (v 0: shadow floors, saturation, margins) get 1 and are rejected as
            # no_texture or low_signal; elsewhere 1 <= rho <= rho_max
            den_g = np.maximum(v_g - nv * h_g2, v_g / rho_max)
            den_l = np.maximum(v_l - nv * h_l2, v_l / rho_max)
            rho_g = _ratio(v_g, den_g, den_g > 0, 1.0)
            rho_l = _ratio(v_l, den_l, den_l > 0, 1.0)
            return rho_g, rho_l

        # --- right: B-spline polynomial planes for the rows the tile can reach
        d0 = d0_full[ys:ye, xs:xe]
        dlo = float(d0.min()) - p.max_refine_px
        dhi = float(d0.max()) + p.max_refine_px
        order, half = self.order, self.half
        r0 = max(0, int(math.floor(ys - dhi)) - half - 1)
        r1 = min(self.hr, int(math.floor(ye - 1 - dlo)) + half + 3)
        ph = r1 - r0 - order  # plane row j <-> tap row n = r0 + half + j
        if ph < 1:
            nan = np.full((y1 - y0, x1 - x0), np.nan, np.float32)
            no_data = np.full(nan.shape, REASONS.index("no_data") + 1, np.uint8)
            return nan, np.zeros_like(nan), nan.copy(), no_data
        coef = self.coef[r0:r1, xs:xe]
        cr = f32(np.mean(coef))
        planes = [
            cv2.filter2D(
                coef,
                cv2.CV_32F,
                self.poly[m].astype(np.float32).reshape(-1, 1),
                anchor=(0, 0),
                borderType=cv2.BORDER_REPLICATE,
            )[:ph]
            for m in range(order + 1)
        ]
        planes[0] -= cr
        mx = np.broadcast_to(np.arange(ww, dtype=np.float32), (hh, ww)).copy()
        # disparities are handled relative to cd (a value of the tile) for float32 precision
        cd = f32(round(float(d0[hh // 2, ww // 2])))
        yrel = np.arange(ys - r0 - half, ye - r0 - half, dtype=np.float32)[:, None] - cd
        jmax = f32(ph - 1)

        def warp(dr: np.ndarray, need_inside: bool) -> tuple[np.ndarray, np.ndarray, Any]:
            q = yrel - dr
            j = np.floor(q)
            q -= j  # fractional part t
            inside = ((j >= 0) & (j <= jmax)) if need_inside else None
            np.clip(j, 0, jmax, out=j)
            v = cv2.remap(planes[order], mx, j, cv2.INTER_NEAREST)
            for m in range(order - 1, -1, -1):
                v *= q
                v += cv2.remap(planes[m], mx, j, cv2.INTER_NEAREST)
            return v, j, inside

        # --- iterations; the last one also gives gain, ZNCC and precision of the window
        d0r = d0 - cd
        dr = d0r.copy()
        g0 = f32(self.gain0)
        g_a = G * g0  # the first-order window term uses the global gain
        lo_d = d0r - f32(p.max_refine_px)
        hi_d = d0r + f32(p.max_refine_px)
        min_a = f32(0.05 * self.gain0)
        for it in range(p.iterations):
            last = it == p.iterations - 1
            qv, jq, inside = warp(dr, last)
            corr = g_a * dr
            qv += corr  # qv ~= right(y' - d[p]) over the window of p (first order)
            mq = f(qv)
            c_lq = f(L * qv)
            c_lq -= mL * mq
            s_gq = f(G * qv)
            c_gq = s_gq - mG * mq
            if sysm.affine:
                # slope terms: covariances of qv with G * (y' - y) and G * (x' - x)
                c_uq = f(sysm.GY * qv)
                c_uq -= sysm.Y * s_gq
                c_uq -= sysm.mGu * mq
                c_vq = f(sysm.GX * qv)
                c_vq -= sysm.X * s_gq
                c_vq -= sysm.mGv * mq
                # eliminate the slope terms: (c_l, c_g) - K (c_u, c_v)
                e_l = c_lq - sysm.k11 * c_uq - sysm.k12 * c_vq
                e_g = c_gq - sysm.k21 * c_uq - sysm.k22 * c_vq
            else:
                e_l, e_g = c_lq, c_gq
            a_new = sysm.s11 * e_l
            a_new += sysm.s12 * e_g
            gam = sysm.s12 * e_l
            gam += sysm.s22 * e_g
            if last:
                # regression residual of qv on (left, 1, gradient[, slope terms]); invariant
                # to the per-window constant times the gradient that separates qv from the
                # exact warp
                v_qq = f(qv * qv)
                v_qq -= mq * mq
                res_var = v_qq - a_new * c_lq - gam * c_gq
                if sysm.affine:
                    # slope parameters theta_b = D^-1 ((c_u, c_v) - B^T (a, gam))
                    b_u = c_uq - sysm.b13 * a_new - sysm.b23 * gam
                    b_v = c_vq - sysm.b14 * a_new - sysm.b24 * gam
                    t_u = sysm.d11 * b_u + sysm.d12 * b_v
                    t_v = sysm.d12 * b_u + sysm.d22 * b_v
                    res_var -= t_u * c_uq + t_v * c_vq
                np.maximum(res_var, 0.0, out=res_var)
                # left noise: the noise model, unless the residual (both images' noise) is
                # smaller (the model also counts fine texture as noise)
                # (a gain beyond 1e4 x g0, near-singular windows rejected as gain, is held
                # there so that its square does not overflow)
                a_c = np.clip(a_new, f32(-1e4) * g0, f32(1e4) * g0)
                nvar = np.minimum(nvar_model, res_var / (f32(1.0) + a_c * a_c) / h_l2)
                rho_g, rho_l = rhos(nvar)
                # the least-squares residual misses the part of the left noise that the
                # attenuated gain absorbed: add it back; degrees of freedom of the fit
                a_f = a_c * rho_l
                res_var += a_f * a_f * nvar * h_l2 * (1.0 - 1.0 / rho_l)
                res_var *= f32(self.n_eff / max(self.n_eff - (5 if sysm.affine else 3), 1.0))
                # ZNCC of the left window with the warp at this window's own disparity:
                # remove the first-order term g0 * dr[p] * G from qv (it depends on the
                # tile's reference cd, which made the quality jump at tile seams)
                gd = dr * g0
                cov = c_lq - gd * cLG
                var_q = v_qq - 2.0 * gd * c_gq + gd * gd * vGG
                zncc = cov / np.sqrt(np.maximum(vLL * var_q, f32(1e-20)))
                # precision per unit residual variance: s22 rho_g / (n_eff alpha^2); a gain
                # near 0 (rejected as gain) is held at 1e-6 g0 so that nothing overflows
                a_abs = np.maximum(np.abs(a_f), f32(1e-6) * g0)
                prec = np.maximum(sysm.s22, f32(0.0)) * f32(1.0 / self.n_eff)
                prec *= rho_g
                prec /= a_abs * a_abs
                if p.presmooth_sigma > 0:
                    prec *= self._correlated_noise_factor(G, f, vGG + mG * mG)
                np.minimum(prec, f32(1e30), out=prec)
                sigma = np.sqrt(res_var * prec)
                # the same with both images' noise at the DN rounding alone: what the
                # window's signal allows at best (flat windows: huge, rejected as low_signal)
                res_sig = f32(1.0) + a_f * a_f
                res_sig *= f32(_ROUNDING_VAR_DN2 * self.h_l2)
                sigma_sig = np.sqrt(res_sig * prec)
                np.maximum(sigma, sigma_sig, out=sigma)
                rok = cv2.remap(
                    self.rvalid_taps[r0 + half : r0 + half + ph, xs:xe], mx, jq, cv2.INTER_NEAREST
                )
            np.maximum(a_new, min_a, out=a_new)
            corr = dr * g0
            gam -= corr
            gam /= a_new
            step = np.clip(gam, -p.max_step_px, p.max_step_px, out=gam)
            dr += step
            np.clip(dr, lo_d, hi_d, out=dr)
        # --- validity (on the tile's core)
        k = p.window
        win_ok = self.lvalid_u8[ys:ye, xs:xe] & rok & inside.view(np.uint8)
        win_ok = cv2.erode(
            win_ok, np.ones((k, k), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=1
        )
        core = np.s_[y0 - ys : y1 - ys, x0 - xs : x1 - xs]
        dr, d0r, step, zncc, sigma, a_f, rho_l, sigma_sig = (
            x[core] for x in (dr, d0r, step, zncc, sigma, a_f, rho_l, sigma_sig)
        )
        # rejection reasons, the first that applies (REASONS order)
        code = np.zeros(dr.shape, np.uint8)

        def reject(reason: str, bad: np.ndarray) -> None:
            code[(code == 0) & bad] = REASONS.index(reason) + 1

        reject("no_data", ~win_ok[core].view(bool))
        reject("no_texture", ~good_det[core])
        reject("no_texture", vLL[core] < f32((p.min_texture_snr * self.noise) ** 2))
        reject("low_signal", ~(sigma_sig <= p.max_signal_sigma_px))
        if cvalid_full is not None:
            reject("left_right_coarse", ~cvalid_full[y0:y1, x0:x1])
        reject("refine_limit", ~(np.abs(dr - d0r) < p.max_refine_px - 1e-3))
        g_lo, g_hi = g0 / f32(p.max_gain_ratio), g0 * f32(p.max_gain_ratio)
        reject("gain", ~((a_f > g_lo) & (a_f < g_hi)))
        reject("not_converged", ~(np.abs(step) <= p.converge_px + p.converge_sigma * sigma))
        # a correct match reaches the ZNCC that the noise allows (~ 1 / rho_l, the noise-free
        # share of the window variance); a chance match of unrelated texture does not
        zncc_min = np.maximum(f32(p.min_zncc), f32(p.min_zncc_ratio) / rho_l)
        reject("low_zncc", ~(zncc >= zncc_min))
        reject("imprecise", ~(sigma <= p.max_sigma_px))
        np.clip(zncc, 0.0, 1.0, out=zncc)
        dr += cd
        return dr, zncc, sigma, code

    def run(
        self,
        d0: np.ndarray,
        cvalid: np.ndarray | None,
        pool: ThreadPoolExecutor | None,
        out: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
        add: float = 0.0,
        codes: np.ndarray | None = None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Refine ``d0``; returns (disparity + add, quality, sigma), written into ``out``.

        ``codes`` (uint8, optional) receives each pixel's rejection reason (0: valid, else
        1 + index in :data:`REASONS`).
        """
        h, w = self.h, self.w

        def spans(n: int, size: int) -> list[tuple[int, int]]:
            res = [(a, min(n, a + size)) for a in range(0, n, size)]
            if len(res) > 1 and res[-1][1] - res[-1][0] < size // 4:
                last = res.pop()
                res[-1] = (res[-1][0], last[1])
            return res

        tiles = [
            (a, b, c, e)
            for a, b in spans(h, self.p.tile_lines)
            for c, e in spans(w, self.p.tile_samples)
        ]
        if out is None:  # np.full: pages touched sequentially before the tile writes
            out = (
                np.full((h, w), np.nan, np.float32),
                np.full((h, w), 0.0, np.float32),
                np.full((h, w), np.nan, np.float32),
            )
        d_out, q_out, s_out = out
        r = self.r
        f32 = np.float32
        border = REASONS.index("no_data") + 1

        def work(t: tuple[int, int, int, int]) -> None:
            a, b, c, e = t
            d, q, sg, code = self.tile(a, b, c, e, d0, cvalid)
            # image borders (reflected windows) are invalid
            if a < r:
                code[: r - a] = border
            if b > h - r:
                code[h - r - a :] = border
            if c < r:
                code[:, : r - c] = border
            if e > w - r:
                code[:, w - r - c :] = border
            valid = code == 0
            nan_or_zero = np.where(valid, f32(0.0), f32(np.nan))
            d += f32(add)
            np.add(d, nan_or_zero, out=d_out[a:b, c:e])
            np.multiply(q, valid, out=q_out[a:b, c:e])
            np.add(sg, nan_or_zero, out=s_out[a:b, c:e])
            if codes is not None:
                codes[a:b, c:e] = code

        if pool is None:
            for t in tiles:
                work(t)
        else:
            # each tile runs in a copy of the caller's context: its np.errstate holds there
            contexts = [contextvars.copy_context() for _ in tiles]
            list(pool.map(lambda ct: ct[0].run(work, ct[1]), zip(contexts, tiles, strict=True)))
        return d_out, q_out, s_out


def count_reasons(codes: np.ndarray) -> dict[str, int]:
    """Pixel counts per rejection reason of a code array of :meth:`_Refiner.run`."""
    counts = np.bincount(codes.ravel(), minlength=len(REASONS) + 1)
    return {name: int(counts[i + 1]) for i, name in enumerate(REASONS)}


def refine_disparity(
    left: np.ndarray,
    right: np.ndarray,
    initial_px: np.ndarray,
    params: MatchParams | Mapping[str, Any] | None = None,
    **overrides: Any,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sub-pixel refinement of an initial disparity (``left[y, x] ~= right[y - d, x]``).

    ``left`` and ``right`` are DN images of the same width (heights may differ; rows are
    indexed from 0 in both). For each pixel the model ``right(y' - d) = alpha*left(y') + beta``
    over a ``window`` x ``window`` neighbourhood (per-window gain and offset, hence
    ZNCC-like) is linearised with the left image's y gradient and solved in closed form from
    box-filtered products; with ``affine`` the disparity is a plane over the window (its
    two gradients are solved for too, so slopes do not bias it); the right image is warped
    by an exact B-spline; a first-order term makes each window act as if shifted by its
    centre pixel's disparity (no smoothing of the field through its neighbours). Steps are
    clamped to ``max_step_px``, the result to ``initial +- max_refine_px``. ``sigma_px``
    is the precision predicted from the image noise and gradients (module docstring).

    Returns ``(disparity_px, quality, sigma_px)``: NaN / 0 / NaN where invalid (see
    :class:`MatchParams` for the tests). ``quality`` is the ZNCC of the refined window.
    """
    p = make_params(params, **overrides)
    lf, lvalid = _filled(_as_image(left, "left"))
    rf, rvalid = _filled(_as_image(right, "right"))
    if lf.shape[1] != rf.shape[1]:
        raise ImageError(f"left and right widths differ ({lf.shape[1]} vs {rf.shape[1]})")
    init = np.asarray(initial_px, dtype=np.float32)
    if init.shape != lf.shape:
        raise ImageError(f"initial disparity shape {init.shape} != left shape {lf.shape}")
    ivalid = np.isfinite(init)
    init = _fill_holes(np.where(ivalid, init, 0).astype(np.float32), ivalid)
    with _NumThreads(p.threads):
        lf_s = _presmooth(lf, p.presmooth_sigma)
        rf_s = _presmooth(rf, p.presmooth_sigma)
        ref = _Refiner(lf_s, lvalid, rf_s, rvalid, p)
    with _NumThreads(1), ThreadPoolExecutor(p.threads) as pool:
        return ref.run(init, ivalid, pool if p.threads > 1 else None)
