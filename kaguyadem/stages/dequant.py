"""Stages of ``dequant.smk``: the training-free ``dequant`` correction.

``dequant_prior_stage`` fits the coefficient prior of one table on the training pairs'
uncompressed images (prior ``fitted``) or writes the training-free Laplacian prior
(``laplace``); ``dequant_stage`` dequantizes both compressed images of a (pair, table) with it,
each in its own 8x8 grid, and rematches them with the same matcher parameters as the
``disparity`` rule. The ``dequant`` method's residual is then ``d_c - d_dq``
(:mod:`kaguyadem.dequant.rematch`, ``docs/dequant.md``).
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..dequant.weights import SMOOTH_PX, WEIGHT_KEYS, predictor_planes
from ..errors import KaguyaDemError
from ..io import atomic
from ._io import check_matched, read_compressed_pair, read_raster


def dequant_prior_stage(
    *,
    images: Sequence[str],
    table: str,
    prior: str,
    kind: str = "fitted",
    n_activity_classes: int = 4,
    table_file: str | None = None,
    dn_per_count: float | None = None,
    chain: str = "paper",
    calibration_dir: str | None = None,
) -> dict[str, Any]:
    """Write the dequantization prior of ``table`` (JSON) from uncompressed ``images``.

    ``kind="fitted"``: offsets measured on the images (compressed here with the table; on
    the onboard ``chain`` in their raw counts, through each product's calibration as the
    ``compress`` rule finds it); ``kind="laplace"``: the per-image Laplacian prior, which
    needs no training image.
    """
    from ..compression import jpeg
    from ..dequant.prior import laplace_prior, write_prior
    from ..dequant.rematch import fit_prior
    from ..errors import ConfigError
    from ..io import pds

    jpeg.set_registry_file(table_file)
    q = jpeg.table(table)
    if kind == "laplace":
        fitted = laplace_prior(n_activity_classes)
    elif kind == "fitted":
        if not images:
            raise ConfigError(
                "a fitted dequant prior needs training images (no training pair)", prior
            )
        from ..dequant.counts import product_calibration

        read = [pds.read_image(p) for p in images]
        cals = [
            product_calibration(
                dn, lbl, None, chain=chain, calibration_dir=_own_calibration(p, calibration_dir)
            )[0]
            for p, (dn, lbl) in zip(images, read, strict=True)
        ]
        onboard = all(c is not None for c in cals)
        fitted = fit_prior(
            (dn for dn, _ in read),
            q,
            n_activity_classes=n_activity_classes,
            table_name=table,
            dn_per_count=None if onboard else dn_per_count,
            calibrations=cals if onboard else None,
        )
        fitted.meta["chain"] = "onboard" if onboard else "paper"
        fitted.meta["images"] = [str(p) for p in images]
    else:
        raise ConfigError(f"unknown dequant prior kind {kind!r} (fitted or laplace)", prior)
    write_prior(fitted, prior)
    return fitted.to_dict()


def dequant_stage(
    *,
    tc1: str,
    tc2: str,
    prior: str,
    disparity: str,
    quality: str,
    info: str,
    tc1_dq: str,
    tc2_dq: str,
    disparity_mean: str | None = None,
    stereo: Mapping[str, Any] | None = None,
    table_file: str | None = None,
    n_samples: int = 0,
    dn_per_count: float | None = None,
    noise: Mapping[str, float] | None = None,
    seed: int = 0,
    disparity_cross: str | None = None,
    cross_view: Mapping[str, Any] | None = None,
    chain: str = "paper",
    calibration: str = "estimated",
    calibration_dir: str | None = None,
) -> dict[str, Any]:
    """Dequantize a compressed pair with the table's prior and rematch it.

    ``chain="onboard"``: each image is dequantized in its raw counts, through its ground
    calibration (:func:`kaguyadem.dequant.counts.pair_count_calibrations`): ``calibration=
    "estimated"`` from the image itself (what a real product allows), ``"files"`` from
    ``calibration_dir`` or, when that is None, the ``calibration/`` folder beside the
    uncompressed products the pair was made from (a synthetic pair's truth: the oracle).
    ``info`` says which.

    Writes the disparity ``d_dq`` and its quality (TC1 geometry), the conditional-mean pair's
    disparity ``disparity_mean`` (the same as ``d_dq`` for ``n_samples = 0``; the second
    predictor of :func:`dequant_gain_stage`), the two dequantized images (each in its own
    geometry, float32 DN) and ``info`` JSON. ``n_samples`` > 0 matches that
    many antithetic pairs of posterior draws instead of the conditional means once
    (:func:`kaguyadem.dequant.rematch.dequant_disparity`, draws from ``seed``); ``noise`` the sensor
    model of the zero-bin draws (``dn_per_count``, ``gain_e_per_count``, ``read_noise_e``:
    :func:`kaguyadem.dequant.sample.sensor_noise_var`; None: off); ``dn_per_count`` as the
    compression used. ``cross_view`` (``enabled``, ``tau_scale``, ``iterations``) also
    dequantizes the pair against each other (:mod:`kaguyadem.dequant.cross`) and writes its
    disparity ``d_x`` to ``disparity_cross`` (the third predictor of
    :func:`dequant_gain_stage`; without ``enabled``, the conditional-mean disparity again).
    """
    from ..compression import jpeg
    from ..dequant.counts import pair_count_calibrations
    from ..dequant.pipeline import DequantSettings, rematch_pair
    from ..dequant.prior import read_prior

    dn1, l1, dn2, l2 = read_compressed_pair(tc1, tc2, table_file, "dequant")
    the_prior = read_prior(prior)
    settings = DequantSettings(int(n_samples), int(seed), noise, dn_per_count, cross_view)
    q = jpeg.table(l1.q_table_id)
    cal, cal_info = pair_count_calibrations(
        dn1,
        dn2,
        (l1, l2),
        q,
        chain=chain,
        calibration_dir=calibration_source(tc1, l1, calibration, calibration_dir),
    )
    disp, extra = rematch_pair(
        dn1, dn2, q, stereo=stereo, prior=the_prior, settings=settings, calibration=cal
    )
    meta = {
        "tc1": str(tc1),
        "tc2": str(tc2),
        "q_table_id": l1.q_table_id,
        "prior": the_prior.kind,
        "n_samples": int(n_samples),
        "n_matches": int(extra["n_matches"]),
        "cross_view": extra.get("cross_view"),
        "chain": cal_info,
        "valid_fraction": float(np.isfinite(disp).mean()),
        **{k: v for k, v in extra["info"].items() if k not in ("params",)},
    }
    check_matched(meta["valid_fraction"], tc1)
    _write_dequant_outputs(
        l1, l2, disp, extra, disparity, quality, tc1_dq, tc2_dq, disparity_mean, disparity_cross
    )
    atomic.write_json(info, meta)
    return meta


def _own_calibration(product: str | os.PathLike, calibration_dir: str | None) -> str | None:
    """``calibration_dir``, else the ``calibration/`` folder beside an uncompressed product
    (a synthetic product's own), else None (estimate from the image)."""
    from pathlib import Path

    if calibration_dir:
        return calibration_dir
    own = Path(product).parent / "calibration"
    return str(own) if own.is_dir() else None


def calibration_source(
    tc1: str | os.PathLike, label: Any, calibration: str, calibration_dir: str | None
) -> str | None:
    """The folder of calibration files ``dequant`` reads, or None to estimate them from the
    image: ``calibration="files"`` takes ``calibration_dir``, else the ``calibration/``
    folder of the uncompressed products a simulated product was made from
    (``KAGUYADEM_SIMULATED_FROM``; the synthetic generator's own calibration)."""
    from ..errors import ConfigError

    if calibration == "estimated":
        return None
    if calibration != "files":
        raise ConfigError(f"dequant.calibration must be estimated or files, got {calibration!r}")
    if calibration_dir:
        return str(calibration_dir)
    origin = label.extra.get("KAGUYADEM_CALIBRATION_DIR")
    if not origin:
        raise ConfigError(
            "dequant.calibration: files needs compression.calibration_dir (the product names "
            "no calibration folder)",
            tc1,
        )
    return str(origin)


def _write_dequant_outputs(
    l1: Any,
    l2: Any,
    disp: np.ndarray,
    extra: Mapping[str, Any],
    disparity: str,
    quality: str,
    tc1_dq: str,
    tc2_dq: str,
    disparity_mean: str | None,
    disparity_cross: str | None,
) -> None:
    """The ``dequant`` rule's rasters: the disparities and quality in TC1 geometry, each
    dequantized image in its own."""
    from ..dem.geometry import georef
    from ..io.geotiff import write_geotiff

    ref = georef(l1, disp.shape)
    px = {"units": "px", "convention": "tc1[y]=tc2[y-d]"}
    write_geotiff(disparity, disp, **ref, tags=px)
    if disparity_mean:
        mean = np.asarray(extra["disparity_mean_px"], np.float32)
        write_geotiff(disparity_mean, mean, **ref, tags=px)
    if disparity_cross:
        cross = extra.get("disparity_cross_px", extra["disparity_mean_px"])
        write_geotiff(disparity_cross, np.asarray(cross, np.float32), **ref, tags=px)
    write_geotiff(quality, np.asarray(extra["quality"], np.float32), **ref)
    write_geotiff(tc1_dq, np.asarray(extra["tc1_dq_dn"], np.float32), **ref, tags={"units": "DN"})
    tc2_dn = np.asarray(extra["tc2_dq_dn"], np.float32)
    write_geotiff(tc2_dq, tc2_dn, **georef(l2, tc2_dn.shape), tags={"units": "DN"})


#: Pixels per table the weights are fitted on at most: above it each training pair gives a
#: seeded random subset of ``MAX_FIT_PIXELS // n_pairs`` of its valid pixels, which bounds
#: the rule's memory on full-size scenes (the demo's and reproduce runs stay below it).
MAX_FIT_PIXELS: int = 10_000_000
def dequant_gain_stage(
    *,
    disp_c: Sequence[str],
    disp_dq: Sequence[str],
    disp_u: Sequence[str],
    table: str,
    gain: str,
    disp_dq_mean: Sequence[str] = (),
    dequant: Mapping[str, Any] | None = None,
    smooth_px: float = SMOOTH_PX,
    stereo: Mapping[str, Any] | None = None,
    disp_dq_cross: Sequence[str] = (),
    tc1_c: Sequence[str] = (),
    modulate: bool = True,
    figure: str | None = None,
) -> dict[str, Any]:
    """The per-table weights of the ``dequant`` predictors, fitted on the training pairs.

    ``disp_c[i]``, ``disp_dq[i]``, ``disp_u[i]`` (and ``disp_dq_mean[i]``,
    ``disp_dq_cross[i]``) are pair ``i``'s compressed, dequantized (the ``dequant`` rule's
    ``disparity.tif``, ``disparity_mean.tif`` and ``disparity_cross.tif``) and uncompressed
    disparity GeoTIFFs. The weights ``w`` of the predictors of :func:`predictor_planes` (the
    Monte Carlo ``p = d_c - d_dq``, the conditional-mean ``p_m = d_c - d_dq_mean``, both
    smoothed, the cross-view ``p_x = d_c - d_dq_cross`` and its smoothing) minimise
    ``sum (r - w . P)^2`` (``r = d_c - d_u``) over every pixel valid in all: which predictor
    serves a table best depends on the table and the terrain (``docs/dequant.md``), and the
    Monte Carlo one over-shoots on the coarse tables. A predictor that is absent or the same
    as an earlier one (``disparity_mean.tif`` is ``disparity.tif`` for ``n_samples = 0``;
    ``disparity_cross.tif`` is ``disparity_mean.tif`` without the cross view) gets weight 0
    with its smoothing. With no training pair the weights are ``(1, 0, ...)``: the plain
    dequant residual.

    ``tc1_c[i]`` is pair ``i``'s compressed TC1 product; given, and with ``modulate``, each weight also
    varies linearly with the local contrast and brightness of that image
    (:mod:`kaguyadem.dequant.covariates`): the blend then has the six planes and the six
    times each standardised covariate (18 weights), and the JSON's ``modulation`` holds the
    covariates' names, window, training median ``center``, clip range ``lo`` / ``hi`` (1st
    and 99th percentiles) and ``weights`` (per covariate, :data:`WEIGHT_KEYS` order), and
    ``r_unmodulated`` / ``cut_pct_train_unmodulated`` the six planes' fit alone. ``figure``:
    a PNG of the weights against the covariates (:func:`kaguyadem.dequant.plots.plot_blend_weights`).

    Writes JSON with the weights (:data:`WEIGHT_KEYS`), ``smooth_px``, ``n_pixels``,
    ``n_pairs``, the correlations ``r`` (blend), ``r_mc``, ``r_mean`` and ``r_cross`` with
    the residual, ``cut_pct_train`` (the blend's cut of the residual SD on these pairs) and
    ``dequant``: the settings the weights belong to (``n_samples``, ``noise``, ``seed``,
    ``dn_per_count``, ``cross_view``; :func:`read_weights` gives them to ``apply``), and
    ``stereo``: the matcher settings of the disparities
    (``stereo``, resolved by :func:`kaguyadem.stereo.provenance.matcher_settings`), which ``apply``
    checks or adopts.
    """
    from ..dequant.blend import blend_predict, blend_weights, sample_pixels
    from ..dequant.covariates import (
        COVARIATES,
        SIGMA_PX,
        covariate_planes,
        standardise,
        training_range,
    )
    from ..io import pds
    from ..stereo.provenance import matcher_settings

    means, crosses, tc1s = list(disp_dq_mean), list(disp_dq_cross), list(tc1_c)
    if not (len(disp_c) == len(disp_dq) == len(disp_u)) or any(
        x and len(x) != len(disp_c) for x in (means, crosses, tc1s)
    ):
        raise ValueError(
            "dequant_gain_stage: one disp_c, disp_dq, disp_u (disp_dq_mean, disp_dq_cross, "
            "tc1_c) per pair"
        )
    modulated = bool(modulate and tc1s)
    per_pair = max(1, MAX_FIT_PIXELS // max(1, len(disp_c)))
    samples = []
    for i, (c, q, u) in enumerate(zip(disp_c, disp_dq, disp_u, strict=True)):
        dc = read_raster(c)
        mean = read_raster(means[i]) if means else None
        cross = read_raster(crosses[i]) if crosses else None
        planes = predictor_planes(dc, read_raster(q), mean, smooth_px, cross)
        covs: list[np.ndarray] = []
        if modulated:
            dn1 = pds.read_image(tc1s[i])[0]
            if dn1.shape != dc.shape:
                raise KaguyaDemError(
                    f"TC1 image {dn1.shape} is not the shape of its disparity {c} {dc.shape}",
                    tc1s[i],
                )
            covs = covariate_planes(dn1)
        samples.append(sample_pixels(planes, dc - read_raster(u), covs, per_pair, seed=i))
    out: dict[str, Any] = {"table": table, **dict.fromkeys(WEIGHT_KEYS, 0.0), "gain": 1.0}
    out.update(smooth_px=float(smooth_px), n_pixels=0, n_pairs=len(samples))
    out.update(r=float("nan"), r_mc=float("nan"), r_mean=float("nan"), r_cross=float("nan"))
    out.update(cut_pct_train=float("nan"), dequant=dict(dequant or {}))
    out["stereo"] = matcher_settings(stereo)
    if samples:
        cols = list(np.concatenate([sm[0] for sm in samples], axis=1))
        t = np.concatenate([sm[1] for sm in samples])
        zcols = list(np.concatenate([sm[2] for sm in samples], axis=1))
        n = int(t.size)

        def same(a: int, b: int) -> bool:
            return float(np.max(np.abs(cols[a] - cols[b]), initial=0.0)) == 0.0

        used = [0, 2]  # a predictor the same as an earlier one is left out with its smoothing
        if n > 8 and not same(0, 1):
            used += [1, 3]
        if n > 8 and not same(1, 4) and not same(0, 4):
            used += [4, 5]
        used.sort()
        x = [cols[k] for k in used]
        fits = n > len(used)
        w = blend_weights(x, t) if fits else np.array([1.0] + [0.0] * (len(used) - 1))
        pred = blend_predict(x, w)
        out["n_pixels"] = n
        if fits:
            out.update(r_mc=_corr(cols[0], t), r_mean=_corr(cols[1], t), r_cross=_corr(cols[4], t))
        if modulated and n > len(used) * (1 + len(COVARIATES)):
            center, lo, hi = training_range(zcols)
            zs = standardise(zcols, center, lo, hi)
            out["r_unmodulated"] = _corr(pred, t)
            out["cut_pct_train_unmodulated"] = _cut_pct(t, pred)
            w_all = blend_weights(x, t, zs)
            pred = blend_predict(x, w_all, zs)
            w, u = w_all[: len(used)], w_all[len(used) :].reshape(len(COVARIATES), len(used))
            mod_w = np.zeros((len(COVARIATES), len(WEIGHT_KEYS)))
            mod_w[:, used] = u
            out["modulation"] = {
                "covariates": list(COVARIATES),
                "sigma_px": float(SIGMA_PX),
                "center": center,
                "lo": lo,
                "hi": hi,
                "weights": [[float(v) for v in row] for row in mod_w],
            }
        for k, wk in zip(used, w, strict=True):
            out[WEIGHT_KEYS[k]] = float(wk)
        if fits:
            out.update(r=_corr(pred, t), cut_pct_train=_cut_pct(t, pred))
    if figure:
        from ..dequant.plots import plot_blend_weights

        cut = out["cut_pct_train"]
        fit = f"in-sample cut {cut:.1f} %" if np.isfinite(cut) else "no fit"
        plot_blend_weights(
            figure,
            [out[k] for k in WEIGHT_KEYS],
            out.get("modulation"),
            f"{table}: dequant weights on {out['n_pairs']} training pairs ({fit})",
        )
    atomic.write_json(gain, out)
    return out


def _cut_pct(target: np.ndarray, pred: np.ndarray) -> float:
    return 100.0 * (1.0 - float(np.std(target - pred) / np.std(target)))


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.corrcoef(a, b)[0, 1])


