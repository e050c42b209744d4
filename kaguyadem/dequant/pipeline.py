"""One compressed pair through ``dequant``, from one place: rematch, then calibrate.

1. :func:`rematch_pair`: both images dequantized in their own 8x8 grids with the table's
   prior and rematched (:func:`kaguyadem.dequant.rematch.dequant_disparity`) with a run's
   :class:`DequantSettings` (Monte Carlo draws, sensor noise model, cross view). The
   ``dequant`` rule (:func:`kaguyadem.stages.dequant.dequant_stage`) writes its outputs.
2. :func:`corrected_disparity`: the same rematch with the settings a table's
   :class:`~kaguyadem.dequant.weights.DequantWeights` were fitted with, then the calibrated
   disparity ``d_c - w . P`` (:func:`kaguyadem.dequant.weights.calibrated_dq`). ``apply``
   corrects a pair with it.
3. :func:`dequantized_images`: the images themselves, for products that other tools read
   (``kaguyadem dequantize``): each image's conditional mean, or optionally the cross view
   of a pair; :func:`dequantized_of` takes them from a rematch that made them.

Each takes the compressed images as arrays or decoded once (:func:`decoded_pair`,
:class:`~kaguyadem.dequant.image.CompressedImage`): ``apply`` decodes a pair once and passes
it to the rematch and the products.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from .image import CompressedImage, compressed_pair
from .rematch import rematch_images
from .sample import sensor_noise_var
from .weights import DequantWeights, calibrated_dq


def cross_view_kwargs(cross_view: Mapping[str, Any] | None) -> dict[str, Any]:
    """:func:`kaguyadem.dequant.rematch.dequant_disparity`'s cross-view keywords from the config's
    ``dequant.cross_view`` mapping (``enabled``, ``tau_scale``, ``iterations``; None: off)."""
    cv = dict(cross_view or {})
    if not cv.get("enabled", False):
        return {"cross_view": False}
    out: dict[str, Any] = {"cross_view": True, "cross_tau_scale": cv.get("tau_scale")}
    if cv.get("iterations") is not None:
        out["cross_iterations"] = int(cv["iterations"])
    return out


def count_noise_var(calibration: Any, noise: Mapping[str, float]) -> tuple[float, float]:
    """The sensor's noise ``var = a * counts + b`` in raw counts for the zero-bin draws of the
    onboard chain: shot noise of the signal above the dark (``a = 1 / gain_e_per_count``,
    ``b`` less the mean dark over the gain), read noise and the count rounding
    (``(read_noise_e / gain)^2 + 1/12``). ``calibration``: one or ``(tc1, tc2)`` (their darks
    averaged); ``noise``: the config's ``dequant.noise`` (its ``dn_per_count`` is not used)."""
    cals = calibration if isinstance(calibration, (tuple, list)) else (calibration,)
    dark = float(np.mean([np.mean(c.dark_counts) for c in cals]))
    g, r = float(noise["gain_e_per_count"]), float(noise["read_noise_e"])
    return 1.0 / g, max((r / g) ** 2 + 1.0 / 12.0 - dark / g, 1.0 / 12.0)


@dataclass(frozen=True)
class DequantSettings:
    """How ``dequant`` rematches a pair: the config's ``dequant:`` block.

    ``n_samples`` antithetic pairs of posterior draws (0: the conditional means once) from
    ``seed``; ``noise`` the sensor model of the zero-bin draws (``dn_per_count``,
    ``gain_e_per_count``, ``read_noise_e``; None: off); ``dn_per_count`` the coder's count
    scale (None: the coder ran on DN); ``cross_view`` the cross-view mapping of
    :func:`cross_view_kwargs` (None: off).
    """

    n_samples: int = 0
    seed: int = 0
    noise: Mapping[str, float] | None = None
    dn_per_count: float | None = None
    cross_view: Mapping[str, Any] | None = None

    @classmethod
    def of_weights(cls, weights: DequantWeights) -> DequantSettings:
        """The settings ``weights`` were fitted with; the cross view only when they blend it,
        with its settings as fitted (the library's defaults where a hand-written JSON names
        none)."""
        opts = weights.settings
        cross = {**dict(opts.get("cross_view") or {}), "enabled": True}
        return cls(
            n_samples=int(opts.get("n_samples") or 0),
            seed=int(opts.get("seed") or 0),
            noise=opts.get("noise"),
            dn_per_count=opts.get("dn_per_count"),
            cross_view=cross if weights.blends_cross else None,
        )


def decoded_pair(
    tc1_c_dn: np.ndarray | CompressedImage,
    tc2_c_dn: np.ndarray | CompressedImage,
    table_q: np.ndarray | str,
    *,
    prior: Any = None,
    settings: DequantSettings | None = None,
    calibration: Any = None,
) -> tuple[CompressedImage, CompressedImage]:
    """Both compressed images decoded once (:func:`kaguyadem.dequant.image.compressed_pair`),
    as a rematch with ``settings`` reads them: with ``prior``, in raw counts through
    ``calibration`` (one, or ``(tc1, tc2)``), else the settings' scalar ``dn_per_count``."""
    dn_per_count = None if calibration is not None or settings is None else settings.dn_per_count
    return compressed_pair(
        tc1_c_dn,
        tc2_c_dn,
        table_q,
        priors=(prior, prior),
        calibration=calibration,
        dn_per_count=dn_per_count,
    )


def rematch_pair(
    tc1_c_dn: np.ndarray | CompressedImage,
    tc2_c_dn: np.ndarray | CompressedImage,
    table_q: np.ndarray | str,
    *,
    stereo: Any,
    prior: Any = None,
    settings: DequantSettings,
    calibration: Any = None,
) -> tuple[np.ndarray, dict[str, Any]]:
    """The dequantized pair's disparity ``d_dq`` and
    :func:`~kaguyadem.dequant.rematch.dequant_disparity`'s extras, with ``settings``.
    ``calibration``: the onboard chain, ``(tc1, tc2)`` ground calibrations
    (:func:`kaguyadem.dequant.counts.pair_count_calibrations`); it replaces the settings'
    scalar ``dn_per_count``. The images may come decoded (:func:`decoded_pair`, with the same
    prior, settings and calibration); else they are decoded here, once for the whole rematch."""
    images = decoded_pair(
        tc1_c_dn, tc2_c_dn, table_q, prior=prior, settings=settings, calibration=calibration
    )
    noise = settings.noise
    counts_var = None
    if calibration is not None and noise:
        counts_var = count_noise_var(calibration, noise)
    return rematch_images(
        images,
        match_params=stereo,
        n_samples=int(settings.n_samples),
        seed=int(settings.seed),
        noise_var_dn=sensor_noise_var(**dict(noise)) if noise else None,
        noise_var_counts=counts_var,
        **cross_view_kwargs(settings.cross_view),
    )


def corrected_disparity(
    tc1_c_dn: np.ndarray | CompressedImage,
    tc2_c_dn: np.ndarray | CompressedImage,
    table_q: np.ndarray,
    disp_c_px: np.ndarray,
    *,
    stereo: Any,
    prior: Any = None,
    weights: DequantWeights,
    calibration: Any = None,
) -> tuple[np.ndarray, dict[str, Any]]:
    """The calibrated dequantized disparity of a compressed pair whose own disparity is
    ``disp_c_px``, rematched with the settings ``weights`` name (and the pair's ground
    ``calibration`` on the onboard chain; the images as :func:`rematch_pair` takes them);
    and the rematch's extras."""
    d_dq, extra = rematch_pair(
        tc1_c_dn,
        tc2_c_dn,
        table_q,
        stereo=stereo,
        prior=prior,
        settings=DequantSettings.of_weights(weights),
        calibration=calibration,
    )
    calibrated = calibrated_dq(
        disp_c_px,
        d_dq,
        weights,
        extra["disparity_mean_px"],
        extra.get("disparity_cross_px"),
        tc1_c_dn.dn if isinstance(tc1_c_dn, CompressedImage) else tc1_c_dn,
    )
    return calibrated, extra


def dequantized_of(
    extra: Mapping[str, Any], cross_view: bool = False
) -> tuple[np.ndarray, np.ndarray]:
    """The dequantized images a rematch's extras hold: the conditional means, or with
    ``cross_view`` the cross view's (which the rematch must have run); each in its own
    geometry, float32 DN."""
    if cross_view:
        return extra["tc1_x_dn"], extra["tc2_x_dn"]
    return extra["tc1_dq_dn"], extra["tc2_dq_dn"]


def dequantized_images(
    tc1_c_dn: np.ndarray | CompressedImage,
    tc2_c_dn: np.ndarray | CompressedImage | None,
    table_q: np.ndarray,
    *,
    prior: Any = None,
    stereo: Any = None,
    cross_view: Mapping[str, Any] | None = None,
    calibration: Any = None,
) -> tuple[np.ndarray, np.ndarray | None, dict[str, Any]]:
    """The dequantized images of one compressed product or of a pair.

    ``calibration``: the onboard chain, each image's ground calibration (one, or ``(tc1,
    tc2)`` for a pair); the images are dequantized in raw counts and returned as DN. Each
    image may come decoded (:func:`kaguyadem.dequant.image.compressed_image`; ``prior`` and
    ``calibration`` None, or its own).

    By default each image is its own conditional mean within its quantization bins
    (:func:`kaguyadem.dequant.rematch.dequantize` with ``prior``): no match is needed, and the
    image owes nothing to the other view. With ``cross_view`` (a mapping; ``tau_scale``,
    ``iterations``: :mod:`kaguyadem.dequant.cross`) a pair is instead dequantized each image
    against the other view, which needs the pair matched (``stereo``) and pulls each image
    towards the other as the current disparity maps it (measured in ``docs/apply.md``: closer
    to the uncompressed DN on the coarse tables, but not at ``SF008S_A``, and a worse rematch
    on some scenes). Returns ``(tc1, tc2, info)``: float32 DN in each image's own geometry
    (``tc2`` None for one image); ``info`` says what was done (``method``, ``n_matches``)."""
    from .rematch import dequantize

    cals = calibration if isinstance(calibration, (tuple, list)) else (calibration, calibration)
    if cross_view is None or tc2_c_dn is None:
        images = [
            dequantize(x, table_q, prior=prior, calibration=c)
            for x, c in zip((tc1_c_dn, tc2_c_dn), cals, strict=True)
            if x is not None
        ]
        tc2 = np.asarray(images[1], np.float32) if len(images) > 1 else None
        return (
            np.asarray(images[0], np.float32),
            tc2,
            {"method": "conditional mean", "n_matches": 0},
        )
    cross = {**dict(cross_view), "enabled": True}
    _, extra = rematch_pair(
        tc1_c_dn,
        tc2_c_dn,
        table_q,
        stereo=stereo,
        prior=prior,
        settings=DequantSettings(cross_view=cross),
        calibration=None if calibration is None else tuple(cals),
    )
    tc1, tc2 = dequantized_of(extra, cross_view=True)
    info = {
        "method": "cross view",
        "n_matches": int(extra["n_matches"]),
        "cross_view": extra.get("cross_view"),
    }
    return np.asarray(tc1, np.float32), np.asarray(tc2, np.float32), info
