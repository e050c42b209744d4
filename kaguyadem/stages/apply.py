"""Stages of ``apply.smk``: correct real compressed products.

- :func:`apply_stage` (rule ``apply_pair``; the ``apply_folder_pair`` rule of the
  ``apply_all`` target): one compressed pair corrected end to end: its table, the correction
  (``dequant`` or a trained model), the match, the residual, the corrected disparity, the DEM,
  optionally the dequantized products;
- :func:`dequantize_stage` (rule ``dequantize_pair``; ``kaguyadem dequantize``): the
  dequantized products of one compressed product or pair, for ISIS and the Ames Stereo
  Pipeline;
- :func:`pair_products_stage` (checkpoint ``pair_products``): the compressed TC1/TC2 pairs of
  a folder, by footprint overlap, and the products that make no pair;
- :func:`apply_summary_stage` (rule ``apply_summary``): one table of every pair corrected and
  every product rejected.
"""

from __future__ import annotations

import json
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import KaguyaDemError
from ..io import atomic
from ..methods import applied_residual
from ._io import (
    apply_table,
    check_matched,
    match_products,
    read_compressed_pair,
    read_compressed_product,
    rewrite_dequantized,
    write_dequantized,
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
    sigma: str | None = None,
    products_dir: str | None = None,
    float32: bool = False,
    progress: bool = False,
    chain: str | None = None,
    calibration_dir: str | None = None,
) -> dict[str, Any]:
    """Correct a compressed TC pair and write the corrected disparity (``disparity``), the
    DEM (``dem``), a hillshade figure (``hillshade``; ``hillshade_tif`` the same as a
    GeoTIFF) and ``info`` JSON; ``sigma``: the matcher's predicted precision (px) of the
    compressed pair's disparity; ``products_dir``: both products dequantized
    (:func:`kaguyadem.dequant.pipeline.dequantized_images`; ``float32``: 32-bit reals) as PDS3
    products of the inputs' names and layout (:func:`kaguyadem.io.rewrite.rewrite_product`;
    each image's conditional mean, from the correction's own rematch when it made them).
    ``info`` holds the seconds of each step (``time_s``); ``progress`` shows them as a bar.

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

    ``chain`` (``compression.chain``; None: the chain the dequant weights were fitted on,
    else ``onboard``): on the onboard chain every dequantization is made in each image's raw
    counts, through a calibration estimated from the image (or read from
    ``calibration_dir``; :mod:`kaguyadem.dequant.counts`); products whose labels lack the
    radiometry stay on DN. ``info["chain"]`` says what was done.

    The steps, in order: read the pair and its table; load the correction (model or dequant
    weights) and settle the matcher settings; match the compressed pair; predict its
    residual; write the corrected disparity, the DEM and the summary.
    """
    from ..stereo.provenance import matcher_settings

    steps = _Steps(("read", "table", "match", "residual", "products", "write"), progress)
    dn1, l1, dn2, l2 = read_compressed_pair(tc1, tc2, table_file, "apply")
    steps.done("read")
    table_q, table_info, made = apply_table(l1, dn1, dn2, estimate_table, chain or "onboard", l2)
    corr = _Correction.load(method, model_dir, dequant_gain, prior, l1.q_table_id, force, tc1)
    fitted_chain = str(corr.weights.settings.get("chain") or "onboard")
    if chain is None and fitted_chain != "onboard" and table_info.get("source") != "registry":
        table_q, table_info, made = apply_table(l1, dn1, dn2, estimate_table, fitted_chain, l2)
    chain = chain or fitted_chain
    stereo = corr.matcher_settings(stereo, force)
    registered = table_q if table_info.get("source") == "registry" else None
    chain_info = corr.count_calibrations(dn1, dn2, (l1, l2), registered, chain, calibration_dir, made)
    steps.done("table")
    result = match_products(dn1, dn2, tc1, tc2, stereo)
    disp = result.disparity_px
    check_matched(float(np.isfinite(disp).mean()), tc1)
    steps.done("match")
    residual, extra_info, images = corr.residual(
        dn1, dn2, table_q, result, stereo, infer_config, want_images=bool(products_dir)
    )
    corrected = disp - applied_residual(residual)
    steps.done("residual")
    if products_dir:
        the_prior = _apply_prior(corr.prior, table_q)
        extra_info["products"] = write_dequantized(
            (tc1, tc2), (dn1, dn2), table_q, images, the_prior, corr.calibration, stereo,
            products_dir, float32,
        )  # fmt: skip
    steps.done("products")
    hinfo = _write_apply_products(
        l1, disp, corrected, corr.method, disparity, dem, hillshade, hillshade_tif
    )
    if sigma:
        from ..dem.geometry import georef
        from ..io.geotiff import write_geotiff

        ref = georef(l1, disp.shape)
        write_geotiff(sigma, np.asarray(result.sigma_px, np.float32), **ref, tags={"units": "px"})
    steps.done("write")
    summary = {
        "tc1": str(tc1),
        "tc2": str(tc2),
        "q_table_id": l1.q_table_id,
        "table": table_info,
        "method": corr.method,
        "chain": chain_info,
        **extra_info,
        "valid_fraction": float(np.isfinite(corrected).mean()),
        "residual_sd_px": float(np.nanstd(residual)),
        "relative": hinfo["relative"],
        "stereo": matcher_settings(stereo),
        "match": {k: v for k, v in result.info.items() if k not in ("params", "overlap")},
        "time_s": steps.close(),
    }
    atomic.write_json(info, summary)
    return summary


@dataclass
class _Correction:
    """What ``apply`` corrects with: ``dequant`` (its weights and prior) or a trained model
    (which may itself sit on top of ``dequant``: ``on_dequant``)."""

    method: str
    weights: Any
    prior: Any
    on_dequant: bool
    model: Any = None
    meta: dict[str, Any] | None = None
    model_dir: str | None = None
    fitted: list[tuple[str, Any]] = field(default_factory=list)
    calibration: Any = None  # (tc1, tc2) ground calibrations on the onboard chain

    def count_calibrations(
        self,
        dn1: np.ndarray,
        dn2: np.ndarray,
        labels: tuple[Any, Any],
        table_q: np.ndarray,
        chain: str,
        calibration_dir: str | None,
        made: Any = None,
    ) -> dict[str, Any]:
        """Set :attr:`calibration` for the chain (``table_q``: the registered table, or None;
        ``made``: what the table's estimate made of them); returns what was done per image."""
        from ..dequant.counts import pair_count_calibrations

        self.calibration, info = pair_count_calibrations(
            dn1, dn2, labels, table_q, chain=chain, calibration_dir=calibration_dir, made=made
        )
        return info

    @classmethod
    def load(
        cls,
        method: str | None,
        model_dir: str | None,
        dequant_gain: str | None,
        prior: str | None,
        table: str,
        force: bool,
        tc1: str,
    ) -> _Correction:
        """The model (refused for another table unless ``force``) or the dequant weights;
        the weights are read only when the correction uses them."""
        from ..dequant.weights import read_weights

        model = meta = None
        fitted: list[tuple[str, Any]] = []
        on_dequant = method == "dequant"
        if not on_dequant:
            from ..learn.train_io import model_json_path

            if not model_dir:
                raise KaguyaDemError(f"apply with method {method!r} needs a model folder", tc1)
            model, meta = _apply_model(model_dir, table, force)
            method = str(meta["method"])
            aux = tuple(getattr(model, "config", {}).get("aux", ()) or ())
            on_dequant = bool({"tc1_dq", "tc2r_dq", "disp_dq"} & set(aux))  # a model on dequant
            stereo = (meta.get("stats") or {}).get("stereo")
            fitted.append((str(model_json_path(model_dir)), stereo))
        weights = read_weights(dequant_gain if on_dequant else None)
        if on_dequant and dequant_gain:
            fitted.append((str(dequant_gain), weights.stereo))
        return cls(str(method), weights, prior, on_dequant, model, meta, model_dir, fitted)

    def matcher_settings(self, stereo: Mapping[str, Any] | None, force: bool) -> Any:
        """The matcher settings: those the correction was fitted with, or ``stereo`` when they
        agree (or ``force``)."""
        import logging

        from ..stereo.provenance import settings_for

        stereo, notes = settings_for(stereo, self.fitted, force)
        for note in notes:
            logging.getLogger(__name__).warning("%s", note)
        return stereo

    def residual(
        self,
        dn1: np.ndarray,
        dn2: np.ndarray,
        table_q: np.ndarray,
        result: Any,
        stereo: Any,
        infer_config: Mapping[str, Any] | None,
        want_images: bool = False,
    ) -> tuple[np.ndarray, dict[str, Any], tuple[np.ndarray, np.ndarray] | None]:
        """The predicted residual of the compressed disparity, what ``info`` says of it, and
        (``want_images``) the conditional-mean images when its rematch made them: they become
        the dequantized products."""
        from ..dequant.pipeline import dequantized_of

        disp = result.disparity_px
        if self.method == "dequant":
            from ..dequant.weights import WEIGHT_KEYS

            the_prior = _apply_prior(self.prior, table_q)
            d_dq, dq = self._dequant(dn1, dn2, table_q, disp, stereo, the_prior)
            w = self.weights
            return (
                (disp - d_dq).astype(np.float32),
                {
                    "prior": the_prior.kind,
                    "weights": dict(zip(WEIGHT_KEYS, w.weights, strict=True)),
                    "modulation": dict(w.modulation) if w.modulation else None,
                    "dequant": dict(w.settings),
                    "model": None,
                },
                dequantized_of(dq) if want_images else None,
            )
        from ..learn import tiles
        from ..learn.infer import predict_scene_residual

        meta = self.meta or {}
        stats = meta.get("stats")
        if not stats:
            stats = json.loads((Path(str(self.model_dir)) / "stats.json").read_text())
        planes = {"quality": result.quality, "sigma_px": result.sigma_px}
        images = None
        if self.on_dequant:
            the_prior = _apply_prior(self.prior, table_q)
            d_dq, dq = self._dequant(dn1, dn2, table_q, disp, stereo, the_prior)
            planes.update(
                disp_dq=d_dq,
                tc1_dq=dq["tc1_dq_dn"],
                tc2r_dq=tiles.rectify(dq["tc2_dq_dn"], disp),
            )
            images = dequantized_of(dq) if want_images else None
        tc2r = tiles.rectify(dn2, disp)
        pred = predict_scene_residual(
            self.model, dn1, tc2r, disp, table_q, stats, infer_config, planes
        )
        return pred["residual_px"], {"model": str(self.model_dir)}, images

    def _dequant(
        self,
        dn1: np.ndarray,
        dn2: np.ndarray,
        table_q: np.ndarray,
        disp: np.ndarray,
        stereo: Any,
        prior: Any,
    ) -> tuple[np.ndarray, dict[str, Any]]:
        from ..dequant.pipeline import corrected_disparity

        return corrected_disparity(
            dn1,
            dn2,
            table_q,
            disp,
            stereo=stereo,
            prior=prior,
            weights=self.weights,
            calibration=self.calibration,
        )


class _Steps:
    """Seconds per named step of a job, with an optional progress bar over the steps."""

    def __init__(self, names: Sequence[str], progress: bool) -> None:
        self.t0 = self.last = time.perf_counter()
        self.times: dict[str, float] = {}
        self.bar = None
        if progress:
            from tqdm.auto import tqdm

            self.bar = tqdm(total=len(names), unit="step", leave=False)

    def done(self, name: str) -> None:
        now = time.perf_counter()
        self.times[name] = round(now - self.last, 3)
        self.last = now
        if self.bar is not None:
            self.bar.set_description(name)
            self.bar.update(1)

    def close(self) -> dict[str, float]:
        if self.bar is not None:
            self.bar.close()
        return {**self.times, "total": round(time.perf_counter() - self.t0, 3)}


def _write_apply_products(
    l1: Any,
    disp: np.ndarray,
    corrected: np.ndarray,
    method: str,
    disparity: str,
    dem: str,
    hillshade: str,
    hillshade_tif: str | None,
) -> dict[str, Any]:
    """The corrected disparity, its DEM and the hillshades of both DEMs; the height info."""
    from ..dem.geometry import disparity_to_height, georef
    from ..dem.plots import plot_hillshades
    from ..dem.shade import hillshades
    from ..io.geotiff import write_geotiff

    height_c, _ = disparity_to_height(disp, l1)
    height, hinfo = disparity_to_height(corrected, l1)
    ref = georef(l1, disp.shape)
    write_geotiff(disparity, corrected, **ref, tags={"units": "px"})
    write_geotiff(
        dem, height, **ref, tags={"units": "m", "relative": hinfo["relative"], "method": method}
    )
    dems = {"compressed": height_c, "corrected": height}
    shades = hillshades(dems, hinfo["spacing_m"])  # once, for the figure and the GeoTIFF
    plot_hillshades(
        hillshade,
        dems,
        hinfo["spacing_m"],
        suptitle=f"{l1.product_id} ({l1.q_table_id}) corrected with {method}",
        shades=shades,
    )
    if hillshade_tif:
        from ..dem.shade import write_hillshade_geotiff

        write_hillshade_geotiff(hillshade_tif, dems, hinfo["spacing_m"], **ref, shades=shades)
    return hinfo


def dequantize_stage(
    *,
    tc1: str,
    out_dir: str,
    info: str,
    tc2: str | None = None,
    prior: str | None = None,
    float32: bool = False,
    stereo: Mapping[str, Any] | None = None,
    table_file: str | None = None,
    estimate_table: bool = True,
    cross_view: Mapping[str, Any] | None = None,
    chain: str = "onboard",
    calibration_dir: str | None = None,
) -> dict[str, Any]:
    """Dequantized PDS3 products of one compressed product (``tc1``) or of a pair.

    ``chain="onboard"`` (default): each image is dequantized in its raw counts through its
    calibration (estimated from the image, or from ``calibration_dir``) and written back as
    L2B0 DN; ``"paper"``: on the DN. The ``KAGUYADEM_PROCESSING`` note says which.

    The table is the label's, or estimated from the image(s) when the registry lacks it
    (unless ``estimate_table`` is False). Each image becomes its conditional mean within its
    quantization bins; with ``cross_view`` (the config's ``dequant.cross_view`` settings) a
    pair is dequantized each image against the other view instead, matched with ``stereo``
    (:func:`kaguyadem.dequant.pipeline.dequantized_images`). Each product is written into
    ``out_dir`` under its own name and layout with its label's text, only the statistics,
    the sample type (``float32``: 32-bit reals instead of rounded 16-bit integers) and a
    ``KAGUYADEM_PROCESSING`` note changed (:mod:`kaguyadem.io.rewrite`); ``info`` JSON says
    what was done.
    """
    from ..compression import jpeg
    from ..dequant.pipeline import dequantized_images

    steps = _Steps(("read", "table", "dequantize", "write"), progress=False)
    jpeg.set_registry_file(table_file)
    from ..dequant.counts import product_calibration

    if tc2 is None:
        dn1, l1 = read_compressed_product(tc1, "dequantize")
        dn2, l2 = None, None
    else:
        dn1, l1, dn2, l2 = read_compressed_pair(tc1, tc2, table_file, "dequantize")
    steps.done("read")
    table_q, table_info, made = apply_table(l1, dn1, dn2, estimate_table, chain, l2)
    registered = table_q if table_info.get("source") == "registry" else None
    the_prior = _apply_prior(prior, table_q)
    cals, chains = [], []
    for dn, lbl, done in zip((dn1, dn2), (l1, l2), made or (None, None), strict=True):
        if dn is not None:
            cal, cinfo = product_calibration(
                dn, lbl, registered, chain=chain, calibration_dir=calibration_dir, made=done
            )
            cals.append(cal)
            chains.append(cinfo)
    calibration = None if any(c is None for c in cals) else (cals if len(cals) == 2 else cals[0])
    steps.done("table")
    im1, im2, how = dequantized_images(
        dn1,
        dn2,
        table_q,
        prior=the_prior,
        stereo=stereo,
        cross_view=cross_view,
        calibration=calibration,
    )
    steps.done("dequantize")
    how_note = f"{how['method']}, {'raw counts' if calibration is not None else 'DN'}"
    written = [rewrite_dequantized(tc1, im1, float32, out_dir, how_note)]
    if tc2 is not None and im2 is not None:
        written.append(rewrite_dequantized(tc2, im2, float32, out_dir, how_note))
    steps.done("write")
    meta = {
        "inputs": [str(p) for p in (tc1, tc2) if p],
        "products": [str(p) for p in written],
        "q_table_id": l1.q_table_id,
        "table": table_info,
        "prior": the_prior.kind,
        "chain": chains,
        "sample_type": "32-bit reals" if float32 else "16-bit integers (rounded)",
        **how,
        "time_s": steps.close(),
    }
    atomic.write_json(info, meta)
    return meta


def pair_products_stage(
    *,
    folder: str,
    pairs: str,
    rejected: str,
    limits: Mapping[str, Any] | None = None,
) -> Any:
    """The compressed TC1/TC2 pairs of ``folder`` by footprint overlap (``pairs`` CSV) and
    every product that makes no pair, with the reason (``rejected`` CSV): the code that
    ``select_pairs`` uses (:func:`kaguyadem.io.pairs.select_pairs` with ``compressed``),
    every pair kept (no ``max_pairs``)."""
    from ..io.pairs import PairLimits, select_pairs

    fields = {k: v for k, v in dict(limits or {}).items() if k in PairLimits.__dataclass_fields__}
    fields["max_pairs"] = 10**9
    if "latitude_range" in fields:
        fields["latitude_range"] = tuple(fields["latitude_range"])
    frame, bad = select_pairs(folder, PairLimits(**fields), compressed=True)
    atomic.write_csv(pairs, frame)
    atomic.write_csv(rejected, bad)
    return frame


#: Columns of ``apply_all``'s summary table.
SUMMARY_COLUMNS: tuple[str, ...] = (
    "pair_id",
    "tc1_product_id",
    "tc2_product_id",
    "q_table_id",
    "table_source",
    "method",
    "valid_fraction",
    "residual_sd_px",
    "time_s",
)


def apply_summary_stage(
    *,
    infos: Sequence[str],
    pairs: str,
    rejected: str,
    out: str,
    markdown: str,
    aligns: Sequence[str] = (),
) -> Any:
    """``apply_all``'s one table: a row per corrected pair (its table, registered or
    estimated, valid fraction, predicted residual SD, seconds), and the rejected products
    with their reasons; as CSV (``out``) and Markdown (``markdown``). ``aligns``: each
    pair's ``align.json`` (with a reference DEM): its alignment columns
    (:func:`kaguyadem.dem.align.alignment_columns`) join the row."""
    import pandas as pd

    from ..dem.align import ALIGNMENT_COLUMNS, alignment_columns
    from ..evaluate.residuals import markdown_table

    frame = pd.read_csv(pairs)
    by_pair = {Path(p).parent.name: json.loads(Path(p).read_text()) for p in infos}
    aligned = {Path(p).parent.name: json.loads(Path(p).read_text()) for p in aligns}
    rows = []
    for _, row in frame.iterrows():
        info = by_pair.get(str(row["pair_id"]))
        if info is None:
            raise KaguyaDemError(f"no info.json for pair {row['pair_id']}", pairs)
        rows.append(
            {
                "pair_id": row["pair_id"],
                "tc1_product_id": row["tc1_product_id"],
                "tc2_product_id": row["tc2_product_id"],
                "q_table_id": info["q_table_id"],
                "table_source": (info.get("table") or {}).get("source", "registry"),
                "method": info["method"],
                "valid_fraction": round(float(info["valid_fraction"]), 4),
                "residual_sd_px": round(float(info["residual_sd_px"]), 4),
                "time_s": round(float((info.get("time_s") or {}).get("total", float("nan"))), 1),
            }
        )
        if aligns:
            if str(row["pair_id"]) not in aligned:
                raise KaguyaDemError(f"no align.json for pair {row['pair_id']}", pairs)
            rows[-1].update(alignment_columns(aligned[str(row["pair_id"])]))
    columns = list(SUMMARY_COLUMNS) + (list(ALIGNMENT_COLUMNS) if aligns else [])
    summary = pd.DataFrame(rows, columns=columns)
    bad = pd.read_csv(rejected)
    atomic.write_csv(out, summary)
    text = [
        "# apply_all",
        "",
        f"{len(summary)} pairs corrected, {len(bad)} products rejected.",
        "",
        "## Pairs",
        "",
        markdown_table(summary),
        "",
        "## Rejected products",
        "",
        markdown_table(bad),
        "",
    ]
    atomic.write_text(markdown, "\n".join(text))
    return summary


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
