"""Global offset of a pair (phase correlation + Fourier-shift least squares) and the crop of
the pair to its overlap."""

from __future__ import annotations

import math

import cv2
import numpy as np

from ..errors import PairError
from .common import _as_image, _filled
from .params import Offset, Overlap


def _taper(shape: tuple[int, int], frac: float = 0.1) -> np.ndarray:
    def one(n: int) -> np.ndarray:
        w = np.ones(n)
        m = max(1, int(n * frac))
        ramp = 0.5 - 0.5 * np.cos(np.pi * (np.arange(m) + 0.5) / m)
        w[:m] = ramp
        w[n - m :] = ramp[::-1]
        return w

    return (one(shape[0])[:, None] * one(shape[1])[None, :]).astype(np.float32)


def _phase_correlation(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float]:
    """Shift (dy, dx) with ``a[y, x] ~= b[y - dy, x - dx]`` and the peak height."""
    ha, wa = a.shape
    hb, wb = b.shape
    ph = cv2.getOptimalDFTSize(ha + hb)
    pw = cv2.getOptimalDFTSize(wa + wb)
    fa = np.zeros((ph, pw), np.float32)
    fb = np.zeros((ph, pw), np.float32)
    fa[:ha, :wa] = (a - a.mean()) * _taper(a.shape)
    fb[:hb, :wb] = (b - b.mean()) * _taper(b.shape)
    spec = np.fft.rfft2(fa) * np.conj(np.fft.rfft2(fb))
    mag = np.abs(spec)
    top = float(mag.max())
    if not top > 0:
        return 0.0, 0.0, 0.0
    spec /= mag + 1e-12 * top
    corr = np.fft.irfft2(spec, s=(ph, pw))
    py, px = np.unravel_index(int(np.argmax(corr)), corr.shape)
    peak = float(corr[py, px])

    def sub(c_m: float, c_0: float, c_p: float) -> float:
        den = c_m - 2.0 * c_0 + c_p
        return 0.0 if den >= 0 else float(np.clip(0.5 * (c_m - c_p) / den, -0.5, 0.5))

    dy = py + sub(corr[(py - 1) % ph, px], peak, corr[(py + 1) % ph, px])
    dx = px + sub(corr[py, (px - 1) % pw], peak, corr[py, (px + 1) % pw])
    if dy > ph / 2:
        dy -= ph
    if dx > pw / 2:
        dx -= pw
    return float(dy), float(dx), peak


def _fourier_shift(img: np.ndarray, dy: float, dx: float) -> np.ndarray:
    """``out[y, x] = img(y - dy, x - dx)`` (periodic)."""
    h, w = img.shape
    ky = np.fft.fftfreq(h)[:, None]
    kx = np.fft.rfftfreq(w)[None, :]
    spec = np.fft.rfft2(img) * np.exp(-2j * np.pi * (ky * dy + kx * dx))
    return np.fft.irfft2(spec, s=(h, w)).astype(np.float32)


def _refine_translation(
    a: np.ndarray, b: np.ndarray, dy: float, dx: float, iterations: int = 5
) -> tuple[float, float, float]:
    """Least-squares refinement of ``a[y, x] ~= g * b[y - dy, x - dx] + o`` (same-size crops).

    Returns (dy, dx, zncc) with the Fourier-shifted ``b``; border weights taper to 0.
    """
    w = _taper(a.shape, 0.15)
    gy, gx = np.gradient(a.astype(np.float64))
    a64 = a.astype(np.float64)
    design = np.stack([a64, np.ones_like(a64), gy, gx], -1).reshape(-1, 4)
    wd = design * w.reshape(-1, 1)
    normal = wd.T @ design
    zncc = float("nan")
    for _ in range(iterations):
        bs = _fourier_shift(b, dy, dx).astype(np.float64)
        rhs = wd.T @ bs.ravel()
        try:
            alpha, _, gam_y, gam_x = np.linalg.solve(normal, rhs)
        except np.linalg.LinAlgError:
            break
        if not abs(alpha) > 1e-6:
            break
        sy, sx = gam_y / alpha, gam_x / alpha
        dy += float(np.clip(sy, -1, 1))
        dx += float(np.clip(sx, -1, 1))
        if abs(sy) < 1e-4 and abs(sx) < 1e-4:
            break
    bs = _fourier_shift(b, dy, dx).astype(np.float64)
    am = a64 - np.average(a64, weights=w)
    bm = bs - np.average(bs, weights=w)
    den = math.sqrt(float(np.sum(w * am * am) * np.sum(w * bm * bm)))
    if den > 0:
        zncc = float(np.sum(w * am * bm) / den)
    return dy, dx, zncc


def estimate_offset(
    left: np.ndarray,
    right: np.ndarray,
    *,
    downsample: int = 8,
    refine: bool = True,
    refine_size: int = 512,
) -> Offset:
    """Global offset of a pair, ``left[y, x] ~= right[y - lines, x - samples]``.

    Phase correlation (zero-padded, tapered, whitened) of the pair downsampled by
    ``downsample`` (reduced automatically for small images) gives the integer offset; with
    ``refine`` a least-squares Fourier-shift fit on a central ``refine_size`` crop of the
    overlap at full resolution makes it sub-pixel (lines and samples) and gives ``score``
    (ZNCC of the aligned crop). For a real pair ``lines`` is a mean over the crop's
    terrain; ``samples`` is the cross-track misregistration. Raises
    :class:`~kaguyadem.errors.PairError` when the images do not overlap.
    """
    lf, lv = _filled(_as_image(left, "left"))
    rf, rv = _filled(_as_image(right, "right"))
    for name, img, valid in (("left", lf, lv), ("right", rf, rv)):
        if not valid.any():
            raise PairError(f"the {name} image has no valid pixels")
        if float(np.ptp(img[valid])) == 0.0:
            raise PairError(f"the {name} image has no texture (constant DN)")
    f = int(max(1, min(downsample, min(*lf.shape, *rf.shape) // 64)))
    if f > 1:
        ls = cv2.resize(lf, (lf.shape[1] // f, lf.shape[0] // f), interpolation=cv2.INTER_AREA)
        rs = cv2.resize(rf, (rf.shape[1] // f, rf.shape[0] // f), interpolation=cv2.INTER_AREA)
    else:
        ls, rs = lf, rf
    dy, dx, _ = _phase_correlation(ls, rs)
    lines, samples = dy * f, dx * f
    score = float("nan")
    if refine:
        n, m = int(round(lines)), int(round(samples))
        y0, y1 = max(0, n), min(lf.shape[0], rf.shape[0] + n)
        x0, x1 = max(0, m), min(lf.shape[1], rf.shape[1] + m)
        if y1 - y0 < 16 or x1 - x0 < 16:
            raise PairError(
                f"images do not overlap (offset {lines:.0f} lines, {samples:.0f} samples)"
            )
        hh = min(refine_size, y1 - y0)
        ww = min(refine_size, x1 - x0)
        cy0 = y0 + (y1 - y0 - hh) // 2
        cx0 = x0 + (x1 - x0 - ww) // 2
        a = lf[cy0 : cy0 + hh, cx0 : cx0 + ww]
        b = rf[cy0 - n : cy0 - n + hh, cx0 - m : cx0 - m + ww]
        ry, rx, _ = _phase_correlation(a, b)
        if abs(ry) > 2 * f or abs(rx) > 2 * f:
            ry, rx = 0.0, 0.0
        ry, rx, score = _refine_translation(a, b, ry, rx)
        if abs(ry) < hh / 4 and abs(rx) < ww / 4:
            lines, samples = n + ry, m + rx
    return Offset(lines=float(lines), samples=float(samples), score=float(score))


def crop_to_overlap(
    left: np.ndarray, right: np.ndarray, offset: Offset, *, margin: int = 0
) -> tuple[np.ndarray, np.ndarray, Overlap]:
    """Crop a pair to its overlap with the integer part of ``offset`` removed.

    ``left_c`` holds the left lines/samples that have a counterpart in ``right`` at the
    integer offset (n, m) = (round(offset.lines), round(offset.samples)); ``right_c`` the
    matching right lines, extended by ``margin`` lines on both ends where available (so
    that a matcher can search +-margin; then heights differ). With ``margin=0``
    ``left_c[y, x] ~= right_c[y - r, x - s]`` where ``r = offset.lines - n`` and
    ``s = offset.samples - m`` are the residual (sub-pixel) offsets; in general a crop
    disparity ``d_c`` maps back as ``D = d_c + meta.left_line0 - meta.right_line0``.
    """
    hl, wl = left.shape
    hr, wr = right.shape
    n, m = int(round(offset.lines)), int(round(offset.samples))
    y0, y1 = max(0, n), min(hl, hr + n)
    x0, x1 = max(0, m), min(wl, wr + m)
    if y1 - y0 < 8 or x1 - x0 < 8:
        raise PairError(
            f"images do not overlap at offset {offset.lines:.1f} lines, {offset.samples:.1f} samples"
        )
    ry0 = max(0, y0 - n - margin)
    ry1 = min(hr, y1 - n + margin)
    meta = Overlap(
        left_line0=y0,
        left_sample0=x0,
        right_line0=ry0,
        right_sample0=x0 - m,
        lines_n=y1 - y0,
        samples_n=x1 - x0,
        right_lines_n=ry1 - ry0,
        offset_lines=n,
        offset_samples=m,
        residual_lines=float(offset.lines - n),
        residual_samples=float(offset.samples - m),
    )
    return left[y0:y1, x0:x1], right[ry0:ry1, x0 - m : x1 - m], meta
