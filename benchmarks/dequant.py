"""Benchmark the training-free ``dequant`` correction against the LPF baseline on synthetic pairs.

Run as ``.venv/bin/python benchmarks/dequant.py [--size N] [--seeds 1 2 3] [--tables ...]``.
Scenes: :func:`kaguyadem.scene.synth.make_pair` (``scene_type`` highland and mare,
``target_mean_dn`` 200 and 600, ``incidence_deg`` 45, ``N x N``), both views compressed with
:func:`kaguyadem.compression.jpeg.compress`, matched with :mod:`kaguyadem.stereo` (``converge_px=1.0``,
``min_texture_snr=0``: most pixels valid). Truth of the correction is the residual
``d_c - d_u`` (compressed minus uncompressed match). For every method the predicted residual
``r_hat`` gives ``d_corr = d_c - r_hat`` and the table prints, averaged over the seeds (pixels
valid in ``d_c``, ``d_u`` and ``d_corr``): SD(d_c - d_u) before, SD(d_corr - d_u) after, the
cut in %, and the Pearson r between ``r_hat`` and ``d_c - d_u``. Methods:

* ``lpf``: the paper's Gaussian low-pass baseline (:func:`kaguyadem.learn.models.lpf.lpf_residual`);
* ``dq laplace``: :func:`kaguyadem.dequant.rematch.dequant_disparity` with the plain per-image
  Laplacian (no training);
* ``dq laplace act4``: the same with lambda per block-activity class (4 classes);
* ``dq fitted act4``: :func:`kaguyadem.dequant.rematch.fit_prior` per table on the TRUE training
  images (``--train-seeds``, both scene types and both DN levels pooled, as the workflow would
  fit one prior per table on its training split);
* ``dq mcN``: the Monte Carlo posterior mean (``dequant_disparity(n_samples=N)``: ``N``
  antithetic pairs of Laplacian posterior draws of both images, ``2 N`` matches);
* ``dq mcN noise``: the same with the sensor noise model of the synthetic scenes
  (:func:`kaguyadem.dequant.sample.sensor_noise_var` of ``synth.DN_PER_COUNT``,
  ``GAIN_E_PER_COUNT``, ``READ_NOISE_E``) for the zero-bin draws;
* ``... gain``: an MC variant times one gain per table fitted on the training pairs
  (:func:`kaguyadem.dequant.rematch.fit_residual_weights`, training pairs = ``--train-seeds`` of
  every ``--train-scenes`` case, table by table);
* ``... + lpf``: per-table weights of an MC variant's and the ``lpf`` residuals fitted on the
  training pairs the same way;
* ``--oracle``: instead of the above, a diagnostic of which coefficients carry the residual:
  the pair rematched after replacing the compressed coefficients by the TRUE ones in one
  subset (zero levels, non-zero levels, steps ``q >= 8``, ``q < 8``), first scene and seed.
* ``dq joint (exp.)`` (``--joint``): an experiment kept here, not in the library because it
  loses: after the Laplacian step each view is pulled 25 % toward the other view warped by
  ``d_c`` and projected back into its own quantization bins (one POCS round), then rematched.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import numpy as np  # noqa: E402
from scipy import ndimage  # noqa: E402

from kaguyadem import stereo
from kaguyadem.compression import jpeg
from kaguyadem.dequant import rematch
from kaguyadem.dequant.prior import laplace_prior  # noqa: E402
from kaguyadem.dequant.sample import sensor_noise_var  # noqa: E402
from kaguyadem.learn.models.lpf import lpf_residual  # noqa: E402
from kaguyadem.scene import synth  # noqa: E402

SCENES = [("highland", 200), ("mare", 200), ("highland", 600), ("mare", 600)]


def _pair(seed: int, size: int, scene: str, dn: float) -> synth.SyntheticPair:
    return synth.make_pair(
        seed, (size, size), scene_type=scene, target_mean_dn=dn, incidence_deg=45.0
    )


# ------------------------------------------------------------------ the joint experiment
def _warp_to_tc1(img2: np.ndarray, d: np.ndarray) -> np.ndarray:
    """``img2[y - d, x]`` by cubic interpolation (NaN where ``d`` is NaN)."""
    h, w = d.shape
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)
    df = np.where(np.isfinite(d), d, np.nanmedian(d))
    out = ndimage.map_coordinates(
        np.nan_to_num(img2.astype(np.float64)), [yy - df, xx], order=3, mode="nearest"
    )
    out[~np.isfinite(d)] = np.nan
    return out


def _warp_to_tc2(img1: np.ndarray, d: np.ndarray, shape2: tuple[int, int]) -> np.ndarray:
    """TC1 image resampled into TC2 geometry: solves ``y1 - d(y1) = y2`` by fixed point."""
    h, w = d.shape
    df = np.where(np.isfinite(d), d, np.nanmedian(d)).astype(np.float64)
    yy, xx = np.mgrid[0 : shape2[0], 0 : shape2[1]].astype(np.float64)
    y1 = yy + np.nanmedian(d)
    for _ in range(4):
        y1 = yy + ndimage.map_coordinates(df, [y1, xx], order=1, mode="nearest")
    valid = ndimage.map_coordinates(np.isfinite(d).astype(float), [y1, xx], order=0, cval=0) > 0.5
    valid &= (y1 >= 0) & (y1 <= h - 1) & (xx <= w - 1)
    out = ndimage.map_coordinates(
        np.nan_to_num(img1.astype(np.float64)), [y1, xx], order=3, mode="nearest"
    )
    out[~valid] = np.nan
    return out


def _project(x: np.ndarray, comp: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Clip ``x``'s block coefficients into the quantization bins of ``comp``."""
    levels, usable, grid = rematch.quantization_levels(comp, q)
    coeff = rematch.block_dct(x.astype(np.float32))
    coeff = np.clip(coeff, (levels - 0.5) * q, (levels + 0.5) * q)
    rec = np.where(usable[..., None, None], rematch.block_idct(coeff), grid.blocks(comp))
    return grid.paste(comp, rec)


def _pulled(x: np.ndarray, other: np.ndarray, weight: float) -> np.ndarray:
    m = np.isfinite(x) & np.isfinite(other)
    a, b = np.linalg.lstsq(np.stack([other[m], np.ones(m.sum())], 1), x[m], rcond=None)[0]
    t = a * other + b
    return np.where(np.isfinite(t), x + weight * (t - x), x)


def joint_disparity(
    c1: np.ndarray,
    c2: np.ndarray,
    table: str,
    d_c: np.ndarray,
    mp: stereo.MatchParams,
    weight: float = 0.25,
) -> np.ndarray:
    q = jpeg.table(table).astype(np.float64)
    x1 = rematch.dequantize(c1, q).astype(np.float64)
    x2 = rematch.dequantize(c2, q).astype(np.float64)
    x1n = _project(_pulled(x1, _warp_to_tc1(x2, d_c), weight), c1, q)
    x2n = _project(_pulled(x2, _warp_to_tc2(x1, d_c, c2.shape), weight), c2, q)
    return stereo.match(x1n, x2n, mp)


def oracle(p: synth.SyntheticPair, table: str, mp: stereo.MatchParams) -> None:
    """Print cut and r when a subset of coefficients is replaced by the truth (diagnostic)."""
    q = jpeg.table(table).astype(np.float64)
    t1, t2 = p.tc1_dn, p.tc2_dn
    c1, c2 = jpeg.compress(t1, table), jpeg.compress(t2, table)
    d_u, d_c = stereo.match(t1, t2, mp), stereo.match(c1, c2, mp)
    subsets = {
        "zero levels": lambda lv: lv == 0,
        "non-zero levels": lambda lv: lv != 0,
        "q >= 8": lambda lv: np.broadcast_to(q >= 8, lv.shape),
        "q < 8": lambda lv: np.broadcast_to(q < 8, lv.shape),
    }
    for name, sel in subsets.items():
        if not sel(np.ones((1, 1, 8, 8), np.int64)).any() and name.startswith("q"):
            print(f"oracle {table:9s} true {name:16s}: no such step in this table")
            continue
        fixed = []
        for c, t in ((c1, t1), (c2, t2)):
            levels, _, grid = rematch.quantization_levels(c, q)
            coeff = np.where(sel(levels), rematch.block_dct(t), rematch.block_dct(c))
            fixed.append(grid.paste(c, rematch.block_idct(coeff)))
        before, after, r = _score(d_c, d_u, d_c - stereo.match(fixed[0], fixed[1], mp))
        print(
            f"oracle {table:9s} true {name:16s}: cut {100 * (1 - after / before):5.1f}% r={r:.3f}",
            flush=True,
        )


# ------------------------------------------------------------------ measurement
def _score(d_c: np.ndarray, d_u: np.ndarray, r_hat: np.ndarray) -> tuple[float, float, float]:
    m = np.isfinite(d_c) & np.isfinite(d_u) & np.isfinite(r_hat)
    r = (d_c - d_u)[m]
    rh = r_hat[m]
    return float(np.std(r)), float(np.std(r - rh)), float(np.corrcoef(r, rh)[0, 1])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=512)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1, 2, 3])
    ap.add_argument("--train-seeds", type=int, nargs="+", default=[11, 12])
    ap.add_argument("--tables", nargs="+", default=["SF008S_A", "DRV_S050", "DRV_S100"])
    ap.add_argument("--joint", action="store_true", help="also run the joint experiment")
    ap.add_argument(
        "--methods",
        nargs="+",
        default=["mean", "mc", "mc-noise"],
        choices=["mean", "mc", "mc-noise"],
        help="dequant variants to run (lpf always runs)",
    )
    ap.add_argument("--oracle", action="store_true", help="only the oracle diagnostic")
    ap.add_argument("--mc", type=int, default=8, help="antithetic pairs of the MC variant")
    ap.add_argument(
        "--scenes",
        nargs="+",
        default=[f"{s}:{d}" for s, d in SCENES],
        help="scene_type:target_mean_dn cases",
    )
    ap.add_argument(
        "--train-scenes",
        nargs="+",
        default=None,
        help="cases of the training pairs (default: --scenes)",
    )
    ap.add_argument("--per-pair", action="store_true", help="also print every pair's row")
    args = ap.parse_args()
    t0 = time.perf_counter()
    mp = stereo.make_params(converge_px=1.0, min_texture_snr=0.0, threads=1)
    scenes = [(c.split(":")[0], float(c.split(":")[1])) for c in args.scenes]
    mc = f"dq mc{args.mc}"
    mcn = f"dq mc{args.mc} noise"
    noise = sensor_noise_var(synth.DN_PER_COUNT, synth.GAIN_E_PER_COUNT, synth.READ_NOISE_E)
    mcs = [m for m, k in ((mc, "mc"), (mcn, "mc-noise")) if k in args.methods and args.mc > 0]
    if args.oracle:
        p = _pair(args.seeds[0], args.size, *scenes[0])
        for tab in args.tables:
            oracle(p, tab, mp)
        return

    def predictions(p: synth.SyntheticPair, tab: str, prior, mean_variants: bool):
        c1, c2 = jpeg.compress(p.tc1_dn, tab), jpeg.compress(p.tc2_dn, tab)
        d_c = stereo.match(c1, c2, mp)
        preds = {"lpf": lpf_residual(d_c)}
        if mean_variants and "mean" in args.methods:
            for name, pr in (
                ("dq laplace", None),
                ("dq laplace act4", laplace_prior(4)),
                ("dq fitted act4", prior),
            ):
                preds[name] = (
                    d_c - rematch.dequant_disparity(c1, c2, tab, match_params=mp, prior=pr)[0]
                )
            if args.joint:
                preds["dq joint (exp.)"] = d_c - joint_disparity(c1, c2, tab, d_c, mp)
        for name in mcs:
            d_mc, _ = rematch.dequant_disparity(
                c1,
                c2,
                tab,
                match_params=mp,
                n_samples=args.mc,
                noise_var_dn=noise if name == mcn else None,
            )
            preds[name] = d_c - d_mc
        return d_c, preds

    train = {}
    train_scenes = scenes
    if args.train_scenes:
        train_scenes = [(c.split(":")[0], float(c.split(":")[1])) for c in args.train_scenes]
    for scene, dn in train_scenes:
        for s in args.train_seeds:
            train[(scene, dn, s)] = _pair(s, args.size, scene, dn)
    images = [im for p in train.values() for im in (p.tc1_dn, p.tc2_dn)]
    priors = {t: rematch.fit_prior(images, t, n_activity_classes=4) for t in args.tables}
    weights: dict[tuple[str, str], dict[str, np.ndarray]] = {}
    if mcs:
        train_u = {k: stereo.match(p.tc1_dn, p.tc2_dn, mp) for k, p in train.items()}
        for tab in args.tables:
            feats: dict[str, list] = {name: [] for name in mcs}
            truths = []
            for k, p in train.items():
                d_c, preds = predictions(p, tab, priors[tab], False)
                for name in mcs:
                    feats[name].append((preds[name], preds["lpf"]))
                truths.append(d_c - train_u[k])
            for name in mcs:
                w = {
                    "gain": rematch.fit_residual_weights([f[:1] for f in feats[name]], truths),
                    "blend": rematch.fit_residual_weights(feats[name], truths),
                }
                weights[(tab, name)] = w
                print(
                    f"{tab} {name}: fitted gain {w['gain'].round(3).tolist()}, "
                    f"blend (mc, lpf) {w['blend'].round(3).tolist()}",
                    flush=True,
                )

    rows: dict[tuple[str, float, str, str], list[tuple[float, float, float, float]]] = {}
    for scene, dn in scenes:
        for seed in args.seeds:
            p = _pair(seed, args.size, scene, dn)
            d_u = stereo.match(p.tc1_dn, p.tc2_dn, mp)
            for tab in args.tables:
                d_c, preds = predictions(p, tab, priors[tab], True)
                for name in mcs:
                    w = weights[(tab, name)]
                    preds[name + " gain"] = w["gain"][0] * preds[name]
                    preds[name + " + lpf"] = (
                        w["blend"][0] * preds[name] + w["blend"][1] * preds["lpf"]
                    )
                valid = float(np.mean(np.isfinite(d_c) & np.isfinite(d_u)))
                for name, r_hat in preds.items():
                    before, after, r = _score(d_c, d_u, r_hat)
                    rows.setdefault((scene, dn, tab, name), []).append((before, after, r, valid))
                    if args.per_pair:
                        print(
                            f"{scene:8s} {dn:4.0f} seed {seed:2d} {tab:9s} {name:16s} "
                            f"{before:.4f} {after:.4f} {100 * (1 - after / before):6.1f}% "
                            f"r={r:.3f}",
                            flush=True,
                        )

    print(
        f"\nsynthetic {args.size}x{args.size}, incidence 45, seeds {args.seeds}, fitted prior "
        f"from seeds {args.train_seeds}; mean over seeds"
    )
    print("| scene | DN | table | method | SD before (px) | SD after (px) | cut % | r | valid |")
    print("|---|---|---|---|---|---|---|---|---|")
    for (scene, dn, tab, name), vals in rows.items():
        a = np.mean(np.array(vals), axis=0)
        cut = np.mean([100 * (1 - v[1] / v[0]) for v in vals])
        print(
            f"| {scene} | {dn:.0f} | {tab} | {name} | {a[0]:.4f} | {a[1]:.4f} | {cut:.1f} | "
            f"{a[2]:.3f} | {a[3]:.2f} |"
        )
    print(f"\n{time.perf_counter() - t0:.0f} s")


if __name__ == "__main__":
    main()
