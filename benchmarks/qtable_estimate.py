"""Coverage and correctness of kaguyadem.compression.estimate on synthetic compressed scenes.

Run as ``.venv/bin/python benchmarks/qtable_estimate.py [--size 768] [--dn 200 1500]
[--products 4] [--tables all]``. For every mean DN, ``--products`` synthetic scenes
(``synth.make_pair(seed).tc1_dn``, seeds 1..N) are compressed with each table; the first is
estimated alone, all N combined (:func:`combine_estimates`). Per table and DN it prints the
entries reported with confidence >= 0.9 among the first 15 zig-zag positions and among all
64, and how many of those are wrong (must be 0), single and combined, then the seconds per
estimate. BLAS is pinned to one thread before numpy is imported.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from kaguyadem.compression import jpeg  # noqa: E402
from kaguyadem.compression.estimate import ZIGZAG, combine_estimates, estimate_table  # noqa: E402
from kaguyadem.scene import synth  # noqa: E402


def _counts(est, truth: np.ndarray) -> tuple[int, int, int]:
    """(confident among first 15 zig-zag, confident of 64, confident but wrong)."""
    ok = est.identified().ravel()
    wrong = ok & (est.table.ravel() != truth.ravel())
    return int(ok[ZIGZAG[:15]].sum()), int(ok.sum()), int(wrong.sum())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--size", type=int, default=768)
    parser.add_argument("--dn", type=float, nargs="+", default=[200.0, 1500.0])
    parser.add_argument("--products", type=int, default=4)
    parser.add_argument("--tables", nargs="+", default=["all"])
    args = parser.parse_args()
    names = jpeg.table_names() if args.tables == ["all"] else args.tables
    print(
        f"{'table':16s} {'DN':>5s} | single: zz15 all64 wrong | "
        f"{args.products} combined: zz15 all64 wrong | s/estimate"
    )
    totals: dict[float, list[tuple[int, int, int, int, int, int]]] = {d: [] for d in args.dn}
    for dn in args.dn:
        scenes = [
            synth.make_pair(seed, (args.size, args.size), target_mean_dn=dn).tc1_dn
            for seed in range(1, args.products + 1)
        ]
        for name in names:
            truth = jpeg.table(name).astype(np.float64)
            t0 = time.perf_counter()
            ests = [estimate_table(jpeg.compress(s, name)) for s in scenes]
            per = (time.perf_counter() - t0) / len(scenes)
            single, comb = _counts(ests[0], truth), _counts(combine_estimates(ests), truth)
            totals[dn].append(single + comb)
            print(
                f"{name:16s} {dn:5.0f} | {single[0]:11d} {single[1]:5d} {single[2]:5d} | "
                f"{comb[0]:15d} {comb[1]:5d} {comb[2]:5d} | {per:5.1f}",
                flush=True,
            )
    for dn, rows in totals.items():
        a = np.array(rows)
        print(
            f"DN {dn:.0f}: single zz15 min {a[:, 0].min()} mean {a[:, 0].mean():.1f}, "
            f"all64 mean {a[:, 1].mean():.1f}, wrong {a[:, 2].sum()}; combined zz15 min "
            f"{a[:, 3].min()} mean {a[:, 3].mean():.1f}, all64 mean {a[:, 4].mean():.1f}, "
            f"wrong {a[:, 5].sum()}"
        )


if __name__ == "__main__":
    main()
