"""What correcting an archive costs: seconds and peak memory per full-frame pair and step.

Builds one full TC frame pair (3208 samples x 4656 lines, ``benchmarks/stereo.py``'s textured
test image at DN 300 shifted by 97 lines) through the onboard chain: raw counts of a LONG
exposure, each view's ground calibration drawn as the generator draws it
(:func:`kaguyadem.scene.sensor.draw_ground_calibration`), the L2B0 DN, written as PDS3
products whose labels carry the radiometry, compressed with ``SF008S_A`` on their counts.
Then runs ``apply`` on it as ``apply_all``'s per-pair job does (corrected disparity, sigma,
DEM, hillshades, both dequantized products), each variant in a fresh process so that its
peak memory (``ru_maxrss``) is its own:

* ``default``: ``dequant``, the conditional-mean rematch, on the onboard chain with each
  image's calibration estimated from the image (the ``apply_all`` default);
* ``estimated``: the same with a ``Q_TABLE_ID`` the registry lacks (the table estimated);
* ``mc8``: with weights that name 8 Monte Carlo draw pairs and the sensor noise model
  (16 more matches), the option the run's ``dequant_gain`` weights may ask for.

Prints one Markdown row per variant: seconds of each step of ``info.json``'s ``time_s``
(read, table, match, residual, products, write) and the peak resident memory. ``--readme``
writes the table into README.md between the ``COST`` markers; ``--size H W`` a smaller frame.
Run: ``.venv/bin/python benchmarks/archive_cost.py --readme`` (about 6 min on 2 cores).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import resource
import subprocess
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SHIFT = 97
STEPS = ("read", "table", "match", "residual", "products", "write", "total")
VARIANTS = ("default", "estimated", "mc8")


def make_products(folder: Path, shape: tuple[int, int]) -> tuple[Path, Path]:
    """A full-frame compressed pair as PDS3 products (labels of a small synthetic pair with
    the frame's pixels)."""
    import importlib.util
    from dataclasses import replace

    import numpy as np

    from kaguyadem.compression.calibration import FILE_KEYS
    from kaguyadem.io import pds
    from kaguyadem.io.radiometry import radiometry_keywords, radiometry_of
    from kaguyadem.scene import products, synth
    from kaguyadem.scene.products import write_calibration_files
    from kaguyadem.scene.sensor import draw_ground_calibration
    from kaguyadem.stages.compress import compress_product

    spec = importlib.util.spec_from_file_location("bench_stereo", ROOT / "benchmarks/stereo.py")
    bench = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(bench)  # type: ignore[union-attr]
    lines, samples = shape
    image = bench.make_test_image((lines + SHIFT, samples), seed=5, mean_dn=300.0)
    small = products.write_pair(synth.make_pair(5, (64, 64)), folder / "small")
    rng = np.random.default_rng(5)
    out = []
    for key, view in (("tc1_lbl", image[:-SHIFT]), ("tc2_lbl", image[SHIFT:])):
        _, label = pds.read_image(small[key])
        # the radiometry a real label carries (LONG exposure, ~3.1 DN per count), so that
        # ``apply`` takes the default onboard chain and estimates each image's calibration
        extra, units, objects = radiometry_keywords(label.instrument_id, "LONG", 5000, True)
        label = replace(
            label,
            extra={**label.extra, **extra},
            units={**label.units, **units},
            objects={**label.objects, **objects},
        )
        k = radiometry_of(label).dn_per_count
        first = int(getattr(label, "first_pixel_number", None) or 1)
        cal, flat = draw_ground_calibration(rng, samples, first, k)
        raw = cal.delinearize(view / k * flat[None, :] + cal.dark_counts[None, :])
        raw = np.clip(np.floor(raw + 0.5), 0.0, 1023.0)
        full = folder / "full" / Path(small[key]).name
        pds.write_product(full, cal.to_dn(raw, rounded=True), label)
        write_calibration_files(
            folder / "calibration",
            {n: extra[n] for n in FILE_KEYS},
            dark_counts=cal.dark_counts,
            flat=flat,
            nonlinearity=cal.nonlinearity,
            first_pixel=first,
        )
        compressed = folder / "compressed" / full.name
        compress_product(
            full, "SF008S_A", compressed, chain="onboard", calibration_dir=folder / "calibration"
        )
        out.append(compressed)
    return out[0], out[1]


def _unregistered(src: Path, folder: Path) -> Path:
    folder.mkdir(parents=True, exist_ok=True)
    text = src.read_text()
    (folder / src.name).write_text(re.sub(r"SF008S_A", "XQ_UNREG", text))
    img = src.with_suffix(".img")
    os.link(img, folder / img.name)
    return folder / src.name


def run_variant(variant: str, tc1: Path, tc2: Path, out: Path) -> dict[str, float]:
    """One ``apply`` in this process, set up as a workflow job is (:func:`kaguyadem.runner.run`
    lets malloc reuse freed memory); the step times and the peak memory (GB)."""
    from kaguyadem.runner import reuse_freed_memory
    from kaguyadem.stages.apply import apply_stage

    reuse_freed_memory()

    weights = None
    if variant == "estimated":
        tc1 = _unregistered(tc1, out / "in")
        tc2 = _unregistered(tc2, out / "in")
    if variant == "mc8":
        weights = out / "weights.json"
        from kaguyadem.scene.sensor import DN_PER_COUNT, GAIN_E_PER_COUNT, READ_NOISE_E

        noise = {
            "dn_per_count": DN_PER_COUNT,
            "gain_e_per_count": GAIN_E_PER_COUNT,
            "read_noise_e": READ_NOISE_E,
        }
        weights.write_text(json.dumps({"gain": 1.0, "dequant": {"n_samples": 8, "noise": noise}}))
    info = apply_stage(
        tc1=str(tc1),
        tc2=str(tc2),
        method="dequant",
        dequant_gain=str(weights) if weights else None,
        disparity=str(out / "disparity_corrected.tif"),
        sigma=str(out / "sigma.tif"),
        dem=str(out / "dem.tif"),
        hillshade=str(out / "hillshade.png"),
        hillshade_tif=str(out / "hillshade.tif"),
        products_dir=str(out / "dequantized"),
        info=str(out / "info.json"),
        stereo={"threads": 2},
        progress=True,
    )
    peak_gb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024**2
    return {**info["time_s"], "peak_gb": round(peak_gb, 2)}


def markdown(rows: dict[str, dict[str, float]], shape: tuple[int, int]) -> str:
    cols = [*STEPS, "peak_gb"]
    head = "| variant | " + " | ".join(f"{c}_s" if c in STEPS else c for c in cols) + " |"
    lines = [head, "|" + "---|" * (len(cols) + 1)]
    for name, r in rows.items():
        lines.append(
            f"| {name} | " + " | ".join(f"{r.get(c, float('nan')):.1f}" for c in cols) + " |"
        )
    return f"One {shape[1]} x {shape[0]} pair (samples x lines):\n\n" + "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument(
        "--size", type=int, nargs=2, default=(4656, 3208), metavar=("LINES", "SAMPLES")
    )
    parser.add_argument("--variants", nargs="+", default=list(VARIANTS), choices=VARIANTS)
    parser.add_argument("--readme", action="store_true", help="write the table into README.md")
    parser.add_argument(
        "--one", nargs=4, metavar=("VARIANT", "TC1", "TC2", "OUT"), help=argparse.SUPPRESS
    )
    args = parser.parse_args(argv)
    if args.one:
        variant, tc1, tc2, out = args.one
        print(json.dumps(run_variant(variant, Path(tc1), Path(tc2), Path(out))))
        return 0
    shape = (int(args.size[0]), int(args.size[1]))
    rows: dict[str, dict[str, float]] = {}
    with tempfile.TemporaryDirectory() as tmp:
        tc1, tc2 = make_products(Path(tmp), shape)
        for variant in args.variants:
            out = Path(tmp) / variant
            out.mkdir()
            cmd = [sys.executable, __file__, "--one", variant, str(tc1), str(tc2), str(out)]
            done = subprocess.run(cmd, capture_output=True, text=True, check=False)
            if done.returncode != 0:
                print(done.stderr[-3000:], file=sys.stderr)
                return 1
            rows[variant] = json.loads(done.stdout.strip().splitlines()[-1])
            print(markdown({variant: rows[variant]}, shape).splitlines()[-1], flush=True)
    table = markdown(rows, shape)
    print(table)
    if args.readme:
        from sgbm_transfer import write_block

        commit = subprocess.run(
            ["git", "rev-parse", "--short", "HEAD"], cwd=ROOT, capture_output=True, text=True
        ).stdout.strip()
        where = (
            f"`benchmarks/archive_cost.py` at commit `{commit}` on {len(os.sched_getaffinity(0))} CPU cores "
            f"({platform.machine()}, no GPU)."
        )
        write_block(ROOT / "README.md", "COST", where + " " + table)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
