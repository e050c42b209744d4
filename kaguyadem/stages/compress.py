"""Stage of ``compress.smk``: simulate onboard DCT compression of a pair with one table."""

from __future__ import annotations

import os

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
) -> None:
    """Compress one uncompressed product with ``table`` and write it as a compressed product.

    The label says what happened (``Q_TABLE_ID`` = the table, ``COMPRESSION_TYPE =
    DCT_DECOMPRESSED``), so it reads exactly like a real compressed product.
    """
    from dataclasses import replace

    from ..compression import jpeg
    from ..errors import ImageError
    from ..io import pds

    codes, _ = pds.read_stored(in_path)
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
            **{k: v for k, v in label.extra.items() if k not in _UNCOMPRESSED_ONLY},
            "KAGUYADEM_SIMULATED_FROM": label.product_id,
            "KAGUYADEM_TABLE_SOURCE": jpeg.table_source(table),
        },
    )
    # invalid pixels keep their own INVALID_VALUE codes (saturation, minus, defects, ...)
    pds.write_product(out_lbl, out, new_label, codes=codes)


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
    from ..compression import jpeg

    jpeg.set_registry_file(table_file)
    compress_product(tc1, table, out_tc1, dn_per_count=dn_per_count)
    compress_product(tc2, table, out_tc2, dn_per_count=dn_per_count)
