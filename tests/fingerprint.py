"""Content fingerprints of a workflow's deterministic outputs (for rerun/Slurm comparisons).

Compares what the files hold, not their bytes: ``.npz`` archives carry zip timestamps and
GeoTIFFs/PNGs carry library metadata, so arrays are hashed after loading. Timing columns
(``seconds``, ``images_per_s``, ...) and files that only record timings are left out.

    python tests/fingerprint.py results/ > fingerprints.txt
"""

from __future__ import annotations

import hashlib
import json
import sys
from pathlib import Path

import numpy as np

TIMING_KEYS = {"seconds", "images_per_s", "elapsed_s", "wall_s", "timings_s", "time_s", "stopped"}
SKIP_NAMES = {"train_log.csv", "info.json", "summary.md", "meta.json"}
SKIP_SUFFIXES = {".png", ".html", ".log", ".tsv", ".img", ".lbl", ".md"}


def _hash_array(h: hashlib._Hash, name: str, arr: np.ndarray) -> None:
    h.update(name.encode())
    h.update(str(arr.dtype).encode() + str(arr.shape).encode())
    h.update(np.ascontiguousarray(arr).tobytes())


def _strip(obj):
    if isinstance(obj, dict):
        return {k: _strip(v) for k, v in sorted(obj.items()) if k not in TIMING_KEYS}
    if isinstance(obj, list):
        return [_strip(v) for v in obj]
    if isinstance(obj, float):
        return round(obj, 9)
    return obj


def file_fingerprint(path: Path) -> str | None:
    """Hash of a file's content as kaguya-dem writes it; None for files not compared."""
    if path.name in SKIP_NAMES or path.suffix in SKIP_SUFFIXES or "checkpoints" in path.parts:
        return None
    h = hashlib.sha256()
    suffix = path.suffix
    if suffix == ".npz":
        with np.load(path, allow_pickle=False) as data:
            for key in sorted(data.files):
                _hash_array(h, key, data[key])
    elif suffix == ".tif":
        import rasterio

        with rasterio.open(path) as ds:
            _hash_array(h, "data", ds.read())
            h.update(str(ds.transform).encode() + str(ds.crs).encode())
    elif suffix == ".safetensors":
        from safetensors.numpy import load_file

        for key, arr in sorted(load_file(str(path)).items()):
            _hash_array(h, key, arr)
    elif suffix == ".json":
        h.update(json.dumps(_strip(json.loads(path.read_text())), sort_keys=True).encode())
    elif suffix == ".csv":
        import pandas as pd

        frame = pd.read_csv(path)
        frame = frame[[c for c in frame.columns if c not in TIMING_KEYS]]
        h.update(frame.to_csv(index=False, float_format="%.9g").encode())
    else:
        h.update(path.read_bytes())
    return h.hexdigest()


def fingerprints(results_dir: str | Path) -> dict[str, str]:
    """``relative path -> hash`` of every compared file under ``results_dir``."""
    root = Path(results_dir)
    out = {}
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        digest = file_fingerprint(path)
        if digest is not None:
            out[str(path.relative_to(root))] = digest
    return out


if __name__ == "__main__":
    for rel, digest in fingerprints(sys.argv[1]).items():
        print(f"{digest}  {rel}")
