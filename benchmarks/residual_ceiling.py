"""How much of the compression residual ``d_c - d_u`` a correction can know: the sensor noise.

For each synthetic scene (:func:`kaguyadem.scene.synth.make_pair` with ``noise=False``: the
continuous scene as the camera would see it without noise) this draws ``K`` independent
sensor-noise realizations (:func:`kaguyadem.scene.sensor.sensor_dn`, the synthetic sensor's shot,
read and A/D noise), compresses each with a table and matches the compressed and the
uncompressed pair. It prints, per scene and table:

* ``SD res``: SD of the residual ``d_c - d_u`` (px), realization 0;
* ``noise SD d_u``: SD of ``d_u`` between two realizations / sqrt(2): the uncompressed
  disparity's own noise error (px);
* ``corr res_i res_j``: the mean correlation of the residuals of different realizations of
  the same scene, i.e. the fraction of the residual's variance that the scene (not the noise
  realization) fixes; ``sqrt`` of it is the ``r`` that a predictor knowing the scene perfectly
  but nothing of the noise could reach;
* ``r mc / r mean``: correlation with the residual of the ``dequant`` predictors
  ``d_c - d_dq`` (Monte Carlo posterior mean, ``--mc`` antithetic pairs) and
  ``d_c - d_dq_mean`` (conditional-mean rematch), realization 0;
* ``blend r / cut``: the least-squares blend of the four (``--cross-view``: six) predictors of
  :func:`kaguyadem.dequant.weights.predictor_planes`, fitted **in sample** (on the scored
  pixels themselves: an upper bound on what the workflow's per-table weights, fitted on
  training pairs, can do with them);
* ``oracle r`` and ``blend + oracle r / cut``: the mean residual of realizations ``1..K-1``
  (the part of the residual the scene fixes, as a perfectly *trained* model could know it; a
  lower bound of that, since the mean still holds ``1/(K-1)`` of their noise parts) alone,
  and added to those planes in the in-sample blend: how much a learned model could add to
  ``dequant``.

A compressed pair carries some information on its own noise realization (the quantizer keeps
the coefficients' bins), so the dequant predictors can exceed the scene-only ``r``. What none
can know is the noise that quantization erased (DN 200: ~6 DN of noise per pixel). The
``oracle`` averages the other realizations' ``d_c`` as well as their ``d_u``, so on the
coarse tables it understates what knowing the scene would add; ``benchmarks/bayes_bound.py``
bounds that with this realization's ``d_c`` kept. ``--dn-per-count N`` runs the coder (and
the dequant) on raw counts of ``N`` DN (``compression.dn_per_count``; default on DN);
``--mc-noise`` draws the Monte Carlo zero bins with the synthetic sensor's noise model, as
the workflow's ``dequant.noise`` does (default: without); ``--cross-view`` adds the
cross-view predictor ``d_c - d_dq_cross`` (:mod:`kaguyadem.dequant.cross`, ``r cross``) and
its smoothing to the blend, as the workflow's ``dequant.cross_view`` does (default: the four planes;
``--cross-tau-scale`` its ``tau_scale``). ``--bound N`` adds ``bound_r`` / ``bound_cut_pct``:
the predictor ``d_c - E[d_u | compressed pair, noise-free scene]`` of
``benchmarks/bayes_bound.py`` on realization 0, from ``N`` draws, corrected for its Monte
Carlo noise (an upper bound on any correction; unlike ``oracle`` it keeps this realization's
``d_c``); ``--scene-blur-px S ...`` with it adds ``blur<S>_r``, the same draws around the
scene blurred by ``S`` px (a diagnostic of the scales the knowable part lives at).
``--two-view SWEEPS`` adds ``two_view_r``, the two-view posterior ``d_c - E[d_u | compressed
pair]`` with the scene unknown (``bayes_bound.two_view_draws``: ``SWEEPS`` Gibbs sweeps of
burn-in, then 16 kept draws), and ``blend_two_view_r`` / ``blend_two_view_cut_pct``, the
blend with it as one more plane. Run (2 cores, ~3 min)::

    .venv/bin/python benchmarks/residual_ceiling.py
    .venv/bin/python benchmarks/residual_ceiling.py --electrons-factor 8   # a quieter sensor
"""

from __future__ import annotations

import argparse
import itertools
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402
from scipy.ndimage import gaussian_filter  # noqa: E402

from kaguyadem import stereo  # noqa: E402
from kaguyadem.compression import jpeg
from kaguyadem.dequant import rematch
from kaguyadem.dequant.sample import sensor_noise_var  # noqa: E402
from kaguyadem.dequant.weights import predictor_planes  # noqa: E402
from kaguyadem.evaluate.residuals import markdown_table  # noqa: E402
from kaguyadem.scene import sensor, synth

BORDER_PX = 20


def _noisy(rng: np.random.Generator, dn_clean: np.ndarray, factor: float) -> np.ndarray:
    """One sensor-noise realization of a noise-free DN image (``factor`` x the electrons)."""
    gain = sensor.GAIN_E_PER_COUNT * factor
    return sensor.sensor_dn(rng, dn_clean, 1.0 / sensor.DN_PER_COUNT, gain_e_per_count=gain)[0]


def _inner(shape: tuple[int, int]) -> np.ndarray:
    m = np.zeros(shape, bool)
    m[BORDER_PX:-BORDER_PX, BORDER_PX:-BORDER_PX] = True
    return m


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.corrcoef(a, b)[0, 1])


#: kept draws of the two-view posterior (``--two-view``)
TWO_VIEW_DRAWS = 16


def two_view_scores(
    args: argparse.Namespace,
    comp: tuple[np.ndarray, np.ndarray],
    d_c: np.ndarray,
    table: str,
    seed: int,
    noise_var: tuple[float, float],
    mp: stereo.MatchParams,
    planes: np.ndarray,
    target: np.ndarray,
    ok: np.ndarray,
) -> dict[str, float]:
    """``two_view_r`` and the blend of ``planes`` (pixels x planes, on ``ok``) with it added."""
    from bayes_bound import mean_match, two_view_draws

    dpc = args.dn_per_count
    start = [rematch.dequantize(c, table, dn_per_count=dpc) for c in comp]
    rng = np.random.default_rng([seed, 13])
    draws = two_view_draws(
        comp, start, d_c, table, rng, noise_var, TWO_VIEW_DRAWS, args.two_view, dn_per_count=dpc
    )
    pred = (d_c - mean_match(draws, mp)[0])[ok]
    fine = np.isfinite(pred)
    x = np.column_stack([planes[fine], pred[fine]])
    t = target[fine]
    blend = x @ np.linalg.lstsq(x, t, rcond=None)[0]
    return {
        "two_view_r": _corr(pred[fine], t),
        "blend_two_view_r": _corr(blend, t),
        "blend_two_view_cut_pct": 100.0 * (1.0 - float(np.std(t - blend) / np.std(t))),
    }


def scene_rows(args: argparse.Namespace, scene: str, dn: float, seed: int) -> list[dict]:
    mp = stereo.MatchParams(threads=args.threads, window=args.window)
    p = synth.make_pair(
        seed,
        shape=(args.size, args.size),
        scene_type=scene,
        target_mean_dn=dn,
        incidence_deg=45.0,
        noise=False,
        d0_px=12.4,
    )
    rngs = [np.random.default_rng([seed, 7, k]) for k in range(args.realizations)]
    views = [
        (_noisy(r, p.tc1_dn, args.electrons_factor), _noisy(r, p.tc2_dn, args.electrons_factor))
        for r in rngs
    ]
    d_u = [stereo.match(a, b, mp) for a, b in views]
    rows = []
    dpc = args.dn_per_count
    # the sensor's noise model (DN^2 = a DN + b) of these realizations
    nv_true = sensor_noise_var(
        sensor.DN_PER_COUNT, sensor.GAIN_E_PER_COUNT * args.electrons_factor, sensor.READ_NOISE_E
    )
    noise_var = nv_true if args.mc_noise else None
    for table in args.tables:
        comp = [
            (jpeg.compress(a, table, dn_per_count=dpc), jpeg.compress(b, table, dn_per_count=dpc))
            for a, b in views
        ]
        d_c = [stereo.match(a, b, mp) for a, b in comp]
        res = [c - u for c, u in zip(d_c, d_u, strict=True)]
        d_mc, extra = rematch.dequant_disparity(
            comp[0][0],
            comp[0][1],
            table,
            match_params=mp,
            n_samples=args.mc,
            seed=seed,
            dn_per_count=dpc,
            noise_var_dn=noise_var,
            cross_view=args.cross_view,
            cross_tau_scale=args.cross_tau_scale,
        )
        planes = predictor_planes(
            d_c[0], d_mc, extra["disparity_mean_px"], disp_dq_cross=extra.get("disparity_cross_px")
        )
        if not args.cross_view:
            planes = planes[:4]
        ok = _inner(d_c[0].shape) & np.isfinite(np.stack(res + d_u + planes)).all(axis=0)
        noise_sd = float(np.std((d_u[0] - d_u[1])[ok]) / np.sqrt(2.0))
        scene_c = float(
            np.mean(
                [
                    _corr(res[i][ok], res[j][ok])
                    for i, j in itertools.combinations(range(len(res)), 2)
                ]
            )
        )
        t = res[0][ok]
        x = np.stack([pl[ok] for pl in planes], axis=1)
        w = np.linalg.lstsq(x, t, rcond=None)[0]
        blend = x @ w
        oracle = np.mean([r[ok] for r in res[1:]], axis=0)
        xo = np.column_stack([x, oracle])
        blend_o = xo @ np.linalg.lstsq(xo, t, rcond=None)[0]
        bound = {}
        if args.two_view:
            scores = two_view_scores(args, comp[0], d_c[0], table, seed, nv_true, mp, x, t, ok)
            bound.update(scores)
        if args.bound:
            from bayes_bound import bound_disparity, mc_corrected_r

            rng_b = np.random.default_rng([seed, 11])
            mean, even, odd = (
                d_c[0] - b
                for b in bound_disparity(
                    comp[0], (p.tc1_dn, p.tc2_dn), table, rng_b, nv_true, mp, args.bound, dpc
                )
            )
            good = ok & np.isfinite(mean + even + odd)
            r_b = mc_corrected_r(res[0][good], mean[good], even[good], odd[good])
            bound = {"bound_r": r_b, "bound_cut_pct": 100.0 * (1.0 - np.sqrt(1.0 - r_b**2))}
            for px in args.scene_blur_px:
                blurred = [gaussian_filter(v, px) for v in (p.tc1_dn, p.tc2_dn)]
                pred = (
                    d_c[0]
                    - bound_disparity(comp[0], blurred, table, rng_b, nv_true, mp, args.bound, dpc)[
                        0
                    ]
                )
                fine = good & np.isfinite(pred)
                bound[f"blur{px:g}_r"] = _corr(pred[fine], res[0][fine])
        rows.append(
            {
                "scene": scene,
                "mean_dn": dn,
                "seed": seed,
                "table": table,
                "sd_res_px": float(np.std(t)),
                "noise_sd_du_px": noise_sd,
                "corr_res_i_res_j": scene_c,
                "r_scene_only": float(np.sqrt(max(scene_c, 0.0))),
                "r_mc": _corr(planes[0][ok], t),
                "r_mean": _corr(planes[1][ok], t),
                **({"r_cross": _corr(planes[4][ok], t)} if args.cross_view else {}),
                "blend_r": _corr(blend, t),
                "blend_cut_pct": 100.0 * (1.0 - float(np.std(t - blend) / np.std(t))),
                "oracle_r": _corr(oracle, t),
                "blend_oracle_r": _corr(blend_o, t),
                "blend_oracle_cut_pct": 100.0 * (1.0 - float(np.std(t - blend_o) / np.std(t))),
                **bound,
            }
        )
        print(f"  {scene}:{dn:g} seed {seed} {table} done", file=sys.stderr, flush=True)
    return rows


def main() -> None:
    from bayes_bound import add_scene_blur_option  # benchmarks/ is this script's sys.path[0]

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--size", type=int, default=320)
    ap.add_argument("--scenes", nargs="+", default=["highland:200", "mare:200"])
    ap.add_argument("--seeds", nargs="+", type=int, default=[3, 4])
    ap.add_argument("--tables", nargs="+", default=["SF008S_A", "DRV_S050", "DRV_S100"])
    ap.add_argument("--realizations", type=int, default=5)
    ap.add_argument("--mc", type=int, default=8, help="antithetic pairs of the MC predictor")
    ap.add_argument("--electrons-factor", type=float, default=1.0, help="x electrons per count")
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--dn-per-count", type=float, default=None, help="coder on counts of N DN")
    ap.add_argument("--mc-noise", action="store_true", help="MC draws with the noise model")
    ap.add_argument("--cross-view", action="store_true", help="add the cross-view predictor")
    ap.add_argument(
        "--cross-tau-scale", type=float, default=None, help="its tau_scale (default: the library's)"
    )
    ap.add_argument(
        "--window", type=int, default=None, help="the matcher's window (px; default: its own)"
    )
    add_scene_blur_option(ap, "with --bound: also the scene known only up to a blur of SIGMA px")
    ap.add_argument(
        "--bound",
        type=int,
        default=0,
        metavar="N",
        help="also the Bayes bound of benchmarks/bayes_bound.py from N scene-known draws (even)",
    )
    ap.add_argument(
        "--two-view",
        type=int,
        default=0,
        metavar="SWEEPS",
        help="also the two-view posterior (Gibbs, SWEEPS burn-in sweeps; 0: off)",
    )
    args = ap.parse_args()
    if args.two_view < 0:
        ap.error("--two-view must be >= 0")
    if args.realizations < 2:
        ap.error("--realizations must be at least 2")
    if args.bound % 2:
        ap.error("--bound needs an even number of draws")
    if args.scene_blur_px and not args.bound:
        ap.error("--scene-blur-px needs --bound")
    args.window = args.window or stereo.MatchParams.window
    t0 = time.time()
    rows = []
    for case, seed in itertools.product(args.scenes, args.seeds):
        scene, dn = case.split(":")
        rows += scene_rows(args, scene, float(dn), seed)
    import pandas as pd

    frame = pd.DataFrame(rows)
    print(
        f"\nsize {args.size}, window {args.window}, electrons x {args.electrons_factor:g}, "
        f"MC {args.mc}{' with the noise model' if args.mc_noise else ''}, "
        f"{'cross view, ' if args.cross_view else ''}coder on "
        f"{f'counts of {args.dn_per_count:g} DN' if args.dn_per_count else 'DN'}, "
        f"{time.time() - t0:.0f} s\n"
    )
    print(markdown_table(frame))


if __name__ == "__main__":
    main()
