"""Stages of ``disparity.smk``: match a pair; the known-shift experiment (paper Table II)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..io import atomic
from ._io import check_matched, match_products


def disparity_stage(
    tc1: str,
    tc2: str,
    *,
    disparity: str,
    quality: str,
    info: str,
    preview: str,
    sigma: str | None = None,
    stereo: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """Match a TC1/TC2 pair; write disparity, quality (ZNCC) and ``sigma`` (the predicted
    1-sigma precision, px) GeoTIFFs, info JSON (with the rejected pixels by reason) and a
    preview."""
    from ..dem.geometry import georef
    from ..io import pds
    from ..io.geotiff import write_geotiff
    from ..io.pairs import check_pair_labels
    from ..io.preview import disparity_preview

    dn1, l1 = pds.read_image(tc1)
    dn2, l2 = pds.read_image(tc2)
    check_pair_labels(tc1, tc2, l1, l2)
    result = match_products(dn1, dn2, tc1, tc2, stereo)
    disp = result.disparity_px
    meta = {"tc1": str(tc1), "tc2": str(tc2), "q_table_id": l1.q_table_id, **result.info}
    valid = np.isfinite(disp)
    meta["valid_fraction"] = float(valid.mean())
    if valid.any():
        meta["disparity_median_px"] = float(np.median(disp[valid]))
    check_matched(meta["valid_fraction"], tc1)
    ref = georef(l1, disp.shape)
    write_geotiff(disparity, disp, **ref, tags={"units": "px", "convention": "tc1[y]=tc2[y-d]"})
    write_geotiff(quality, result.quality.astype(np.float32), **ref)
    if sigma:
        write_geotiff(sigma, np.asarray(result.sigma_px, np.float32), **ref, tags={"units": "px"})
    disparity_preview(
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
    dn_per_count: float | None = None,
) -> Any:
    """Paper Table II on ``images``: the integer shift and (optionally) a fractional one,
    compressed as the run compresses (``dn_per_count``: ``compression.dn_per_count``)."""
    import pandas as pd

    from ..compression import jpeg
    from ..evaluate.shift import plot_shift_experiment, run_shift_test

    jpeg.set_registry_file(table_file)
    common = {"scales": scales, "table": table, "stereo": stereo, "dn_per_count": dn_per_count}
    frames = [run_shift_test(images, shift=int(shift), **common)]
    if fractional_shift:
        frames.append(
            run_shift_test(images, shift=float(fractional_shift), fractional=True, **common)
        )
    frame = pd.concat(frames, ignore_index=True)
    atomic.write_csv(csv, frame)
    labelled = frame.assign(image=frame["image"] + " shift " + frame["shift"].map("{:g}".format))
    plot_shift_experiment(labelled, png)
    return frame
