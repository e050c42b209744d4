"""What several stages share: reading a raster or a compressed pair, the table ``apply`` and
``dequantize`` use (registered, or estimated: on the onboard chain from each image's
recovered raw counts), matching a pair, writing dequantized products."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import KaguyaDemError


def read_raster(path: str | os.PathLike) -> np.ndarray:
    """Band 1 of a GeoTIFF as float32 (NaN nodata)."""
    from ..io.geotiff import read_geotiff

    return read_geotiff(path)[0]


def match_products(
    dn1: np.ndarray,
    dn2: np.ndarray,
    tc1: str | os.PathLike,
    tc2: str | os.PathLike,
    stereo: Mapping[str, Any] | None,
) -> Any:
    """:func:`kaguyadem.stereo.pipeline.match_pair`, with the products named in any error it raises."""
    from .. import stereo as st

    try:
        return st.match_pair(dn1, dn2, **dict(stereo or {}))
    except KaguyaDemError as exc:
        if exc.path is not None:
            raise
        raise type(exc)(f"{exc.problem} (pair with {Path(tc2).name})", tc1) from exc


#: Fewer matched pixels than this fraction: the pair is refused (no texture, no overlap).
MIN_VALID_FRACTION = 0.05


def check_matched(valid_fraction: float, path: str | os.PathLike) -> None:
    """Refuse a match with too few valid pixels (one message for every stage)."""
    from ..errors import PairError

    if valid_fraction < MIN_VALID_FRACTION:
        raise PairError(
            f"only {100 * valid_fraction:.1f}% of pixels matched: texture-less or "
            "all-shadow scene, or the images do not overlap",
            path,
        )


def read_compressed_pair(
    tc1: str, tc2: str, table_file: str | None, stage: str
) -> tuple[np.ndarray, Any, np.ndarray, Any]:
    """TC1's DN and label, TC2's DN and label of a compressed pair (``table_file``: the
    table registry to use); refused, naming ``tc1``, when the products are no pair or TC1 is
    uncompressed (``stage`` names who needs it in that message)."""
    from ..compression import jpeg
    from ..io import pds
    from ..io.pairs import check_pair_labels

    jpeg.set_registry_file(table_file)
    dn1, l1 = read_compressed_product(tc1, stage)
    dn2, l2 = pds.read_image(tc2)
    check_pair_labels(tc1, tc2, l1, l2)
    return dn1, l1, dn2, l2


def read_compressed_product(path: str, stage: str) -> tuple[np.ndarray, Any]:
    """A compressed product's DN and label; refused, naming it, when it is uncompressed or
    was already dequantized by kaguyadem (its ``KAGUYADEM_PROCESSING`` note)."""
    from ..errors import ImageError
    from ..io import pds
    from ..io.rewrite import NOTE_KEYWORD, is_rewritten

    dn, label = pds.read_image(path)
    if not label.compressed:
        raise ImageError(
            f"{stage} needs a compressed product (Q_TABLE_ID is N/A): nothing to correct", path
        )
    if is_rewritten(label):
        raise ImageError(
            f"already processed by kaguyadem ({NOTE_KEYWORD}: {label.extra[NOTE_KEYWORD]}); "
            "give the compressed original",
            path,
        )
    return dn, label


def write_dequantized(
    paths: tuple[str, str],
    compressed: tuple[np.ndarray, np.ndarray],
    table_q: np.ndarray,
    images: tuple[np.ndarray, np.ndarray] | None,
    prior: Any,
    calibration: Any,
    stereo: Any,
    out_dir: str,
    float32: bool,
) -> list[str]:
    """Both products dequantized into ``out_dir`` (each image's conditional mean: the
    correction's own when its rematch made them, else computed here); the written labels."""
    from ..dequant.pipeline import dequantized_images

    if images is None:
        tc1, tc2, _ = dequantized_images(
            *compressed,
            table_q,
            prior=prior,
            stereo=stereo,
            calibration=calibration,
        )
        images = (tc1, tc2)  # type: ignore[assignment]
    return [
        str(rewrite_dequantized(path, image, float32, out_dir, "conditional mean"))
        for path, image in zip(paths, images, strict=True)
    ]


def rewrite_dequantized(
    path: str, image: np.ndarray, float32: bool, out_dir: str, how: str
) -> Path:
    """``image`` written into ``out_dir`` as the product ``path`` dequantized (``how``: the note's
    words), its label's text kept (:func:`kaguyadem.io.rewrite.rewrite_product`)."""
    from .. import __version__
    from ..io.pds import read_label
    from ..io.rewrite import rewrite_product

    label = read_label(path)
    note = (
        f"dequantized by kaguyadem {__version__} ({how}, table {label.q_table_id}); "
        f"{'32-bit reals' if float32 else 'rounded to 16-bit integers'}"
    )
    return rewrite_product(path, out_dir, image, note=note, float32=float32)


def apply_table(
    label: Any,
    dn1: np.ndarray,
    dn2: np.ndarray | None,
    estimate: bool,
    chain: str = "paper",
    label2: Any = None,
) -> tuple[np.ndarray, dict[str, Any], list[tuple[Any, dict[str, Any]] | None] | None]:
    """The pair's 8x8 table: the registered one of its ``Q_TABLE_ID``, else estimated; on the
    onboard chain from the raw counts recovered from each image (without the table, so the
    top row's confidence is capped: :func:`kaguyadem.compression.estimate.cap_column_row`).

    Third: the ``(calibration, info)`` of each image that those counts came from
    (:func:`kaguyadem.dequant.counts.product_calibration` without a table or calibration
    folder; None for an absent image), for the caller to use instead of making them again;
    None when none were made."""
    import logging

    from ..compression import jpeg
    from ..compression.estimate import resolve_table

    images, kw = (dn1, dn2), {}
    made: list[tuple[Any, dict[str, Any]] | None] | None = None
    if chain == "onboard" and label.q_table_id not in jpeg.registry():
        from ..dequant.counts import product_calibration

        made = [
            None if dn is None else product_calibration(dn, lbl, None, chain=chain)
            for dn, lbl in ((dn1, label), (dn2, label2))
        ]
        counts = [
            dn if m is None or m[0] is None else m[0].to_counts(dn)
            for dn, m in zip((dn1, dn2), made, strict=True)
        ]
        if all(c is not None for c in counts[: 1 if dn2 is None else 2]):
            images, kw = (counts[0], counts[1]), {"max_dn": 1023.0, "column_row_unresolved": True}
    table, info = resolve_table(label, images[0], images[1], allow_estimate=estimate, **kw)
    if isinstance(table, str):
        return jpeg.table(table), info, made
    logging.getLogger(__name__).warning("%s: %s", label.path, info.get("message", "estimated"))
    return (
        np.asarray(table, np.float64),
        {k: v for k, v in info.items() if isinstance(v, (str, int, float, bool, list, dict))},
        made,
    )
