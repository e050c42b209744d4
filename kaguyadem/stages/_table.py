"""The quantization table ``apply`` and ``dequantize`` use: registered, or estimated (on the
onboard chain from each image's recovered raw counts)."""

from __future__ import annotations

from typing import Any

import numpy as np


def apply_table(
    label: Any,
    dn1: np.ndarray,
    dn2: np.ndarray | None,
    estimate: bool,
    chain: str = "paper",
    label2: Any = None,
) -> tuple[np.ndarray, dict[str, Any]]:
    """The pair's 8x8 table: the registered one of its ``Q_TABLE_ID``, else estimated; on the
    onboard chain from the raw counts recovered from each image (without the table, so the
    top row's confidence is capped: :func:`kaguyadem.compression.estimate.cap_column_row`)."""
    import logging

    from ..compression import jpeg
    from ..compression.estimate import resolve_table

    images, kw = (dn1, dn2), {}
    if chain == "onboard" and label.q_table_id not in jpeg.registry():
        from ..dequant.counts import product_calibration

        counts = []
        for dn, lbl in ((dn1, label), (dn2, label2)):
            cal = None if dn is None else product_calibration(dn, lbl, None, chain=chain)[0]
            counts.append(dn if cal is None else cal.to_counts(dn))
        if all(c is not None for c in counts[: 1 if dn2 is None else 2]):
            images, kw = (counts[0], counts[1]), {"max_dn": 1023.0, "column_row_unresolved": True}
    table, info = resolve_table(label, images[0], images[1], allow_estimate=estimate, **kw)
    if isinstance(table, str):
        return jpeg.table(table), info
    logging.getLogger(__name__).warning("%s: %s", label.path, info.get("message", "estimated"))
    return np.asarray(table, np.float64), {
        k: v for k, v in info.items() if isinstance(v, (str, int, float, bool, list, dict))
    }
