"""A compressed product's raw counts for ``dequant``: which chain, and its calibration.

``compression.chain: onboard`` (the default): TC's coder ran on raw 10-bit counts and the
ground calibrated afterwards, so a compressed L2B0 image is dequantized in its counts
(:mod:`kaguyadem.compression.calibration`). Its calibration comes from the files its label
names when a folder of them is given (``calibration_dir``), else from the image itself
(:func:`kaguyadem.compression.recover.estimate_calibration`, with the product's table).
``paper``: the table was applied to the DN (Iwashita et al.'s simplification); no calibration.

:func:`product_calibration` serves one image; :func:`pair_count_calibrations` a pair.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError

#: The compression chains (``compression.chain``).
CHAINS: tuple[str, ...] = ("onboard", "paper")


def check_chain(chain: str) -> str:
    """``chain`` if it is one of :data:`CHAINS` (ConfigError otherwise)."""
    if chain not in CHAINS:
        raise ConfigError(f"compression.chain must be one of {', '.join(CHAINS)}, got {chain!r}")
    return chain


def product_calibration(
    dn: np.ndarray,
    label: Any,
    table_q: np.ndarray | None,
    *,
    chain: str = "onboard",
    calibration_dir: str | os.PathLike | None = None,
    phase_yx: Sequence[int] = (0, 0),
    made: tuple[Any, dict[str, Any]] | None = None,
) -> tuple[Any, dict[str, Any]]:
    """The calibration one compressed (or uncompressed: ``table_q`` None) image is mapped
    through, and what was done (``chain``, ``calibration``: files / estimated / none, the
    estimate's report). ``(None, info)`` on the paper chain, and on the onboard chain where
    the label lacks the exposure or ``RAD_CNV_COEF`` (then ``info["chain"]`` says
    ``"paper (label lacks the radiometry)"``).

    ``made``: this image's result of a call on this chain without a table, a calibration
    folder or a phase (:func:`kaguyadem.stages._io.apply_table` makes one to estimate an
    unregistered table): returned as it is when this call asks the same, not made again."""
    from ..compression.calibration import read_calibration_files
    from ..compression.recover import estimate_calibration
    from ..io.radiometry import radiometry_of

    check_chain(chain)
    no_folder = calibration_dir is None or not Path(calibration_dir).is_dir()
    if made is not None and table_q is None and no_folder and tuple(phase_yx) == (0, 0):
        return made
    if chain == "paper":
        return None, {"chain": "paper", "calibration": "none"}
    rad = radiometry_of(label)
    if not rad.known:
        return None, {"chain": "paper (label lacks the radiometry)", "calibration": "none"}
    info: dict[str, Any] = {
        "chain": "onboard",
        "exposure_mode": rad.exposure_mode,
        "dn_per_count": round(rad.dn_per_count, 6),
    }
    if calibration_dir is not None and Path(calibration_dir).is_dir():
        cal = read_calibration_files(
            calibration_dir,
            rad.files,
            dn_per_count=rad.dn_per_count,
            first_pixel=int(getattr(label, "first_pixel_number", None) or 1),
            width=int(np.asarray(dn).shape[1]),
        )
        info.update(calibration="files", **cal.summary())
        return cal, info
    cal, report = estimate_calibration(dn, rad.dn_per_count, table=table_q, phase_yx=phase_yx)
    info.update(calibration="estimated", estimate=report)
    return cal, info


def pair_count_calibrations(
    tc1_dn: np.ndarray,
    tc2_dn: np.ndarray,
    labels: tuple[Any, Any],
    table_q: np.ndarray | None,
    *,
    chain: str = "onboard",
    calibration_dir: str | os.PathLike | None = None,
    phases: tuple[Sequence[int], Sequence[int]] = ((0, 0), (0, 0)),
    made: Sequence[tuple[Any, dict[str, Any]] | None] | None = None,
) -> tuple[tuple[Any, Any] | None, dict[str, Any]]:
    """Both images' calibrations (None when either image stays on DN) and the info of each;
    the two are made at once, on two threads (each image's own: the same as one by one).
    ``made``: both images' results already made (:func:`product_calibration`'s ``made``)."""
    from concurrent.futures import ThreadPoolExecutor

    def one(i: int) -> tuple[Any, dict[str, Any]]:
        dn = (tc1_dn, tc2_dn)[i]
        return product_calibration(
            dn,
            labels[i],
            table_q,
            chain=chain,
            calibration_dir=calibration_dir,
            phase_yx=phases[i],
            made=None if made is None else made[i],
        )

    with ThreadPoolExecutor(max_workers=2) as pool:
        (c1, i1), (c2, i2) = pool.map(one, (0, 1))
    info = {"tc1": i1, "tc2": i2}
    if c1 is None or c2 is None:
        return None, info
    return (c1, c2), info
