"""Network inputs and targets built from the per-tile arrays (see ``docs/tiles.md``).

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
the full scene (used by :func:`kaguyadem.learn.infer.predict_scene`).

Beside ``cond``, :func:`make_inputs` builds ``aux``: planes that start from the physics of
the compression, named in ``aux_names`` (groups of :data:`AUX_CHANNELS` channels each)::

    phase1_y  TC1 8x8 grid phase along lines, p = (y0 + y) mod 8           (7 planes)
    phase1_x  TC1 grid phase across, p = (x0 + x) mod 8                      (7 planes)
    phase2_y  TC2 grid phase seen in TC1 geometry, p = (y0 + y - d_c) mod 8  (7 planes)
    grad_y    TC1 line gradient (central difference) / (DN_DETAIL_FRACTION * dn_median)
    diff      (tc1 - tc2r) / (DN_DETAIL_FRACTION * dn_median)
    quality   (ZNCC - 0.75) / 0.1 of the compressed match           [shard array quality]
    sigma     log(sigma_px / residual_sd)                           [shard array sigma_px]
    tc1_dq    (tc1_dq - tc1) / (DQ_DN_FRACTION * dn_median)         [shard array tc1_dq]
    tc2r_dq   (tc2r_dq - tc2r) / (DQ_DN_FRACTION * dn_median)       [shard array tc2r_dq]
    disp_dq   (disp_c - disp_dq) / residual_sd: the dequant correction [shard array disp_dq]

A phase ``p`` is encoded by the real Fourier basis of the 8 block positions
(``cos, sin`` of ``2 pi k p / 8`` for k = 1, 2, 3, and ``cos(pi p)``), a complete basis of the
functions of ``p`` with no ordering artefact at the block edge. ``(y0, x0)`` is the scene
position of the array's pixel (0, 0) (``origin_yx``: the tile's ``rows``/``cols`` plus the
crop offset); the scene's pixel (0, 0) is taken as a block corner of both images, and TC2's
across-track phase as TC1's (``tiles.rectify`` warps along lines only). The first five groups
are always built; the last five only when their array is passed in ``planes``. Invalid
pixels are 0 in every aux plane.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np
import torch

from ...smoothing import gaussian_radius_px, nan_gaussian

#: Gaussian sigma (px) of the local DN mean used for the detail and level channels.
DN_LOCAL_SIGMA_PX: float = 8.0
#: Default Gaussian sigma (px) of the local disparity mean removed from the disparity channel;
#: ``stats["disp_local_sigma_px"]`` overrides it.
DISP_LOCAL_SIGMA_PX: float = 5.0
#: Image detail is expressed in units of this fraction of the training-set median DN.
DN_DETAIL_FRACTION: float = 0.1
#: Number of conditioning channels.
N_COND: int = 4
#: Number of quantization-table values.
N_TABLE: int = 64
#: JPEG block size (px).
BLOCK_PX: int = 8
#: Harmonics k of the phase encoding (cos and sin each) plus cos(pi p) (the Nyquist term);
#: :func:`phase_planes` computes exactly these (by angle addition).
PHASE_HARMONICS: tuple[int, ...] = (1, 2, 3)
#: Dequantization differences are expressed in units of this fraction of the median DN.
DQ_DN_FRACTION: float = 0.01
#: Channels of every aux plane group, in the order :func:`make_inputs` stacks them.
AUX_CHANNELS: dict[str, int] = {
    "phase1_y": 2 * len(PHASE_HARMONICS) + 1,
    "phase1_x": 2 * len(PHASE_HARMONICS) + 1,
    "phase2_y": 2 * len(PHASE_HARMONICS) + 1,
    "grad_y": 1,
    "diff": 1,
    "quality": 1,
    "sigma": 1,
    "tc1_dq": 1,
    "tc2r_dq": 1,
    "disp_dq": 1,
}
#: Aux groups built from the four base arrays and the origin (always present).
AUX_ALWAYS: tuple[str, ...] = ("phase1_y", "phase1_x", "phase2_y", "grad_y", "diff")
#: Aux group -> the shard array it needs (built only when that array is passed).
AUX_ARRAYS: dict[str, str] = {
    "quality": "quality",
    "sigma": "sigma_px",
    "tc1_dq": "tc1_dq",
    "tc2r_dq": "tc2r_dq",
    "disp_dq": "disp_dq",
}

_EPS = 1e-6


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


def phase_planes(phase_px: np.ndarray) -> np.ndarray:
    """(B, 7, ...) Fourier encoding of a block phase ``p`` (px, any real, period 8).

    ``phase_px`` is (B, ...); planes: ``cos, sin`` of ``2 pi k p / 8`` for k = 1, 2, 3
    (:data:`PHASE_HARMONICS`), then ``cos(pi p)``. On integer phases they span every
    function of the 8 block positions. Harmonics come from the angle-addition recursion
    (float32, ~1e-6 of the direct cosines).
    """
    theta = (2.0 * np.pi / BLOCK_PX) * np.asarray(phase_px, dtype=np.float32)
    c1, s1 = np.cos(theta), np.sin(theta)
    c2, s2 = 2.0 * c1 * c1 - 1.0, 2.0 * s1 * c1
    c3, s3 = c1 * c2 - s1 * s2, s1 * c2 + c1 * s2
    c4 = 2.0 * c2 * c2 - 1.0
    return np.stack([c1, s1, c2, s2, c3, s3, c4], axis=1).astype(np.float32, copy=False)


def _origins(origin_yx: Any, batch: int) -> tuple[np.ndarray, np.ndarray]:
    """(B,) y and x origins from None, a (2,) pair or a (B, 2) array."""
    if origin_yx is None:
        return np.zeros(batch), np.zeros(batch)
    o = np.asarray(origin_yx, dtype=np.float64)
    o = o.reshape(1, 2) if o.size == 2 else o.reshape(-1, 2)
    if o.shape[0] == 1:
        o = np.repeat(o, batch, axis=0)
    if o.shape[0] != batch:
        raise ValueError(f"origin batch {o.shape[0]} does not match image batch {batch}")
    return o[:, 0], o[:, 1]


def aux_inputs(
    tc1: np.ndarray,
    tc2r: np.ndarray,
    disp_c: np.ndarray,
    ok: np.ndarray,
    stats: Mapping[str, Any],
    origin_yx: Any = None,
    planes: Mapping[str, np.ndarray] | None = None,
) -> tuple[np.ndarray, tuple[str, ...]]:
    """The aux planes (B, C, H, W) of the module docstring and their group names.

    ``tc1``, ``tc2r``, ``disp_c`` and ``ok`` are batched (B, H, W); ``planes`` maps shard
    array names (:data:`AUX_ARRAYS` values) to (H, W) or (B, H, W) arrays.
    """
    b, h, w = tc1.shape
    oy, ox = _origins(origin_yx, b)
    y_line = oy[:, None] + np.arange(h, dtype=np.float64)[None]  # (B, H) scene lines
    x_line = ox[:, None] + np.arange(w, dtype=np.float64)[None]  # (B, W) scene samples
    dn_scale = DN_DETAIL_FRACTION * max(float(stats["dn_median"]), 1.0)
    dq_scale = DQ_DN_FRACTION * max(float(stats["dn_median"]), 1.0)
    res_sd = max(float(stats["residual_sd"]), _EPS)
    p2 = np.mod(y_line[:, :, None] - np.nan_to_num(disp_c, nan=0.0), BLOCK_PX)
    groups: list[np.ndarray] = [
        np.broadcast_to(phase_planes(y_line % BLOCK_PX)[..., None], (b, 7, h, w)),
        np.broadcast_to(phase_planes(x_line % BLOCK_PX)[:, :, None, :], (b, 7, h, w)),
        phase_planes(p2),
    ]
    grad = np.zeros_like(tc1)
    with np.errstate(invalid="ignore"):
        grad[:, 1:-1] = 0.5 * (tc1[:, 2:] - tc1[:, :-2]) / dn_scale
        groups += [grad[:, None], ((tc1 - tc2r) / dn_scale)[:, None]]
    names = list(AUX_ALWAYS)
    for group, array in AUX_ARRAYS.items():
        if planes is None or planes.get(array) is None:
            continue
        v = _batched(planes[array])
        if v.shape != tc1.shape:
            raise ValueError(f"aux array {array} shape {v.shape} differs from {tc1.shape}")
        with np.errstate(invalid="ignore", divide="ignore"):
            if group == "quality":
                plane = (v - 0.75) / 0.1
            elif group == "sigma":
                plane = np.log(np.clip(v, 1e-4, None) / res_sd)
            elif group == "tc1_dq":
                plane = (v - tc1) / dq_scale
            elif group == "tc2r_dq":
                plane = (v - tc2r) / dq_scale
            else:  # disp_dq
                plane = (disp_c - v) / res_sd
        groups.append(plane[:, None])
        names.append(group)
    aux = np.concatenate(groups, axis=1)
    aux = np.where(ok[:, None] & np.isfinite(aux), aux, 0.0).astype(np.float32)
    return aux, tuple(names)


def aux_channel_slices(names: tuple[str, ...] | list[str]) -> dict[str, slice]:
    """Channel slice of every aux group in a stack ordered as ``names``."""
    out, start = {}, 0
    for n in names:
        if n not in AUX_CHANNELS:
            raise ValueError(f"unknown aux plane group {n!r} (known: {', '.join(AUX_CHANNELS)})")
        out[n] = slice(start, start + AUX_CHANNELS[n])
        start += AUX_CHANNELS[n]
    return out


def make_inputs(
    tc1: np.ndarray,
    tc2r: np.ndarray,
    disp_c: np.ndarray,
    mask: np.ndarray | None,
    stats: Mapping[str, Any],
    table_q: Any = None,
    *,
    origin_yx: Any = None,
    planes: Mapping[str, np.ndarray] | None = None,
) -> dict[str, Any]:
    """Conditioning tensors for a tile (H, W) or a batch of tiles (B, H, W).

    Parameters
    ----------
    tc1, tc2r : compressed TC1 DN and compressed TC2 DN rectified into TC1 geometry (NaN invalid).
    disp_c : compressed-pair disparity in px (NaN invalid).
    mask : uint8/bool validity (1 valid) or None (then validity = all inputs finite).
    stats : the tile statistics (``dn_median``, ``dn_log_mean``, ``dn_log_std``,
        ``residual_sd``; optional ``disp_local_sigma_px``).
    table_q : quantization table, (64,) or (B, 64), or None.
    origin_yx : scene position ``(y0, x0)`` of pixel (0, 0), (2,) or (B, 2); None: (0, 0).
        Only the grid-phase planes use it (what matters is ``y0 mod 8`` and ``x0 mod 8``).
    planes : optional shard arrays for the optional aux groups (``quality``, ``sigma_px``,
        ``tc1_dq``, ``tc2r_dq``, ``disp_dq``), (H, W) or (B, H, W).

    Returns
    -------
    ``{"cond": (B, 4, H, W) float32, "mask": (B, 1, H, W) float32, "table": (B, 64) | None,
    "aux": (B, C, H, W) float32, "aux_names": tuple of group names}`` (module docstring).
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
    aux, aux_names = aux_inputs(t1, t2, dc, ok, stats, origin_yx, planes)
    out: dict[str, Any] = {
        "cond": torch.from_numpy(np.ascontiguousarray(cond)),
        "mask": torch.from_numpy(ok[:, None].astype(np.float32)),
        "table": None if table_q is None else table_features(table_q, t1.shape[0]),
        "aux": torch.from_numpy(np.ascontiguousarray(aux)),
        "aux_names": aux_names,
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
