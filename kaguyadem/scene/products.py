"""Output of synthetic pairs: PDS3 products, truth GeoTIFFs, scene.json and an overview figure."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from ..dem.shade import hillshade
from ..io import atomic, geotiff
from ..io.pds import TCLabel

if TYPE_CHECKING:  # pragma: no cover - typing only
    from .synth import SyntheticPair


def plot_pair(pair: SyntheticPair, max_px: int = 900) -> Any:
    """Figure with TC1, TC2, the truth DEM hillshade and the truth disparity (colourbars)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    step = max(1, int(math.ceil(max(pair.tc1_dn.shape) / max_px)))
    sl = (slice(None, None, step), slice(None, None, step))
    h, w = pair.tc1_dn.shape
    ext = {"extent": (-0.5, w - 0.5, h - 0.5, -0.5)}  # axes in full-resolution pixels
    fig, axes = plt.subplots(2, 2, figsize=(11, 10), constrained_layout=True)
    p = pair.params
    for ax, img, title in (
        (axes[0, 0], pair.tc1_dn, pair.tc1_label.product_id),
        (axes[0, 1], pair.tc2_dn, pair.tc2_label.product_id),
    ):
        lo, hi = np.nanpercentile(img, [0.5, 99.5])
        im = ax.imshow(img[sl], cmap="gray", vmin=lo, vmax=hi, interpolation="nearest", **ext)
        ax.set_title(f"{title}\nmean {np.nanmean(img):.0f} DN", fontsize=9)
        fig.colorbar(im, ax=ax, shrink=0.8, label="DN")
    shade = hillshade(pair.dem_m, (pair.m_per_line, pair.m_per_sample))
    axes[1, 0].imshow(shade[sl], cmap="gray", vmin=0, vmax=1, **ext)
    im = axes[1, 0].imshow(pair.dem_m[sl], cmap="terrain", alpha=0.45, **ext)
    fig.colorbar(im, ax=axes[1, 0], shrink=0.8, label="height (m)")
    axes[1, 0].set_title(
        f"truth DEM ({p.get('scene_type')}), {pair.m_per_line:.2f} x {pair.m_per_sample:.2f} m",
        fontsize=9,
    )
    im = axes[1, 1].imshow(pair.disparity_px[sl], cmap="viridis", **ext)
    fig.colorbar(im, ax=axes[1, 1], shrink=0.8, label="disparity (px)")
    axes[1, 1].set_title(
        f"truth disparity, d0 = {pair.d0_px:.2f} px, direction {p.get('moving_direction')}",
        fontsize=9,
    )
    for ax in axes.ravel():
        ax.set_xlabel("sample")
        ax.set_ylabel("line")
    fig.suptitle(
        f"synthetic pair {pair.pair_id}: incidence {p.get('incidence_deg', 0):.1f} deg, "
        f"sun azimuth {p.get('sun_azimuth_deg', 0):.0f} deg",
        fontsize=11,
    )
    return fig


def _write_raster(path: Path, array: np.ndarray, label: TCLabel, tags: dict[str, Any]) -> None:
    """A truth raster in TC1 geometry, georeferenced by the label's corners (a COG)."""

    transform, _ = geotiff.geotransform_from_corners(label.corners, array.shape)
    geotiff.write_geotiff(
        path, array, transform=transform, nodata=float("nan"), overviews=False, tags=tags
    )


def write_calibration_files(
    directory: str | os.PathLike,
    file_names: dict[str, Any],
    *,
    dark_counts: np.ndarray,
    flat: np.ndarray,
    nonlinearity: float,
    first_pixel: int = 1,
) -> list[Path]:
    """Write a view's ground calibration as the files its label names (``file_names``: the
    label's ``*_FILE_NAME`` keywords) in the format
    :func:`kaguyadem.compression.calibration.read_calibration_files` reads: ``pixel,value``
    rows by detector pixel from ``first_pixel`` (dark in counts, flat, efficiency 1) and the
    nonlinearity as the row ``0,nu``. Returns the paths (dark first). Written atomically."""
    from ..compression.calibration import FILE_KEYS

    root = Path(directory)
    root.mkdir(parents=True, exist_ok=True)
    pixels = np.arange(int(first_pixel), int(first_pixel) + len(dark_counts))
    content = {"dark": dark_counts, "flat": flat, "effic": np.ones(len(dark_counts))}
    out = []
    for key, what in FILE_KEYS.items():
        path = root / str(file_names[key])
        if what == "nonlin":
            text = f"pixel,value\n0,{float(nonlinearity)!r}\n"
        else:
            rows = (f"{p},{float(v)!r}\n" for p, v in zip(pixels, content[what], strict=True))
            text = "pixel,value\n" + "".join(rows)
        atomic.write_text(path, text)
        out.append(path)
    return out


def write_pair(pair: SyntheticPair, out_dir: str | os.PathLike) -> dict[str, Path]:
    """Write a pair: two PDS3 products, truth DEM/disparity GeoTIFFs, scene.json, a figure.

    File names: ``<product_id>.lbl/.img`` for TC1 and TC2, ``<pair_id>_truth_dem_m.tif``,
    ``<pair_id>_truth_disparity_px.tif``, ``overview.png`` and ``scene.json``
    (its ``files`` hold the names relative to ``out_dir``). Returns the paths by key
    (``tc1_lbl``, ``tc1_img``, ``tc2_lbl``, ``tc2_img``, ``truth_dem``, ``truth_disparity``,
    ``figure``, ``scene_json``). Every file is written atomically.
    """
    from ..io import pds

    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths: dict[str, Path] = {}
    for key, img, label in (
        ("tc1", pair.tc1_dn, pair.tc1_label),
        ("tc2", pair.tc2_dn, pair.tc2_label),
    ):
        lbl = out / f"{label.product_id}.lbl"
        pds.write_product(lbl, img, label)
        paths[f"{key}_lbl"] = lbl
        paths[f"{key}_img"] = lbl.with_suffix(".img")
    if pair.calibrations:  # the ground calibration's files, as the labels name them
        for name, label in (("TC1", pair.tc1_label), ("TC2", pair.tc2_label)):
            cal = pair.calibrations[name]
            written = write_calibration_files(
                out / "calibration",
                label.extra,
                dark_counts=cal.dark_counts,
                flat=pair.flats[name],
                nonlinearity=cal.nonlinearity,
                first_pixel=label.first_pixel_number or 1,
            )
            paths[f"{name.lower()}_calibration"] = written[0]
    tags = {
        "PAIR_ID": pair.pair_id,
        "M_PER_LINE": pair.m_per_line,
        "M_PER_SAMPLE": pair.m_per_sample,
        "D0_PX": pair.d0_px,
    }
    paths["truth_dem"] = out / f"{pair.pair_id}_truth_dem_m.tif"
    _write_raster(paths["truth_dem"], pair.dem_m, pair.tc1_label, {**tags, "UNIT": "m"})
    paths["truth_disparity"] = out / f"{pair.pair_id}_truth_disparity_px.tif"
    _write_raster(
        paths["truth_disparity"], pair.disparity_px, pair.tc1_label, {**tags, "UNIT": "px"}
    )
    paths["figure"] = out / "overview.png"
    # 70 dpi: about 770 x 700 px, ~0.5 MB (0.95 MB at 110): the report embeds one per scene
    atomic.save_figure(paths["figure"], plot_pair(pair), dpi=70)
    paths["scene_json"] = out / "scene.json"
    meta = {
        "pair_id": pair.pair_id,
        "tc1_product_id": pair.tc1_label.product_id,
        "tc2_product_id": pair.tc2_label.product_id,
        "files": {
            k: str(v.relative_to(out)) for k, v in paths.items() if k != "scene_json"
        },
        "m_per_line": pair.m_per_line,
        "m_per_sample": pair.m_per_sample,
        "height_m_per_px": pair.geometry.height_m_per_px,
        "d0_px": pair.d0_px,
        "offset_lines": pair.offset_lines,
        "offset_samples": pair.offset_samples,
        "moving_direction": pair.params.get("moving_direction"),
        "disparity_convention": "TC1[y, x] ~= TC2[y - d, x - offset_samples]",
        "params": pair.params,
    }
    atomic.write_json(paths["scene_json"], meta)
    return paths
