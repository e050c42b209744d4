"""Stages of ``dem.smk``: full-scene residuals, DEMs, their quality, and ``apply``."""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ImageError, KaguyaDemError
from ..io import atomic
from ..methods import applied_residual
from ._io import check_matched, match_products, read_raster

if TYPE_CHECKING:
    import pandas as pd


def _scene_inputs(
    tc1: str, tc2: str, disparity: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray, Any]:
    """TC1 DN, TC2 DN rectified by the disparity, the disparity, TC1's label."""
    from ..io import pds
    from ..learn import tiles

    dn1, l1 = pds.read_image(tc1)
    dn2, _ = pds.read_image(tc2)
    disp = read_raster(disparity)
    if disp.shape != dn1.shape:
        raise ImageError(f"disparity {disp.shape} does not match TC1 {dn1.shape}", disparity)
    return dn1, tiles.rectify(dn2, disp), disp, l1


def infer_scene_stage(
    *,
    method: str,
    tc1: str,
    tc2: str,
    disparity: str,
    stats: str,
    residual: str,
    model: str | None = None,
    infer_config: Mapping[str, Any] | None = None,
    table_file: str | None = None,
    quality: str | None = None,
    sigma_px: str | None = None,
    disp_dq: str | None = None,
    tc1_dq: str | None = None,
    tc2_dq: str | None = None,
    dequant_gain: str | None = None,
    disp_dq_mean: str | None = None,
    disp_dq_cross: str | None = None,
) -> None:
    """Residual map (px) of a whole compressed scene, as a GeoTIFF in TC1 geometry.

    Optional scene planes, as the tiles hold them: the compressed match's ``quality`` and
    ``sigma_px``, and the ``dequant`` rule's disparity ``disp_dq`` and dequantized images
    ``tc1_dq`` / ``tc2_dq`` (TC2 geometry, rectified here) - for ``dequant`` (which reads
    ``disp_dq``) and for learned models with aux planes; ``dequant_gain`` calibrates ``disp_dq``
    (with ``disp_dq_mean`` and ``disp_dq_cross``) as the tile stage does."""
    from ..compression import jpeg
    from ..dem.geometry import georef
    from ..io.geotiff import write_geotiff
    from ..learn.infer import predict_scene_residual

    jpeg.set_registry_file(table_file)
    dn1, tc2r, disp, label = _scene_inputs(tc1, tc2, disparity)
    planes = {
        name: read_raster(path)
        for name, path in (
            ("quality", quality),
            ("sigma_px", sigma_px),
            ("disp_dq", disp_dq),
            ("tc1_dq", tc1_dq),
        )
        if path
    }
    if "disp_dq" in planes and dequant_gain:
        from .dequant import calibrated_dq_of_files

        planes["disp_dq"] = calibrated_dq_of_files(
            disp, planes["disp_dq"], dequant_gain, disp_dq_mean, disp_dq_cross, dn1
        )
    if tc2_dq:
        from ..learn.tiles import rectify

        planes["tc2r_dq"] = rectify(read_raster(tc2_dq), disp)
    out = predict_scene_residual(
        model or method, dn1, tc2r, disp, label.q_table_id, stats, infer_config, planes
    )
    bands = [out["residual_px"]]
    if out.get("uncertainty_px") is not None:
        bands.append(out["uncertainty_px"])
    write_geotiff(
        residual,
        np.stack(bands),
        **georef(label, disp.shape),
        tags={
            "units": "px",
            "method": method,
            "bands": ",".join(["residual", "uncertainty"][: len(bands)]),
        },
    )


def dem_stage(
    *,
    tc1: str,
    disparity: str,
    dem: str,
    pair: Mapping[str, Any] | None = None,
    residual: str | None = None,
) -> dict[str, Any]:
    """A DEM GeoTIFF from a disparity map, optionally corrected: ``d_c - r_hat``.

    Where ``r_hat`` is NaN (``dequant`` where the rematch of the dequantized pair found no
    match) the uncorrected ``d_c`` is kept, as :func:`apply_stage` does and as the evaluation
    scores it: a method without an answer leaves the pixel as it was instead of a hole.
    """
    from ..dem.geometry import disparity_to_height, georef
    from ..io import pds
    from ..io.geotiff import write_geotiff

    label = pds.read_label(tc1)
    disp = read_raster(disparity)
    if residual:
        res = read_raster(residual)
        if res.shape != disp.shape:
            raise ImageError(
                f"residual {res.shape} does not match disparity {disp.shape}", residual
            )
        disp = disp - applied_residual(res).astype(disp.dtype)
    d0 = (pair or {}).get("d0_px")
    d0 = float(d0) if d0 not in (None, "") else None
    height, info = disparity_to_height(disp, label, d0)
    write_geotiff(
        dem,
        height,
        **georef(label, height.shape),
        tags={
            "units": "m",
            "source_disparity": disparity,
            "residual": residual or "",
            **{k: v for k, v in info.items() if k not in ("plane_removed", "emission_deg")},
        },
    )
    return info


def dem_compare_stage(
    *,
    reference: str,
    compressed: str,
    tc1: str,
    corrected: Mapping[str, str],
    pair: str,
    table: str,
    metrics: str,
    hillshade: str,
    errors: str,
    truth_dem: str | None = None,
    hillshade_tif: str | None = None,
) -> pd.DataFrame:
    """DEM quality (RMSE, NMAD, slope error at 10/30 m, per DN band) and the figures
    (``hillshade_tif``: the hillshades as a georeferenced GeoTIFF, one band per DEM)."""
    import pandas as pd

    from ..dem.geometry import label_geometry
    from ..dem.metrics import dem_metrics_by_band, error_maps
    from ..dem.plots import plot_error_maps, plot_hillshades
    from ..io import pds

    dn, label = pds.read_image(tc1)
    geom = label_geometry(label)
    # slopes on one spacing (square-pixel metrics: m_per_sample); hillshades on both
    spacing, grid_m = geom.m_per_sample, (geom.m_per_line, geom.m_per_sample)
    ref = read_raster(reference)
    dems = {
        "compressed": read_raster(compressed),
        **{m: read_raster(p) for m, p in corrected.items()},
    }
    refs = {"uncompressed": ref}
    if truth_dem:
        refs["truth"] = read_raster(truth_dem)
    rows = []
    for ref_name, ref_dem in refs.items():
        compared = {**dems, "uncompressed": ref} if ref_name == "truth" else dems
        for name, dem in compared.items():
            frame = dem_metrics_by_band(dem, ref_dem, dn, spacing)
            frame.insert(0, "reference", ref_name)
            frame.insert(0, "dem", name)
            rows.append(frame)
    out = pd.concat(rows, ignore_index=True)
    out.insert(0, "table", table)
    out.insert(0, "pair", pair)
    atomic.write_csv(metrics, out)

    panels = {**dems, "uncompressed (reference)": ref}
    if truth_dem:
        panels["truth"] = refs["truth"]
    plot_hillshades(hillshade, panels, grid_m, suptitle=f"{pair} — {table}: hillshades")
    if hillshade_tif:
        from ..dem.geometry import georef
        from ..dem.shade import write_hillshade_geotiff

        write_hillshade_geotiff(hillshade_tif, panels, grid_m, **georef(label, ref.shape))
    err_h, err_s = error_maps(dems, ref, spacing, baseline_m=30.0)
    plot_error_maps(
        errors,
        err_h,
        slope_errors=err_s,
        slope_baseline_m=30.0,
        suptitle=f"{pair} — {table}: error vs the uncompressed DEM",
    )
    return out


def dem_summary_stage(*, metrics: Sequence[str], out: str) -> pd.DataFrame:
    """Concatenate the per-(pair, table) DEM metrics into one table."""
    import pandas as pd

    frames = [pd.read_csv(p) for p in metrics]
    if not frames:
        raise KaguyaDemError("no DEM metrics to summarise (no test pair?)", out)
    frame = pd.concat(frames, ignore_index=True)
    atomic.write_csv(out, frame)
    return frame


def _apply_dequant(
    dn1: np.ndarray,
    dn2: np.ndarray,
    table_q: np.ndarray,
    disp_c: np.ndarray,
    stereo: Mapping[str, Any] | None,
    prior: Any,
    weights: Any,
) -> tuple[np.ndarray, dict[str, Any]]:
    """The calibrated dequantized disparity of a pair, with the settings its
    :class:`~kaguyadem.stages.dequant.DequantWeights` name."""
    from ..dequant.rematch import dequant_disparity
    from ..dequant.sample import sensor_noise_var
    from .dequant import calibrated_dq, cross_view_kwargs

    opts = weights.settings
    noise = opts.get("noise")
    # the cross view only when the weights use it, with its settings as they were fitted
    # (the library's defaults where a hand-written JSON names none)
    fitted_cross = {**dict(opts.get("cross_view") or {}), "enabled": True}
    cross = cross_view_kwargs(fitted_cross if weights.blends_cross else None)
    d_dq, extra = dequant_disparity(
        dn1,
        dn2,
        table_q,
        match_params=stereo,
        prior=prior,
        n_samples=int(opts.get("n_samples") or 0),
        seed=int(opts.get("seed") or 0),
        noise_var_dn=sensor_noise_var(**dict(noise)) if noise else None,
        dn_per_count=opts.get("dn_per_count"),
        **cross,
    )
    return (
        calibrated_dq(
            disp_c,
            d_dq,
            weights,
            extra["disparity_mean_px"],
            extra.get("disparity_cross_px"),
            dn1,
        ),
        extra,
    )


def apply_stage(
    *,
    tc1: str,
    tc2: str,
    disparity: str,
    dem: str,
    hillshade: str,
    info: str,
    hillshade_tif: str | None = None,
    method: str | None = None,
    model_dir: str | None = None,
    prior: str | None = None,
    force: bool = False,
    stereo: Mapping[str, Any] | None = None,
    table_file: str | None = None,
    infer_config: Mapping[str, Any] | None = None,
    estimate_table: bool = True,
    dequant_gain: str | None = None,
) -> dict[str, Any]:
    """Correct a compressed TC pair and write the corrected disparity (``disparity``), the
    DEM (``dem``), a hillshade figure (``hillshade``; ``hillshade_tif`` the same as a
    GeoTIFF) and ``info`` JSON.

    ``method="dequant"`` needs no model: both images are dequantized with ``prior`` (the
    workflow's fitted prior of the table; the Laplacian prior when None or fitted for another
    table) and rematched. Otherwise ``model_dir`` is a trained model folder (``method``
    defaults to its method), refused for a table it was not trained on unless ``force``.

    ``dequant_gain``: the run's per-table weights of the dequant residual (the
    ``dequant_gain`` rule's JSON, which also says which dequant settings they were fitted for:
    ``n_samples``, ``noise``, ``seed``). Without it: the conditional-mean rematch, gain 1.
    A ``Q_TABLE_ID`` that the registry does not hold is estimated from both images
    (:func:`kaguyadem.compression.estimate.resolve_table`; said in the log and ``info``), unless
    ``estimate_table`` is False.

    ``stereo``: the matcher settings. A correction is only valid for the matcher it was fitted
    with, which the weights JSON and the model's ``model.json`` (its tile stats) record
    (:mod:`kaguyadem.stereo.provenance`): with ``stereo`` None those settings are used (the
    defaults when nothing records any); given settings that differ are refused, naming the
    file and each setting, unless ``force``. ``info`` says which settings matched the pair.
    """
    import logging

    from ..compression import jpeg
    from ..dem.geometry import disparity_to_height, georef
    from ..dem.plots import plot_hillshades
    from ..io import pds
    from ..io.geotiff import write_geotiff
    from ..io.pairs import check_pair_labels
    from ..learn import tiles
    from ..stereo.provenance import matcher_settings, settings_for
    from .dequant import read_weights

    jpeg.set_registry_file(table_file)
    dn1, l1 = pds.read_image(tc1)
    dn2, l2 = pds.read_image(tc2)
    check_pair_labels(tc1, tc2, l1, l2)
    if not l1.compressed:
        raise KaguyaDemError(
            "apply needs a compressed product (Q_TABLE_ID is N/A): nothing to correct", tc1
        )
    table = l1.q_table_id
    table_q, table_info = _apply_table(l1, dn1, dn2, estimate_table)
    fitted: list[tuple[str, Any]] = []
    on_dequant = method == "dequant"
    if method != "dequant":
        if not model_dir:
            raise KaguyaDemError(f"apply with method {method!r} needs a model folder", tc1)
        model, meta = _apply_model(model_dir, table, force)
        method = str(meta["method"])
        aux = tuple(getattr(model, "config", {}).get("aux", ()) or ())
        on_dequant = bool({"tc1_dq", "tc2r_dq", "disp_dq"} & set(aux))  # a model on dequant
        from ..learn.train_io import model_json_path

        fitted.append((str(model_json_path(model_dir)), (meta.get("stats") or {}).get("stereo")))
    weights = read_weights(dequant_gain if on_dequant else None)  # only read when used
    if on_dequant and dequant_gain:
        fitted.append((str(dequant_gain), weights.stereo))
    stereo, notes = settings_for(stereo, fitted, force)
    for note in notes:
        logging.getLogger(__name__).warning("%s", note)

    result = match_products(dn1, dn2, tc1, tc2, stereo)
    disp = result.disparity_px
    check_matched(float(np.isfinite(disp).mean()), tc1)
    extra_info: dict[str, Any] = {}
    if method == "dequant":
        from .dequant import WEIGHT_KEYS

        the_prior = _apply_prior(prior, table_q)
        d_dq, _ = _apply_dequant(dn1, dn2, table_q, disp, stereo, the_prior, weights)
        residual = (disp - d_dq).astype(np.float32)
        extra_info = {
            "prior": the_prior.kind,
            "weights": dict(zip(WEIGHT_KEYS, weights.weights, strict=True)),
            "modulation": dict(weights.modulation) if weights.modulation else None,
            "dequant": dict(weights.settings),
            "model": None,
        }
    else:
        from ..learn.infer import predict_scene_residual

        stats = meta.get("stats") or json.loads((Path(model_dir) / "stats.json").read_text())
        tc2r = tiles.rectify(dn2, disp)
        planes = {"quality": result.quality, "sigma_px": result.sigma_px}
        if on_dequant:
            d_dq, dq = _apply_dequant(
                dn1, dn2, table_q, disp, stereo, _apply_prior(prior, table_q), weights
            )
            planes.update(
                disp_dq=d_dq,
                tc1_dq=dq["tc1_dq_dn"],
                tc2r_dq=tiles.rectify(dq["tc2_dq_dn"], disp),
            )
        pred = predict_scene_residual(model, dn1, tc2r, disp, table_q, stats, infer_config, planes)
        residual = pred["residual_px"]
        extra_info = {"model": str(model_dir)}
    corrected = disp - applied_residual(residual)
    height_c, _ = disparity_to_height(disp, l1)
    height, hinfo = disparity_to_height(corrected, l1)

    ref = georef(l1, disp.shape)
    write_geotiff(disparity, corrected, **ref, tags={"units": "px"})
    write_geotiff(
        dem,
        height,
        **ref,
        tags={"units": "m", "relative": hinfo["relative"], "method": method},
    )
    plot_hillshades(
        hillshade,
        {"compressed": height_c, "corrected": height},
        hinfo["spacing_m"],
        suptitle=f"{l1.product_id} ({table}) corrected with {method}",
    )
    if hillshade_tif:
        from ..dem.shade import write_hillshade_geotiff

        write_hillshade_geotiff(
            hillshade_tif, {"compressed": height_c, "corrected": height}, hinfo["spacing_m"], **ref
        )
    summary = {
        "tc1": str(tc1),
        "tc2": str(tc2),
        "q_table_id": table,
        "table": table_info,
        "method": method,
        **extra_info,
        "valid_fraction": float(np.isfinite(corrected).mean()),
        "residual_sd_px": float(np.nanstd(residual)),
        "relative": hinfo["relative"],
        "stereo": matcher_settings(stereo),
        "match": {k: v for k, v in result.info.items() if k not in ("params", "overlap")},
    }
    atomic.write_json(info, summary)
    return summary


def _apply_table(
    label: Any, dn1: np.ndarray, dn2: np.ndarray, estimate: bool
) -> tuple[np.ndarray, dict[str, Any]]:
    """The pair's 8x8 table: the registered one of its ``Q_TABLE_ID``, else estimated."""
    import logging

    from ..compression import jpeg
    from ..compression.estimate import resolve_table

    table, info = resolve_table(label, dn1, dn2, allow_estimate=estimate)
    if isinstance(table, str):
        return jpeg.table(table), info
    logging.getLogger(__name__).warning("%s: %s", label.path, info.get("message", "estimated"))
    return np.asarray(table, np.float64), {
        k: v for k, v in info.items() if isinstance(v, (str, int, float, bool, list, dict))
    }


def _apply_model(model_dir: str, table: str, force: bool) -> tuple[Any, dict[str, Any]]:
    """The trained model of ``model_dir``, refused for a table it was not trained on."""
    from ..learn.train_io import load_model
    from ..methods import check_model_table

    model, meta = load_model(model_dir)
    check_model_table(meta, table, model_dir, force)
    return model, meta


def _apply_prior(prior: str | None, table_q: np.ndarray) -> Any:
    """The dequantization prior for ``apply``: the fitted one of this very table, else the
    training-free Laplacian prior."""
    from ..dequant.prior import laplace_prior, read_prior

    if prior and Path(prior).exists():
        fitted = read_prior(prior)
        if fitted.table_q is None or np.array_equal(np.asarray(fitted.table_q), table_q):
            return fitted
    return laplace_prior(4)
