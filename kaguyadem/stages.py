"""One function per workflow stage: read the stage's input files, call the library, write
the stage's output files (atomically). The Snakemake scripts and the CLI are thin wrappers
around these, so every stage can be run and tested without Snakemake.
"""

from __future__ import annotations

import json
import logging
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from . import atomic
from .errors import ImageError, KaguyaDemError, PairError

if TYPE_CHECKING:
    import pandas as pd

log = logging.getLogger(__name__)


# --- helpers ---------------------------------------------------------------------------
def _use_tables(table_file: str | None) -> None:
    from . import jpeg

    if table_file:
        jpeg.set_registry_file(table_file)


def georef(label: Any, shape: tuple[int, int]) -> dict[str, Any]:
    """``transform`` and ``crs`` for a raster in a product's image geometry (from corners)."""
    from .dem import geotransform_from_corners, lunar_crs

    if not getattr(label, "corners", None):
        return {}
    transform, _ = geotransform_from_corners(label.corners, shape)
    return {"transform": transform, "crs": lunar_crs()}


def _raster(path: str | os.PathLike) -> np.ndarray:
    from .dem import read_geotiff

    return read_geotiff(path)[0]


# --- stage 0: synthetic scenes ------------------------------------------------------------
def synthesize_stage(
    scene_json: str | os.PathLike,
    *,
    seed: int,
    index: int,
    n_scenes: int,
    shape: Sequence[int],
    scene_kwargs: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Generate synthetic scene ``index`` of a catalog of ``n_scenes`` into its folder."""
    from . import synth

    out_dir = Path(scene_json).parent
    return synth.synthesize_scene(
        out_dir,
        seed=seed,
        index=index,
        n_scenes=n_scenes,
        shape=tuple(shape),
        **dict(scene_kwargs or {}),
    )


# --- stage 1: pairs --------------------------------------------------------------------
def select_pairs_stage(
    folder: str | os.PathLike,
    pairs_csv: str | os.PathLike,
    rejected_csv: str | os.PathLike,
    *,
    limits: Mapping[str, Any] | None = None,
    pinned: str | os.PathLike | None = None,
) -> pd.DataFrame:
    """Select pairs (or take the pinned list) and write ``pairs.csv`` / ``rejected.csv``."""
    import pandas as pd

    from .pairs import PairLimits, read_pairs, select_pairs

    if pinned:
        pairs = read_pairs(pinned)
        for col in ("tc1_path", "tc2_path"):
            for path in pairs[col]:
                if not Path(path).exists():
                    raise PairError(f"{col} {path} of the pinned pair list does not exist", pinned)
        rejected = pd.DataFrame(columns=["product", "reason"])
    else:
        keys = PairLimits.__dataclass_fields__
        kw = {k: v for k, v in dict(limits or {}).items() if k in keys}
        if "latitude_range" in kw:
            kw["latitude_range"] = tuple(kw["latitude_range"])
        pairs, rejected = select_pairs(folder, PairLimits(**kw))
    atomic.write_csv(rejected_csv, rejected)
    atomic.write_csv(pairs_csv, pairs)
    return pairs


# --- stage 2: compression ----------------------------------------------------------------
def compress_product(
    in_path: str | os.PathLike,
    table: str,
    out_lbl: str | os.PathLike,
    *,
    dn_per_count: float | None = None,
) -> None:
    """Compress one uncompressed product with ``table`` and write it as a compressed product.

    The label says what happened (``Q_TABLE_ID`` = the table, ``COMPRESSION_TYPE =
    DCT_DECOMPRESSED``), so it reads exactly like a real compressed product.
    """
    from dataclasses import replace

    from . import jpeg, pds

    dn, label = pds.read_image(in_path)
    if label.compressed:
        raise ImageError(f"already compressed (Q_TABLE_ID={label.q_table_id})", in_path)
    q = jpeg.table(table)  # unknown name -> TableError listing the known names
    out = jpeg.compress(dn, q, dn_per_count=dn_per_count)
    new_label = replace(
        label,
        q_table_id=table,
        compression_type="DCT_DECOMPRESSED",
        huffman_table_id=label.huffman_table_id or "N/A",
        data_compression_percent_mean=None,
        extra={
            **label.extra,
            "KAGUYADEM_SIMULATED_FROM": label.product_id,
            "KAGUYADEM_TABLE_SOURCE": jpeg.table_source(table),
        },
    )
    pds.write_product(out_lbl, out, new_label)


def compress_stage(
    tc1: str,
    tc2: str,
    table: str,
    out_tc1: str,
    out_tc2: str,
    *,
    table_file: str | None = None,
    dn_per_count: float | None = None,
) -> None:
    """Compress both images of a pair, independently, with ``table``."""
    _use_tables(table_file)
    compress_product(tc1, table, out_tc1, dn_per_count=dn_per_count)
    compress_product(tc2, table, out_tc2, dn_per_count=dn_per_count)


# --- stage 3: disparity ------------------------------------------------------------------
def _check_pair_labels(tc1: str, tc2: str, l1: Any, l2: Any) -> None:
    if l1.instrument_id != "TC1" or l2.instrument_id != "TC2":
        raise PairError(
            f"expected a TC1 and a TC2 product, got {l1.instrument_id} and {l2.instrument_id}", tc2
        )
    if l1.line_samples != l2.line_samples:
        raise PairError(
            f"mismatched pair: {l1.line_samples} samples per line vs {l2.line_samples} in {tc1}",
            tc2,
        )
    if (l1.q_table_id or None) != (l2.q_table_id or None):
        raise PairError(
            f"mismatched pair: Q_TABLE_ID {l1.q_table_id} vs {l2.q_table_id} in {tc1}", tc2
        )


def _match(
    dn1: np.ndarray, dn2: np.ndarray, tc1: str, tc2: str, stereo: Mapping[str, Any] | None
) -> Any:
    """``stereo.match_pair``, with the product named in any error it raises."""
    from . import stereo as st

    try:
        return st.match_pair(dn1, dn2, **dict(stereo or {}))
    except KaguyaDemError as exc:
        if exc.path is not None:
            raise
        raise type(exc)(f"{exc.problem} (pair with {Path(tc2).name})", tc1) from exc


def disparity_stage(
    tc1: str,
    tc2: str,
    *,
    disparity: str,
    quality: str,
    info: str,
    preview: str,
    stereo: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Match a TC1/TC2 pair; write disparity and quality GeoTIFFs, info JSON and a preview."""
    from . import pds, plots
    from .dem import write_geotiff

    dn1, l1 = pds.read_image(tc1)
    dn2, l2 = pds.read_image(tc2)
    _check_pair_labels(tc1, tc2, l1, l2)
    result = _match(dn1, dn2, tc1, tc2, stereo)
    disp = result.disparity_px
    meta = {"tc1": str(tc1), "tc2": str(tc2), "q_table_id": l1.q_table_id, **result.info}
    valid = np.isfinite(disp)
    meta["valid_fraction"] = float(valid.mean())
    if valid.any():
        meta["disparity_median_px"] = float(np.median(disp[valid]))
    if meta["valid_fraction"] < 0.05:
        raise PairError(
            f"only {100 * meta['valid_fraction']:.1f}% of pixels matched: texture-less or "
            "all-shadow scene, or the images do not overlap",
            tc1,
        )
    ref = georef(l1, disp.shape)
    write_geotiff(disparity, disp, **ref, tags={"units": "px", "convention": "tc1[y]=tc2[y-d]"})
    write_geotiff(quality, result.quality.astype(np.float32), **ref)
    plots.disparity_preview(
        preview,
        dn1,
        disp,
        result.quality,
        title=f"{l1.product_id} ({l1.q_table_id or 'uncompressed'})",
    )
    atomic.write_json(info, meta)
    return meta


def shift_experiment_stage(
    *,
    images: Sequence[str],
    csv: str,
    png: str,
    shift: int,
    scales: Sequence[float],
    table: str,
    fractional_shift: float | None = None,
    table_file: str | None = None,
    stereo: Mapping[str, Any] | None = None,
) -> Any:
    """Paper Table II on ``images``: the integer shift and (optionally) a fractional one."""
    import pandas as pd

    from .shift import plot_shift_experiment, run_shift_test

    _use_tables(table_file)
    frames = [run_shift_test(images, shift=int(shift), scales=scales, table=table, stereo=stereo)]
    if fractional_shift:
        frames.append(
            run_shift_test(
                images,
                shift=float(fractional_shift),
                scales=scales,
                table=table,
                fractional=True,
                stereo=stereo,
            )
        )
    frame = pd.concat(frames, ignore_index=True)
    atomic.write_csv(csv, frame)
    labelled = frame.assign(image=frame["image"] + " shift " + frame["shift"].map("{:g}".format))
    plot_shift_experiment(labelled, png)
    return frame


# --- stage 4: tiles ----------------------------------------------------------------------
def tile_stage(
    *,
    tc1: str,
    tc2: str,
    disp_c: str,
    disp_u: str,
    shard: str,
    summary: str,
    size: int,
    stride: int,
    min_valid_fraction: float,
    truth_dem: str | None = None,
    truth_disparity: str | None = None,
    table_file: str | None = None,
) -> dict[str, Any]:
    """Cut a (pair, table) into rectified tiles; write the shard and its summary JSON."""
    from . import jpeg, pds, tiles

    _use_tables(table_file)
    dn1, l1 = pds.read_image(tc1)
    dn2, l2 = pds.read_image(tc2)
    table = l1.q_table_id
    if table is None:
        raise ImageError("tile needs a compressed product (Q_TABLE_ID is N/A)", tc1)
    pair = Path(shard).parent.name
    arrays, info = tiles.make_tiles(
        dn1,
        dn2,
        _raster(disp_c),
        _raster(disp_u),
        size=size,
        stride=stride,
        min_valid_fraction=min_valid_fraction,
        table_q=jpeg.table(table),
        pair=pair,
        table=table,
        disp_true=_raster(truth_disparity) if truth_disparity else None,
        dem_true=_raster(truth_dem) if truth_dem else None,
    )
    tiles.write_shard(shard, arrays)
    atomic.write_json(summary, info)
    return info


def tile_index_stage(
    shards: Sequence[str],
    *,
    index: str,
    stats: str,
    counts: str,
    split: Mapping[str, Any],
    pairs: str | None = None,
) -> dict[str, Any]:
    """Index all shards, assign the split, compute training statistics, count tiles.

    With ``pairs`` (the pair table) the test pairs are drawn from all selected pairs, as the
    DEM stage does, even if some pair yielded no tile.
    """
    from . import tiles
    from .pairs import read_pairs

    tiles_dir = Path(index).parent
    kw = {
        k: split[k]
        for k in ("by", "test_fraction", "min_test_pairs", "seed", "holdout_tables")
        if k in split
    }
    if pairs:
        kw["pair_ids"] = list(read_pairs(pairs)["pair_id"])
    frame, stat = tiles.build_index(shards, tiles_dir, **kw)
    dropped = 0
    for shard in shards:
        side = Path(shard).with_suffix(".json")
        if side.exists():
            dropped += int(json.loads(side.read_text()).get("n_dropped", 0))
    stat["n_dropped"] = dropped
    stat["split_by"] = kw.get("by", "pair")
    stat["holdout_tables"] = list(kw.get("holdout_tables", []))
    count = (
        frame.groupby(["split", "pair"])
        .agg(tiles=("tile_id", "size"), tables=("table", "nunique"))
        .reset_index()
    )
    atomic.write_csv(index, frame)
    atomic.write_json(stats, stat)
    atomic.write_csv(counts, count)
    return stat


# --- stage 6: DEMs -----------------------------------------------------------------------
def _altitude_km(label: Any) -> float:
    from .constants import gsd_m

    alt = label.spacecraft_altitude_km
    if alt is None or not np.isfinite(alt) or alt <= 0:
        log.warning(
            "%s: no SPACECRAFT_ALTITUDE; assuming 100 km (GSD %.2f m)", label.path, gsd_m(100.0)
        )
        return 100.0
    return float(alt)


def disparity_to_height(
    disparity_px: np.ndarray, label: Any, d0_px: float | None = None
) -> tuple[np.ndarray, dict[str, Any]]:
    """Height (m) from TC1-geometry disparity, with the label's geometry.

    With a known ``d0_px`` (synthetic pairs) heights are absolute (relative to the datum of
    the generator). Without it (real pairs) the height is relative: the median disparity is
    taken as d0 and the best-fit plane is removed — absolute heights need camera models or
    LOLA control, which this workflow does not do.
    """
    from .constants import gsd_m
    from .dem import height_from_disparity, remove_plane

    gsd = gsd_m(_altitude_km(label))
    finite = np.isfinite(disparity_px)
    if not finite.any():
        raise KaguyaDemError("disparity map has no valid pixel", label.path)
    relative = d0_px is None or not np.isfinite(d0_px)
    d0 = float(np.median(disparity_px[finite])) if relative else float(d0_px)
    height = height_from_disparity(
        disparity_px, gsd_m=gsd, d0_px=d0, moving_direction=label.satellite_moving_direction
    )
    info: dict[str, Any] = {
        "gsd_m": gsd,
        "d0_px": d0,
        "relative": relative,
        "moving_direction": label.satellite_moving_direction,
    }
    if relative:
        height, plane = remove_plane(height)
        info["plane_removed"] = [float(c) for c in plane]
    return height, info


def dem_stage(
    *,
    tc1: str,
    disparity: str,
    dem: str,
    pair: Mapping[str, Any] | None = None,
    residual: str | None = None,
) -> dict[str, Any]:
    """A DEM GeoTIFF from a disparity map, optionally corrected: ``d_c - r_hat``."""
    from . import pds
    from .dem import write_geotiff

    label = pds.read_label(tc1)
    disp = _raster(disparity)
    if residual:
        res = _raster(residual)
        if res.shape != disp.shape:
            raise ImageError(
                f"residual {res.shape} does not match disparity {disp.shape}", residual
            )
        disp = disp - res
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
            **{k: v for k, v in info.items() if k != "plane_removed"},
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
) -> pd.DataFrame:
    """DEM quality (RMSE, NMAD, slope error at 10/30 m, per DN band) and the figures."""
    import pandas as pd

    from . import pds
    from .constants import gsd_m
    from .dem import dem_metrics_by_band, error_maps, plot_error_maps, plot_hillshades

    dn, label = pds.read_image(tc1)
    spacing = gsd_m(_altitude_km(label))
    ref = _raster(reference)
    dems = {"compressed": _raster(compressed), **{m: _raster(p) for m, p in corrected.items()}}
    refs = {"uncompressed": ref}
    if truth_dem:
        refs["truth"] = _raster(truth_dem)
        dems_for_truth = {**dems, "uncompressed": ref}
    rows = []
    for ref_name, ref_dem in refs.items():
        for name, dem in (dems_for_truth if ref_name == "truth" else dems).items():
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
    plot_hillshades(hillshade, panels, spacing, suptitle=f"{pair} — {table}: hillshades")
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


# --- stage 5: learning -------------------------------------------------------------------
def train_stage(
    *,
    method: str,
    index: str,
    stats: str,
    out_dir: str,
    train_config: Mapping[str, Any] | None = None,
    threads: int | None = None,
) -> Any:
    """Train one learned method on the training split.

    An interrupted training continues from its last checkpoint; a checkpoint of other tiles,
    another model config or a finished training is set aside (``resume="auto"``), so a rerun
    retrains.
    """
    from .train import train

    cfg = dict(train_config or {})
    device = cfg.pop("device", "auto")
    if method == "stereonet":  # its +-2 px search range is in px: give it the residual scale
        model_cfg = dict(cfg.get("model") or {})
        model_cfg.setdefault(
            "residual_sd", float(json.loads(Path(stats).read_text())["residual_sd"])
        )
        cfg["model"] = model_cfg
    return train(
        method,
        index,
        Path(index).parent,
        stats,
        out_dir,
        config=cfg,
        threads=threads,
        device=device,
        resume="auto",
    )


# --- stage 7: report ---------------------------------------------------------------------
def _md_table(frame: pd.DataFrame, floatfmt: str = ".3f") -> str:
    if frame.empty:
        return "_(none)_\n"
    cols = list(frame.columns)

    def fmt(v: Any) -> str:
        if isinstance(v, (float, np.floating)):
            return "n/a" if not np.isfinite(v) else format(float(v), floatfmt)
        return str(v)

    lines = ["| " + " | ".join(cols) + " |", "|" + "|".join("---" for _ in cols) + "|"]
    lines += [
        "| " + " | ".join(fmt(v) for v in row) + " |" for row in frame.itertuples(index=False)
    ]
    return "\n".join(lines) + "\n"


def report_stage(*, results_dir: str, summary: str) -> str:
    """Write ``summary.md``: the headline numbers of every stage of this run."""
    import pandas as pd

    res = Path(results_dir)
    parts = ["# kaguya-dem run summary\n"]
    pairs = pd.read_csv(res / "pairs.csv")
    parts.append(
        f"## Pairs\n\n{len(pairs)} uncompressed stereo pairs selected "
        f"(latitude {pairs['latitude'].min():.1f}..{pairs['latitude'].max():.1f} deg, "
        f"incidence {pairs['incidence_deg'].min():.0f}..{pairs['incidence_deg'].max():.0f} deg, "
        f"mean DN {pairs['mean_dn'].min():.0f}..{pairs['mean_dn'].max():.0f}).\n"
    )
    shift = pd.read_csv(res / "shift_experiment.csv")
    cols = [
        "image",
        "table",
        "shift",
        "scale",
        "mean_dn",
        "comp_mean",
        "comp_std",
        "unc_mean",
        "unc_std",
    ]
    parts.append(
        "## Known-shift experiment (paper Table II)\n\nError of the estimated disparity "
        "(px) for an image and its copy shifted by a known number of lines.\n\n"
        + _md_table(shift[[c for c in cols if c in shift.columns]], ".4f")
    )
    stats = json.loads((res / "tiles" / "stats.json").read_text())
    parts.append(
        f"## Tiles\n\n{stats['n_train']} training and {stats['n_test']} test tiles "
        f"({stats.get('n_train_pairs', '?')} training / {stats.get('n_test_pairs', '?')} test "
        f"pairs, split by {stats.get('split_by', 'pair')}); {stats.get('n_dropped', 0)} tiles "
        f"dropped for invalid pixels; residual SD {stats['residual_sd']:.4f} px.\n"
    )
    overall = pd.read_csv(res / "metrics" / "overall.csv")
    head = overall[(overall["dn_band"] == "all") & (overall["table"] == "all")]
    keep = [
        c
        for c in [
            "method",
            "n_pixels",
            "err_mean_px",
            "err_sd_px",
            "err_sd_m",
            "r",
            "r2",
            "slope",
            "err_true_sd_px",
        ]
        if c in head.columns
    ]
    parts.append(
        "## Residual prediction on the test split (paper Tables III-IV)\n\n"
        "Remaining disparity error d_c - r_hat - d_u; r and R^2 between predicted and "
        "actual residual.\n\n" + _md_table(head[keep], ".4f")
    )
    bands = overall[(overall["dn_band"] != "all") & (overall["table"] == "all")]
    if not bands.empty:
        parts.append(
            "### By DN band\n\n"
            + _md_table(bands[["method", "dn_band", "n_pixels", "err_sd_px", "r", "r2"]], ".4f")
        )
    held = stats.get("holdout_tables") or []
    held_rows = overall[overall["table"].isin(held) & (overall["dn_band"] == "all")]
    if not held_rows.empty:
        parts.append(
            f"### Held-out table ({', '.join(held)}: never seen in training)\n\n"
            + _md_table(held_rows[[c for c in keep if c in held_rows.columns]], ".4f")
        )
    dem = pd.read_csv(res / "dem" / "metrics.csv")
    sel = dem[dem["band"] == "all"]
    dcols = [
        c
        for c in [
            "pair",
            "table",
            "dem",
            "reference",
            "rmse_m",
            "nmad_m",
            "slope_rmse_deg_10m",
            "slope_rmse_deg_30m",
        ]
        if c in sel.columns
    ]
    parts.append(
        "## DEMs (test pairs)\n\nElevation and slope error of the DEM from the "
        "compressed pair and from each corrected disparity.\n\n" + _md_table(sel[dcols])
    )
    dark = dem[dem["band"].isin(["<155", "155-388"]) & (dem["n_pixels"] > 0)]
    if not dark.empty:
        parts.append(
            "### Dark terrain (local mean DN < 388)\n\n"
            + _md_table(
                dark[
                    [
                        c
                        for c in dcols[:4] + ["band", "n_pixels", "rmse_m", "slope_rmse_deg_30m"]
                        if c in dark.columns
                    ]
                ]
            )
        )
    applied = sorted((res / "apply").glob("*/info.json")) if (res / "apply").exists() else []
    if applied:
        parts.append(
            "## apply\n\n"
            + "\n".join(
                f"- `{p.parent}`: "
                + ", ".join(
                    f"{k}={v}"
                    for k, v in json.loads(p.read_text()).items()
                    if k in ("q_table_id", "method", "valid_fraction", "residual_sd_px", "relative")
                )
                for p in applied
            )
            + "\n"
        )
    text = "\n".join(parts)
    atomic.write_text(summary, text)
    return text


def _device(cfg: Mapping[str, Any]) -> str:
    import torch

    want = str(cfg.get("device", "auto"))
    if want == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    return want


def infer_stage(
    *,
    method: str,
    index: str,
    stats: str,
    predictions: str,
    model: str | None = None,
    infer_config: Mapping[str, Any] | None = None,
) -> Path:
    """Predict the residual of the evaluation tiles (:func:`tiles.evaluation_tiles`).

    ``predictions`` is the output folder's ``meta.json``; ``infer_config`` may hold
    ``max_tiles`` (the same subset for every method), ``batch``, ``device`` and the model's
    own prediction options (e.g. ``n_samples``, ``steps`` of the diffusion sampler).
    """
    from .infer import predict_tiles
    from .tiles import evaluation_tiles

    cfg = dict(infer_config or {})
    device = _device(cfg)
    cfg.pop("device", None)
    batch = int(cfg.pop("batch", 8))
    tiles = evaluation_tiles(_read_index(index), cfg.pop("max_tiles", None))
    target = model if model else method
    return predict_tiles(
        target,
        tiles,
        Path(index).parent,
        stats,
        split="test",
        out_dir=Path(predictions).parent,
        batch=batch,
        device=device,
        **cfg,
    )


def _gsd_by_pair(pairs_csv: str) -> dict[str, float]:
    from . import pds
    from .constants import gsd_m
    from .pairs import read_pairs

    out = {}
    for _, row in read_pairs(pairs_csv).iterrows():
        try:
            out[row["pair_id"]] = gsd_m(_altitude_km(pds.read_label(row["tc1_path"])))
        except KaguyaDemError:
            out[row["pair_id"]] = gsd_m(100.0)
    return out


def evaluate_stage(
    *,
    index: str,
    stats: str,
    predictions: Sequence[str],
    pairs: str,
    methods: Sequence[str],
    per_pair: str,
    overall: str,
    markdown: str,
    residual_maps: str,
    hist2d: str,
    max_tiles: int | None = None,
) -> tuple[Any, Any]:
    """The paper's Tables III-IV for every method, and the figures."""
    from . import evaluate as ev
    from .tiles import evaluation_tiles

    folders = {m: str(Path(p).parent) for m, p in zip(methods, predictions, strict=True)}
    tiles_dir = Path(index).parent
    hists: dict = {}
    tiles = evaluation_tiles(_read_index(index), max_tiles)
    per_pair_df, overall_df = ev.evaluate(
        folders, tiles, tiles_dir, _gsd_by_pair(pairs), histograms=hists
    )
    atomic.write_csv(per_pair, per_pair_df)
    atomic.write_csv(overall, overall_df)
    atomic.write_text(markdown, ev.metrics_markdown(overall_df, per_pair_df))
    ev.plot_residual_maps(residual_maps, ev.residual_examples(folders, tiles, tiles_dir, n=3))
    ev.plot_prediction_hist2d(hist2d, hists, overall_df)
    return per_pair_df, overall_df


def _scene_inputs(
    tc1: str, tc2: str, disparity: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray, Any]:
    from . import pds, tiles

    dn1, l1 = pds.read_image(tc1)
    dn2, _ = pds.read_image(tc2)
    disp = _raster(disparity)
    if disp.shape != dn1.shape:
        raise ImageError(f"disparity {disp.shape} does not match TC1 {dn1.shape}", disparity)
    return dn1, tiles.rectify(dn2, disp), disp, l1


def predict_scene_residual(
    method_or_model: str,
    tc1_dn: np.ndarray,
    tc2r_dn: np.ndarray,
    disparity_px: np.ndarray,
    table: str | None,
    stats: str | Mapping[str, Any],
    infer_config: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Full-scene residual (px) of one compressed pair with a method or a model folder."""
    from . import jpeg
    from .infer import predict_scene

    cfg = dict(infer_config or {})
    device = _device(cfg)
    cfg.pop("device", None)
    tile = int(cfg.pop("tile", 256))
    overlap = int(cfg.pop("overlap", 64))
    batch = int(cfg.pop("batch", 4))
    table_q = jpeg.table(table) if table else None
    return predict_scene(
        method_or_model,
        tc1_dn,
        tc2r_dn,
        disparity_px,
        None,
        stats,
        table_q,
        tile=tile,
        overlap=overlap,
        batch=batch,
        device=device,
        **cfg,
    )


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
) -> None:
    """Residual map (px) of a whole compressed scene, as a GeoTIFF in TC1 geometry."""
    from .dem import write_geotiff

    _use_tables(table_file)
    dn1, tc2r, disp, label = _scene_inputs(tc1, tc2, disparity)
    out = predict_scene_residual(
        model or method, dn1, tc2r, disp, label.q_table_id, stats, infer_config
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


# --- apply: correct a user's compressed pair -----------------------------------------------
def check_model_table(meta: Mapping[str, Any], table: str, model_dir: str, force: bool) -> None:
    """Refuse a model that was trained for other tables (unless ``force``)."""
    from .models import model_class

    if model_class(meta["method"]).uses_table:
        return  # table-conditioned: serves any table of the registry
    trained = list(meta.get("tables") or [])
    if trained and table not in trained and not force:
        raise KaguyaDemError(
            f"model {meta['method']} was trained for table(s) {', '.join(trained)}, not {table}; "
            "use a table-conditioned model (unet_tablecond) or force",
            model_dir,
        )


def apply_stage(
    *,
    tc1: str,
    tc2: str,
    model_dir: str,
    out_dir: str,
    force: bool = False,
    stereo: Mapping[str, Any] | None = None,
    table_file: str | None = None,
    infer_config: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Correct a compressed TC pair: match, predict the residual, write disparity/DEM/hillshade."""
    from . import jpeg, pds, tiles
    from .dem import plot_hillshades, write_geotiff
    from .train import load_model

    _use_tables(table_file)
    dn1, l1 = pds.read_image(tc1)
    dn2, l2 = pds.read_image(tc2)
    _check_pair_labels(tc1, tc2, l1, l2)
    if not l1.compressed:
        raise KaguyaDemError(
            "apply needs a compressed product (Q_TABLE_ID is N/A): nothing to correct", tc1
        )
    jpeg.table(l1.q_table_id)  # an unknown table fails here, with the known names
    model, meta = load_model(model_dir)
    check_model_table(meta, l1.q_table_id, model_dir, force)
    stats = meta.get("stats") or json.loads((Path(model_dir) / "stats.json").read_text())

    result = _match(dn1, dn2, tc1, tc2, stereo)
    disp = result.disparity_px
    if np.isfinite(disp).mean() < 0.05:
        raise PairError("fewer than 5% of pixels matched: texture-less scene or no overlap", tc1)
    tc2r = tiles.rectify(dn2, disp)
    pred = predict_scene_residual(model, dn1, tc2r, disp, l1.q_table_id, stats, infer_config)
    residual = pred["residual_px"]
    corrected = disp - np.where(np.isfinite(residual), residual, 0.0)
    height_c, info_c = disparity_to_height(disp, l1)
    height, info = disparity_to_height(corrected, l1)

    out = Path(out_dir)
    ref = georef(l1, disp.shape)
    write_geotiff(out / "disparity_corrected.tif", corrected, **ref, tags={"units": "px"})
    write_geotiff(
        out / "dem.tif",
        height,
        **ref,
        tags={"units": "m", "relative": info["relative"], "model": meta["method"]},
    )
    spacing = info["gsd_m"]
    plot_hillshades(
        out / "hillshade.png",
        {"compressed": height_c, "corrected": height},
        spacing,
        suptitle=f"{l1.product_id} ({l1.q_table_id}) corrected with {meta['method']}",
    )
    summary = {
        "tc1": str(tc1),
        "tc2": str(tc2),
        "q_table_id": l1.q_table_id,
        "method": meta["method"],
        "model": str(model_dir),
        "valid_fraction": float(np.isfinite(corrected).mean()),
        "residual_sd_px": float(np.nanstd(residual)),
        "relative": info["relative"],
        "match": {k: v for k, v in result.info.items() if k not in ("params", "overlap")},
    }
    atomic.write_json(out / "info.json", summary)
    return summary


def _read_index(index: str) -> Any:
    from .models.tiledata import read_index

    return read_index(index)
