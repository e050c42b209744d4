"""Compare the deterministic outputs of two workflow runs (used by tests/slurm/run.sh).

Walks ``results/`` under both run directories and compares every file that is not excluded:
``.npz`` archives by their arrays (the zip members carry write timestamps, so their bytes
differ between runs), everything else by SHA-256. Excluded by default: PNG/HTML/PDF files,
logs, benchmarks, and Snakemake's own metadata. Prints one line per differing or missing file
and a final ``N passed, N failed`` line; exits 1 when anything differs.

Usage: python compare_outputs.py RUN_A RUN_B [--subdir results] [--exclude GLOB ...]
"""

from __future__ import annotations

import argparse
import fnmatch
import hashlib
import sys
from pathlib import Path

import numpy as np

DEFAULT_EXCLUDES: tuple[str, ...] = (
    "*.png",
    "*.html",
    "*.pdf",
    "*.log",
    "logs/*",
    "*/logs/*",
    "benchmarks/*",
    "*/benchmarks/*",
    ".snakemake*",
)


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

    Arrays are equal when keys, dtypes, shapes and values match, NaN matching NaN.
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
            nan_ok = array_a.dtype.kind in "fc"
            if not np.array_equal(array_a, array_b, equal_nan=nan_ok):
                return f"{key}: values differ"
    return None


def file_difference(path_a: Path, path_b: Path) -> str | None:
    """Return why two output files differ, or None when their content is the same."""
    if path_a.suffix == ".npz":
        return npz_difference(path_a, path_b)
    if sha256_of(path_a) != sha256_of(path_b):
        return "bytes differ"
    return None


def compare_trees(
    root_a: Path, root_b: Path, excludes: tuple[str, ...] | list[str] = DEFAULT_EXCLUDES
) -> tuple[list[str], list[str]]:
    """Compare two output trees; return (equal relative paths, lines describing problems)."""
    files_a, files_b = list_files(root_a, excludes), list_files(root_b, excludes)
    problems = [f"only in {root_a}: {p}" for p in sorted(files_a - files_b)]
    problems += [f"only in {root_b}: {p}" for p in sorted(files_b - files_a)]
    equal = []
    for relative in sorted(files_a & files_b):
        why = file_difference(root_a / relative, root_b / relative)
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
    args = parser.parse_args(argv)
    excludes = list(DEFAULT_EXCLUDES) + args.exclude
    root_a, root_b = args.run_a / args.subdir, args.run_b / args.subdir
    equal, problems = compare_trees(root_a, root_b, excludes)
    for line in problems:
        print(f"  {line}")
    if not equal and not problems:
        problems.append("no outputs to compare")
        print(f"  no outputs found under {root_a} or {root_b}")
    print(f"compare: {len(equal)} passed, {len(problems)} failed")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
