"""Cross-track (sample) offset: its least-squares estimate from a refined disparity and the
resampling of an image across track (8-tap Lanczos)."""

from __future__ import annotations

import math

import cv2
import numpy as np

from .common import _filled


def shift_columns(image: np.ndarray, shift: float) -> np.ndarray:
    """Resample across track: ``out[:, x] = image[:, x - shift]`` (8-tap Lanczos).

    NaN marks invalid pixels; output pixels whose taps touch NaN or fall outside are NaN.
    """
    img = np.asarray(image, dtype=np.float32)
    k = math.floor(shift)
    f = shift - k
    filled, valid = _filled(img)
    if f > 1e-6:
        # out(x) = img(x - f) = sum_j w_j img(x + j), j = -4..3, w_j = lanczos4(f + j)
        j = np.arange(-4, 4, dtype=np.float64)
        u = f + j
        w = np.sinc(u) * np.sinc(u / 4.0)
        w = (w / w.sum()).astype(np.float32)
        res = cv2.filter2D(
            filled, -1, w.reshape(1, -1), anchor=(4, 0), borderType=cv2.BORDER_REFLECT_101
        )
        bad = cv2.dilate(
            (~valid).astype(np.uint8), np.ones((1, 8), np.uint8), anchor=(4, 0)
        ).astype(bool)
        bad[:, :4] = True
        bad[:, -4:] = True
    else:
        res = filled.copy()
        bad = ~valid
    out = np.full_like(res, np.nan)
    outbad = np.ones(res.shape, bool)
    w_ = res.shape[1]
    if k >= 0:
        out[:, k:] = res[:, : w_ - k]
        outbad[:, k:] = bad[:, : w_ - k]
    else:
        out[:, : w_ + k] = res[:, -k:]
        outbad[:, : w_ + k] = bad[:, -k:]
    out[outbad] = np.nan
    return out


def _cross_track_update(
    left: np.ndarray,
    right: np.ndarray,
    disparity: np.ndarray,
    c0: float,
    window: int,
    iterations: int = 3,
) -> float:
    """Least-squares global cross-track offset ``c`` of ``left[y, x] ~= right[y - d, x - c]``.

    ``disparity`` is a refined along-track disparity (NaN invalid) in the left geometry, the
    images are the same width (``right`` may have more lines). Per window the warped right
    image is regressed on the left one (gain, offset) and the residual on both left
    gradients (so that along-track errors of ``disparity`` in anisotropic texture do not
    leak into the cross-track estimate); the global update is the precision-weighted mean
    of the per-window cross-track terms.
    """
    h, w = left.shape
    ok0 = np.isfinite(disparity)
    if ok0.sum() < 1000:
        return c0
    d = np.where(ok0, disparity, 0).astype(np.float32)
    mx = np.broadcast_to(np.arange(w, dtype=np.float32), (h, w))
    my = np.arange(h, dtype=np.float32)[:, None] - d
    lx = np.zeros_like(left)
    lx[:, 1:-1] = (left[:, 2:] - left[:, :-2]) * np.float32(0.5)
    ly = np.zeros_like(left)
    ly[1:-1] = (left[2:] - left[:-2]) * np.float32(0.5)

    def f(a: np.ndarray) -> np.ndarray:
        return cv2.blur(a, (window, window), borderType=cv2.BORDER_REFLECT_101)

    ml = f(left)
    vl = f(left * left) - ml * ml
    lx -= f(lx)
    ly -= f(ly)
    sxx, sxy, syy = f(lx * lx), f(lx * ly), f(ly * ly)
    det = sxx * syy - sxy * sxy
    ok = ok0 & (vl > 1e-3 * float(np.median(vl[ok0]) + 1e-12)) & (det > 1e-6 * sxx * syy + 1e-12)
    ok[:window] = ok[-window:] = False
    ok[:, : window + 4] = ok[:, -window - 4 :] = False
    det[~ok] = 1.0
    c = c0
    for _ in range(iterations):
        rw = cv2.remap(right, (mx - np.float32(c)), my, cv2.INTER_CUBIC)
        mr = f(rw)
        a = (f(left * rw) - ml * mr) / np.maximum(vl, 1e-6)
        res = rw - a * left - (mr - a * ml)
        sxr, syr = f(lx * res), f(ly * res)
        u = (syy * sxr - sxy * syr) / det / np.maximum(a, 1e-3)  # cross-track term, px
        weight = det / np.maximum(syy, 1e-12) * a * a  # its inverse variance (up to noise)
        good = ok & (a > 0.05) & np.isfinite(u) & (np.abs(u) < 2.0)
        wsum = float(np.sum(weight[good]))
        if not wsum > 0:
            break
        step = float(np.sum((weight * u)[good])) / wsum
        c += float(np.clip(step, -1.0, 1.0))
        if abs(step) < 1e-3:
            break
    return c
