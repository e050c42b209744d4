"""Stage of ``compress.smk``: simulate onboard DCT compression of a pair with one table."""

from __future__ import annotations

import os
from pathlib import Path

#: Keywords of an uncompressed product that describe its (lack of) compression: a simulated
#: compressed product must not claim them (real compressed labels carry their own values).
_UNCOMPRESSED_ONLY = (
    "DATA_COMPRESSION_PERCENT_MAX",
    "DATA_COMPRESSION_PERCENT_MIN",
    "ENCODING_COMPRESSION_PERCENT",
)


def compress_product(
    in_path: str | os.PathLike,
    table: str,
    out_lbl: str | os.PathLike,
    *,
    dn_per_count: float | None = None,
    chain: str = "paper",
    calibration_dir: str | os.PathLike | None = None,
) -> dict:
    """Compress one uncompressed product with ``table`` and write it as a compressed product.

    The label says what happened (``Q_TABLE_ID`` = the table, ``COMPRESSION_TYPE =
    DCT_DECOMPRESSED``), so it reads exactly like a real compressed product.

    ``chain="onboard"`` (``compression.chain``): the table runs on the product's raw counts
    (:func:`kaguyadem.compression.jpeg.compress` with ``calibration``), through the
    calibration in ``calibration_dir``, else the ``calibration/`` folder beside the product
    (a synthetic product's own), else one estimated from the image
    (:func:`kaguyadem.dequant.counts.product_calibration`). ``"paper"``: the table on the DN
    (``dn_per_count``: on DN / that many DN per count). Returns what was done.
    """
    from dataclasses import replace

    from ..compression import jpeg
    from ..dequant.counts import product_calibration
    from ..errors import ImageError
    from ..io import pds

    codes, _ = pds.read_stored(in_path)
    dn, label = pds.read_image(in_path)
    if label.compressed:
        raise ImageError(f"already compressed (Q_TABLE_ID={label.q_table_id})", in_path)
    q = jpeg.table(table)  # unknown name -> TableError listing the known names
    cal_dir = calibration_dir
    own = Path(in_path).parent / "calibration"
    if cal_dir is None and own.is_dir():
        cal_dir = own
    cal, info = product_calibration(dn, label, None, chain=chain, calibration_dir=cal_dir)
    if cal is None:
        out = jpeg.compress(dn, q, dn_per_count=dn_per_count)
    else:
        out = jpeg.compress(dn, q, calibration=cal)
    notes = {"KAGUYADEM_CHAIN": info["chain"]}
    if cal is not None and info.get("calibration") == "files":
        notes["KAGUYADEM_CALIBRATION_DIR"] = str(cal_dir)
    new_label = replace(
        label,
        q_table_id=table,
        compression_type="DCT_DECOMPRESSED",
        huffman_table_id=label.huffman_table_id or "N/A",
        data_compression_percent_mean=None,
        extra={
            **{k: v for k, v in label.extra.items() if k not in _UNCOMPRESSED_ONLY},
            "KAGUYADEM_SIMULATED_FROM": label.product_id,
            "KAGUYADEM_TABLE_SOURCE": jpeg.table_source(table),
            **notes,
        },
    )
    # invalid pixels keep their own INVALID_VALUE codes (saturation, minus, defects, ...)
    pds.write_product(out_lbl, out, new_label, codes=codes)
    return info


def compress_stage(
    tc1: str,
    tc2: str,
    table: str,
    out_tc1: str,
    out_tc2: str,
    *,
    table_file: str | None = None,
    dn_per_count: float | None = None,
    chain: str = "paper",
    calibration_dir: str | None = None,
) -> dict:
    """Compress both images of a pair, independently, with ``table`` (the chain and the
    calibration as :func:`compress_product`); returns what was done per image."""
    from ..compression import jpeg

    jpeg.set_registry_file(table_file)
    kw = {"dn_per_count": dn_per_count, "chain": chain, "calibration_dir": calibration_dir}
    return {
        "TC1": compress_product(tc1, table, out_tc1, **kw),
        "TC2": compress_product(tc2, table, out_tc2, **kw),
    }
