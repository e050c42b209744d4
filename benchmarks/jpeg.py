"""Benchmark kaguyadem.compression.jpeg.compress on one core.

Run as ``.venv/bin/python benchmarks/jpeg.py [--repeat N] [--islow]``. Prints a table of image
size, best-of-N seconds and Mpix/s for the default float DCT (and, with ``--islow``, the
bit-exact libjpeg ISLOW emulation). BLAS is pinned to one thread before numpy is imported.
"""

from __future__ import annotations

import os

for _var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
    os.environ[_var] = "1"

import argparse  # noqa: E402
import time  # noqa: E402

import numpy as np  # noqa: E402

from kaguyadem.compression.jpeg import compress  # noqa: E402

SIZES = [(512, 512), (1024, 1024), (2048, 2048), (3208, 4656)]


def _scene(shape: tuple[int, int], seed: int = 0, nan_fraction: float = 0.0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    dn = rng.normal(450.0, 120.0, shape).clip(0, 1023).round().astype(np.float32)
    if nan_fraction:
        dn[rng.random(shape) < nan_fraction] = np.nan
    return dn


def _best_time(fn, repeat: int) -> float:
    best = float("inf")
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        best = min(best, time.perf_counter() - t0)
    return best


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=3, help="best of N runs (default 3)")
    parser.add_argument("--islow", action="store_true", help="also time dct='islow'")
    args = parser.parse_args()

    cases = [("float", 0.0), ("float+NaN", 0.01)]
    if args.islow:
        cases.append(("islow", 0.0))
    print(f"{'mode':<10} {'size':>11} {'seconds':>9} {'Mpix/s':>8}")
    for mode, nan_fraction in cases:
        for shape in SIZES:
            dn = _scene(shape, nan_fraction=nan_fraction)
            dct = "islow" if mode == "islow" else "float"
            seconds = _best_time(
                lambda dn=dn, dct=dct: compress(dn, "SF008S_A", dct=dct), args.repeat
            )
            mpix = shape[0] * shape[1] / 1e6
            size = f"{shape[0]}x{shape[1]}"
            print(f"{mode:<10} {size:>11} {seconds:>9.3f} {mpix / seconds:>8.1f}")


if __name__ == "__main__":
    main()
