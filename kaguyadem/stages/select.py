"""Stage of ``select.smk``: pick the uncompressed stereo pairs."""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import TYPE_CHECKING, Any

from ..errors import PairError
from ..io import atomic

if TYPE_CHECKING:
    import pandas as pd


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

    from ..io.pairs import PairLimits, read_pairs, select_pairs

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
