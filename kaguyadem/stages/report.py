"""Stage of ``report.smk``: ``summary.md``, the headline numbers of a run."""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import TYPE_CHECKING

from ..io import atomic

if TYPE_CHECKING:
    import pandas as pd


def _table(frame: pd.DataFrame, cols: list[str], digits: int) -> str:
    """A Markdown table followed by a blank line."""
    from ..evaluate.residuals import markdown_table  # evaluate imports torch: not at stage import

    return markdown_table(frame, cols, digits) + "\n"


def report_stage(*, results_dir: str, summary: str) -> str:
    """Write ``summary.md``: the headline numbers of every stage of this run."""
    import pandas as pd

    res = Path(results_dir)
    parts = ["# kaguya-dem run summary\n", chain_line(res)]
    overall = pd.read_csv(res / "metrics" / "overall.csv")
    per_pair = pd.read_csv(res / "metrics" / "per_pair.csv")
    pairs = pd.read_csv(res / "pairs.csv")
    parts.append(_headline(overall, per_pair, pairs))
    clean_csv = res / "metrics" / "overall_clean.csv"
    if clean_csv.exists():
        from ..evaluate.residuals import DARK_BAND

        clean = _cut_table(pd.read_csv(clean_csv), DARK_BAND)
        if not clean.empty:
            parts.append(
                "### Dark test tiles, clean targets only (residual outliers > 5 MAD and "
                "matches of quality < 0.55 masked, as in training)\n\n"
                + _table(clean, list(clean.columns), 4)
            )
    parts.append(
        f"## Pairs\n\n{len(pairs)} uncompressed stereo pairs selected "
        f"(latitude {pairs['latitude'].min():.1f}..{pairs['latitude'].max():.1f} deg, "
        f"incidence {pairs['incidence_deg'].min():.0f}..{pairs['incidence_deg'].max():.0f} deg, "
        f"mean DN {pairs['mean_dn'].min():.0f}..{pairs['mean_dn'].max():.0f}).\n"
    )
    catalog = _catalog(res)
    if not catalog.empty:
        parts.append("### Synthetic catalog\n\n" + _table(catalog, list(catalog.columns), 0))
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
        + _table(shift, cols, 4)
    )
    stats = json.loads((res / "tiles" / "stats.json").read_text())
    parts.append(
        f"## Tiles\n\n{stats['n_train']} training and {stats['n_test']} test tiles "
        f"({stats.get('n_train_pairs', '?')} training / {stats.get('n_test_pairs', '?')} test "
        f"pairs, split by {stats.get('split_by', 'pair')}); {stats.get('n_dropped', 0)} tiles "
        f"dropped for invalid pixels; residual SD {stats['residual_sd']:.4f} px.\n"
    )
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
        "actual residual.\n\n" + _table(head, keep, 4)
    )
    bands = overall[(overall["dn_band"] != "all") & (overall["table"] == "all")]
    if not bands.empty:
        parts.append(
            "### By DN band\n\n"
            + _table(bands, ["method", "dn_band", "n_pixels", "err_sd_px", "r", "r2"], 4)
        )
    held = stats.get("holdout_tables") or []
    held_rows = overall[overall["table"].isin(held) & (overall["dn_band"] == "all")]
    if not held_rows.empty:
        parts.append(
            f"### Held-out table ({', '.join(held)}: never seen in training)\n\n"
            + _table(held_rows, keep, 4)
        )
    weights = dequant_weights_table(res)
    if not weights.empty:
        parts.append(
            "### The dequant blend per table (rule `dequant_gain`, on the training pairs)\n\n"
            "Least-squares weights of the six dequant predictors (Monte Carlo, conditional "
            "mean and cross view, raw and smoothed), varying with the compressed TC1's local "
            "contrast and brightness where `modulated`; r and the cut of the residual SD on "
            "the training pairs themselves (in sample), with and without that variation.\n\n"
            + _table(weights, list(weights.columns), 3)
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
        "compressed pair and from each corrected disparity.\n\n" + _table(sel, dcols, 3)
    )
    dark = dem[dem["band"].isin(["<155", "155-388"]) & (dem["n_pixels"] > 0)]
    if not dark.empty:
        parts.append(
            "### Dark terrain (local mean DN < 388)\n\n"
            + _table(dark, dcols[:4] + ["band", "n_pixels", "rmse_m", "slope_rmse_deg_30m"], 3)
        )
    parts += _maps_sections(res)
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


def disparity_sheet_stage(
    *,
    disparities: Sequence[str],
    variants: Sequence[str],
    sheet: str,
    title: str = "",
) -> dict[str, float]:
    """The report's figure of one pair (:func:`kaguyadem.io.preview.disparity_sheet`) from its
    disparity GeoTIFFs; ``variants[i]`` names ``disparities[i]``, ``variants[0]`` is the
    uncompressed reference. The maps are read one at a time. Returns each table's RMS
    difference to the reference (px)."""
    from ..errors import KaguyaDemError
    from ..io.geotiff import read_geotiff
    from ..io.preview import disparity_sheet

    if len(disparities) != len(variants):
        raise KaguyaDemError(f"{len(disparities)} disparity files for {len(variants)} variants")
    maps = ((str(v), read_geotiff(p)[0]) for v, p in zip(variants, disparities, strict=True))
    return disparity_sheet(sheet, maps, title=title)


def dequant_weights_table(res: Path) -> pd.DataFrame:
    """One row per ``results/dequant/gains/<table>.json`` of the run in ``res`` (empty without
    them): pairs and pixels fitted on, the blend's r and cut on them, the cut without the
    covariates' variation, and whether the weights vary (``modulated``)."""
    import pandas as pd

    rows = []
    for path in sorted((res / "dequant" / "gains").glob("*.json")):
        d = json.loads(path.read_text())
        modulated = bool(d.get("modulation"))
        rows.append(
            {
                "table": d.get("table", path.stem),
                "n_pairs": d.get("n_pairs"),
                "n_pixels": d.get("n_pixels"),
                "r_train": d.get("r"),
                "cut_train_pct": d.get("cut_pct_train"),
                "cut_train_unmodulated_pct": d.get(
                    "cut_pct_train_unmodulated" if modulated else "cut_pct_train"
                ),
                "modulated": "yes" if modulated else "no",
            }
        )
    frame = pd.DataFrame(rows)
    if "exposure" in frame and not frame["exposure"].astype(str).str.len().any():
        frame = frame.drop(columns="exposure")  # the paper chain's scenes have no exposure mode
    return frame


def _cut_table(overall: pd.DataFrame, band: str) -> pd.DataFrame:
    """Per method on the test tiles of ``band``: remaining error SD, its cut against no
    correction, r, R^2 and slope of predicted against actual residual."""
    rows = overall[(overall["dn_band"] == band) & (overall["table"] == "all")]
    if rows.empty:
        return rows
    base = rows.loc[rows["method"] == "none", "err_sd_px"]
    sd0 = float(base.iloc[0]) if len(base) else float("nan")
    out = rows[["method", "n_pixels", "err_sd_px", "err_sd_m", "r", "r2", "slope"]].copy()
    out.insert(3, "sd_cut_pct", 100.0 * (1.0 - out["err_sd_px"] / sd0))
    return out.reset_index(drop=True)


def _headline(overall: pd.DataFrame, per_pair: pd.DataFrame, pairs: pd.DataFrame) -> str:
    """The correction's effect first: on the dark test tiles, on all, and per test pair
    (the paper's Table III: SD of d_c - d_u before and of the corrected disparity after)."""
    import pandas as pd

    from ..evaluate.residuals import DARK_BAND, TEXTURE_BAND

    text = [
        "## The correction (test split)\n",
        "Remaining disparity error SD (px and m) of d_c - r_hat against d_u; `sd_cut_pct` "
        "against no correction (`none`); r, R^2 and slope of predicted against actual "
        "residual. Every method on the same pixels: where one has no prediction it counts as "
        "no correction, as in its DEM.\n",
    ]
    dark = _cut_table(overall, DARK_BAND)
    if not dark.empty:
        text.append(
            f"### Dark test tiles (mean DN {DARK_BAND})\n\n" + _table(dark, list(dark.columns), 4)
        )
    texture = _cut_table(overall, TEXTURE_BAND)
    if not texture.empty:
        tex = pairs["texture"].fillna("").astype(str) if "texture" in pairs else None
        source = {} if tex is None else dict(zip(pairs["pair_id"].astype(str), tex, strict=True))
        tested = sorted(p for p in set(per_pair["pair"].astype(str)) if source.get(p))
        names = ", ".join(f"{p} ({source[p]})" for p in tested)
        text.append(
            "### Texture test tiles (scenes rendered from real lunar images)\n\n"
            f"Test pairs: {names or 'none'}; their sources are never trained on "
            "(`split.texture_test_sources`). Not pooled into the DN bands.\n\n"
            + _table(texture, list(texture.columns), 4)
        )
    every = _cut_table(overall, "all")
    text.append("### All test tiles\n\n" + _table(every, list(every.columns), 4))
    pp = per_pair[(per_pair["table"] == "all") & (per_pair["dn_band"] == "all")]
    if not pp.empty:
        wide = pp.pivot_table(index="pair", columns="method", values="err_sd_px")
        dn = pairs.set_index("pair_id")["mean_dn"].reindex(wide.index)
        table3 = pd.DataFrame(
            {"pair": wide.index, "mean_dn": dn.round().astype("Int64").to_numpy()}
        )
        for m in dict.fromkeys(pp["method"]):  # the run's method order
            table3[f"sd_{m}_px"] = wide[m].to_numpy()
        text.append(
            "### Per test pair (paper Table III: SD before = `sd_none_px`, after = each method)\n\n"
            + _table(table3, list(table3.columns), 4)
        )
    return "\n".join(text)


def chain_line(res: Path) -> str:
    """``Compression chain: <chain>.`` from the run's compressed labels (``KAGUYADEM_CHAIN``,
    written by the ``compress`` rule; ``paper`` for runs made before it existed)."""
    from ..io.pds import read_label

    chains = sorted(
        {
            str(read_label(lbl).extra.get("KAGUYADEM_CHAIN", "paper"))
            for lbl in sorted((res / "compressed").glob("*/*/TC1.lbl"))[:50]
        }
    )
    what = {
        "onboard": "onboard (the table on the raw 10-bit counts, then the ground calibration; "
        "docs/onboard.md)",
        "paper": "paper (the table on the calibrated DN, as Iwashita et al.)",
    }
    return "Compression chain: " + ", ".join(what.get(c, c) for c in chains or ["none"]) + ".\n"


def _catalog(res: Path) -> pd.DataFrame:
    """The synthetic scenes of the run: terrain type, mean DN, incidence, moving direction."""
    import pandas as pd

    rows = []
    for path in sorted((res / "synthetic").glob("*/scene.json")):
        scene = json.loads(path.read_text())
        p = scene.get("params", {})
        rows.append(
            {
                "scene": path.parent.name,
                "pair": scene.get("pair_id", ""),
                "class": p.get("catalog_class", p.get("scene_type", "")),
                "terrain": p.get("scene_type", ""),
                "mean_dn": p.get("target_mean_dn", float("nan")),
                "incidence_deg": p.get("incidence_deg", float("nan")),
                "exposure": p.get("exposure_mode", "") if p.get("ground_calibration") else "",
                "moving_direction": scene.get("moving_direction", p.get("moving_direction")),
            }
        )
    return pd.DataFrame(rows)


#: The calibration target of the height uncertainty (issue 41): 68 +- 7 % of cells within
#: 1 sigma, 95 +- 4 % within 2 sigma.
CALIBRATION_TARGET = ((0.68, 0.07), (0.95, 0.04))


def _maps_sections(res: Path) -> list[str]:
    """summary.md's sections of the map DEMs: their alignment to the demo's SLDEM-like
    reference and the calibration of their height uncertainty (when the run made them)."""
    import pandas as pd

    parts = []
    align = res / "dem_map" / "alignment.csv"
    if align.exists():
        frame = pd.read_csv(align)
        for axis in "xy":
            frame[f"tilt_{axis}_err_urad"] = frame[f"tilt_{axis}_err"] * 1e6
        cols = ["pair", "variant", "source", "rmse_m", "nmad_m", "bias_m", "horizontal_err_m"]
        cols += ["dz_err_m", "tilt_x_err_urad", "tilt_y_err_urad"]
        parts.append(
            "## Map DEMs aligned to an SLDEM2015-like reference (test pairs)\n\n"
            "Each test pair's reference is made from its truth (rule `dem_reference`: 59 m, "
            "3 m noise, a known shift and tilt, config `dem.demo_reference`); each map DEM is "
            "aligned to it. `rmse_m`/`nmad_m`: the aligned DEM against the truth in the "
            "reference's frame; `*_err`: the recovered shift (m) and tilt minus the known "
            "ones (tilt in microradians, 1e-6 m/m). The figure `results/dem_map/<pair>/hillshade_map.png` (report, 7. DEMs) "
            "shows a map-projected DEM with its footprint.\n\n" + _table(frame, cols, 4)
        )
    unc = res / "dem" / "uncertainty.csv"
    if unc.exists():
        frame = pd.read_csv(unc)
        pooled = frame[(frame["pair"] == "all") & frame["fitted"].astype(bool)]
        pooled = pooled[pooled["n_pixels"] > 0].copy()
        (c1, t1), (c2, t2) = CALIBRATION_TARGET
        pooled["calibrated"] = [
            "yes" if abs(a - c1) <= t1 and abs(b - c2) <= t2 else "no"
            for a, b in zip(pooled["within_1sigma"], pooled["within_2sigma"], strict=True)
        ]
        cols = ["variant", "source", "kind", "band", "n_pixels", "within_1sigma"]
        cols += ["within_2sigma", "calibrated"]
        parts.append(
            "## DEM height uncertainty (test pairs)\n\n"
            "The 1-sigma height rasters (`results/dem/<pair>/<variant>/<source>_sigma.tif`, "
            "map-projected beside each map DEM) are calibrated on the training pairs' truth "
            "(rule `uncertainty_fit`); here the fraction of the test pairs' cells with "
            "|h - truth| <= sigma (target 68 +- 7 %) and <= 2 sigma (95 +- 4 %), per DN band, "
            "pooled over the test pairs (`results/dem/uncertainty.csv` has them per pair).\n\n"
            + _table(pooled, cols, 3)
        )
    return parts
