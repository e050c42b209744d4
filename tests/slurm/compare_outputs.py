"""Compare the deterministic outputs of two workflow runs (used by tests/slurm/run.sh).

Walks ``results/`` under both run directories and compares every file that is not excluded:
``.npz`` archives by their arrays (the zip members carry write timestamps, so their bytes
differ between runs), ``.safetensors`` by their tensors (not the header metadata), ``.json``
and ``.csv`` by their content without timing fields (keys / columns named in
``TIMING_KEYS``), GeoTIFFs by georeferencing and pixels, everything else by SHA-256.
Floating-point values count as equal within tolerances (``REL_TOL`` of an array's scale;
``SCALAR_REL_TOL`` / ``SCALAR_ABS_TOL`` for single numbers): the same config and seed give the
same computation, but a trained model's last bits sometimes differed between processes (seen
twice, epoch losses 2.5e-6 apart relative to their value; cause not found), and that reaches
everything the model feeds. Integers, masks, NaN patterns, strings and shapes must match
exactly. Excluded by default: PNG/HTML/PDF files, logs,
benchmarks, and Snakemake's own metadata. Prints one line per differing or missing file and a
final ``N passed, N failed`` line; exits 1 when anything differs.

Usage: python compare_outputs.py RUN_A RUN_B [--subdir results] [--exclude GLOB ...]
                                             [--ignore-key NAME ...]
"""

from __future__ import annotations

import argparse
import csv
import fnmatch
import hashlib
import json
import math
import re
import sys
from pathlib import Path
from typing import Any

import numpy as np

DEFAULT_EXCLUDES: tuple[str, ...] = (
    "*.png",
    "*.jpg",
    "*.html",
    "*.pdf",
    "*.log",
    "logs/*",
    "*/logs/*",
    "benchmarks/*",
    "*/benchmarks/*",
    ".snakemake*",
)

# JSON keys (at any depth) and CSV columns that hold wall-clock times or the like; keys that
# end in "_per_s" (throughputs) are ignored as well.
TIMING_KEYS: tuple[str, ...] = (
    "timings_s",
    "seconds",
    "elapsed_s",
    "wall_s",
    "time_s",
    "duration_s",
    "runtime_s",
    "images_per_s",
    "timestamp",
    "created",
    "hostname",
)


# Float arrays agree when |a - b| <= REL_TOL * (the array's largest magnitude). Scalars (JSON,
# CSV cells, numbers in text) agree within SCALAR_REL_TOL or SCALAR_ABS_TOL: statistics of a
# near-zero prediction (an R^2 of 5e-7) carry the drift relatively larger. In Markdown, where
# numbers are rounded for reading, one unit in the last printed place is also accepted. Wrong
# seeds, data or code move values far more.
REL_TOL = 1e-4
ABS_TOL = 1e-9
SCALAR_REL_TOL = 1e-3
SCALAR_ABS_TOL = 1e-6
NUMBER = re.compile(r"[-+]?(?:\d+\.\d*|\.\d+|\d+)(?:[eE][-+]?\d+)?")


def arrays_close(a: np.ndarray, b: np.ndarray) -> bool:
    """Equal dtype and shape; exact for non-floats; floats within ``REL_TOL``, NaN = NaN."""
    if a.dtype != b.dtype or a.shape != b.shape:
        return False
    if a.dtype.kind not in "fc":
        return bool(np.array_equal(a, b))
    finite_a, finite_b = np.isfinite(a), np.isfinite(b)
    if not np.array_equal(finite_a, finite_b):
        return False
    if not np.array_equal(a[~finite_a], b[~finite_b], equal_nan=True):
        return False
    fa, fb = a[finite_a].astype(np.float64), b[finite_b].astype(np.float64)
    if fa.size == 0:
        return True
    scale = max(float(np.max(np.abs(fa))), float(np.max(np.abs(fb))))
    return bool(np.all(np.abs(fa - fb) <= REL_TOL * scale + ABS_TOL))


def floats_close(a: float, b: float, last_place: float = 0.0) -> bool:
    """Two scalars within the scalar tolerances, or ``last_place`` apart (NaN equals NaN)."""
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    if abs(a - b) <= last_place * (1 + 1e-9):
        return True
    return math.isclose(a, b, rel_tol=SCALAR_REL_TOL, abs_tol=SCALAR_ABS_TOL)


def _last_place(token: str) -> float:
    mantissa = token.lower().split("e")[0]
    return 10.0 ** -len(mantissa.split(".")[1]) if "." in mantissa else 0.0


def numbers_close(x: str, y: str, rounded: bool = False) -> bool:
    """Two number strings within the scalar tolerances; with ``rounded`` (numbers formatted
    for reading, as in Markdown) also one unit in the last printed place."""
    try:
        a, b = float(x), float(y)
    except ValueError:
        return False
    return floats_close(a, b, max(_last_place(x), _last_place(y)) if rounded else 0.0)


def text_difference(path_a: Path, path_b: Path) -> str | None:
    """Return the first line where two text files differ beyond the tolerance for numbers."""
    lines_a = path_a.read_text(errors="replace").splitlines()
    lines_b = path_b.read_text(errors="replace").splitlines()
    if len(lines_a) != len(lines_b):
        return f"text has {len(lines_a)} vs {len(lines_b)} lines"
    for number, (la, lb) in enumerate(zip(lines_a, lines_b, strict=True), start=1):
        if la == lb:
            continue
        nums_a, nums_b = NUMBER.findall(la), NUMBER.findall(lb)
        same_words = NUMBER.sub("#", la) == NUMBER.sub("#", lb)
        if not same_words or len(nums_a) != len(nums_b):
            return f"line {number} differs"
        if not all(numbers_close(x, y, True) for x, y in zip(nums_a, nums_b, strict=True)):
            return f"line {number} differs in a number"
    return None


def is_excluded(relative_path: str, excludes: tuple[str, ...] | list[str]) -> bool:
    """Return True when ``relative_path`` (POSIX form) matches one of the glob patterns."""
    return any(fnmatch.fnmatch(relative_path, pattern) for pattern in excludes)


def list_files(root: Path, excludes: tuple[str, ...] | list[str]) -> set[str]:
    """Return the POSIX paths, relative to ``root``, of all non-excluded files below it."""
    if not root.is_dir():
        return set()
    found = set()
    for path in root.rglob("*"):
        relative = path.relative_to(root).as_posix()
        if path.is_file() and not is_excluded(relative, excludes):
            found.add(relative)
    return found


def sha256_of(path: Path) -> str:
    """Return the hex SHA-256 digest of a file's bytes."""
    digest = hashlib.sha256()
    with path.open("rb") as handle:
        for block in iter(lambda: handle.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def npz_difference(path_a: Path, path_b: Path) -> str | None:
    """Return why two ``.npz`` archives hold different arrays, or None when they are equal.

    Arrays are equal when keys, dtypes and shapes match and values do (:func:`arrays_close`).
    """
    with (
        np.load(path_a, allow_pickle=False) as archive_a,
        np.load(path_b, allow_pickle=False) as archive_b,
    ):
        keys_a, keys_b = set(archive_a.files), set(archive_b.files)
        if keys_a != keys_b:
            return f"arrays differ: {sorted(keys_a ^ keys_b)}"
        for key in sorted(keys_a):
            array_a, array_b = archive_a[key], archive_b[key]
            if array_a.dtype != array_b.dtype or array_a.shape != array_b.shape:
                return f"{key}: {array_a.dtype}{array_a.shape} vs {array_b.dtype}{array_b.shape}"
            if not arrays_close(array_a, array_b):
                return f"{key}: values differ"
    return None


def is_ignored(key: str, ignore: tuple[str, ...] | list[str]) -> bool:
    """Return True for a JSON key / CSV column that holds a timing (see ``TIMING_KEYS``)."""
    return key in ignore or key.endswith("_per_s")


def drop_keys(value: Any, ignore: tuple[str, ...] | list[str]) -> Any:
    """Return parsed JSON ``value`` without the timing keys (``is_ignored``), at any depth."""
    if isinstance(value, dict):
        return {k: drop_keys(v, ignore) for k, v in value.items() if not is_ignored(k, ignore)}
    if isinstance(value, list):
        return [drop_keys(v, ignore) for v in value]
    return value


def json_difference(a: Any, b: Any, where: str = "") -> str | None:
    """Return the path of the first value that differs between two parsed JSON documents.

    NaN equals NaN; returns None when the documents are equal.
    """
    if isinstance(a, dict) and isinstance(b, dict):
        for key in sorted(set(a) | set(b)):
            if key not in a or key not in b:
                return f"{where}/{key} present in one only"
            found = json_difference(a[key], b[key], f"{where}/{key}")
            if found:
                return found
        return None
    if isinstance(a, list) and isinstance(b, list) and len(a) == len(b):
        for index, (item_a, item_b) in enumerate(zip(a, b, strict=True)):
            found = json_difference(item_a, item_b, f"{where}[{index}]")
            if found:
                return found
        return None
    if isinstance(a, float) and isinstance(b, float) and floats_close(a, b):
        return None  # also both NaN (json writes NaN for e.g. a missing validation loss)
    return None if a == b else f"{where or '/'}: {a!r} vs {b!r}"[:200]


def csv_rows(path: Path, ignore: tuple[str, ...] | list[str]) -> list[list[str]]:
    """Return a CSV file's rows (header first) without the columns named in ``ignore``."""
    with path.open(newline="") as handle:
        rows = list(csv.reader(handle))
    if not rows:
        return rows
    keep = [i for i, name in enumerate(rows[0]) if not is_ignored(name, ignore)]
    return [[row[i] if i < len(row) else "" for i in keep] for row in rows]


def safetensors_difference(path_a: Path, path_b: Path) -> str | None:
    """Return why two ``.safetensors`` files hold different tensors, or None when equal."""
    from safetensors.numpy import load_file

    tensors_a, tensors_b = load_file(str(path_a)), load_file(str(path_b))
    if set(tensors_a) != set(tensors_b):
        return f"tensors differ: {sorted(set(tensors_a) ^ set(tensors_b))}"
    for key in sorted(tensors_a):
        a, b = tensors_a[key], tensors_b[key]
        if not arrays_close(a, b):
            return f"{key}: values differ"
    return None


def geotiff_difference(path_a: Path, path_b: Path) -> str | None:
    """Return why two GeoTIFFs differ (georeferencing exactly, pixels by :func:`arrays_close`)."""
    import rasterio

    with rasterio.open(path_a) as a, rasterio.open(path_b) as b:
        for what in ("count", "dtypes", "shape", "crs", "transform", "nodata"):
            x, y = getattr(a, what), getattr(b, what)
            both_nan = (
                isinstance(x, float) and isinstance(y, float) and math.isnan(x) and math.isnan(y)
            )
            if x != y and not both_nan:
                return f"{what}: {getattr(a, what)} vs {getattr(b, what)}"[:200]
        if not arrays_close(a.read(), b.read()):
            return "pixel values differ"
    return None


def _cells_equal(x: str, y: str) -> bool:
    return x == y or numbers_close(x, y)


def file_difference(
    path_a: Path, path_b: Path, ignore_keys: tuple[str, ...] | list[str] = TIMING_KEYS
) -> str | None:
    """Return why two output files differ, or None when their content is the same."""
    if sha256_of(path_a) == sha256_of(path_b):
        return None
    suffix = path_a.suffix.lower()
    if suffix == ".npz":
        return npz_difference(path_a, path_b)
    if suffix == ".safetensors":
        return safetensors_difference(path_a, path_b)
    if suffix in (".tif", ".tiff"):
        return geotiff_difference(path_a, path_b)
    if suffix == ".json":
        a = drop_keys(json.loads(path_a.read_text()), ignore_keys)
        b = drop_keys(json.loads(path_b.read_text()), ignore_keys)
        found = json_difference(a, b)
        return None if found is None else f"JSON {found}"
    if suffix == ".csv":
        rows_a, rows_b = csv_rows(path_a, ignore_keys), csv_rows(path_b, ignore_keys)
        if rows_a == rows_b:
            return None
        if len(rows_a) != len(rows_b):
            return f"CSV has {len(rows_a)} vs {len(rows_b)} rows"
        header = rows_a[0] if rows_a else []
        for number, (row_a, row_b) in enumerate(zip(rows_a, rows_b, strict=True), start=1):
            if len(row_a) != len(row_b):
                return f"CSV row {number} has {len(row_a)} vs {len(row_b)} cells"
            for column, (x, y) in enumerate(zip(row_a, row_b, strict=True)):
                if not _cells_equal(x, y):
                    name = header[column] if column < len(header) else column
                    return f"CSV row {number} differs in column {name}"
        return None
    if suffix == ".md":
        return text_difference(path_a, path_b)
    return "bytes differ"


def compare_trees(
    root_a: Path,
    root_b: Path,
    excludes: tuple[str, ...] | list[str] = DEFAULT_EXCLUDES,
    ignore_keys: tuple[str, ...] | list[str] = TIMING_KEYS,
) -> tuple[list[str], list[str]]:
    """Compare two output trees; return (equal relative paths, lines describing problems)."""
    files_a, files_b = list_files(root_a, excludes), list_files(root_b, excludes)
    problems = [f"only in {root_a}: {p}" for p in sorted(files_a - files_b)]
    problems += [f"only in {root_b}: {p}" for p in sorted(files_b - files_a)]
    equal = []
    for relative in sorted(files_a & files_b):
        why = file_difference(root_a / relative, root_b / relative, ignore_keys)
        if why is None:
            equal.append(relative)
        else:
            problems.append(f"differs: {relative} ({why})")
    return equal, problems


def main(argv: list[str] | None = None) -> int:
    """Command-line entry point; see the module docstring."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_a", type=Path)
    parser.add_argument("run_b", type=Path)
    parser.add_argument("--subdir", default="results")
    parser.add_argument("--exclude", action="append", default=[], metavar="GLOB")
    parser.add_argument("--ignore-key", action="append", default=[], metavar="NAME")
    args = parser.parse_args(argv)
    excludes = list(DEFAULT_EXCLUDES) + args.exclude
    ignore_keys = list(TIMING_KEYS) + args.ignore_key
    root_a, root_b = args.run_a / args.subdir, args.run_b / args.subdir
    equal, problems = compare_trees(root_a, root_b, excludes, ignore_keys)
    for line in problems:
        print(f"  {line}")
    if not equal and not problems:
        problems.append("no outputs to compare")
        print(f"  no outputs found under {root_a} or {root_b}")
    print(f"compare: {len(equal)} passed, {len(problems)} failed")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
