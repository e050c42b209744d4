"""Calibration table of the synthetic scenes (kaguyadem.scene.synth) against the paper's regime.

Run as ``.venv/bin/python benchmarks/synth.py [--size N] [--seed S] [--acceptance]
[--timings] [--full-size]``. For mare / highland x target mean DN {200, 600, 1500}
(incidence 45 deg, ``N x N`` pixels, default 512) it renders a pair with sensor noise,
compresses both images with table SF008S_A (:func:`kaguyadem.compression.jpeg.compress`), matches the
uncompressed (``d_u``) and compressed (``d_c``) pair with the CURRENT matcher's defaults
(:func:`kaguyadem.stereo.pipeline.match`) and prints one row:

* ``valid``: fraction of pixels where both ``d_u`` and ``d_c`` are valid;
* ``SD(dc-du)``: the compression noise of the disparity (the paper's residual);
* ``RMS(du-truth)``: the uncompressed disparity against the rendered truth (all valid);
* ``flat``: the same where ``|grad truth| < 0.02 px/px``, and ``flat %`` their share;
* ``nf flat``: noise-free pair (``noise=False``), matcher relaxed (``converge_px=1``,
  ``min_texture_snr=0``), RMS(d_u - truth) where ``|grad truth| < 0.02``;
* ``nf box``: the same against the truth averaged over the matching window (its default
  size; what a window matcher can resolve), all valid pixels;
* ``std/mean``: the TC1 scene contrast.

``--table2 [SIGMA ...]`` prints paper Table II's known-shift experiment
(:func:`kaguyadem.evaluate.shift.shift_experiment`, SF008S_A, shift 97) on a 1550-DN synthetic TC1 image
rendered with each Gaussian MTF sigma (px; default 0.5 1.0 1.5), at brightness scales 1,
0.13 and 0.05, next to the paper's 0.017 px (1552 DN) and 0.095 px (scale 0.05): the
compression error of the disparity without any sensor noise between the views.
``--dn-per-count [N ...]`` repeats it with the coder on raw counts of N DN (``0``: on DN,
the default), as ``compression.dn_per_count`` sets it.

``--acceptance`` adds issue 14's acceptance case (768 x 768, mare, 200 DN, incidence 45,
noise-free); ``--timings`` times :func:`~kaguyadem.scene.synth.make_pair` at 320^2 and 768^2
(``--full-size``: also 3208 x 4656), wall and CPU seconds (wall times on a shared machine
are noisy; the CPU time is what one free core would take).
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402

from kaguyadem import stereo
from kaguyadem.compression import jpeg
from kaguyadem.scene import synth  # noqa: E402
from kaguyadem.smoothing import nan_box  # noqa: E402

RELAXED = {"converge_px": 1.0, "min_texture_snr": 0.0}


def _rms(e: np.ndarray) -> float:
    return float(np.sqrt(np.mean(e * e))) if e.size else float("nan")


def _flat(truth: np.ndarray) -> np.ndarray:
    gy, gx = np.gradient(truth.astype(np.float64))
    return np.hypot(gy, gx) < 0.02


def noise_free_errors(
    seed: int, shape: tuple[int, int], threads: int, **scene: object
) -> tuple[float, float, float]:
    """(RMS on flat pixels, RMS against the window-averaged truth, flat share) of a noise-free pair."""
    pair = synth.make_pair(seed, shape, noise=False, **scene)
    d_u = stereo.match(pair.tc1_dn, pair.tc2_dn, {**RELAXED, "threads": threads})
    truth = pair.disparity_px
    ok = np.isfinite(d_u) & np.isfinite(truth)
    flat = ok & _flat(truth)
    box = nan_box(truth, stereo.MatchParams().window, min_valid_fraction=0.999)
    inner = ok & np.isfinite(box)
    return (
        _rms((d_u - truth)[flat]),
        _rms((d_u - box)[inner]),
        float(flat.sum() / max(ok.sum(), 1)),
    )


def calibration_row(seed: int, n: int, scene_type: str, dn: float, threads: int) -> dict:
    """One row of the table (see the module docstring)."""
    kw = {"scene_type": scene_type, "target_mean_dn": dn, "incidence_deg": 45.0}
    pair = synth.make_pair(seed, (n, n), **kw)
    p = {"threads": threads}
    d_u = stereo.match(pair.tc1_dn, pair.tc2_dn, p)
    c1 = jpeg.compress(pair.tc1_dn, "SF008S_A")
    c2 = jpeg.compress(pair.tc2_dn, "SF008S_A")
    d_c = stereo.match(c1, c2, p)
    truth = pair.disparity_px
    both = np.isfinite(d_u) & np.isfinite(d_c)
    ok_u = np.isfinite(d_u) & np.isfinite(truth)
    flat = ok_u & _flat(truth)
    nf_flat, nf_box, _ = noise_free_errors(seed, (n, n), threads, **kw)
    return {
        "scene": scene_type,
        "DN": dn,
        "mean DN": float(pair.tc1_dn.mean()),
        "std/mean": float(pair.tc1_dn.std() / pair.tc1_dn.mean()),
        "valid": float(both.mean()),
        "SD(dc-du)": float(np.std((d_c - d_u)[both])) if both.any() else float("nan"),
        "RMS(du-truth)": _rms((d_u - truth)[ok_u]),
        "flat": _rms((d_u - truth)[flat]),
        "flat %": 100.0 * float(flat.sum() / max(ok_u.sum(), 1)),
        "nf flat": nf_flat,
        "nf box": nf_box,
    }


def table2(
    sigmas: list[float], seed: int, size: int, threads: int, dn_per_counts: list[float]
) -> None:
    """Known-shift compression error (px) of 1550-DN scenes per MTF sigma, as paper Table II."""
    from kaguyadem.evaluate import shift

    scales = (1.0, 0.13, 0.05)
    print(f"known-shift experiment (SF008S_A, shift 97), {size}^2, seed {seed}")
    print(
        "| MTF sigma (px) | DN per count | scene | std/mean | "
        + " | ".join(f"comp_std at x{s:g}" for s in scales)
        + " |"
    )
    print("|" + "---|" * (4 + len(scales)))
    print("| paper (real TC image) | - | - | 0.19 | 0.017 (1552 DN) | - | 0.095 |")
    for sigma, dpc, scene_type in itertools.product(sigmas, dn_per_counts, ("mare", "highland")):
        pair = synth.make_pair(
            seed,
            (size, size),
            scene_type=scene_type,
            target_mean_dn=1550.0,
            incidence_deg=45.0,
            psf_sigma_px=sigma,
        )
        img = pair.tc1_dn
        df = shift.shift_experiment(
            img,
            scales=scales,
            progress=False,
            stereo={"threads": threads},
            dn_per_count=dpc or None,
        )
        cells = [f"{r.comp_std:.4f} ({r.mean_dn:.0f} DN)" for r in df.itertuples()]
        print(
            f"| {sigma:g} | {dpc or 'on DN'} | {scene_type} | {img.std() / img.mean():.3f} | "
            + " | ".join(cells)
            + " |",
            flush=True,
        )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, default=512)
    parser.add_argument("--seed", type=int, default=1)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--acceptance", action="store_true")
    parser.add_argument("--timings", action="store_true")
    parser.add_argument("--full-size", action="store_true")
    parser.add_argument("--table2", nargs="*", type=float, default=None, metavar="SIGMA")
    parser.add_argument("--dn-per-count", nargs="+", type=float, default=[0.0], metavar="N")
    args = parser.parse_args(argv)
    if args.table2 is not None:
        sigmas = args.table2 or [0.5, 1.0, 1.5]
        table2(sigmas, args.seed, args.size, args.threads, args.dn_per_count)
        return 0

    cols = ["scene", "DN", "mean DN", "std/mean", "valid", "SD(dc-du)", "RMS(du-truth)"]
    cols += ["flat", "flat %", "nf flat", "nf box"]
    print(f"synthetic calibration, {args.size}^2, incidence 45 deg, seed {args.seed}, SF008S_A")
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    for scene_type in ("mare", "highland"):
        for dn in (200.0, 600.0, 1500.0):
            row = calibration_row(args.seed, args.size, scene_type, dn, args.threads)
            cells = [
                f"{row[c]:.0f}"
                if c in ("DN", "mean DN")
                else f"{row[c]:.1f}"
                if c == "flat %"
                else f"{row[c]:.3f}"
                if isinstance(row[c], float)
                else str(row[c])
                for c in cols
            ]
            print("| " + " | ".join(cells) + " |", flush=True)
    if args.acceptance:
        flat_rms, box_rms, share = noise_free_errors(
            args.seed,
            (768, 768),
            args.threads,
            scene_type="mare",
            target_mean_dn=200.0,
            incidence_deg=45.0,
        )
        print(
            f"acceptance (768^2 mare 200 DN inc 45 noise-free, seed {args.seed}): "
            f"RMS(du-truth) where |grad| < 0.02 = {flat_rms:.4f} px on {100 * share:.1f} % of "
            f"valid pixels; against the window-averaged truth {box_rms:.4f} px"
        )
    if args.timings or args.full_size:
        shapes = [(320, 320), (768, 768)] + ([(3208, 4656)] if args.full_size else [])
        synth.make_pair(0, (64, 64))  # build the crater profile table once
        for shape in shapes:
            for scene_type in ("mare", "highland"):
                t0, c0 = time.perf_counter(), time.process_time()
                pair = synth.make_pair(args.seed, shape, scene_type=scene_type, d0_px=12.4)
                wall, cpu = time.perf_counter() - t0, time.process_time() - c0
                print(
                    f"make_pair {shape[0]}x{shape[1]} {scene_type}: {wall:.2f} s wall, "
                    f"{cpu:.2f} s CPU "
                    f"(oversample {pair.params['oversample']}, {pair.params['n_craters']} "
                    f"craters; steps {pair.timings_s})",
                    flush=True,
                )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
