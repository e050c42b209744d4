"""Network inputs and targets built from the per-tile arrays (see ``.agents/TILES.md``).

:func:`make_inputs` turns the compressed TC1 image, the compressed TC2 image rectified into
TC1 geometry, the compressed disparity and the validity mask into the conditioning tensor every
learned method sees::

    cond[:, 0]  TC1 detail     (tc1  - G_8(tc1))  / (DN_DETAIL_FRACTION * dn_median)
    cond[:, 1]  TC2r detail    (tc2r - G_8(tc2r)) / (DN_DETAIL_FRACTION * dn_median)
    cond[:, 2]  disparity HP   (disp_c - G_s(disp_c)) / residual_sd,  s = disp_local_sigma_px
    cond[:, 3]  DN level       (log G_8(tc1) - dn_log_mean) / dn_log_std

``G_s`` is a NaN-aware Gaussian (normalised convolution ``G(x m) / G(m)`` with zero padding,
so a pixel's local mean only uses valid pixels of the array it is computed on). The image
channels keep texture in DN units (JPEG quantization acts on DN, so the absolute texture
amplitude matters) and the DN level rides in its own plane. Invalid pixels are 0 in every
channel; the mask travels separately. Everything depends only on a neighbourhood of radius
:func:`feature_halo_px`, so features of a crop with that much context equal the features of
the full scene (used by :func:`kaguyadem.infer.predict_scene`).
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import cv2
import numpy as np
import torch

#: Gaussian sigma (px) of the local DN mean used for the detail and level channels.
DN_LOCAL_SIGMA_PX: float = 8.0
#: Default Gaussian sigma (px) of the local disparity mean removed from the disparity channel;
#: ``stats["disp_local_sigma_px"]`` overrides it.
DISP_LOCAL_SIGMA_PX: float = 5.0
#: Image detail is expressed in units of this fraction of the training-set median DN.
DN_DETAIL_FRACTION: float = 0.1
#: Gaussian truncation (in sigmas) used by every local mean here and by the LPF baseline.
TRUNCATE: float = 4.0
#: Number of conditioning channels.
N_COND: int = 4
#: Number of quantization-table values.
N_TABLE: int = 64

_EPS = 1e-6


def nan_gaussian(
    values: np.ndarray,
    sigma: float,
    valid: np.ndarray | None = None,
    truncate: float = TRUNCATE,
) -> np.ndarray:
    """NaN-aware Gaussian smoothing by normalised convolution ``G(x m) / G(m)``.

    Parameters
    ----------
    values : (H, W) or (B, H, W) float array; NaN marks invalid pixels.
    sigma : Gaussian standard deviation in pixels (same along both image axes).
    valid : optional boolean/uint8 mask of the same shape (combined with ``isfinite``).
    truncate : kernel radius in sigmas (``scipy.ndimage.gaussian_filter`` convention).

    Returns
    -------
    float32 array of the input shape; NaN where no valid pixel lies within the kernel.
    Zero padding (``mode="constant"``) is used for both numerator and denominator, so on a
    NaN-free map it equals ``gaussian_filter(x, sigma, mode="constant")`` renormalised at the
    borders and matches ``gaussian_filter`` with any mode in the interior.
    """
    x = np.asarray(values, dtype=np.float32)
    m = np.isfinite(x)
    if valid is not None:
        m &= np.asarray(valid).astype(bool)
    if x.ndim not in (2, 3):
        raise ValueError(f"expected an (H, W) or (B, H, W) array, got shape {x.shape}")
    num = _gaussian_zero_pad(np.where(m, x, np.float32(0.0)), sigma, truncate)
    den = _gaussian_zero_pad(m.astype(np.float32), sigma, truncate)
    with np.errstate(invalid="ignore", divide="ignore"):
        out = num / den
    out[den < 1e-6] = np.nan
    return out.astype(np.float32, copy=False)


def _gaussian_zero_pad(x: np.ndarray, sigma: float, truncate: float) -> np.ndarray:
    """Gaussian filter with zero padding; same kernel as ``ndimage.gaussian_filter``.

    OpenCV (float32, separable) is ~5x faster than scipy and agrees to ~1e-7.
    """
    radius = gaussian_radius_px(sigma, truncate)
    if radius == 0:
        return x.astype(np.float32, copy=True)
    k = 2 * radius + 1
    imgs = x[None] if x.ndim == 2 else x
    out = np.empty(imgs.shape, dtype=np.float32)
    for i, img in enumerate(imgs):
        out[i] = cv2.GaussianBlur(
            np.ascontiguousarray(img, dtype=np.float32),
            (k, k),
            float(sigma),
            borderType=cv2.BORDER_CONSTANT,
        )
    return out[0] if x.ndim == 2 else out


def gaussian_radius_px(sigma: float, truncate: float = TRUNCATE) -> int:
    """Kernel radius (px) of ``scipy.ndimage.gaussian_filter`` for ``sigma``/``truncate``."""
    return int(truncate * float(sigma) + 0.5)


def disp_local_sigma(stats: Mapping[str, Any] | None) -> float:
    """Sigma (px) of the local disparity mean: ``stats["disp_local_sigma_px"]`` or the default."""
    if stats is not None and stats.get("disp_local_sigma_px") is not None:
        return float(stats["disp_local_sigma_px"])
    return DISP_LOCAL_SIGMA_PX


def feature_halo_px(stats: Mapping[str, Any] | None = None) -> int:
    """Context (px) on each side that makes crop features equal full-scene features."""
    return max(gaussian_radius_px(DN_LOCAL_SIGMA_PX), gaussian_radius_px(disp_local_sigma(stats)))


def _batched(a: Any, dtype: Any = np.float32) -> np.ndarray:
    arr = np.asarray(a)
    if arr.ndim == 2:
        arr = arr[None]
    if arr.ndim != 3:
        raise ValueError(f"expected an (H, W) or (B, H, W) array, got shape {arr.shape}")
    return arr.astype(dtype, copy=False)


def valid_mask(
    tc1: np.ndarray, tc2r: np.ndarray, disp_c: np.ndarray, mask: np.ndarray | None = None
) -> np.ndarray:
    """Boolean (B, H, W) mask: ``mask`` (if given) and all three inputs finite."""
    ok = np.isfinite(_batched(tc1)) & np.isfinite(_batched(tc2r)) & np.isfinite(_batched(disp_c))
    if mask is not None:
        ok &= _batched(mask, np.uint8).astype(bool)
    return ok


def table_features(table_q: Any, batch: int) -> torch.Tensor:
    """(B, 64) float32 tensor of ``log(q)`` from a (64,) or (B, 64) table (8x8 accepted)."""
    q = np.asarray(table_q, dtype=np.float64)
    q = q.reshape(1, N_TABLE) if q.size == N_TABLE else q.reshape(-1, N_TABLE)
    if q.shape[0] == 1 and batch > 1:
        q = np.repeat(q, batch, axis=0)
    if q.shape[0] != batch:
        raise ValueError(f"table batch {q.shape[0]} does not match image batch {batch}")
    return torch.from_numpy(np.log(np.clip(q, 1.0, None)).astype(np.float32))


def make_inputs(
    tc1: np.ndarray,
    tc2r: np.ndarray,
    disp_c: np.ndarray,
    mask: np.ndarray | None,
    stats: Mapping[str, Any],
    table_q: Any = None,
) -> dict[str, torch.Tensor | None]:
    """Conditioning tensors for a tile (H, W) or a batch of tiles (B, H, W).

    Parameters
    ----------
    tc1, tc2r : compressed TC1 DN and compressed TC2 DN rectified into TC1 geometry (NaN invalid).
    disp_c : compressed-pair disparity in px (NaN invalid).
    mask : uint8/bool validity (1 valid) or None (then validity = all inputs finite).
    stats : the tile statistics (``dn_median``, ``dn_log_mean``, ``dn_log_std``,
        ``residual_sd``; optional ``disp_local_sigma_px``).
    table_q : quantization table, (64,) or (B, 64), or None.

    Returns
    -------
    ``{"cond": (B, 4, H, W) float32, "mask": (B, 1, H, W) float32, "table": (B, 64) | None}``.
    """
    t1 = _batched(tc1)
    t2 = _batched(tc2r)
    dc = _batched(disp_c)
    ok = valid_mask(t1, t2, dc, mask)
    dn_scale = DN_DETAIL_FRACTION * max(float(stats["dn_median"]), 1.0)
    res_sd = max(float(stats["residual_sd"]), _EPS)
    log_mean = float(stats["dn_log_mean"])
    log_std = max(float(stats["dn_log_std"]), _EPS)

    m1 = nan_gaussian(t1, DN_LOCAL_SIGMA_PX, ok)
    m2 = nan_gaussian(t2, DN_LOCAL_SIGMA_PX, ok)
    md = nan_gaussian(dc, disp_local_sigma(stats), ok)
    with np.errstate(invalid="ignore"):
        c0 = (t1 - m1) / dn_scale
        c1 = (t2 - m2) / dn_scale
        c2 = (dc - md) / res_sd
        c3 = (np.log(np.clip(m1, 1.0, None)) - log_mean) / log_std
    cond = np.stack([c0, c1, c2, c3], axis=1)
    cond = np.where(ok[:, None] & np.isfinite(cond), cond, 0.0).astype(np.float32)
    out: dict[str, torch.Tensor | None] = {
        "cond": torch.from_numpy(np.ascontiguousarray(cond)),
        "mask": torch.from_numpy(ok[:, None].astype(np.float32)),
        "table": None if table_q is None else table_features(table_q, t1.shape[0]),
    }
    return out


def make_target(
    residual: np.ndarray, mask: np.ndarray | None, stats: Mapping[str, Any]
) -> torch.Tensor:
    """(B, 1, H, W) float32 target ``residual / residual_sd`` with 0 at invalid pixels."""
    r = _batched(residual)
    ok = np.isfinite(r)
    if mask is not None:
        ok &= _batched(mask, np.uint8).astype(bool)
    res_sd = max(float(stats["residual_sd"]), _EPS)
    t = np.where(ok, r / res_sd, 0.0).astype(np.float32)
    return torch.from_numpy(t[:, None])


def residual_to_px(residual_norm: Any, stats: Mapping[str, Any]) -> np.ndarray:
    """Normalised network residual (tensor or array) -> float32 numpy residual in px."""
    if isinstance(residual_norm, torch.Tensor):
        residual_norm = residual_norm.detach().float().cpu().numpy()
    return (np.asarray(residual_norm, dtype=np.float32) * float(stats["residual_sd"])).astype(
        np.float32
    )
