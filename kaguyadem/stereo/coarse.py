"""Coarse disparity: OpenCV StereoSGBM on transposed, 8-bit, block-averaged images."""

from __future__ import annotations

import math

import cv2
import numpy as np

from .common import _fill_holes
from .params import _SGBM_MODES, MatchParams


def _to_uint8(img: np.ndarray, valid: np.ndarray) -> np.ndarray:
    step = max(1, img.size // 200_000)
    vals = img[valid].ravel()[::step] if not valid.all() else img.ravel()[::step]
    if vals.size == 0:
        return np.zeros(img.shape, np.uint8)
    lo, hi = (float(v) for v in np.percentile(vals, [0.5, 99.5]))
    if hi <= lo:
        hi = lo + 1.0
    gain = 255.0 / (hi - lo)
    # saturating a * img + b -> uint8
    return cv2.addWeighted(img, gain, img, 0.0, -lo * gain, dtype=cv2.CV_8U)


def _block_valid(valid: np.ndarray, s: int, hs: int, ws: int) -> np.ndarray:
    """Downsampled validity: a coarse pixel is valid when all its s x s pixels are."""
    if s == 1:
        return valid[:hs, :ws].copy()
    blocks = valid[: hs * s, : ws * s].reshape(hs, s, ws, s)
    return blocks.all(axis=(1, 3))


def _coarse_sgbm(
    left: np.ndarray,
    lvalid: np.ndarray,
    right: np.ndarray,
    rvalid: np.ndarray,
    center_px: float,
    p: MatchParams,
) -> tuple[np.ndarray, np.ndarray]:
    """Coarse disparity (full resolution, holes filled) and its validity mask.

    ``left[y] ~= right[y - d]``, searched over ``center_px +- search_px``. Both images are
    block-averaged by ``coarse_scale`` first (the right one shifted by a multiple of the
    scale so that the blocks stay aligned), so only a few full-resolution passes remain.
    """
    h, w = left.shape
    hr = right.shape[0]
    s = p.coarse_scale
    hs, ws = max(1, h // s), max(1, w // s)
    cint = s * int(round(center_px / s))

    def down(img: np.ndarray) -> np.ndarray:
        n = img.shape[0] // s
        img = img[: n * s, : ws * s]
        return img.copy() if s == 1 else cv2.resize(img, (ws, n), interpolation=cv2.INTER_AREA)

    l_small = down(left)
    lv_small = np.ones((hs, ws), bool) if lvalid.all() else _block_valid(lvalid, s, hs, ws)
    # right shifted so that the search is centred on 0: rs[y] = right[y - cint]
    r_small = np.zeros((hs, ws), np.float32)
    rv_small = np.zeros((hs, ws), bool)
    y0 = max(0, cint)
    y1 = min(hs * s, hr + cint) // s * s
    if y1 > y0:
        part = right[y0 - cint : y1 - cint]
        r_small[y0 // s : y1 // s] = down(part)
        pv = rvalid[y0 - cint : y1 - cint]
        rv_small[y0 // s : y1 // s] = (
            True if rvalid.all() else _block_valid(pv, s, (y1 - y0) // s, ws)
        )
    l8 = _to_uint8(l_small, lv_small)
    r8 = _to_uint8(r_small, rv_small)
    l8[~lv_small] = 0
    r8[~rv_small] = 0
    ndisp = 16 * max(1, math.ceil(2 * math.ceil(p.search_px / s) / 16))
    mind = -ndisp // 2
    pad = ndisp + p.sgbm_block
    # transpose: lines become OpenCV's horizontal axis; left^T[x, y] ~= right^T[x, y - d]
    lt = cv2.copyMakeBorder(np.ascontiguousarray(l8.T), 0, 0, pad, pad, cv2.BORDER_REFLECT_101)
    rt = cv2.copyMakeBorder(np.ascontiguousarray(r8.T), 0, 0, pad, pad, cv2.BORDER_REFLECT_101)
    bs = p.sgbm_block
    sgbm = cv2.StereoSGBM.create(
        minDisparity=mind,
        numDisparities=ndisp,
        blockSize=bs,
        P1=8 * bs * bs,
        P2=32 * bs * bs,
        disp12MaxDiff=int(round(p.coarse_lr_px)) if p.coarse_lr_px >= 0 else -1,
        uniquenessRatio=p.sgbm_uniqueness,
        speckleWindowSize=100,
        speckleRange=2,
        mode=_SGBM_MODES[p.sgbm_mode],
    )
    raw = sgbm.compute(lt, rt)[:, pad:-pad].T
    small_valid = (raw > (mind - 1) * 16) & lv_small
    small = raw.astype(np.float32)
    small *= np.float32(s / 16.0)
    small = _fill_holes(small, small_valid)
    small += np.float32(cint)
    cv8 = small_valid.view(np.uint8)
    if s == 1:
        return small, small_valid
    # one replicated row/column so that the exact s-times upsampling covers the image
    ext_h, ext_w = (1 if hs * s < h else 0), (1 if ws * s < w else 0)
    if ext_h or ext_w:
        small = cv2.copyMakeBorder(small, 0, ext_h, 0, ext_w, cv2.BORDER_REPLICATE)
        cv8 = cv2.copyMakeBorder(cv8, 0, ext_h, 0, ext_w, cv2.BORDER_REPLICATE)
    size = ((ws + ext_w) * s, (hs + ext_h) * s)
    d = cv2.resize(small, size, interpolation=cv2.INTER_LINEAR)[:h, :w]
    cvalid = cv2.resize(cv8, size, interpolation=cv2.INTER_NEAREST)[:h, :w]
    return d, cvalid.view(bool)
