"""Training-free ``dequant`` correction: dequantize DCT-compressed images with a coefficient prior.

A decompressed image (:func:`kaguyadem.compression.jpeg.compress`) holds, in every 8x8 block of its own
compression grid, DCT coefficients on the lattice ``k q`` (``q`` the quantization table). The
true coefficient lay anywhere in ``[(k - 1/2) q, (k + 1/2) q)``; since AC coefficients are
peaked at zero its conditional mean is closer to zero than ``k q``. :func:`dequantize` moves
every AC coefficient to the conditional mean under a prior
(:class:`~kaguyadem.dequant.prior.DequantPrior`) and inverts the DCT, which removes part of the
compression error's bias (the part that the stereo matcher turns into disparity error).
:func:`dequant_disparity` does it for both images of a pair and rematches, or (``n_samples >
0``) averages the disparity over antithetic pairs of posterior draws of both images
(:mod:`kaguyadem.dequant.sample`), which also restores the matcher's noise bias that the
quantizer removed; the predicted residual of the compressed disparity is ``d_c - d_dq``.
:func:`fit_prior` fits a per-table prior from true training images, and
:func:`fit_residual_weights` an optional per-table gain. The method, its variants and their
measured effect are in ``docs/dequant.md``.

Conventions (the same as :func:`kaguyadem.compression.jpeg.compress`):

* The grid phase ``phase_yx = (py, px)`` says where block rows/columns start: ``y = py + 8 i``.
  An image compressed by ``compress`` has phase ``(0, 0)``; a crop that drops ``c`` leading
  lines of it has ``py = (-c) % 8``. Only whole blocks are dequantized: partial blocks at
  any edge (before ``py``/``px``, or the image's last lines/samples when its size is not
  ``phase + 8 n``; ``compress`` padded those by edge replication, and the padding's
  decompressed values are gone) are returned unchanged.
* Level shift and clip range follow ``compress``'s ``max_dn`` / ``level_shift`` arguments
  (default: shift 512, clip ``[0, 65535]``). With ``dn_per_count`` (``compress`` quantized raw
  10-bit counts) the image is divided into counts, dequantized on the count scale (shift 512,
  clip ``[0, 1023]``) and multiplied back.
* Blocks holding a NaN, or a pixel at the clip limits (whose pre-clip value is lost), are
  returned unchanged. The decompressed DN were rounded to integers: the rounding error
  (<= 1/2 DN per pixel) moves coefficients off the lattice by far less than half a step for
  ``q >= 2``, so the level is recovered by rounding ``F / q``; steps ``q < 2`` are left as
  they are.
* The output is float32 (not rounded), clipped to ``[0, max_dn]``, NaN where the input is.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

import numpy as np

from ..compression import jpeg
from ..errors import ImageError
from .blocks import (
    MIN_STEP,
    BlockGrid,
    as_dn_image,
    as_qtable,
    block_dct,
    block_idct,
    check_dn_per_count,
    count_calibration,
    count_level_shift,
    level_shift_for,
    quantization_levels,
)
from .image import CompressedImage, compressed_image, compressed_pair
from .prior import (
    DequantPrior,
    activity_class,
    block_activity,
    block_classes,
    check_prior_table,
    class_lambdas,
    laplace_offset,
    laplace_prior,
    quantile_edges,
)
from .sample import posterior_draw

__all__ = [
    "MIN_STEP",
    "BlockGrid",
    "block_dct",
    "block_idct",
    "coefficient_offsets",
    "conditional_mean",
    "dequant_disparity",
    "dequantize",
    "fit_prior",
    "fit_residual_weights",
    "level_shift_for",
    "quantization_levels",
    "rematch_images",
]


def coefficient_offsets(
    levels: np.ndarray, usable: np.ndarray, table: str | np.ndarray, prior: DequantPrior | None
) -> np.ndarray:
    """Sign-relative offset (units of q) of every coefficient, float64 like ``levels``.

    0 for zero levels, the DC coefficient, steps below :data:`MIN_STEP` and unusable blocks.
    """
    q = as_qtable(table)
    prior = laplace_prior() if prior is None else prior
    activity = block_activity(levels)
    cls = block_classes(prior, activity, usable)
    check_prior_table(prior, q)
    if prior.kind == "laplace":
        lam = class_lambdas(levels, usable, cls, q, prior.n_activity_classes)
        off = laplace_offset(lam, q)[cls]  # (nby, nbx, 8, 8)
    else:
        lv = np.clip(np.abs(levels), 1, prior.max_level) - 1
        u, v = np.meshgrid(np.arange(8), np.arange(8), indexing="ij")
        off = np.asarray(prior.offsets)[cls[..., None, None], u, v, lv]
    off = np.where(levels != 0, off, 0.0)
    off[..., 0, 0] = 0.0
    off = np.where(q >= MIN_STEP, off, 0.0)
    return np.where(usable[..., None, None], off, 0.0)


def dequantize(
    dn: np.ndarray | CompressedImage,
    table: str | np.ndarray,
    *,
    phase_yx: Sequence[int] = (0, 0),
    prior: DequantPrior | None = None,
    max_dn: float | None = None,
    level_shift: float | None = None,
    dn_per_count: float | None = None,
    calibration: Any = None,
) -> np.ndarray:
    """Dequantize a decompressed DCT image: every AC coefficient to its bin's conditional mean.

    Parameters
    ----------
    dn : numpy.ndarray or CompressedImage
        2-D decompressed DN image in its own compression geometry (NaN invalid), or the image
        decoded once (:func:`kaguyadem.dequant.image.compressed_image`: its own table, phase,
        prior and calibration are used; the arguments that follow must agree with them).
    table : str or numpy.ndarray
        The quantization table it was compressed with (registry name or 8x8 array).
    phase_yx : (int, int)
        Grid phase; ``(0, 0)`` for an image as :func:`kaguyadem.compression.jpeg.compress` returns it.
    prior : DequantPrior, optional
        Default: plain Laplacian, lambda per frequency from this image's levels.
    max_dn, level_shift, dn_per_count : float, optional
        As given to :func:`kaguyadem.compression.jpeg.compress` (clip range, level shift, DN per raw
        count).
    calibration : Calibration, optional
        The onboard chain: the image's ground calibration
        (:class:`~kaguyadem.compression.calibration.Calibration`). The image is dequantized
        in its raw counts (level shift 512, 0..1023) and mapped back to DN (not rounded).

    Returns
    -------
    numpy.ndarray
        float32 image of the same shape; unusable blocks (NaN, clipped) and partial edge
        blocks unchanged, NaN where ``dn`` is NaN.
    """
    return conditional_mean(
        compressed_image(
            dn,
            table,
            phase_yx=phase_yx,
            prior=prior,
            max_dn=max_dn,
            level_shift=level_shift,
            dn_per_count=dn_per_count,
            calibration=calibration,
        )
    )


def conditional_mean(image: CompressedImage) -> np.ndarray:
    """:func:`dequantize` of an image already decoded: in its coded image (its raw counts on
    the onboard chain, then mapped back to DN and clipped to ``[0, max_dn]``), float32."""
    levels, usable, grid, q = image.levels, image.usable, image.grid, image.table_q
    coded = image.coded
    off = coefficient_offsets(levels, usable, q, image.prior)
    coeff = q * (levels + np.sign(levels) * off)
    recon = np.clip(block_idct(coeff, level_shift=image.shift), 0.0, image.hi)
    recon = np.where(usable[..., None, None], recon, grid.blocks(coded))
    out = grid.paste(coded, recon)
    out[np.isnan(coded)] = np.nan
    if image.calibration is None:
        return out
    return np.clip(image.calibration.to_dn(out), 0.0, image.hi_dn).astype(np.float32)


def fit_prior(
    images: Iterable[np.ndarray],
    table: str | np.ndarray,
    *,
    n_activity_classes: int = 4,
    max_level: int = 4,
    max_dn: float | None = None,
    level_shift: float | None = None,
    dn_per_count: float | None = None,
    shrink_count: float = 20.0,
    table_name: str | None = None,
    calibrations: Sequence[Any] | None = None,
) -> DequantPrior:
    """Fit a ``"fitted"`` prior from TRUE (uncompressed) training images for one table.

    Each image is compressed with :func:`kaguyadem.compression.jpeg.compress` (``max_dn``,
    ``level_shift``, ``dn_per_count``: use the workflow's compression settings), its levels
    are read back as :func:`dequantize` reads them, and for every
    non-zero AC level the sign-relative position of the true coefficient in its bin,
    ``(F / q - k) sign(k)``, is averaged per activity class (quantile edges of the training
    blocks' non-zero AC count), frequency and ``|k|`` (``1 .. max_level``, the last bin
    pooling larger levels). Sparse cells are shrunk toward their class-and-frequency mean
    (which is shrunk toward 0) with weight ``shrink_count`` samples. ``calibrations`` (the
    onboard chain): each image's ground calibration, in the images' order; each image is then
    compressed and read in its raw counts.

    Parameters
    ----------
    images : iterable of numpy.ndarray
        Uncompressed DN images (NaN allowed: blocks with NaN are skipped).
    table : str or numpy.ndarray
        The quantization table (registry name or 8x8 array).

    Returns
    -------
    DequantPrior
        ``kind="fitted"``, with ``meta`` holding the number of images and blocks.
    """
    q = as_qtable(table)
    if int(n_activity_classes) < 1 or int(max_level) < 1:
        raise ImageError("n_activity_classes and max_level must be >= 1")
    cals = list(calibrations) if calibrations is not None else None
    if dn_per_count is not None and cals is not None:
        raise ImageError("give calibrations or dn_per_count, not both")
    if dn_per_count is None and cals is None:
        shift, work_max = level_shift_for(max_dn, level_shift), max_dn
    else:
        if dn_per_count is not None:
            check_dn_per_count(dn_per_count)
        shift, work_max = count_level_shift(level_shift), float(jpeg.MAX_COUNT)
    acts, samples = [], []
    n_images = 0
    for i, img in enumerate(images):
        truth = as_dn_image(img, "training image")
        cal = count_calibration(None if cals is None else cals[i], dn_per_count)
        comp = jpeg.compress(truth, q, max_dn=max_dn, level_shift=level_shift, calibration=cal)
        if cal is not None:  # the coder's domain: raw counts
            truth = cal.to_counts(truth)
            comp = cal.to_counts(comp)
        levels, usable, _ = quantization_levels(comp, q, max_dn=work_max, level_shift=shift)
        f_true = block_dct(truth, level_shift=shift)
        ok = usable & np.isfinite(f_true).all(axis=(2, 3))
        acts.append(block_activity(levels)[ok])
        samples.append((levels[ok], f_true[ok] / q - levels[ok]))
        n_images += 1
    if n_images == 0 or sum(a.size for a in acts) == 0:
        raise ImageError("fit_prior needs at least one training image with usable blocks")
    activity = np.concatenate(acts)
    edges = quantile_edges(activity, int(n_activity_classes))
    n_cls = edges.size + 1
    levels = np.concatenate([s[0] for s in samples])
    delta = np.concatenate([s[1] for s in samples])
    cls = activity_class(activity, edges)
    lv = np.clip(np.abs(levels), 1, max_level) - 1
    signed = delta * np.sign(levels)
    nz = levels != 0
    sums = np.zeros((n_cls, 8, 8, max_level))
    counts = np.zeros((n_cls, 8, 8, max_level), dtype=np.int64)
    u, v = np.meshgrid(np.arange(8), np.arange(8), indexing="ij")
    idx_c = np.broadcast_to(cls[:, None, None], levels.shape)[nz]
    idx_u = np.broadcast_to(u, levels.shape)[nz]
    idx_v = np.broadcast_to(v, levels.shape)[nz]
    np.add.at(sums, (idx_c, idx_u, idx_v, lv[nz]), signed[nz])
    np.add.at(counts, (idx_c, idx_u, idx_v, lv[nz]), 1)
    pooled_n = counts.sum(axis=3, keepdims=True)
    pooled = sums.sum(axis=3, keepdims=True) / (pooled_n + shrink_count)
    offsets = (sums + shrink_count * pooled) / (counts + shrink_count)
    offsets[:, 0, 0, :] = 0.0
    name = table_name if table_name is not None else (table if isinstance(table, str) else "")
    return DequantPrior(
        kind="fitted",
        n_activity_classes=n_cls,
        activity_edges=tuple(float(e) for e in edges),
        offsets=np.clip(offsets, -0.5, 0.5),
        counts=counts,
        table_q=q,
        table_name=name,
        meta={
            "n_images": n_images,
            "n_blocks": int(activity.size),
            "max_dn": max_dn,
            "level_shift": shift,
            "dn_per_count": dn_per_count,
            "shrink_count": float(shrink_count),
        },
    )


def dequant_disparity(
    tc1_c_dn: np.ndarray | CompressedImage,
    tc2_c_dn: np.ndarray | CompressedImage,
    table: str | np.ndarray,
    *,
    match_params: Any = None,
    prior: DequantPrior | None = None,
    prior_tc2: DequantPrior | None = None,
    phase1_yx: Sequence[int] = (0, 0),
    phase2_yx: Sequence[int] = (0, 0),
    max_dn: float | None = None,
    level_shift: float | None = None,
    dn_per_count: float | None = None,
    calibration: Any = None,
    n_samples: int = 0,
    seed: int = 0,
    zero_bins: bool = True,
    noise_var_dn: tuple[float, float] | None = None,
    noise_var_counts: tuple[float, float] | None = None,
    cross_view: bool = False,
    cross_tau_scale: float | None = None,
    cross_iterations: int = 2,
) -> tuple[np.ndarray, dict[str, Any]]:
    """Dequantize both compressed images of a pair (each in its own grid) and rematch.

    With ``n_samples = 0`` the pair of conditional-mean images (:func:`dequantize`) is
    matched once. With ``n_samples = n > 0`` the disparity is the Monte Carlo posterior mean:
    ``n`` antithetic pairs of posterior draws of both images
    (:func:`kaguyadem.dequant.sample.posterior_pair`, ``mean +- deviation``), i.e. ``2 n``
    matches, averaged per pixel (valid where at least half of them are).

    Parameters
    ----------
    tc1_c_dn, tc2_c_dn : numpy.ndarray or CompressedImage
        The decompressed TC1 and TC2 DN images, each in its own compression geometry, or
        each decoded once (:func:`kaguyadem.dequant.image.compressed_pair`; the per-image
        arguments below must then agree with them). Each image is decoded once here and
        passed down to every dequantization, draw and cross-view round
        (:func:`rematch_images`).
    table : str or numpy.ndarray
        Their quantization table.
    match_params : MatchParams or mapping, optional
        Passed to :func:`kaguyadem.stereo.pipeline.match_pair` (use the same as for ``d_c``).
    prior, prior_tc2 : DequantPrior, optional
        Prior of TC1 and of TC2 (``prior_tc2`` defaults to ``prior``; default plain Laplacian).
    phase1_yx, phase2_yx : (int, int)
        Grid phases of the two images.
    max_dn, level_shift, dn_per_count : float, optional
        As given to :func:`kaguyadem.compression.jpeg.compress`.
    calibration : Calibration or (Calibration, Calibration), optional
        The onboard chain: each image's ground calibration (one for both, or TC1's and
        TC2's); every dequantization and draw is made in raw counts and mapped back to DN,
        and the pairs are matched in DN.
    n_samples : int
        Antithetic pairs of posterior draws (0: match the conditional means once).
    seed : int
        Seed of the draws (the result is deterministic for a seed).
    zero_bins : bool
        Draw the coefficients of level 0 too (see ``posterior_pair``).
    noise_var_dn : (float, float), optional
        Sensor noise model ``var = a * mean_dn + b`` for the zero-bin draws (see
        ``posterior_pair``; :func:`kaguyadem.dequant.sample.sensor_noise_var`). Measured to
        help the coarse tables (``docs/dequant.md``).
    noise_var_counts : (float, float), optional
        With ``calibration``: the same model in raw counts (``var = a * counts + b``),
        used instead of ``noise_var_dn`` (:func:`kaguyadem.dequant.pipeline.count_noise_var`).
    cross_view : bool
        Also dequantize the pair against each other, starting from the conditional-mean
        pair and its disparity (:func:`kaguyadem.dequant.cross.cross_view_disparity`,
        ``cross_iterations`` rounds of ``cross_tau_scale``, default
        :data:`kaguyadem.dequant.cross.TAU_SCALE`): ``cross_iterations`` more matches.

    Returns
    -------
    disparity_px : numpy.ndarray
        float32 disparity ``d_dq`` of the dequantized pair in TC1 geometry (NaN invalid);
        the predicted residual of the compressed disparity ``d_c`` is ``d_c - d_dq``.
    extra : dict
        ``quality`` (ZNCC, float32; the mean over the draws), ``sigma_px`` (the matcher's
        for ``n_samples = 0``, else the SD of the draws' disparities: a posterior spread),
        ``tc1_dq_dn`` and ``tc2_dq_dn`` (the conditional-mean images), ``disparity_mean_px``
        (their disparity: the returned one for ``n_samples = 0``, one more match otherwise),
        ``n_matches`` and ``info`` (the matcher's info dict of the last match); with
        ``cross_view``, ``disparity_cross_px`` (``d_x``), ``tc1_x_dn`` / ``tc2_x_dn`` (the
        cross-view dequantized images) and ``cross_view`` (its settings and
        the observation errors ``tau_over_q``).
    """
    images = compressed_pair(
        tc1_c_dn,
        tc2_c_dn,
        table,
        phases=(phase1_yx, phase2_yx),
        priors=(prior, prior if prior_tc2 is None else prior_tc2),
        calibration=calibration,
        dn_per_count=dn_per_count,
        max_dn=max_dn,
        level_shift=level_shift,
    )
    return rematch_images(
        images,
        match_params=match_params,
        n_samples=n_samples,
        seed=seed,
        zero_bins=zero_bins,
        noise_var_dn=noise_var_dn,
        noise_var_counts=noise_var_counts,
        cross_view=cross_view,
        cross_tau_scale=cross_tau_scale,
        cross_iterations=cross_iterations,
    )


def rematch_images(
    images: tuple[CompressedImage, CompressedImage],
    *,
    match_params: Any = None,
    n_samples: int = 0,
    seed: int = 0,
    zero_bins: bool = True,
    noise_var_dn: tuple[float, float] | None = None,
    noise_var_counts: tuple[float, float] | None = None,
    cross_view: bool = False,
    cross_tau_scale: float | None = None,
    cross_iterations: int = 2,
) -> tuple[np.ndarray, dict[str, Any]]:
    """:func:`dequant_disparity` of a pair already decoded
    (:func:`kaguyadem.dequant.image.compressed_pair`: each image's table, phase, prior and
    calibration its own); the same returns."""
    from .. import stereo

    if isinstance(n_samples, bool) or int(n_samples) != n_samples or n_samples < 0:
        raise ImageError(f"n_samples must be an integer >= 0, got {n_samples!r}")
    img1, img2 = images
    cross_kw = {
        "match_params": match_params,
        "iterations": cross_iterations,
        "tau_scale": cross_tau_scale,
    }
    if n_samples == 0:
        tc1_dq, tc2_dq = conditional_mean(img1), conditional_mean(img2)
        res = stereo.match_pair(tc1_dq, tc2_dq, match_params)
        extra = {
            "quality": res.quality,
            "sigma_px": res.sigma_px,
            "tc1_dq_dn": tc1_dq,
            "tc2_dq_dn": tc2_dq,
            "disparity_mean_px": res.disparity_px,
            "n_matches": 1,
            "info": res.info,
        }
        if cross_view:
            extra.update(_cross((img1, img2), (tc1_dq, tc2_dq), res, extra, cross_kw))
        return res.disparity_px, extra

    rng = np.random.default_rng(seed)
    total = sq = qual = count = None
    for _ in range(int(n_samples)):
        m1, e1 = posterior_draw(img1, rng, zero_bins, noise_var_dn, noise_var_counts)
        m2, e2 = posterior_draw(img2, rng, zero_bins, noise_var_dn, noise_var_counts)
        for sign in (1.0, -1.0):
            res = stereo.match_pair(m1 + sign * e1, m2 + sign * e2, match_params)
            d = res.disparity_px.astype(np.float64)
            ok = np.isfinite(d)
            d0 = np.where(ok, d, 0.0)
            if total is None:
                total, sq = np.zeros(d.shape), np.zeros(d.shape)
                qual, count = np.zeros(d.shape, np.float32), np.zeros(d.shape, np.int32)
            total += d0
            sq += d0 * d0
            qual += res.quality
            count += ok
    n = 2 * int(n_samples)
    valid = count * 2 >= n
    c = np.maximum(count, 1)
    mean = np.where(valid, total / c, np.nan).astype(np.float32)
    var = np.maximum(sq / c - (total / c) ** 2, 0.0) * c / np.maximum(c - 1, 1)
    # the conditional-mean pair (the draws' centre) matched once: the second predictor that
    # the per-table weights blend with the Monte Carlo mean (stages.dequant.dequant_gain_stage)
    res_mean = stereo.match_pair(m1, m2, match_params)
    extra = {
        "quality": (qual / n).astype(np.float32),
        "sigma_px": np.where(valid, np.sqrt(var), np.nan).astype(np.float32),
        "tc1_dq_dn": m1,
        "tc2_dq_dn": m2,
        "disparity_mean_px": res_mean.disparity_px,
        "n_matches": n + 1,
        "info": res.info,
    }
    if cross_view:
        extra.update(_cross((img1, img2), (m1, m2), res_mean, extra, cross_kw))
    return mean, extra


def _cross(
    images: tuple[CompressedImage, CompressedImage],
    start: tuple[np.ndarray, np.ndarray],
    res_mean: Any,
    extra: dict[str, Any],
    cross_kw: dict[str, Any],
) -> dict[str, Any]:
    """The cross-view entries of :func:`dequant_disparity`'s ``extra``: ``d_x`` from the
    conditional-mean pair ``start`` and its match ``res_mean``."""
    from .cross import TAU_SCALE, cross_view_images

    kw = dict(cross_kw)
    kw["tau_scale"] = TAU_SCALE if kw["tau_scale"] is None else float(kw["tau_scale"])
    d_x, x = cross_view_images(
        images,
        start,
        res_mean.disparity_px,
        float(res_mean.info.get("cross_track_px", 0.0)),
        **kw,
    )
    return {
        "disparity_cross_px": d_x,
        "tc1_x_dn": x["tc1_x_dn"],
        "tc2_x_dn": x["tc2_x_dn"],
        "n_matches": extra["n_matches"] + x["n_matches"],
        "cross_view": {
            "tau_scale": kw["tau_scale"],
            "iterations": int(kw["iterations"]),
            "tau_over_q": x["tau_over_q"],
        },
    }


def fit_residual_weights(
    features: Sequence[Sequence[np.ndarray]], residuals: Sequence[np.ndarray]
) -> np.ndarray:
    """Least-squares weights of predicted residuals against true ones, over training pairs.

    For pair ``j`` with predictions ``features[j] = (f_1, ..., f_m)`` (px, e.g. ``d_c - d_dq``
    and an LPF residual) and true residual ``residuals[j]`` (``d_c - d_u``), the weights
    ``w`` minimise ``sum (r - sum_i w_i f_i)**2`` over every pixel where all are finite; the
    corrected residual of a new pair is ``sum_i w_i f_i``. One feature gives a per-table gain
    (the Monte Carlo ``dequant`` residual comes out too small by a stable factor).

    Returns
    -------
    numpy.ndarray
        float64 ``(m,)`` weights (the solve of :func:`kaguyadem.dequant.blend.blend_weights`,
        on the finite pixels' float32 values).
    """
    from .blend import blend_weights, sample_pixels

    if len(features) != len(residuals) or not features:
        raise ImageError("fit_residual_weights needs one feature list per residual map")
    m = len(features[0])
    cols, target = [], []
    for feats, res in zip(features, residuals, strict=True):
        if len(feats) != m or m == 0:
            raise ImageError("every pair needs the same, non-zero number of features")
        x, t, _ = sample_pixels(feats, res)
        cols.append(x)
        target.append(t)
    t = np.concatenate(target)
    if t.size < m:
        raise ImageError("fit_residual_weights: too few finite pixels")
    return blend_weights(list(np.concatenate(cols, axis=1)), t)
