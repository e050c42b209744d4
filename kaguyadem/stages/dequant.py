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
from ._io import check_matched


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
