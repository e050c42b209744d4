"""Stages of ``dem.smk``: full-scene residuals, DEMs and their quality."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import TYPE_CHECKING, Any

import numpy as np

from ..errors import ImageError, KaguyaDemError
from ..io import atomic
from ..methods import applied_residual
from ._io import read_raster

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
        from ..dequant.weights import calibrated_dq_of_files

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
    from ..dem.shade import hillshades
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
    shades = hillshades(panels, grid_m)  # once, for the figure and the GeoTIFF
    plot_hillshades(
        hillshade, panels, grid_m, suptitle=f"{pair} — {table}: hillshades", shades=shades
    )
    if hillshade_tif:
        from ..dem.geometry import georef
        from ..dem.shade import write_hillshade_geotiff

        write_hillshade_geotiff(
            hillshade_tif, panels, grid_m, **georef(label, ref.shape), shades=shades
        )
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
