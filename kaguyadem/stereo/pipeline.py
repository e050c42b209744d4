"""The full matching pipeline (:func:`match_pair`, :func:`match`, :func:`match_with_quality`)."""

from __future__ import annotations

import dataclasses
import time
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from typing import Any

import numpy as np

from ..errors import PairError
from .coarse import _coarse_sgbm
from .common import _as_image, _filled, _noise_model, _NumThreads, _presmooth, _sample_rows
from .crosstrack import _cross_track_update, shift_columns
from .offset import crop_to_overlap, estimate_offset
from .params import MatchParams, MatchResult, Offset, make_params
from .refine import REASONS, _Refiner, count_reasons
from .validity import outlier_mask, relative_precision_mask


def _match_core(
    left: np.ndarray,
    right: np.ndarray,
    center_px: float,
    p: MatchParams,
    pool: ThreadPoolExecutor,
    out: tuple[np.ndarray, np.ndarray, np.ndarray],
    add: float,
    cross_px: float,
) -> dict[str, Any]:
    """Coarse + refined disparity for ``left[y, x] ~= right[y - d, x - cross]``.

    ``cross_px`` is the initial (fractional) cross-track offset; with ``p.cross_track`` it is
    re-estimated from a refined central crop and compensated by resampling the right image
    across track. Writes ``d + add``, quality and sigma into the ``out`` arrays; returns
    info (with ``cross_track_residual_px``, the compensated offset).
    """
    lf, lvalid = _filled(left)
    rf, rvalid = _filled(right)
    use_pool = pool if p.threads > 1 else None
    with _NumThreads(p.threads):
        d0, cvalid = _coarse_sgbm(lf, lvalid, rf, rvalid, center_px, p)
    h, w = lf.shape
    noise = _noise_model(lf, lvalid)
    if p.cross_track and abs(cross_px) >= 0.25 * p.min_cross_track_px:
        # refine a central crop with the initial offset, then fit the cross-track offset.
        # Crop frame: left_sub[y] = left[y + y0] ~= right[y - (d - y0)], so the crop's
        # disparity is d - y0 against the full-height right columns.
        ch, cw = min(768, max(64, h // 2), h), min(768, max(64, w // 2), w)
        y0, x0 = (h - ch) // 2, (w - cw) // 2
        sub = np.s_[y0 : y0 + ch, x0 : x0 + cw]
        r_sub, rv_sub = _filled(np.ascontiguousarray(right[:, x0 : x0 + cw]))
        d_init = d0[sub] - np.float32(y0)
        # the probe only feeds the cross-track fit: fronto-parallel windows (cheaper)
        p_probe = dataclasses.replace(p, affine=False)
        for _ in range(p.cross_track_rounds):
            with _NumThreads(p.threads):
                r_shift = shift_columns(r_sub, cross_px) if abs(cross_px) > 1e-3 else r_sub
                rs_f, rs_v = _filled(r_shift)
                rs_v &= rv_sub
                probe = _Refiner(lf[sub], lvalid[sub], rs_f, rs_v, p_probe, noise=noise)
            with _NumThreads(1):
                d_sub, _, _ = probe.run(d_init, cvalid[sub], use_pool)
            del probe
            with _NumThreads(p.threads):
                new_px = _cross_track_update(lf[sub], r_sub, d_sub, cross_px, p.window)
            done = abs(new_px - cross_px) < 0.01
            cross_px = new_px
            if done:
                break
    if p.cross_track and abs(cross_px) >= p.min_cross_track_px:
        with _NumThreads(p.threads):
            right = shift_columns(right, cross_px)
            rf, rvalid = _filled(right)
    else:
        cross_px = 0.0
    with _NumThreads(p.threads):
        lf_s = _presmooth(lf, p.presmooth_sigma)
        rf_s = _presmooth(rf, p.presmooth_sigma)
        ref = _Refiner(lf_s, lvalid, rf_s, rvalid, p, noise=noise)
    codes = np.zeros((h, w), np.uint8)
    with _NumThreads(1):
        d, quality, sigma = ref.run(d0, cvalid, use_pool, out=out, add=add, codes=codes)
    info = {
        "coarse_valid_fraction": float(np.count_nonzero(cvalid) / cvalid.size),
        "noise_dn": ref.noise,
        "gain": ref.gain0,
        "noise_var_dn2": [float(noise[0]), float(noise[1])],
        "cross_track_residual_px": float(cross_px),
    }
    if p.lr_check == "refined":
        del d0, ref
        with _NumThreads(p.threads):
            e0, evalid = _coarse_sgbm(rf, rvalid, lf, lvalid, -center_px, p)
            back_ref = _Refiner(rf_s, rvalid, lf_s, lvalid, p, noise=_noise_model(rf, rvalid))
        with _NumThreads(1):
            e, _, _ = back_ref.run(e0, evalid, use_pool)
        yy = np.arange(d.shape[0], dtype=np.float32)[:, None] + np.float32(add)
        rel = np.where(np.isfinite(d), yy - d, -10.0)  # right row seen by each left pixel
        back = _sample_rows(e, rel)
        bad = ~(np.abs(d - np.float32(add) + back) <= p.lr_tolerance_px)
        codes[bad & (codes == 0)] = REASONS.index("left_right") + 1
        d[bad] = np.nan
        quality[bad] = 0.0
        sigma[bad] = np.nan
    bad = relative_precision_mask(sigma, p.max_sigma_ratio)
    if bad.any():
        codes[bad] = REASONS.index("imprecise_relative") + 1
        d[bad] = np.nan
        quality[bad] = 0.0
        sigma[bad] = np.nan
    with _NumThreads(p.threads):
        bad = outlier_mask(d, sigma, p.outlier_px, p.outlier_sigma)
    if bad.any():
        codes[bad] = REASONS.index("outlier") + 1
        d[bad] = np.nan
        quality[bad] = 0.0
        sigma[bad] = np.nan
    info["rejected"] = count_reasons(codes)
    return info


def match_pair(
    tc1: np.ndarray,
    tc2: np.ndarray,
    params: MatchParams | Mapping[str, Any] | None = None,
    **overrides: Any,
) -> MatchResult:
    """Match a TC1 (left) / TC2 (right) pair: the workflow's entry point.

    Args:
        tc1, tc2: float DN images (NaN invalid); heights and widths may differ and the
            scenes may be offset by any number of lines.
        params: :class:`MatchParams` or a mapping of its fields; ``overrides`` are further
            fields as keywords. Unknown keys raise :class:`~kaguyadem.errors.ConfigError`.

    Returns:
        :class:`MatchResult` in TC1's full geometry (NaN outside the overlap). The
        disparity is in the original line frames: ``tc1[Y, X] ~= tc2[Y - d, X - c]`` with
        ``c = info["cross_track_px"]`` (the integer + compensated fractional sample
        offset). ``info`` also holds the offset estimate and valid fractions.
    """
    t0 = time.perf_counter()
    p = make_params(params, **overrides)
    left = _as_image(tc1, "tc1")
    right = _as_image(tc2, "tc2")
    with _NumThreads(p.threads):
        if p.estimate_offset:
            off = estimate_offset(left, right, refine_size=256)
        else:
            off = Offset(0.0, 0.0, float("nan"))
    if not p.cross_track:
        off = Offset(off.lines, 0.0, off.score)
    if abs(off.samples) > p.max_cross_track_px:
        raise PairError(
            f"estimated cross-track offset {off.samples:.1f} px exceeds max_cross_track_px="
            f"{p.max_cross_track_px:g}"
        )
    margin = p.search_px + p.window + 4
    left_c, right_c, ov = crop_to_overlap(left, right, off, margin=margin)
    base = ov.left_line0 - ov.right_line0
    center = off.lines - base
    # np.full touches the pages sequentially (cheap) before the tiles write into them
    disparity = np.full(left.shape, np.nan, np.float32)
    quality = np.full(left.shape, 0.0, np.float32)
    sigma = np.full(left.shape, np.nan, np.float32)
    sl = np.s_[
        ov.left_line0 : ov.left_line0 + ov.lines_n, ov.left_sample0 : ov.left_sample0 + ov.samples_n
    ]
    with ThreadPoolExecutor(p.threads) as pool:
        core_info = _match_core(
            left_c,
            right_c,
            center,
            p,
            pool,
            (disparity[sl], quality[sl], sigma[sl]),
            float(base),
            ov.residual_samples if p.cross_track else 0.0,
        )
    cross = float(ov.offset_samples) + core_info.pop("cross_track_residual_px")
    rejected = {"no_overlap": int(disparity.size - ov.lines_n * ov.samples_n)}
    rejected.update(core_info.pop("rejected"))
    info: dict[str, Any] = {
        "offset_lines": off.lines,
        "offset_samples": off.samples,
        "offset_score": off.score,
        "offset_lines_int": ov.offset_lines,
        "cross_track_px": cross,
        "valid_fraction": float(np.count_nonzero(np.isfinite(disparity)) / disparity.size),
        **core_info,
        "rejected": rejected,
        "overlap": ov.as_dict(),
        "seconds": time.perf_counter() - t0,
        "params": dataclasses.asdict(p),
    }
    return MatchResult(
        disparity_px=disparity, quality=quality, sigma_px=sigma, info=info, rejected=rejected
    )


def match(
    left: np.ndarray,
    right: np.ndarray,
    params: MatchParams | Mapping[str, Any] | None = None,
    **overrides: Any,
) -> np.ndarray:
    """Disparity (px, float32, NaN invalid) with ``left[y, x] ~= right[y - d, x]``.

    Same pipeline and parameters as :func:`match_pair` (which also returns quality and info).
    """
    return match_pair(left, right, params, **overrides).disparity_px


def match_with_quality(
    left: np.ndarray,
    right: np.ndarray,
    params: MatchParams | Mapping[str, Any] | None = None,
    **overrides: Any,
) -> tuple[np.ndarray, np.ndarray]:
    """``(disparity_px, quality)``; quality in [0, 1] is the ZNCC of the refined window
    (0 where invalid). See :func:`match_pair`."""
    res = match_pair(left, right, params, **overrides)
    return res.disparity_px, res.quality


def match_with_sigma(
    left: np.ndarray,
    right: np.ndarray,
    params: MatchParams | Mapping[str, Any] | None = None,
    **overrides: Any,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(disparity_px, quality, sigma_px)``; ``sigma_px`` is the predicted 1-sigma precision
    (px, NaN where invalid; see :class:`~kaguyadem.stereo.params.MatchResult`). See
    :func:`match_pair`."""
    res = match_pair(left, right, params, **overrides)
    return res.disparity_px, res.quality, res.sigma_px
