"""Small helpers shared by the stereo modules: input checks, NaN filling, noise estimate,
thread control, hole filling, pre-smoothing and row sampling."""

from __future__ import annotations

import math

import cv2
import numpy as np

from ..errors import ImageError


def _as_image(a: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(a)
    if arr.ndim != 2 or min(arr.shape) < 8:
        raise ImageError(f"{name} must be a 2-D image of at least 8x8 pixels, got {arr.shape}")
    if not np.issubdtype(arr.dtype, np.number) or np.iscomplexobj(arr):
        raise ImageError(f"{name} must be real-valued, got dtype {arr.dtype}")
    out = np.ascontiguousarray(arr, dtype=np.float32)
    if not np.isfinite(out).all():
        out = np.where(np.isfinite(out), out, np.float32(np.nan)).astype(np.float32)
    return out


def _filled(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(copy with NaN replaced by the valid mean, validity mask)."""
    valid = np.isfinite(a)
    if valid.all():
        return a, valid
    fill = float(np.mean(a[valid])) if valid.any() else 0.0
    return np.where(valid, a, np.float32(fill)).astype(np.float32), valid


def _robust_noise(dn: np.ndarray, valid: np.ndarray) -> float:
    """Noise sigma (DN) from the MAD of the cross-track second difference."""
    step = max(1, dn.size // 400_000)
    rows = dn[::step]
    vrows = valid[::step]
    d2 = rows[:, :-2] - 2.0 * rows[:, 1:-1] + rows[:, 2:]
    ok = vrows[:, :-2] & vrows[:, 1:-1] & vrows[:, 2:]
    vals = d2[ok]
    if vals.size < 16:
        return 1.0
    mad = float(np.median(np.abs(vals - np.median(vals))))
    return max(1.4826 * mad / math.sqrt(6.0), 1e-3)


class _NumThreads:
    """Temporarily set OpenCV's thread count."""

    def __init__(self, n: int) -> None:
        self.n = n

    def __enter__(self) -> None:
        self.old = cv2.getNumThreads()
        cv2.setNumThreads(self.n)

    def __exit__(self, *exc: object) -> None:
        cv2.setNumThreads(self.old)


def _fill_holes(d: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Fill invalid entries smoothly from the valid ones (normalized convolution pyramid)."""
    if valid.all():
        return d
    if not valid.any():
        return np.zeros_like(d, dtype=np.float32)
    v = valid.astype(np.float32)
    num = np.where(valid, d, 0).astype(np.float32)
    out = d.astype(np.float32, copy=True)
    # small holes: a 7x7 normalized box
    s_num = cv2.blur(num, (7, 7), borderType=cv2.BORDER_CONSTANT)
    s_den = cv2.blur(v, (7, 7), borderType=cv2.BORDER_CONSTANT)
    todo = ~valid
    ok = todo & (s_den > 1e-3)
    out[ok] = s_num[ok] / s_den[ok]
    todo &= ~ok
    if todo.any():
        # large holes: normalized averages on a pyramid, from the finest level that has data
        levels = []
        n_, v_ = num, v
        while min(n_.shape) > 2:
            size = (max(1, n_.shape[1] // 2), max(1, n_.shape[0] // 2))
            n_ = cv2.resize(n_, size, interpolation=cv2.INTER_AREA)
            v_ = cv2.resize(v_, size, interpolation=cv2.INTER_AREA)
            levels.append((n_, v_))
        fill = None
        for n_, v_ in reversed(levels):
            est = n_ / np.maximum(v_, 1e-6)
            if fill is not None:
                up = cv2.resize(fill, (n_.shape[1], n_.shape[0]), interpolation=cv2.INTER_LINEAR)
                est = np.where(v_ > 1e-3, est, up)
            elif not (v_ > 1e-3).all():
                est = np.where(v_ > 1e-3, est, float(np.median(d[valid])))
            fill = est.astype(np.float32)
        up = cv2.resize(fill, (d.shape[1], d.shape[0]), interpolation=cv2.INTER_LINEAR)
        out[todo] = up[todo]
    return out


def _presmooth(a: np.ndarray, sigma: float) -> np.ndarray:
    if sigma <= 0:
        return a
    return cv2.GaussianBlur(a, (0, 0), sigma, borderType=cv2.BORDER_REFLECT_101)


def _sample_rows(field_: np.ndarray, yq: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``field_`` at rows ``yq`` (same columns); NaN outside."""
    h, w = field_.shape
    n = np.floor(yq)
    t = (yq - n).astype(np.float32)
    n = n.astype(np.int64)
    inside = (n >= 0) & (n <= h - 2)
    n = np.clip(n, 0, h - 2)
    col = np.arange(w)[None, :]
    a = field_[n, col]
    b = field_[n + 1, col]
    out = a + t * (b - a)
    out[~inside] = np.nan
    return out


def _noise_model(dn: np.ndarray, valid: np.ndarray, bins: int = 8) -> tuple[float, float]:
    """Signal-dependent noise ``var(DN) = var0 + var_per_dn * DN`` (shot + read noise).

    From the cross-track second difference ``d2 = a[x-1] - 2 a[x] + a[x+1]`` (white noise:
    ``var(d2) = 6 var``), binned by the local mean DN in ``bins`` quantile bins; each bin's
    variance is a robust (MAD) estimate, the line is a least-squares fit through them with
    both terms >= 0. Falls back to a constant (:func:`_robust_noise`) with too few pixels.
    """
    step = max(1, dn.size // 100_000)
    rows = dn[::step]
    vrows = valid[::step]
    d2 = rows[:, :-2] - 2.0 * rows[:, 1:-1] + rows[:, 2:]
    mean = (rows[:, :-2] + rows[:, 1:-1] + rows[:, 2:]) / 3.0
    ok = vrows[:, :-2] & vrows[:, 1:-1] & vrows[:, 2:]
    v, m = d2[ok].astype(np.float64), mean[ok].astype(np.float64)
    if v.size < 64 * bins:
        s = _robust_noise(dn, valid)
        return s * s, 0.0
    edges = np.quantile(m, np.linspace(0.0, 1.0, bins + 1))
    idx = np.clip(np.searchsorted(edges, m, side="right") - 1, 0, bins - 1)
    xs, ys = [], []
    for b in range(bins):
        sel = v[idx == b]
        if sel.size < 32:
            continue
        mad = float(np.median(np.abs(sel - np.median(sel))))
        xs.append(float(0.5 * (edges[b] + edges[b + 1])))
        ys.append((1.4826 * mad) ** 2 / 6.0)
    x, y = np.asarray(xs), np.asarray(ys)
    if x.size >= 2 and np.ptp(x) > 0:
        slope, icpt = np.polyfit(x, y, 1)
        if slope < 0:
            slope, icpt = 0.0, float(np.median(y))
        elif icpt < 0:
            slope, icpt = float(np.sum(x * y) / np.sum(x * x)), 0.0
    else:
        slope, icpt = 0.0, float(np.median(y)) if y.size else 1.0
    return max(float(icpt), 1e-6), max(float(slope), 0.0)
