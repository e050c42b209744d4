"""Cross-view dequantization: each image's coefficients given the other view of the ground.

TC1 and TC2 see the same ground and were compressed separately, each in its own 8x8 grid
(the grids fall at different places on the ground unless the parallax is a multiple of 8
lines), so their quantization errors are independent while the scene they quantize is
shared. :func:`kaguyadem.dequant.rematch.dequantize` knows of a coefficient ``F`` only its bin
``[(k - 1/2) q, (k + 1/2) q)`` and a prior peaked at zero; at the coarse tables most
high-frequency levels are 0, and the conditional mean of a zero bin is 0 by symmetry. The
other view says where in the bin ``F`` lay:

1. the other image's current estimate is moved into this image's geometry by the disparity
   (:mod:`kaguyadem.stereo.transfer`) and matched in brightness by a local linear fit over
   ``gain_window`` px (the two views' photometry differs);
2. its block DCT in this image's grid gives an observation ``F_o`` of every coefficient,
   with an error ``F_o - F ~ N(0, tau^2)`` (the other image's noise and quantization error,
   the disparity error, the photometric difference). ``tau`` is measured per frequency on the
   coefficients whose level is not 0 (whose bin centre ``k q`` is known to within ``q``):
   ``tau^2 = mean((k q - F_o)^2) - q^2 / 12``, floored at ``0.05 q``, times ``tau_scale``;
3. ``F`` moves to the mean of ``N(F_o, tau^2)`` truncated to its own bin (a flat prior
   inside the bin: the Laplacian prior of :mod:`kaguyadem.dequant.prior`, multiplied in,
   made the coarse tables worse: it is fitted to levels that are mostly 0).

:func:`cross_view_disparity` (:func:`cross_view_images` on a pair already decoded,
:mod:`kaguyadem.dequant.image`) alternates this with rematching: from the conditional-mean
pair and its disparity, both images are dequantized against each other, the pair is
rematched, and (``iterations = 2``, the default) both are dequantized again against the new
estimates and matched once more. Its prediction of the compression residual is
``d_c - d_x``; the ``dequant_gain`` rule blends it with the other dequant predictors per
table (``docs/dequant.md`` gives the measurements, including ``tau_scale``).

Conventions as :func:`kaguyadem.dequant.rematch.dequantize`: grid phases, whole blocks only, the
level shift and clip range of :func:`kaguyadem.compression.jpeg.compress`, ``dn_per_count`` (the coder ran
on counts: everything is done on the count scale and multiplied back), blocks with a NaN or a
clipped pixel unchanged, DC coefficients and steps below ``MIN_STEP`` at their lattice value.
Where the observation is unknown (outside the overlap, invalid disparity), this image's own
estimate stands in for it.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import cv2
import numpy as np
from scipy.special import log_ndtr

from ..errors import ImageError
from ..stereo.transfer import to_left_geometry, to_right_geometry
from .blocks import MIN_STEP, as_dn_image, block_idct
from .image import CompressedImage, compressed_image, compressed_pair

__all__ = [
    "GAIN_WINDOW_PX",
    "TAU_SCALE",
    "cross_view_dequantize",
    "cross_view_disparity",
    "cross_view_images",
    "local_gain_match",
    "observed_posterior_mean",
]

#: Default multiplier of the measured observation error ``tau`` (docs/dequant.md: 0.5 gave the
#: highest correlation on the dark synthetic pairs at every table; 1.0 is the measured value).
TAU_SCALE: float = 0.5
#: Side (px) of the box of the local brightness fit of the transferred view.
GAIN_WINDOW_PX: int = 31
#: Fewest non-zero levels of a frequency to measure its ``tau`` (else the median of the others).
MIN_TAU_SAMPLES: int = 20


def local_gain_match(
    observed: np.ndarray, reference: np.ndarray, window: int = GAIN_WINDOW_PX
) -> np.ndarray:
    """``observed`` brought to ``reference``'s brightness by a local linear fit.

    ``a (o - mean_o) + mean_r`` with ``a = cov(o, r) / var(o)`` over ``window`` x ``window``
    boxes (NaN pixels of either are left out of the fit; NaN in ``observed`` stays NaN).
    """
    o = np.asarray(observed, dtype=np.float32)
    r = np.asarray(reference, dtype=np.float32)
    ok = (np.isfinite(o) & np.isfinite(r)).astype(np.float32)
    o0, r0 = np.where(ok > 0, o, 0.0), np.where(ok > 0, r, 0.0)

    def box(a: np.ndarray) -> np.ndarray:
        return cv2.blur(a.astype(np.float32), (window, window))

    n = np.maximum(box(ok), 1e-6)
    mo, mr = box(o0) / n, box(r0) / n
    var = box(o0 * o0) / n - mo * mo
    cov = box(o0 * r0) / n - mo * mr
    a = np.where(var > 1e-3, cov / np.maximum(var, 1e-3), 1.0)
    out = a * (o - mo) + mr
    return np.where(np.isfinite(o), out, np.nan).astype(np.float32)


def _truncated_normal_mean(
    lo: np.ndarray, hi: np.ndarray, mu: np.ndarray, tau: np.ndarray
) -> np.ndarray:
    """Mean of ``N(mu, tau^2)`` restricted to ``[lo, hi]`` (stable far in the tails)."""
    a, b = (lo - mu) / tau, (hi - mu) / tau
    # log of the mass Phi(b) - Phi(a), taken in the lower tail (by symmetry for a > 0)
    upper = a > 0
    la = log_ndtr(np.where(upper, -b, a))
    lb = log_ndtr(np.where(upper, -a, b))
    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        log_mass = lb + np.log1p(-np.exp(np.minimum(la - lb, 0.0)))
        dens = (np.exp(-0.5 * a * a) - np.exp(-0.5 * b * b)) / np.sqrt(2.0 * np.pi)
        mean = mu + tau * dens / np.exp(log_mass)
    mean = np.where(np.isfinite(mean), mean, np.clip(mu, lo, hi))
    return np.clip(mean, lo, hi)


def observed_posterior_mean(
    dn: np.ndarray | CompressedImage,
    table: str | np.ndarray,
    observed_dn: np.ndarray,
    *,
    phase_yx: Sequence[int] = (0, 0),
    tau_scale: float = TAU_SCALE,
    max_dn: float | None = None,
    level_shift: float | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Dequantize ``dn`` given an observation of the same image (steps 2-3 of the module).

    Parameters
    ----------
    dn : numpy.ndarray or CompressedImage
        2-D decompressed DN image in its own compression geometry (NaN invalid), or the image
        decoded once (:func:`kaguyadem.dequant.image.compressed_image`: then in the image the
        coder quantized, its raw counts where it has a calibration, ``observed_dn`` too).
    table : str or numpy.ndarray
        Its quantization table.
    observed_dn : numpy.ndarray
        Another estimate of the uncompressed image, same shape and geometry (NaN: unknown,
        ``dn`` stands in).
    phase_yx, max_dn, level_shift
        As for :func:`kaguyadem.dequant.rematch.dequantize`.
    tau_scale : float
        Multiplier of the measured observation error.

    Returns
    -------
    image : numpy.ndarray
        float32, as ``dn`` where nothing is dequantized, NaN where ``dn`` is NaN.
    tau : numpy.ndarray
        float64 ``(8, 8)``: the observation error used per frequency (coefficient DN).
    """
    img = compressed_image(dn, table, phase_yx=phase_yx, max_dn=max_dn, level_shift=level_shift)
    obs = as_dn_image(observed_dn, "observed_dn")
    if obs.shape != img.dn.shape:
        raise ImageError(f"the observation {obs.shape} must have the image's shape {img.dn.shape}")
    return _observed_mean(img, obs, _checked_tau(tau_scale))


def _checked_tau(tau_scale: float) -> float:
    """``tau_scale`` as a float (ImageError unless > 0)."""
    if not (float(tau_scale) > 0):
        raise ImageError(f"tau_scale must be > 0, got {tau_scale!r}")
    return float(tau_scale)


def _observed_mean(
    img: CompressedImage, obs: np.ndarray, tau_scale: float
) -> tuple[np.ndarray, np.ndarray]:
    """:func:`observed_posterior_mean` of an image already decoded, in its coded image
    (``obs`` on that scale: its raw counts on the onboard chain)."""
    image, q, grid = img.coded, img.table_q, img.grid
    levels, usable = img.levels, img.usable
    shift = img.shift
    obs = np.where(np.isfinite(obs), obs, image)
    obs = np.where(np.isfinite(obs), obs, np.float32(shift))
    f_obs = grid.dct(obs, shift)
    k = levels.astype(np.float64)
    lattice = k * q
    nonzero = (levels != 0) & usable[..., None, None]
    count = nonzero.sum(axis=(0, 1))
    sq = (np.where(nonzero, (lattice - f_obs) ** 2, 0.0)).sum(axis=(0, 1))
    with np.errstate(invalid="ignore", divide="ignore"):
        tau2 = np.where(count >= MIN_TAU_SAMPLES, sq / count - q * q / 12.0, np.nan)
    measured = np.isfinite(tau2)
    tau2 = np.where(measured, tau2, np.nanmedian(tau2) if measured.any() else np.nan)
    tau2 = np.where(np.isfinite(tau2), tau2, (q * q).mean())  # no non-zero level at all
    tau = np.sqrt(np.maximum(tau2, (0.05 * q) ** 2)) * float(tau_scale)
    mean = _truncated_normal_mean(
        lattice - 0.5 * q, lattice + 0.5 * q, f_obs, tau * np.ones_like(f_obs)
    )
    keep = (q < MIN_STEP) | ~usable[..., None, None]
    keep = keep | np.zeros(levels.shape, bool)
    keep[..., 0, 0] = True
    coeff = np.where(keep, lattice, mean)
    recon = np.clip(block_idct(coeff, level_shift=shift), 0.0, img.hi)
    recon = np.where(usable[..., None, None], recon, grid.blocks(image))
    out = grid.paste(image, recon)
    out[np.isnan(image)] = np.nan
    return out, tau


def cross_view_dequantize(
    tc1_c_dn: np.ndarray | CompressedImage,
    tc2_c_dn: np.ndarray | CompressedImage,
    table: str | np.ndarray,
    tc1_est_dn: np.ndarray,
    tc2_est_dn: np.ndarray,
    disparity_px: np.ndarray,
    *,
    cross_track_px: float = 0.0,
    tau_scale: float = TAU_SCALE,
    phase1_yx: Sequence[int] = (0, 0),
    phase2_yx: Sequence[int] = (0, 0),
    max_dn: float | None = None,
    level_shift: float | None = None,
    dn_per_count: float | None = None,
    gain_window: int = GAIN_WINDOW_PX,
    calibration: Any = None,
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """Both compressed images dequantized against the other view (one round, steps 1-3).

    ``tc1_est_dn`` / ``tc2_est_dn`` are the current estimates of the uncompressed images
    (e.g. :func:`kaguyadem.dequant.rematch.dequantize`'s), each in its own geometry;
    ``disparity_px`` (TC1 geometry) and ``cross_track_px`` relate the two as the matcher
    returns them. Returns ``(tc1_x, tc2_x, info)``, ``info["tau_over_q"]`` the median
    observation error per step of each image. The compressed images may be decoded already
    (:func:`kaguyadem.dequant.image.compressed_pair`; the per-image arguments must agree).
    """
    img1, img2 = compressed_pair(
        tc1_c_dn,
        tc2_c_dn,
        table,
        phases=(phase1_yx, phase2_yx),
        calibration=calibration,
        dn_per_count=dn_per_count,
        max_dn=max_dn,
        level_shift=level_shift,
    )
    e1, e2 = as_dn_image(tc1_est_dn, "tc1_est_dn"), as_dn_image(tc2_est_dn, "tc2_est_dn")
    if e1.shape != img1.dn.shape or e2.shape != img2.dn.shape:
        raise ImageError("each estimate must have its compressed image's shape")
    d = as_dn_image(disparity_px, "disparity_px")
    if d.shape != img1.dn.shape:
        raise ImageError(f"the disparity {d.shape} must have TC1's shape {img1.dn.shape}")
    tau = _checked_tau(tau_scale)
    return _cross_round((img1, img2), (e1, e2), d, float(cross_track_px), tau, gain_window)


def _cross_round(
    images: tuple[CompressedImage, CompressedImage],
    estimates: tuple[np.ndarray, np.ndarray],
    d: np.ndarray,
    cross_track_px: float,
    tau_scale: float,
    gain_window: int,
) -> tuple[np.ndarray, np.ndarray, dict[str, Any]]:
    """:func:`cross_view_dequantize` of a pair already decoded, with checked float32
    estimates and disparity: each image in its coded image (its raw counts on the onboard
    chain, the observation taken there, the result mapped back to DN)."""
    (img1, img2), (e1, e2) = images, estimates
    q = img1.table_q
    obs1 = local_gain_match(to_left_geometry(e2, d, cross_track_px), e1, gain_window)
    obs2 = local_gain_match(
        to_right_geometry(e1, d, img2.dn.shape, cross_track_px), e2, gain_window
    )
    out, taus = [], []
    for img, obs in ((img1, obs1), (img2, obs2)):
        cal = img.calibration
        if cal is not None:
            obs = cal.to_counts(obs, rounded=False)
        x, tau = _observed_mean(img, obs, tau_scale)
        if cal is not None:
            x = np.clip(cal.to_dn(x), 0.0, img.hi_dn).astype(np.float32)
        out.append(x)
        taus.append(tau)
    coarse = q >= MIN_STEP
    info = {
        "tau_over_q": [
            float(np.median((t / q)[coarse])) if coarse.any() else float("nan") for t in taus
        ]
    }
    return out[0], out[1], info


def cross_view_disparity(
    tc1_c_dn: np.ndarray | CompressedImage,
    tc2_c_dn: np.ndarray | CompressedImage,
    table: str | np.ndarray,
    *,
    tc1_start_dn: np.ndarray,
    tc2_start_dn: np.ndarray,
    disparity_px: np.ndarray,
    cross_track_px: float = 0.0,
    match_params: Mapping[str, Any] | Any = None,
    iterations: int = 2,
    tau_scale: float = TAU_SCALE,
    phase1_yx: Sequence[int] = (0, 0),
    phase2_yx: Sequence[int] = (0, 0),
    max_dn: float | None = None,
    level_shift: float | None = None,
    dn_per_count: float | None = None,
    calibration: Any = None,
) -> tuple[np.ndarray, dict[str, Any]]:
    """The disparity ``d_x`` of the pair dequantized against each other, rematched in turn.

    Starts from the estimates ``tc1_start_dn`` / ``tc2_start_dn`` (the conditional-mean
    pair) and their ``disparity_px`` / ``cross_track_px``; each of ``iterations`` rounds
    dequantizes both compressed images against the other's current estimate
    (:func:`cross_view_dequantize`) and rematches them (``match_params`` as for ``d_c``).
    Returns ``(d_x, extra)``: float32 TC1 geometry (NaN invalid); ``extra`` holds
    ``tc1_x_dn`` / ``tc2_x_dn``, ``quality``, ``sigma_px``, ``n_matches``, ``tau_over_q``
    and the last match's ``info``. Both compressed images are decoded once (or given so:
    :func:`kaguyadem.dequant.image.compressed_pair`) for every round
    (:func:`cross_view_images`).
    """
    images = compressed_pair(
        tc1_c_dn,
        tc2_c_dn,
        table,
        phases=(phase1_yx, phase2_yx),
        calibration=calibration,
        dn_per_count=dn_per_count,
        max_dn=max_dn,
        level_shift=level_shift,
    )
    x1, x2 = as_dn_image(tc1_start_dn, "tc1_start_dn"), as_dn_image(tc2_start_dn, "tc2_start_dn")
    d = as_dn_image(disparity_px, "disparity_px")
    if x1.shape != images[0].dn.shape or x2.shape != images[1].dn.shape:
        raise ImageError("each estimate must have its compressed image's shape")
    if d.shape != images[0].dn.shape:
        raise ImageError(f"the disparity {d.shape} must have TC1's shape {images[0].dn.shape}")
    return cross_view_images(
        images,
        (x1, x2),
        d,
        float(cross_track_px),
        match_params=match_params,
        iterations=iterations,
        tau_scale=tau_scale,
    )


def cross_view_images(
    images: tuple[CompressedImage, CompressedImage],
    start: tuple[np.ndarray, np.ndarray],
    disparity_px: np.ndarray,
    cross_track_px: float = 0.0,
    *,
    match_params: Mapping[str, Any] | Any = None,
    iterations: int = 2,
    tau_scale: float = TAU_SCALE,
) -> tuple[np.ndarray, dict[str, Any]]:
    """:func:`cross_view_disparity` of a pair already decoded
    (:func:`kaguyadem.dequant.image.compressed_pair`), from the start pair and its disparity
    in their shapes (float32 DN, px)."""
    from .. import stereo

    if isinstance(iterations, bool) or int(iterations) != iterations or iterations < 1:
        raise ImageError(f"iterations must be an integer >= 1, got {iterations!r}")
    x1, x2 = (np.asarray(x, np.float32) for x in start)
    d, ct = np.asarray(disparity_px, np.float32), float(cross_track_px)
    tau, res = _checked_tau(tau_scale), None
    taus: list[list[float]] = []
    for _ in range(int(iterations)):
        x1, x2, info = _cross_round(images, (x1, x2), d, ct, tau, GAIN_WINDOW_PX)
        taus.append(info["tau_over_q"])
        res = stereo.match_pair(x1, x2, match_params)
        if not np.isfinite(res.disparity_px).any():
            raise ImageError("the cross-view dequantized pair did not match (no valid pixel)")
        d = np.asarray(res.disparity_px, np.float32)  # as the next round checks it
        ct = float(res.info.get("cross_track_px", 0.0))
    assert res is not None
    extra = {
        "tc1_x_dn": x1,
        "tc2_x_dn": x2,
        "quality": res.quality,
        "sigma_px": res.sigma_px,
        "n_matches": int(iterations),
        "tau_over_q": taus,
        "info": res.info,
    }
    return res.disparity_px, extra
