"""Stages of ``dequant.smk``: the training-free ``dequant`` correction.

``dequant_prior_stage`` fits the coefficient prior of one table on the training pairs'
uncompressed images (prior ``fitted``) or writes the training-free Laplacian prior
(``laplace``); ``dequant_stage`` dequantizes both compressed images of a (pair, table) with it,
each in its own 8x8 grid, and rematches them with the same matcher parameters as the
``disparity`` rule. The ``dequant`` method's residual is then ``d_c - d_dq``
(:mod:`kaguyadem.dequant`, ``docs/dequant.md``).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from .. import atomic
from ._io import check_matched, read_raster


def dequant_prior_stage(
    *,
    images: Sequence[str],
    table: str,
    prior: str,
    kind: str = "fitted",
    n_activity_classes: int = 4,
    table_file: str | None = None,
    dn_per_count: float | None = None,
) -> dict[str, Any]:
    """Write the dequantization prior of ``table`` (JSON) from uncompressed ``images``.

    ``kind="fitted"``: offsets measured on the images (compressed here with the table);
    ``kind="laplace"``: the per-image Laplacian prior, which needs no training image.
    """
    from .. import dequant, jpeg, pds
    from ..dequant_prior import laplace_prior, write_prior
    from ..errors import ConfigError

    jpeg.set_registry_file(table_file)
    q = jpeg.table(table)
    if kind == "laplace":
        fitted = laplace_prior(n_activity_classes)
    elif kind == "fitted":
        if not images:
            raise ConfigError(
                "a fitted dequant prior needs training images (no training pair)", prior
            )
        fitted = dequant.fit_prior(
            (pds.read_image(p)[0] for p in images),
            q,
            n_activity_classes=n_activity_classes,
            table_name=table,
            dn_per_count=dn_per_count,
        )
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
    stereo: Mapping[str, Any] | None = None,
    table_file: str | None = None,
    n_samples: int = 0,
    dn_per_count: float | None = None,
    noise: Mapping[str, float] | None = None,
    seed: int = 0,
) -> dict[str, Any]:
    """Dequantize a compressed pair with the table's prior and rematch it.

    Writes the disparity ``d_dq`` and its quality (TC1 geometry), the two dequantized images
    (each in its own geometry, float32 DN) and ``info`` JSON. ``n_samples`` > 0 matches that
    many antithetic pairs of posterior draws instead of the conditional means once
    (:func:`kaguyadem.dequant.dequant_disparity`, draws from ``seed``); ``noise`` the sensor
    model of the zero-bin draws (``dn_per_count``, ``gain_e_per_count``, ``read_noise_e``:
    :func:`kaguyadem.dequant_sample.sensor_noise_var`; None: off); ``dn_per_count`` as the
    compression used.
    """
    from .. import jpeg, pds
    from ..dem import write_geotiff
    from ..dequant import dequant_disparity
    from ..dequant_prior import read_prior
    from ..errors import ImageError
    from ..height import georef
    from ..pairs import check_pair_labels

    jpeg.set_registry_file(table_file)
    dn1, l1 = pds.read_image(tc1)
    dn2, l2 = pds.read_image(tc2)
    check_pair_labels(tc1, tc2, l1, l2)
    if not l1.compressed:
        raise ImageError("dequant needs a compressed product (Q_TABLE_ID is N/A)", tc1)
    from ..dequant_sample import sensor_noise_var

    the_prior = read_prior(prior)
    noise_var = sensor_noise_var(**dict(noise)) if noise else None
    disp, extra = dequant_disparity(
        dn1,
        dn2,
        jpeg.table(l1.q_table_id),
        match_params=stereo,
        prior=the_prior,
        n_samples=int(n_samples),
        dn_per_count=dn_per_count,
        noise_var_dn=noise_var,
        seed=int(seed),
    )
    valid = np.isfinite(disp)
    meta = {
        "tc1": str(tc1),
        "tc2": str(tc2),
        "q_table_id": l1.q_table_id,
        "prior": the_prior.kind,
        "n_samples": int(n_samples),
        "valid_fraction": float(valid.mean()),
        **{k: v for k, v in extra["info"].items() if k not in ("params",)},
    }
    check_matched(meta["valid_fraction"], tc1)
    ref = georef(l1, disp.shape)
    write_geotiff(disparity, disp, **ref, tags={"units": "px", "convention": "tc1[y]=tc2[y-d]"})
    write_geotiff(quality, np.asarray(extra["quality"], np.float32), **ref)
    write_geotiff(tc1_dq, np.asarray(extra["tc1_dq_dn"], np.float32), **ref, tags={"units": "DN"})
    write_geotiff(
        tc2_dq,
        np.asarray(extra["tc2_dq_dn"], np.float32),
        **georef(l2, dn2.shape),
        tags={"units": "DN"},
    )
    atomic.write_json(info, meta)
    return meta


def dequant_gain_stage(
    *,
    disp_c: Sequence[str],
    disp_dq: Sequence[str],
    disp_u: Sequence[str],
    table: str,
    gain: str,
) -> dict[str, Any]:
    """The per-table gain of the ``dequant`` residual, fitted on the training pairs.

    ``disp_c[i]``, ``disp_dq[i]``, ``disp_u[i]`` are pair ``i``'s compressed, dequantized and
    uncompressed disparity GeoTIFFs. The gain ``g`` minimises ``sum (r - g p)^2`` over every
    pixel valid in all three (``p = d_c - d_dq``, ``r = d_c - d_u``): where the dequantized
    pair's disparity over-shoots (the coarse tables, whose residual is mostly in zero bins)
    it is < 1. With no training pair the gain is 1. Writes ``{"table", "gain", "n_pixels",
    "r"}`` as JSON.
    """
    from ..dequant import fit_residual_weights

    if not (len(disp_c) == len(disp_dq) == len(disp_u)):
        raise ValueError("dequant_gain_stage: one disp_c, disp_dq and disp_u per pair")
    feats, targets = [], []
    for c, q, u in zip(disp_c, disp_dq, disp_u, strict=True):
        dc = read_raster(c)
        feats.append((dc - read_raster(q),))
        targets.append(dc - read_raster(u))
    g, n, r = 1.0, 0, float("nan")
    if feats:
        g = float(fit_residual_weights(feats, targets)[0])
        p = np.concatenate([f[0].ravel() for f in feats])
        t = np.concatenate([x.ravel() for x in targets])
        ok = np.isfinite(p) & np.isfinite(t)
        n = int(ok.sum())
        r = float(np.corrcoef(p[ok], t[ok])[0, 1]) if n > 2 else float("nan")
    out = {"table": table, "gain": g, "n_pixels": n, "r": r, "n_pairs": len(feats)}
    atomic.write_json(gain, out)
    return out


def read_gain(path: str | None) -> float:
    """The gain a :func:`dequant_gain_stage` JSON holds (1 when no path is given)."""
    import json
    from pathlib import Path

    if not path:
        return 1.0
    return float(json.loads(Path(path).read_text())["gain"])


def calibrated_dq(disp_c: np.ndarray, disp_dq: np.ndarray, gain: float) -> np.ndarray:
    """``d_c - gain (d_c - d_dq)``: the dequantized disparity with the residual rescaled."""
    return (disp_c - gain * (disp_c - disp_dq)).astype(np.float32)
