"""A folder of compressed TC products as a mapper has them (for the apply_all tests).

Three synthetic stereo pairs compressed onboard-style: two with ``SF008S_A`` and one with a
table the registry does not hold (``DRV_S050``'s values under the name ``XQ_UNREG``, so that
``apply`` must estimate it), one product whose label is garbled, and an uncompressed one.
"""

from __future__ import annotations

import re
import shutil
from pathlib import Path

SHAPE = (160, 160)
PAIRS = (("p1", 11, "SF008S_A", -30.0), ("p2", 12, "SF008S_A", 5.0), ("p3", 13, "DRV_S050", 40.0))
UNREGISTERED = "XQ_UNREG"


def make_archive(root: Path) -> Path:
    """Write the folder under ``root``; returns it."""
    from kaguyadem.scene import products, synth
    from kaguyadem.stages.compress import compress_product

    folder = root / "archive"
    work = root / "uncompressed"
    for name, seed, table, lat in PAIRS:
        pair = synth.make_pair(
            seed, SHAPE, d0_px=4.5, target_mean_dn=300.0, incidence_deg=55.0, latitude=lat
        )
        paths = products.write_pair(pair, work / name)
        for key in ("tc1_lbl", "tc2_lbl"):
            src = Path(paths[key])
            out = folder / name / src.name
            compress_product(src, table, out)
            if table == "DRV_S050":
                text = out.read_text()
                out.write_text(re.sub(r'(Q_TABLE_ID\s*=\s*)"?DRV_S050"?', rf'\1"{UNREGISTERED}"', text))
    broken = folder / "broken" / "TC1_BROKEN.lbl"
    broken.parent.mkdir(parents=True)
    broken.write_text('PDS_VERSION_ID = "PDS3"\nOBJECT = IMAGE\n  LINES = \nEND\n')
    plain = Path(products.write_pair(synth.make_pair(14, SHAPE), work / "plain")["tc1_lbl"])
    for f in plain.parent.glob(plain.stem + ".*"):
        shutil.copy(f, folder / "broken" / f.name)
    return folder
