"""Does a dequantized image help another matcher? OpenCV SGBM against kaguyadem's matcher.

Planetary mappers match TC pairs with the matchers of ISIS and the Ames Stereo Pipeline, not
with kaguyadem's; ``kaguyadem dequantize`` gives them dequantized products. This benchmark
asks how much of the dequantization's gain survives into another matcher (OpenCV's 5-path
StereoSGBM on 8-bit images, standing in for them; the settings of ``benchmarks/stereo.py``)
and through the products' 16-bit rounding. For each case and matcher it prints the SD of the
disparity error of the compressed pair, of the dequantized pair in 32-bit reals and rounded to
16-bit integers (each image's conditional mean, :func:`kaguyadem.dequant.pipeline.
dequantized_images`, as ``kaguyadem dequantize`` writes it), on the pixels valid in all three
and within :data:`GROSS_PX` of the reference in all three (``gross``: the share of valid
pixels that are not), and the cut of each against the compressed pair.

Cases:

* ``--results DIR``: the dark test pairs of a finished run (``make demo``) and each of its
  tables: the error is against the same matcher's disparity of the uncompressed pair;
* the known-shift images (paper Table II, ``left = I[:-97]``, ``right = I[97:]``, true
  disparity +97): ``benchmarks/stereo.py``'s textured test image, dark (DN 200) and bright
  (DN 1500), and any ``--images`` (PNG, TIFF, ISIS cube, PDS), each scaled to the two
  brightnesses, compressed with ``SF008S_A``; the error is against the truth.

``--readme`` writes the table between the ``SGBM`` markers of docs/apply.md (with the commit
and the machine); README links to it. Run: ``.venv/bin/python benchmarks/sgbm_transfer.py --results results
--readme`` (about 2 min on 2 cores for the demo).
"""

from __future__ import annotations

import argparse
import functools
import importlib.util
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from kaguyadem import stereo  # noqa: E402
from kaguyadem.compression import jpeg  # noqa: E402
from kaguyadem.dequant.pipeline import dequantized_images  # noqa: E402
from kaguyadem.io import pds  # noqa: E402

SHIFT = 97
TABLE = "SF008S_A"
SCALES_DN = (200.0, 1500.0)


@functools.cache
def _bench_stereo():
    spec = importlib.util.spec_from_file_location("bench_stereo", ROOT / "benchmarks/stereo.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)  # type: ignore[union-attr]
    return module


def _matchers(offset: int):
    bench = _bench_stereo()

    def ours(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return stereo.match_pair(a, b, {"threads": 2}).disparity_px

    def sgbm(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return bench.opencv_match(a, b, offset, "sgbm")

    return {"kaguyadem": ours, "SGBM": sgbm}


def _variants(c1: np.ndarray, c2: np.ndarray, q: np.ndarray) -> dict[str, tuple]:
    d1, d2, _ = dequantized_images(c1, c2, q, prior=None)
    return {
        "compressed": (c1, c2),
        "dequantized float": (d1, d2),
        "dequantized 16-bit": (np.round(d1), np.round(d2)),
    }


#: An error above this (px) is a gross mismatch: counted, left out of the SDs.
GROSS_PX = 1.0


def _row(case: str, matcher: str, errors: dict[str, np.ndarray]) -> dict[str, object]:
    finite = np.logical_and.reduce([np.isfinite(e) for e in errors.values()])
    fine = np.logical_and.reduce([np.abs(np.nan_to_num(e, nan=9e9)) < GROSS_PX for e in errors.values()])
    ok = finite & fine
    sd = {k: float(np.std(e[ok])) for k, e in errors.items()}
    base = sd["compressed"]
    return {
        "case": case,
        "matcher": matcher,
        "valid": f"{100 * finite.mean():.0f}%",
        "gross": f"{100 * (finite & ~fine).sum() / max(finite.sum(), 1):.1f}%",
        "sd_compressed_px": sd["compressed"],
        "sd_dq_float_px": sd["dequantized float"],
        "sd_dq_16bit_px": sd["dequantized 16-bit"],
        "cut_float_pct": 100 * (1 - sd["dequantized float"] / base),
        "cut_16bit_pct": 100 * (1 - sd["dequantized 16-bit"] / base),
    }


def run_pairs(results: Path) -> list[dict[str, object]]:
    """The dark test pairs of a run, every table: errors against the uncompressed pair."""
    import pandas as pd

    pairs = pd.read_csv(results / "pairs.csv").set_index("pair_id")
    per_pair = pd.read_csv(results / "metrics" / "per_pair.csv")
    dark = sorted({p for p in per_pair["pair"] if float(pairs.loc[p, "mean_dn"]) < 388})
    rows = []
    for pair in dark:
        run = results.resolve().parent  # pairs.csv's paths are relative to the run's folder
        u1, _ = pds.read_image(run / pairs.loc[pair, "tc1_path"])
        u2, _ = pds.read_image(run / pairs.loc[pair, "tc2_path"])
        tables = sorted(p.name for p in (results / "compressed" / pair).iterdir())
        for table in tables:
            c1, l1 = pds.read_image(results / "compressed" / pair / table / "TC1.lbl")
            c2, _ = pds.read_image(results / "compressed" / pair / table / "TC2.lbl")
            variants = _variants(c1, c2, jpeg.table(l1.q_table_id))
            offset = int(round(float(np.nanmedian(stereo.match_pair(u1, u2).disparity_px))))
            for name, match in _matchers(offset).items():
                ref = match(u1, u2)
                errors = {k: match(a, b) - ref for k, (a, b) in variants.items()}
                rows.append(_row(f"{pair} {table} (DN {pairs.loc[pair, 'mean_dn']:.0f})", name, errors))
                print(_line(rows[-1]), flush=True)
    return rows


def _shift_images(paths: list[str]) -> dict[str, np.ndarray]:
    bench = _bench_stereo()
    images = {"test image": bench.make_test_image((1024 + SHIFT, 1024), seed=3, mean_dn=1000.0)}
    if paths:
        from kaguyadem.io.images import read_any_image

        for p in paths:
            images[Path(p).name] = np.asarray(read_any_image(p), np.float64)
    return images


def run_shift(paths: list[str]) -> list[dict[str, object]]:
    """The known-shift pairs: errors against the true +97 lines."""
    q = jpeg.table(TABLE)
    rows = []
    for name, image in _shift_images(paths).items():
        finite = np.isfinite(image)
        for mean_dn in SCALES_DN:
            scaled = np.clip(image * (mean_dn / float(np.mean(image[finite]))), 0, 1023)
            left, right = scaled[:-SHIFT], scaled[SHIFT:]
            c1, c2 = jpeg.compress(np.round(left), q), jpeg.compress(np.round(right), q)
            variants = _variants(c1, c2, q)
            for matcher, match in _matchers(SHIFT).items():
                errors = {k: match(a, b) - SHIFT for k, (a, b) in variants.items()}
                rows.append(_row(f"{name}, DN {mean_dn:.0f}, shift {SHIFT}", matcher, errors))
                print(_line(rows[-1]), flush=True)
    return rows



COLUMNS = (
    "case",
    "matcher",
    "valid",
    "gross",
    "sd_compressed_px",
    "sd_dq_float_px",
    "sd_dq_16bit_px",
    "cut_float_pct",
    "cut_16bit_pct",
)


def _cell(column: str, value: object) -> str:
    if isinstance(value, float):
        return f"{value:.1f}" if column.endswith("_pct") else f"{value:.4f}"
    return str(value)


def _line(row: dict[str, object]) -> str:
    return "| " + " | ".join(_cell(c, row[c]) for c in COLUMNS) + " |"


def markdown(rows: list[dict[str, object]]) -> str:
    head = "| " + " | ".join(COLUMNS) + " |\n|" + "---|" * len(COLUMNS)
    return head + "\n" + "\n".join(_line(r) for r in rows)


def write_block(readme: Path, block: str, body: str) -> None:
    begin, end = f"<!-- {block}:BEGIN -->", f"<!-- {block}:END -->"
    text = readme.read_text()
    if begin not in text or end not in text:
        raise SystemExit(f"{readme}: no {begin} ... {end} markers")
    a, b = text.index(begin) + len(begin), text.index(end)
    readme.write_text(text[:a] + "\n" + body.strip() + "\n" + text[b:])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", type=Path, default=None, help="a finished run's results/")
    parser.add_argument("--images", nargs="*", default=[], help="more known-shift images")
    parser.add_argument("--readme", action="store_true", help="write the table into docs/apply.md")
    args = parser.parse_args(argv)
    print(markdown([]), flush=True)
    rows = run_pairs(args.results) if args.results else []
    rows += run_shift(args.images)
    if args.readme:
        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
        ).stdout.strip()
        where = f"`benchmarks/sgbm_transfer.py` at commit `{commit}` ({platform.machine()}, CPU)."
        write_block(ROOT / "docs" / "apply.md", "SGBM", where + "\n\n" + markdown(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
