"""Stages of ``maps.smk``: map-projected DEMs (``point2dem``) and their alignment to a
reference DEM (``pc_align`` + ``geodiff``)."""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..errors import KaguyaDemError
from ..io import atomic


def check_mappable(tc1: str, projection: str = "auto", posting_m: float = 10.0) -> None:
    """Refuse, naming ``tc1``, a product whose corners cannot give a bounded map grid
    (:func:`kaguyadem.dem.mapproj.check_map_extent`); nothing is read but the label."""
    from ..dem.geometry import label_geometry
    from ..dem.mapproj import check_map_extent, projection_crs
    from ..io import pds

    label = pds.read_label(tc1)
    if not getattr(label, "corners", None):
        raise KaguyaDemError("the label has no corner coordinates: cannot map-project", tc1)
    lat = float(np.mean([c[0] for c in label.corners]))
    lon = float(label.scene_center_longitude or label.corners[0][1])
    try:
        check_map_extent(
            label.corners,
            (label.lines, label.line_samples),
            label_geometry(label),
            projection_crs(lat, lon, projection),
            posting_m,
        )
    except KaguyaDemError as exc:
        if exc.path is not None:
            raise
        raise type(exc)(exc.problem, tc1) from exc


def map_dem(
    image_dem: str,
    tc1: str,
    out: str,
    *,
    projection: str = "auto",
    posting_m: float = 10.0,
    sigma: str | None = None,
    sigma_out: str | None = None,
) -> dict[str, Any]:
    """One TC1-geometry DEM GeoTIFF as a map-projected COG (``out``); returns its info.

    ``sigma``: the DEM's 1-sigma height raster (m, TC1 geometry; rule ``dem_uncertainty``),
    projected onto the same grid as ``sigma_out``."""
    if bool(sigma) != bool(sigma_out):
        raise KaguyaDemError("a sigma raster and its map output go together", image_dem)
    from ..dem.geometry import label_geometry
    from ..dem.mapproj import map_project, projection_crs
    from ..io import pds
    from ..io.geotiff import read_geotiff, write_geotiff

    label = pds.read_label(tc1)
    if not getattr(label, "corners", None):
        raise KaguyaDemError("the label has no corner coordinates: cannot map-project", tc1)
    height, profile = read_geotiff(image_dem)
    if height.ndim != 2 or height.shape != (label.lines, label.line_samples):
        raise KaguyaDemError(
            f"DEM {height.shape} is not in the TC1 image geometry "
            f"({label.lines} x {label.line_samples})",
            image_dem,
        )
    lat = float(np.mean([c[0] for c in label.corners]))
    lon = float(label.scene_center_longitude or label.corners[0][1])
    crs = projection_crs(lat, lon, projection)
    extra = []
    if sigma:
        sig, _ = read_geotiff(sigma)
        if sig.shape != height.shape:
            raise KaguyaDemError(f"sigma {sig.shape} does not match the DEM {height.shape}", sigma)
        extra.append(sig)
    try:
        grid = map_project(
            height,
            label.corners,
            label_geometry(label),
            crs=crs,
            posting_m=posting_m,
            extra_bands=extra,
        )
    except KaguyaDemError as exc:
        if exc.path is not None:
            raise
        raise type(exc)(exc.problem, tc1) from exc
    relative = str(profile["tags"].get("relative", "")).lower() == "true"
    info = {
        "crs": crs.name,
        "posting_m": grid.posting_m,
        "shape": list(grid.bands.shape[1:]),
        "valid_fraction": float(np.isfinite(grid.bands[0]).mean()),
        "heights": "relative" if relative else "absolute (m above the 1737.4 km sphere)",
    }
    write_geotiff(
        out,
        grid.bands[0],
        transform=grid.transform,
        crs=grid.rasterio_crs,
        units="m",
        tags={
            "source_dem": image_dem,
            "placement": "great circles between the label corners + the height's shift",
            "heights": info["heights"],
            "relative": str(relative),
        },
    )
    if sigma_out:
        write_geotiff(
            sigma_out,
            np.where(np.isfinite(grid.bands[0]), grid.bands[1], np.nan).astype(np.float32),
            transform=grid.transform,
            crs=grid.rasterio_crs,
            units="m",
            tags={"what": "1-sigma height uncertainty", "source": sigma, "dem": out},
        )
    return info


def dem_map_stage(
    *,
    dems: Mapping[str, str],
    tc1: str,
    out: Mapping[str, str],
    projection: str = "auto",
    posting_m: float = 10.0,
    sigma: Mapping[str, str] | None = None,
    sigma_out: Mapping[str, str] | None = None,
) -> dict[str, Any]:
    """Map-project several TC1-geometry DEMs of one pair (``dems`` and ``out`` by name),
    and their 1-sigma rasters (``sigma`` and ``sigma_out``, by the same names) when given."""
    sigma, sigma_out = dict(sigma or {}), dict(sigma_out or {})
    missing = sorted((set(dems) ^ set(out)) | (set(sigma) ^ set(sigma_out)))
    if missing:
        raise KaguyaDemError(f"DEMs and outputs do not match: {', '.join(missing)}", tc1)
    return {
        name: map_dem(
            dems[name],
            tc1,
            out[name],
            projection=projection,
            posting_m=posting_m,
            sigma=sigma.get(name),
            sigma_out=sigma_out.get(name),
        )
        for name in dems
    }


def _reference_on(reference: str, transform: Any, crs: Any, shape: tuple[int, int]) -> Any:
    """The reference DEM resampled (bilinear) onto a grid; and its own posting (m)."""
    import rasterio
    from rasterio.errors import RasterioError
    from rasterio.warp import Resampling, reproject

    try:
        with rasterio.open(reference) as src:
            if src.crs is None:
                raise KaguyaDemError("the reference DEM has no CRS", reference)
            data = src.read(1, masked=True).astype(np.float32).filled(np.nan)
            src_t, src_crs = src.transform, src.crs
            native = float(abs(src.res[0])) if src.crs.is_projected else None
    except RasterioError as exc:
        raise KaguyaDemError(f"cannot read the reference DEM ({exc})", reference) from exc
    out = np.full(shape, np.nan, np.float32)
    reproject(
        data,
        out,
        src_transform=src_t,
        src_crs=src_crs,
        dst_transform=transform,
        dst_crs=crs,
        resampling=Resampling.bilinear,
        src_nodata=np.nan,
        dst_nodata=np.nan,
    )
    return out, native


def align_stage(
    *,
    dem: str,
    reference: str,
    aligned: str,
    diff: str,
    info: str,
    max_shift_m: float = 300.0,
    tilt: bool = True,
) -> dict[str, Any]:
    """Align a map-projected DEM to a reference DEM (any lunar CRS GDAL reads).

    Writes ``aligned`` (the DEM's cells moved by the horizontal shift, heights corrected by
    the vertical shift and tilt: absolute heights in the reference's datum), ``diff``
    (aligned - reference, the reference resampled onto the aligned grid) and ``info`` (JSON:
    the alignment and the ``geodiff``/``pc_align`` statistics before and after).
    """
    from affine import Affine

    from ..dem.align import difference_stats, fit_alignment
    from ..io.geotiff import read_geotiff, write_geotiff

    height, profile = read_geotiff(dem)
    t, crs = profile["transform"], profile["crs"]
    if crs is None or not crs.is_projected or t.b != 0 or t.d != 0 or t.a != -t.e:
        raise KaguyaDemError("not a north-up map-projected DEM (run the map stage first)", dem)
    posting = float(t.a)
    pad = int(np.ceil(max_shift_m / posting)) + 2
    shape = (height.shape[0] + 2 * pad, height.shape[1] + 2 * pad)
    ref_pad, ref_posting = _reference_on(reference, t @ Affine.translation(-pad, -pad), crs, shape)
    ref_here = ref_pad[pad:-pad, pad:-pad]
    before = difference_stats(height - ref_here)
    fit = fit_alignment(
        height,
        ref_pad,
        posting_m=posting,
        pad_cells=pad,
        x0_m=t.c,
        y0_m=t.f,
        reference_posting_m=ref_posting,
        tilt=tilt,
    )
    cols, rows = np.meshgrid(np.arange(height.shape[1]) + 0.5, np.arange(height.shape[0]) + 0.5)
    x, y = t @ (cols, rows)
    out = (height + fit.height_correction(x, y)).astype(np.float32)
    t_aligned = Affine.translation(fit.dx_m, fit.dy_m) @ t
    ref_aligned, _ = _reference_on(reference, t_aligned, crs, height.shape)
    difference = out - ref_aligned
    after = difference_stats(difference)
    tags = {
        "heights": "absolute (aligned to the reference)",
        "reference": reference,
        "relative": "False",
    }
    write_geotiff(
        aligned, out, transform=t_aligned, crs=crs, units="m", tags={**tags, "source_dem": dem}
    )
    write_geotiff(
        diff,
        difference,
        transform=t_aligned,
        crs=crs,
        units="m",
        tags={**tags, "what": "aligned DEM - reference"},
    )
    result = {
        "dem": dem,
        "reference": reference,
        "reference_posting_m": ref_posting,
        **fit.to_dict(),
        "before": before,
        "after": after,
    }
    atomic.write_text(info, json.dumps(result, indent=2) + "\n")
    return result


def apply_map_stage(
    *,
    image_dem: str,
    tc1: str,
    dem: str,
    reference: str | None = None,
    aligned: str | None = None,
    diff: str | None = None,
    align: str | None = None,
    projection: str = "auto",
    posting_m: float = 10.0,
    sigma_px: str | None = None,
    info: str | None = None,
    uncertainty_model: str | None = None,
    sigma: str | None = None,
    sigma_map: str | None = None,
) -> dict[str, Any]:
    """The apply DEM map-projected; with ``reference`` also aligned (``aligned``, ``diff``,
    ``align``: all three or none). Without a reference the heights stay relative.

    With ``uncertainty_model`` (a ``results/dem/uncertainty/model.json``), the match's
    ``sigma_px`` (``sigma.tif``) and the apply ``info`` JSON (its table and method): the DEM's
    1-sigma height raster (m) in image geometry (``sigma``) and on the map grid
    (``sigma_map``), the calibration of the ``dequant`` kind for ``dequant``, else the
    ``compressed`` one (not fitted for a learned correction)."""
    want = (sigma_px, info, uncertainty_model, sigma, sigma_map)
    if any(want) and not all(want):
        raise KaguyaDemError(
            "a height uncertainty needs sigma_px, info, the model and both outputs", dem
        )
    if all(want):
        _apply_sigma(image_dem, tc1, sigma_px, info, uncertainty_model, sigma)
    out: dict[str, Any] = {
        "map": map_dem(
            image_dem,
            tc1,
            dem,
            projection=projection,
            posting_m=posting_m,
            sigma=sigma,
            sigma_out=sigma_map,
        )
    }
    paths = (aligned, diff, align)
    if reference:
        if not all(paths):
            raise KaguyaDemError("a reference needs the aligned, diff and align outputs", dem)
        out["align"] = align_stage(
            dem=dem, reference=reference, aligned=aligned, diff=diff, info=align
        )
    elif any(paths):
        raise KaguyaDemError("aligned, diff and align outputs need a reference DEM", dem)
    return out


def _truth_on_map(truth_dem: str, tc1: str, projection: str, posting_m: float) -> Any:
    """The truth DEM (TC1 geometry) map-projected as the DEMs are: (grid, crs)."""
    from ..dem.geometry import label_geometry
    from ..dem.mapproj import map_project, projection_crs
    from ..io import pds
    from ..io.geotiff import read_geotiff

    label = pds.read_label(tc1)
    truth, _ = read_geotiff(truth_dem)
    lat = float(np.mean([c[0] for c in label.corners]))
    lon = float(label.scene_center_longitude or label.corners[0][1])
    crs = projection_crs(lat, lon, projection)
    grid = map_project(truth, label.corners, label_geometry(label), crs=crs, posting_m=posting_m)
    return grid, crs


def demo_align_stage(
    *,
    truth_dem: str,
    tc1: str,
    dems: Mapping[str, str],
    reference: str,
    aligned: Mapping[str, str],
    diff: Mapping[str, str],
    align: Mapping[str, str],
    table: str,
    pair: str,
    hillshade: str | None = None,
    shift_m: tuple[float, float, float] = (30.0, -20.0, 100.0),
    tilt: tuple[float, float] = (2e-5, -1e-5),
    reference_posting_m: float = 59.0,
    noise_m: float = 3.0,
    seed: int = 0,
    projection: str = "auto",
    posting_m: float = 10.0,
) -> Any:
    """The demo's check of the alignment: an SLDEM2015-like ``reference`` made from the
    pair's truth (map-projected as the DEMs are; block-averaged to ``reference_posting_m``,
    ``noise_m`` of noise, the known ``shift_m`` and ``tilt`` about the truth grid's centre:
    :func:`kaguyadem.dem.reference.sldem_like_reference`), every map DEM of ``dems`` aligned
    to it (:func:`align_stage`: ``aligned``, ``diff``, ``align`` by the same names), and
    ``table`` (CSV): per DEM the recovered shift and tilt against the known ones and the
    aligned DEM's error against the truth where the reference's frame puts it
    (:func:`kaguyadem.dem.reference.truth_in_reference_frame`; RMSE, NMAD, bias).
    ``hillshade``: a figure of the (first) ``dequant`` DEM, map-projected, with the
    footprint of the label's corners."""
    import pandas as pd

    from ..dem.metrics import nmad
    from ..dem.reference import sldem_like_reference, truth_in_reference_frame
    from ..io.geotiff import read_geotiff, write_geotiff

    names = set(dems)
    if names != set(aligned) or names != set(diff) or names != set(align):
        raise KaguyaDemError("DEMs and aligned/diff/align outputs do not match", tc1)
    grid, _ = _truth_on_map(truth_dem, tc1, projection, posting_m)
    t = grid.transform
    ny, nx = grid.bands.shape[1:]
    centre = (t.c + 0.5 * nx * t.a, t.f + 0.5 * ny * t.e)
    ref, ref_t = sldem_like_reference(
        grid.bands[0],
        t,
        shift_m=shift_m,
        tilt=tilt,
        tilt_centre_m=centre,
        posting_m=reference_posting_m,
        noise_m=noise_m,
        rng=np.random.default_rng(seed),
    )
    write_geotiff(
        reference,
        ref,
        transform=ref_t,
        crs=grid.rasterio_crs,
        units="m",
        tags={
            "what": "SLDEM2015-like reference made from the truth",
            "shift_m": json.dumps(list(shift_m)),
            "tilt_m_per_m": json.dumps(list(tilt)),
            "tilt_centre_m": json.dumps(list(centre)),
            "noise_m": str(noise_m),
            "seed": str(seed),
        },
    )
    rows = []
    for name in dems:
        fit = align_stage(
            dem=dems[name],
            reference=reference,
            aligned=aligned[name],
            diff=diff[name],
            info=align[name],
        )
        height, profile = read_geotiff(aligned[name])
        ta = profile["transform"]
        cols, rws = np.meshgrid(np.arange(height.shape[1]) + 0.5, np.arange(height.shape[0]) + 0.5)
        x, y = ta @ (cols, rws)
        truth = truth_in_reference_frame(
            grid.bands[0], t, x, y, shift_m=shift_m, tilt=tilt, tilt_centre_m=centre
        )
        err = (height - truth)[np.isfinite(height) & np.isfinite(truth)].astype(np.float64)
        dx, dy, dz = (fit["shift_m"][k] for k in "xyz")
        a, b = fit["tilt_m_per_m"]["x"], fit["tilt_m_per_m"]["y"]
        cx, cy = fit["tilt_centre_m"]["x"], fit["tilt_centre_m"]["y"]
        dz_known = shift_m[2] + tilt[0] * (cx - centre[0]) + tilt[1] * (cy - centre[1])
        variant, _, source = name.partition("__")
        rows.append(
            {
                "pair": pair,
                "variant": variant,
                "source": source,
                "cells": int(err.size),
                "rmse_m": float(np.sqrt(np.mean(err**2))) if err.size else np.nan,
                "nmad_m": nmad(err) if err.size else np.nan,
                "bias_m": float(np.mean(err)) if err.size else np.nan,
                "dx_m": dx,
                "dy_m": dy,
                "dz_m": dz,
                "dx_err_m": dx - shift_m[0],
                "dy_err_m": dy - shift_m[1],
                "horizontal_err_m": float(np.hypot(dx - shift_m[0], dy - shift_m[1])),
                "dz_err_m": dz - dz_known,
                "tilt_x_err": a - tilt[0],
                "tilt_y_err": b - tilt[1],
                "after_nmad_m": fit["after"]["nmad"],
            }
        )
    frame = pd.DataFrame(rows)
    atomic.write_csv(table, frame)
    if hillshade:
        shown = next((n for n in dems if n.endswith("__dequant")), next(iter(dems)))
        _map_figure(hillshade, dems[shown], tc1, f"{pair} {shown.replace('__', ' ')}")
    return frame


def _map_figure(path: str, dem: str, tc1: str, title: str) -> None:
    """:func:`kaguyadem.dem.plots.plot_map_hillshade` of a map DEM with its TC1 footprint."""
    from pyproj import CRS

    from ..dem.footprint import footprint_lonlat
    from ..dem.mapproj import lonlat_to_map
    from ..dem.plots import plot_map_hillshade
    from ..io import pds
    from ..io.geotiff import read_geotiff

    height, profile = read_geotiff(dem)
    label = pds.read_label(tc1)
    lon, lat = footprint_lonlat(label.corners, (label.lines, label.line_samples))
    crs = CRS.from_wkt(profile["crs"].to_wkt())
    x, y = lonlat_to_map(crs, lon, lat)
    name = crs.name
    plot_map_hillshade(
        path,
        height,
        profile["transform"],
        footprint_xy=(x, y),
        crs_name=f"({name})",
        title=f"{title}: map-projected DEM and TC1 footprint",
    )


def table_concat_stage(*, tables: Sequence[str], out: str) -> Any:
    """The CSV tables of several jobs (rule ``dem_reference``'s) in one."""
    import pandas as pd

    if not tables:
        raise KaguyaDemError("no table to gather (no test pair with a truth?)", out)
    frame = pd.concat([pd.read_csv(p) for p in tables], ignore_index=True)
    atomic.write_csv(out, frame)
    return frame


def _json_value(value: Any) -> Any:
    """A GeoJSON property value: numpy scalars as Python ones, NaN as null."""
    if isinstance(value, (np.generic,)):
        value = value.item()
    if isinstance(value, float) and not np.isfinite(value):
        return None
    return value


def footprints_stage(
    *,
    summary: str,
    pairs: str,
    infos: Sequence[str],
    out: str,
    aligns: Sequence[str] = (),
) -> dict[str, Any]:
    """``apply_all``'s ``footprints.geojson``: each corrected pair's TC1 footprint as a lon/lat
    polygon (:mod:`kaguyadem.dem.footprint`: the label's corners joined by great circles, cut
    at the antimeridian, closed through a pole) carrying the row of ``summary`` (its table,
    registered or estimated, method, valid fraction, the predicted residual SD in px and,
    as ``predicted_noise_m``, in metres of height; the alignment columns with a reference)
    and the product paths. ``aligns`` is only checked to be there (its columns are in
    ``summary``)."""
    import pandas as pd

    from ..dem.footprint import feature_collection, footprint_geometry, footprint_lonlat
    from ..dem.geometry import label_geometry
    from ..io import pds

    table = pd.read_csv(summary)
    paths = pd.read_csv(pairs).set_index("pair_id")
    info_dirs = {os.path.basename(os.path.dirname(p)): os.path.dirname(p) for p in infos}
    if aligns and "align_dx_m" not in table.columns:
        raise KaguyaDemError("the summary has no alignment columns", summary)
    features = []
    for _, row in table.iterrows():
        pair = str(row["pair_id"])
        if pair not in paths.index:
            raise KaguyaDemError(f"pair {pair} is not in the pair table", pairs)
        tc1 = str(paths.loc[pair, "tc1_path"])
        label = pds.read_label(tc1)
        if not getattr(label, "corners", None):
            raise KaguyaDemError("the label has no corner coordinates: no footprint", tc1)
        lon, lat = footprint_lonlat(label.corners, (label.lines, label.line_samples))
        m_per_px = abs(float(label_geometry(label).height_m_per_px))
        props = {k: _json_value(v) for k, v in row.items()}
        noise = props.get("residual_sd_px")
        props["height_m_per_px"] = m_per_px
        props["predicted_noise_m"] = None if noise is None else float(noise) * m_per_px
        props["tc1"] = tc1
        if pair in info_dirs:
            props["products"] = info_dirs[pair]
        features.append((footprint_geometry(lon, lat), props))
    collection = feature_collection(features)
    atomic.write_text(out, json.dumps(collection, indent=1) + "\n")
    return collection


def _apply_sigma(image_dem: str, tc1: str, sigma_px: str, info: str, model: str, out: str) -> None:
    """The 1-sigma height raster (m, TC1 geometry) of an ``apply`` DEM (see
    :func:`apply_map_stage`)."""
    from ..compression import jpeg
    from ..dem.geometry import georef, label_geometry
    from ..dem.uncertainty import UncertaintyModel, dem_height_sigma_m
    from ..io import pds
    from ..io.geotiff import read_geotiff, write_geotiff

    try:
        the_model = UncertaintyModel.from_dict(json.loads(open(model, encoding="utf-8").read()))
        meta = json.loads(open(info, encoding="utf-8").read())
    except (OSError, ValueError) as exc:
        raise KaguyaDemError(f"cannot read ({exc})", model) from exc
    table = meta.get("table") or {}
    if table.get("source") == "estimated":
        table_q = np.asarray(table["values"], np.float64)
    else:
        table_q = jpeg.table(str(table.get("table") or meta["q_table_id"]))
    kind = "dequant" if meta.get("method") == "dequant" else "compressed"
    note = kind if kind == "dequant" else f"{kind} (not fitted for {meta.get('method')})"
    height, _ = read_geotiff(image_dem)
    sig_px, _ = read_geotiff(sigma_px)
    dn, label = pds.read_image(tc1)
    if not (height.shape == sig_px.shape == np.shape(dn)):
        raise KaguyaDemError(
            f"sigma {sig_px.shape} does not match the DEM {height.shape}", sigma_px
        )
    result = dem_height_sigma_m(
        the_model.params(kind),
        sigma_px=sig_px,
        dn=dn,
        height_m_per_px=float(label_geometry(label).height_m_per_px),
        table_q=table_q,
        valid=np.isfinite(height),
    )
    write_geotiff(
        out,
        result,
        **georef(label, result.shape),
        tags={
            "units": "m",
            "what": "1-sigma height uncertainty",
            "source_dem": image_dem,
            "calibration": note,
            "model": model,
        },
    )
