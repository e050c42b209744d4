"""Re-score a finished run's dequant predictors with other per-table weightings.

Reads a run's folders (``results/disparity``, ``results/dequant``, ``results/compressed``,
``results/tiles/index.csv`` for the test split), builds per (pair, table) the six predictor
planes of :func:`kaguyadem.dequant.weights.predictor_planes` over the whole scene (less a
16-px border), fits each weighting per table on the non-test pairs (as the ``dequant_gain``
rule does) and scores it on the test pairs, pooled over the tables, by the local mean DN band
of the pixel (compressed TC1, Gaussian sigma 16 px; dark: < 388 DN, as the evaluation's band):

* ``mc gain``: one gain on ``p = d_c - d_dq`` (what ``dequant_gain`` fitted before the blend);
* ``p, p_m``: the Monte Carlo and conditional-mean predictors;
* ``4 planes``: both and their 1.5-px smoothings (the rule's blend before the cross view);
* ``4 planes per band``: separate weights for pixels below and above 388 DN;
* ``6 planes``: the 4 and the cross-view ``p_x = d_c - d_dq_cross`` with its smoothing (the
  rule's blend; without ``disparity_cross.tif``, an older run, ``p_x`` is ``p_m``), and
  ``6 planes per band`` with separate weights below and above 388 DN;
* ``6 planes modulated``: the 6 planes and the 6 times each of the two standardised
  covariates of the compressed TC1 (local log contrast and log DN,
  :mod:`kaguyadem.dequant.covariates`, clipped to the training pairs' 1-99 % range): the
  rule's blend with ``dequant.modulate: true`` (the default);
* ``ridge +extras``: the 6 planes, texture- and sigma-weighted copies, ``d_c``'s high-pass
  and 16 grid-phase indicators (TC1 ``y mod 8``, TC2 ``(y - d_c) mod 8``), ridge-regularised:
  what a local linear model of the physics planes adds;
* ``ridge +extras +neighbours``: those and the spatial context of the first plane (shifted
  by 1-6 px along and across the line, box means over 5, 9 and 17 px, ``N_NEIGHBOURS``
  columns): a linear convolutional model of the residual, fitted in closed form, i.e. a
  learned model that converges within any budget;
* ``6 planes fitted on test``, ``6 planes modulated fitted on test``, ``ridge +extras
  fitted on test`` and ``ridge +extras +neighbours fitted on test``: the same, with the weights
  fitted on the test pairs themselves (in sample). Not a method: the most any weighting of
  these planes could reach there, so the gap to the rows above is what a better fit (more
  training pairs, a trained model of the same inputs) could still win.

Run (a few seconds per (pair, table) at 320^2)::

    .venv/bin/python benchmarks/dequant_weights.py --results results
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from scipy.ndimage import uniform_filter  # noqa: E402

from kaguyadem.dequant.covariates import covariate_planes, standardise, training_range
from kaguyadem.dequant.weights import predictor_planes_of_files  # noqa: E402
from kaguyadem.evaluate.residuals import markdown_table  # noqa: E402
from kaguyadem.io import pds  # noqa: E402
from kaguyadem.smoothing import nan_gaussian  # noqa: E402
from kaguyadem.stages._io import read_raster  # noqa: E402

BORDER_PX = 16
DARK_DN = 388.0
NEIGHBOUR_SHIFTS_PX = (1, 2, 3, 4, 6)
NEIGHBOUR_BOXES_PX = (5, 9, 17)
N_NEIGHBOURS = 4 * len(NEIGHBOUR_SHIFTS_PX) + len(NEIGHBOUR_BOXES_PX)


def scene_planes(
    results: Path, pair: str, table: str
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Feature matrix (n, k), residual (n,), local mean DN (n,) and the raw covariates of
    :func:`kaguyadem.dequant.covariates.covariate_planes` (n, 2) of one (pair, table)."""
    disp = results / "disparity" / pair
    dq = results / "dequant" / pair / table
    d_c = read_raster(str(disp / table / "disparity.tif"))
    d_u = read_raster(str(disp / "uncompressed" / "disparity.tif"))
    sigma = read_raster(str(disp / table / "sigma.tif"))
    planes = predictor_planes_of_files(d_c, dq)
    dn = pds.read_image(results / "compressed" / pair / table / "TC1.lbl")[0]
    tex = (np.log(nan_gaussian(np.gradient(dn, axis=0) ** 2, 3.0) + 1.0) - 4.0) / 2.0
    rel_sigma = sigma / np.nanmean(sigma) - 1.0
    y = np.arange(d_c.shape[0], dtype=np.float32)[:, None] * np.ones_like(d_c)
    ph1 = np.mod(y, 8).astype(int)
    ph2 = np.mod(np.round(y - np.nan_to_num(d_c)), 8).astype(int)
    extras = [planes[0] * tex, planes[1] * tex, planes[0] * rel_sigma, planes[1] * rel_sigma]
    extras.append(d_c - nan_gaussian(d_c, 4.0))
    extras += [(ph == k).astype(np.float32) for ph in (ph1, ph2) for k in range(8)]
    # spatial context (the last N_NEIGHBOURS columns): the blend's first plane at +-1..6 px
    # along and across the line, and its box means over 5, 9 and 17 px
    p0 = np.nan_to_num(planes[0])
    for shift in NEIGHBOUR_SHIFTS_PX:
        extras += [np.roll(p0, sgn * shift, axis) for axis in (0, 1) for sgn in (1, -1)]
    extras += [uniform_filter(p0, size) for size in NEIGHBOUR_BOXES_PX]
    x = np.stack(planes + extras, axis=-1)
    z = np.stack(covariate_planes(dn), axis=-1)
    t = d_c - d_u
    ok = np.isfinite(t) & np.isfinite(x).all(axis=-1) & np.isfinite(z).all(axis=-1)
    ok[:BORDER_PX] = ok[-BORDER_PX:] = False
    ok[:, :BORDER_PX] = ok[:, -BORDER_PX:] = False
    return x[ok], t[ok], nan_gaussian(dn, 16.0)[ok], z[ok]


def modulated(x: np.ndarray, z: np.ndarray, z_train: np.ndarray) -> np.ndarray:
    """The 6 planes and the 6 times each covariate, standardised on the training pixels
    (median, 1-99 % clip) as rule ``dequant_gain`` does."""
    zs = standardise(list(z.T), *training_range(list(z_train.T)))
    six = x[:, :6]
    return np.concatenate([six] + [six * zj[:, None] for zj in zs], axis=1)


def _fit(x: np.ndarray, t: np.ndarray, ridge: float = 0.0) -> np.ndarray:
    reg = ridge * len(x) * np.diag(np.mean(x * x, axis=0))
    return np.linalg.solve(x.T @ x + reg, x.T @ t)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", type=Path, default=Path("results"))
    args = ap.parse_args()
    res = args.results
    index = pd.read_csv(res / "tiles" / "index.csv")
    test = set(index.loc[index["split"] == "test", "pair"].astype(str))
    tables = sorted(p.stem for p in (res / "dequant" / "gains").glob("*.json"))
    pairs = sorted(p.name for p in (res / "disparity").iterdir() if p.is_dir())
    variants = {
        "mc gain": [0],
        "p, p_m": [0, 1],
        "4 planes": [0, 1, 2, 3],
        "4 planes per band": [0, 1, 2, 3],
        "6 planes": [0, 1, 2, 3, 4, 5],
        "6 planes per band": [0, 1, 2, 3, 4, 5],
        "6 planes modulated": "modulated",
        "ridge +extras": "extras",
        "ridge +extras +neighbours": None,
        "6 planes fitted on test": [0, 1, 2, 3, 4, 5],
        "6 planes modulated fitted on test": "modulated",
        "ridge +extras fitted on test": "extras",
        "ridge +extras +neighbours fitted on test": None,
    }
    scored: dict[str, list[tuple[np.ndarray, np.ndarray, np.ndarray]]] = {v: [] for v in variants}
    for table in tables:
        train = [scene_planes(res, p, table) for p in pairs if p not in test]
        tests = [scene_planes(res, p, table) for p in pairs if p in test]
        x, t, lm, z = (np.concatenate(a) for a in zip(*train, strict=True))
        xt, tt, lmt, zt = (np.concatenate(a) for a in zip(*tests, strict=True))
        for name, cols in variants.items():
            if cols == "modulated":
                fit_on_test = name.endswith("fitted on test")
                xm = modulated(x, z, zt if fit_on_test else z)
                xmt = modulated(xt, zt, zt if fit_on_test else z)
                w = _fit(xmt, tt) if fit_on_test else _fit(xm, t)
                scored[name].append((tt, xmt @ w, lmt))
                continue
            if cols == "extras":
                cols = list(range(x.shape[1] - N_NEIGHBOURS))
            elif cols is None:
                cols = list(range(x.shape[1]))
            if name.endswith("per band"):
                pred = np.zeros_like(tt)
                for dark in (True, False):
                    k, kt = (lm < DARK_DN) == dark, (lmt < DARK_DN) == dark
                    w = _fit(x[k][:, cols], t[k]) if k.sum() > 100 else _fit(x[:, cols], t)
                    pred[kt] = xt[kt][:, cols] @ w
            else:
                ridge = 1e-3 if name.startswith("ridge") else 0.0
                if name.endswith("fitted on test"):
                    w = _fit(xt[:, cols], tt, ridge)
                else:
                    w = _fit(x[:, cols], t, ridge)
                pred = xt[:, cols] @ w
            scored[name].append((tt, pred, lmt))
        print(f"  {table} done", file=sys.stderr, flush=True)
    rows = []
    for name, parts in scored.items():
        t, p, lm = (np.concatenate(a) for a in zip(*parts, strict=True))
        for band, k in (("<388", lm < DARK_DN), (">=388", lm >= DARK_DN), ("all", lm == lm)):
            if k.sum() < 10:
                continue
            rows.append(
                {
                    "weighting": name,
                    "band": band,
                    "n_pixels": int(k.sum()),
                    "sd_res_px": float(np.std(t[k])),
                    "cut_pct": 100.0 * (1.0 - float(np.std(t[k] - p[k]) / np.std(t[k]))),
                    "r": float(np.corrcoef(p[k], t[k])[0, 1]),
                }
            )
    print(
        f"\n{res}: weights per table on {len(pairs) - len(test)} pairs, scored on {sorted(test)}\n"
    )
    print(markdown_table(pd.DataFrame(rows)))


if __name__ == "__main__":
    main()
