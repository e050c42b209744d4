"""Which dequantized images to write as products: each image's conditional mean, or the pair
dequantized against each other (the cross view), in 32-bit reals or rounded to 16 bits.

On rendered dark pairs (``make_pair``, DN 200, 256 x 256) compressed with fine to coarse
tables, prints per seed and table: the RMS DN error of TC1 against the uncompressed image and
the SD of the disparity error against the uncompressed pair's (kaguyadem's matcher) for the
compressed pair, the conditional means and the cross view, each as float and rounded to
integers. ``kaguyadem dequantize`` writes the conditional means unless ``--cross-view``
(``docs/apply.md`` says why). Run: ``.venv/bin/python benchmarks/dequantize_products.py``
(about 1 min on 2 cores).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from kaguyadem import stereo  # noqa: E402
from kaguyadem.compression import jpeg  # noqa: E402
from kaguyadem.dequant.pipeline import dequantized_images  # noqa: E402
from kaguyadem.scene import synth  # noqa: E402

COLUMNS = ("seed", "table", "image", "rms_dn", "rms_dn_int", "err_sd_px", "err_sd_px_int")


def _err(a: np.ndarray, b: np.ndarray, d_u: np.ndarray) -> float:
    return float(np.nanstd(stereo.match_pair(a, b).disparity_px - d_u))


def _rms(a: np.ndarray, u: np.ndarray) -> float:
    return float(np.sqrt(np.nanmean((a - u) ** 2)))


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, nargs="+", default=[3, 4])
    parser.add_argument("--tables", nargs="+", default=["SF008S_A", "DRV_S050", "DRV_S100"])
    args = parser.parse_args(argv)
    print("| " + " | ".join(COLUMNS) + " |\n|" + "---|" * len(COLUMNS), flush=True)
    for seed in args.seeds:
        pair = synth.make_pair(
            seed, (256, 256), d0_px=5.5, target_mean_dn=200.0, incidence_deg=60.0, latitude=-10.0
        )
        u1, u2 = pair.tc1_dn, pair.tc2_dn
        d_u = stereo.match_pair(u1, u2).disparity_px
        for table in args.tables:
            q = jpeg.table(table)
            c1, c2 = jpeg.compress(u1, q), jpeg.compress(u2, q)
            m1, m2, _ = dequantized_images(c1, c2, q, prior=None)
            x1, x2, _ = dequantized_images(c1, c2, q, prior=None, cross_view={})
            for name, (a, b) in {
                "compressed": (c1, c2),
                "conditional mean": (m1, m2),
                "cross view": (x1, x2),
            }.items():

                ai, bi = np.round(a), np.round(b)
                cells = [_rms(a, u1), _rms(ai, u1), _err(a, b, d_u), _err(ai, bi, d_u)]
                print(
                    f"| {seed} | {table} | {name} | " + " | ".join(f"{c:.4f}" for c in cells) + " |",
                    flush=True,
                )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
