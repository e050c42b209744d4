"""Stages of ``uncertainty.smk``: the height-uncertainty calibration and rasters.

- :func:`uncertainty_fit_stage` (rule ``uncertainty_fit``): the calibration of
  :mod:`kaguyadem.dem.uncertainty` fitted on the training pairs' DEMs against their truth:
  the uncompressed DEM, every table's compressed DEM and its ``dequant`` correction, made
  as the ``dem`` stage makes them;
- :func:`dem_uncertainty_stage` (rule ``dem_uncertainty``): a 1-sigma height-uncertainty
  raster (m) for every DEM of a test pair, in its TC1 geometry, and the coverage of
  ``|h - truth|`` by 1 and 2 sigma per DN band;
- :func:`uncertainty_summary_stage` (rule ``uncertainty_summary``): the test pairs' coverage
  in one table.
"""

from __future__ import annotations

import json
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..errors import KaguyaDemError
from ..io import atomic
from ..methods import applied_residual
from ._io import read_raster

#: The DEM kind whose calibration a DEM of each ``source`` takes (``raw`` is the compressed
#: match itself; a learned or smoothing correction takes the compressed kind's: not fitted).
SOURCE_KIND: dict[str, str] = {"raw": "compressed", "dequant": "dequant"}


def kind_of(variant: str, source: str) -> str:
    """The calibrated kind of a DEM (``uncompressed``, ``compressed``, ``dequant``)."""
    if variant == "uncompressed":
        return "uncompressed"
    return SOURCE_KIND.get(source, "compressed")


def _read_dn(tc1: str) -> tuple[np.ndarray, Any]:
    from ..io import pds

    dn, label = pds.read_image(tc1)
    return np.asarray(dn, np.float32), label


def _heights(disp: np.ndarray, label: Any, d0_px: float | None) -> tuple[np.ndarray, float]:
    """The DEM of a disparity as the ``dem`` stage makes it, and its metres per px."""
    from ..dem.geometry import disparity_to_height, label_geometry

    height, _ = disparity_to_height(disp, label, d0_px)
    return height, float(label_geometry(label).height_m_per_px)


def dequant_disparity(
    *,
    tc1: str,
    tc2: str,
    disparity: str,
    disp_dq: str,
    dequant_gain: str,
    disp_dq_mean: str | None = None,
    disp_dq_cross: str | None = None,
) -> np.ndarray:
    """The ``dequant``-corrected disparity of a compressed pair, as ``infer_scene`` +
    ``dem`` make it: ``d_c - r_hat``, ``r_hat = d_c - `` the calibrated rematch, ``d_c`` kept
    where the rematch has no answer or TC2 does not reach."""
    from ..dequant.weights import calibrated_dq_of_files
    from ..learn.models import predict_residual_px
    from ..learn.tiles import rectify

    dn1, _ = _read_dn(tc1)
    dn2, _ = _read_dn(tc2)
    disp = read_raster(disparity)
    calibrated = calibrated_dq_of_files(
        disp, read_raster(disp_dq), dequant_gain, disp_dq_mean, disp_dq_cross, dn1
    )
    valid = np.isfinite(dn1) & np.isfinite(rectify(dn2, disp)) & np.isfinite(disp)
    res = predict_residual_px("dequant", disp, disp_dq=calibrated)
    res = np.where(valid, res, np.nan).astype(np.float32)
    return disp - applied_residual(res).astype(disp.dtype)


def _table_step(table: str) -> float:
    from ..compression import jpeg
    from ..dem.uncertainty import table_step_dn

    return table_step_dn(jpeg.table(table))


def _sample(
    height: np.ndarray,
    truth: np.ndarray,
    sigma_px: np.ndarray,
    dn: np.ndarray,
    m_per_px: float,
    step: float | None,
    path: str,
    baseline: np.ndarray | None = None,
) -> Any:
    from ..dem.metrics import local_mean_dn
    from ..dem.uncertainty import Sample

    if not (height.shape == truth.shape == sigma_px.shape == dn.shape):
        raise KaguyaDemError(
            f"shapes differ: DEM {height.shape}, truth {truth.shape}, "
            f"sigma {sigma_px.shape}, DN {dn.shape}",
            path,
        )
    base = None if baseline is None else baseline - truth
    return Sample(height - truth, sigma_px, local_mean_dn(dn), m_per_px, step, base)


def uncertainty_fit_stage(
    *, training: Sequence[Mapping[str, Any]], out: str, table_file: str | None = None
) -> dict[str, Any]:
    """Fit the calibration on training pairs and write it as JSON (``out``).

    Each entry of ``training`` is a pair: ``pair``, ``d0_px``, ``truth_dem``, ``tc1``
    (uncompressed), ``disparity`` and ``sigma`` (the uncompressed match's), and ``tables``:
    per table ``tc1``, ``tc2`` (compressed products), ``disparity``, ``sigma``, and for the
    ``dequant`` kind ``disp_dq``, ``disp_dq_mean``, ``disp_dq_cross``, ``dequant_gain``
    (without ``disp_dq`` the pair gives no dequant sample).
    """
    from ..compression import jpeg
    from ..dem.uncertainty import KINDS, UncertaintyModel, fit_kind

    jpeg.set_registry_file(table_file)
    samples: dict[str, list[Any]] = {k: [] for k in KINDS}
    for entry in training:
        truth = read_raster(entry["truth_dem"])
        dn_u, label = _read_dn(entry["tc1"])
        d0 = entry.get("d0_px")
        d0 = float(d0) if d0 not in (None, "") else None
        h, m_per_px = _heights(read_raster(entry["disparity"]), label, d0)
        sig = read_raster(entry["sigma"])
        samples["uncompressed"].append(
            _sample(h, truth, sig, dn_u, m_per_px, None, entry["disparity"])
        )
        for table, files in dict(entry.get("tables") or {}).items():
            step = _table_step(table)
            dn_c, _ = _read_dn(files["tc1"])
            sig_c = read_raster(files["sigma"])
            h_c, _ = _heights(read_raster(files["disparity"]), label, d0)
            samples["compressed"].append(
                _sample(h_c, truth, sig_c, dn_c, m_per_px, step, files["disparity"], h)
            )
            if files.get("disp_dq"):
                d_dq = dequant_disparity(
                    tc1=files["tc1"],
                    tc2=files["tc2"],
                    disparity=files["disparity"],
                    disp_dq=files["disp_dq"],
                    dequant_gain=files["dequant_gain"],
                    disp_dq_mean=files.get("disp_dq_mean"),
                    disp_dq_cross=files.get("disp_dq_cross"),
                )
                h_dq, _ = _heights(d_dq, label, d0)
                samples["dequant"].append(
                    _sample(h_dq, truth, sig_c, dn_c, m_per_px, step, files["disp_dq"], h)
                )
    kinds, reports = {}, {}
    rng = np.random.default_rng(0)
    for kind, found in samples.items():
        if not found:
            continue
        kinds[kind], reports[kind] = fit_kind(found, compressed=kind != "uncompressed", rng=rng)
    if not kinds:
        raise KaguyaDemError("no training pair to fit the height uncertainty on", out)
    model = UncertaintyModel(
        kinds,
        {
            "pairs": [str(e["pair"]) for e in training],
            "tables": sorted({t for e in training for t in (e.get("tables") or {})}),
            "fit": reports,
        },
    )
    atomic.write_text(out, json.dumps(model.to_dict(), indent=2) + "\n")
    return model.to_dict()


def read_model(path: str) -> Any:
    """The :class:`kaguyadem.dem.uncertainty.UncertaintyModel` of a JSON file."""
    from ..dem.uncertainty import UncertaintyModel

    try:
        data = json.loads(open(path, encoding="utf-8").read())
        return UncertaintyModel.from_dict(data)
    except (OSError, ValueError) as exc:
        raise KaguyaDemError(f"cannot read the uncertainty model ({exc})", path) from exc
    except KaguyaDemError as exc:
        raise KaguyaDemError(exc.problem, path) from exc


def height_sigma_of(
    model: Any,
    *,
    kind: str,
    dem: np.ndarray,
    sigma_px: np.ndarray,
    dn: np.ndarray,
    m_per_px: float,
    table: str | None,
) -> np.ndarray:
    """The 1-sigma height raster (m) of one DEM (NaN where the DEM is); ``table`` a
    registered table's name (None for an uncompressed DEM)."""
    from ..compression import jpeg
    from ..dem.uncertainty import dem_height_sigma_m

    table_q = jpeg.table(table) if kind != "uncompressed" and table else None
    return dem_height_sigma_m(
        model.params(kind),
        sigma_px=sigma_px,
        dn=dn,
        height_m_per_px=m_per_px,
        table_q=table_q,
        valid=np.isfinite(dem),
    )


def dem_uncertainty_stage(
    *,
    model: str,
    tc1: str,
    dems: Mapping[str, str],
    sigma: Mapping[str, str],
    tc1_compressed: Mapping[str, str],
    out: Mapping[str, str],
    coverage: str,
    pair: str,
    truth_dem: str | None = None,
    table_file: str | None = None,
) -> Any:
    """The 1-sigma height raster of every DEM of a test pair, and its coverage.

    ``dems``/``out`` are keyed ``<variant>__<source>`` (``uncompressed__raw``,
    ``<table>__raw``, ``<table>__dequant``, ...); ``sigma`` and ``tc1_compressed`` by
    variant (the match's ``sigma.tif``; the compressed TC1 of each table). ``coverage``
    (CSV): per DEM and DN band, the fraction of cells with ``|h - truth| <= sigma`` and
    ``<= 2 sigma`` (needs ``truth_dem``; without it the CSV has no rows).
    """
    import pandas as pd

    from ..compression import jpeg
    from ..dem.geometry import georef
    from ..dem.metrics import local_mean_dn
    from ..dem.uncertainty import coverage_by_band
    from ..io.geotiff import write_geotiff

    jpeg.set_registry_file(table_file)
    missing = sorted(set(dems) ^ set(out))
    if missing:
        raise KaguyaDemError(f"DEMs and outputs do not match: {', '.join(missing)}", tc1)
    the_model = read_model(model)
    from ..dem.geometry import label_geometry

    dn_u, label = _read_dn(tc1)
    m_per_px = float(label_geometry(label).height_m_per_px)
    band_dn = local_mean_dn(dn_u)
    truth = read_raster(truth_dem) if truth_dem else None
    rows = []
    for name, path in dems.items():
        variant, _, source = name.partition("__")
        kind = kind_of(variant, source)
        dem = read_raster(path)
        dn = dn_u if variant == "uncompressed" else _read_dn(tc1_compressed[variant])[0]
        sig = height_sigma_of(
            the_model,
            kind=kind,
            dem=dem,
            sigma_px=read_raster(sigma[variant]),
            dn=dn,
            m_per_px=m_per_px,
            table=None if variant == "uncompressed" else variant,
        )
        fitted = source in ("raw", "dequant") or variant == "uncompressed"
        write_geotiff(
            out[name],
            sig,
            **georef(label, sig.shape),
            tags={
                "units": "m",
                "what": "1-sigma height uncertainty",
                "source_dem": path,
                "calibration": kind if fitted else f"{kind} (not fitted for {source})",
                "model": model,
            },
        )
        if truth is not None:
            for row in coverage_by_band(dem - truth, sig, band_dn):
                rows.append(
                    {
                        "pair": pair,
                        "variant": variant,
                        "source": source,
                        "kind": kind,
                        "fitted": fitted,
                        **row,
                    }
                )
    frame = pd.DataFrame(rows)
    atomic.write_csv(coverage, frame)
    return frame


def uncertainty_summary_stage(*, coverage: Sequence[str], out: str) -> Any:
    """The test pairs' coverage tables in one, plus per (variant, source, band) the pooled
    coverage over the pairs (``pair`` = ``all``)."""
    import pandas as pd

    frames = [pd.read_csv(p) for p in coverage]
    frames = [f for f in frames if not f.empty]
    if not frames:
        raise KaguyaDemError("no coverage to summarise (no test pair with a truth?)", out)
    frame = pd.concat(frames, ignore_index=True)
    per = frame[frame["band"] != "all"].copy()
    per["n1"] = per["within_1sigma"] * per["n_pixels"]
    per["n2"] = per["within_2sigma"] * per["n_pixels"]
    keys = ["variant", "source", "kind", "fitted", "band"]
    pooled = per.groupby(keys, sort=False)[["n_pixels", "n1", "n2"]].sum().reset_index()
    pooled["within_1sigma"] = pooled["n1"] / pooled["n_pixels"].where(pooled["n_pixels"] > 0)
    pooled["within_2sigma"] = pooled["n2"] / pooled["n_pixels"].where(pooled["n_pixels"] > 0)
    pooled = pooled.drop(columns=["n1", "n2"])
    pooled.insert(0, "pair", "all")
    out_frame = pd.concat([frame, pooled], ignore_index=True)
    atomic.write_csv(out, out_frame)
    return out_frame
