"""A finished run's corrections scored against the synthetic truth, not against ``d_u``.

The workflow's headline scores a correction ``r_hat`` by how close ``d_c - r_hat`` comes to
the uncompressed match ``d_u``. On a synthetic run the truth disparity ``t`` is known, and
``d_u`` has an error of its own, ``e_u = d_u - t`` (the window's resolution on the relief and
the sensor noise). Then the corrected error against the truth is::

    d_c - r_hat - t = e_u + (r - r_hat),        r = d_c - d_u

so a correction helps against the truth only if ``r - r_hat`` does not grow with ``e_u``.
Per test pair and table (whole scene less a 16-px border, every method on the pixels where
``t``, ``d_u`` and ``d_c`` are valid; a NaN ``r_hat`` counts as no correction, as in the
DEMs) this prints:

* ``sd e_u``: SD of ``d_u - t`` (px; its mean, the disparity offset, removed);
* ``sd none`` / ``sd <method>``: SD of ``d_c - r_hat - t`` without / with each correction;
* ``excess_removed_<method>``: the share of the error variance that compression added
  against the truth (``sd none^2 - sd e_u^2``) that the correction removes: 1 when
  ``d_c - r_hat`` is as good as ``d_u``, 0 when no better than ``d_c``, negative when worse;
* ``corr(r, e_u)`` and ``corr(r_hat, e_u)``: how the residual and the prediction go with the
  uncompressed match's own error; a prediction that anti-correlates with ``e_u`` moves
  ``d_c`` towards ``d_u``'s error, closer to ``d_u`` but not to the truth.

``--planes`` adds a second table: per (pair, table) each of the six dequant predictor planes
of :func:`kaguyadem.dequant.weights.predictor_planes` (``p``, ``p_m``, their 1.5-px smoothings,
the cross-view ``p_x`` and its smoothing) with its SD and its correlation with ``r`` and with
``e_u``: which predictor carries a part that follows ``d_u``'s own error.

Reads ``results/pairs.csv`` (the truth paths), ``results/tiles/index.csv`` (the test split),
``results/disparity`` and ``results/predictions/<method>/scenes``. Run (seconds per pair)::

    .venv/bin/python benchmarks/against_truth.py --results results
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402

from kaguyadem.evaluate.residuals import markdown_table  # noqa: E402
from kaguyadem.methods import applied_residual  # noqa: E402
from kaguyadem.stages._io import read_raster  # noqa: E402

BORDER_PX = 16


def _sd(x: np.ndarray) -> float:
    return float(np.std(x))


def _corr(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.corrcoef(a, b)[0, 1])


def load_pair(
    results: Path, pair: str, table: str, truth_path: Path
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray] | None:
    """``(ok, e_u, r, d_c)`` of one (pair, table): the scored pixels (valid ``t``, ``d_u`` and
    ``d_c``, less the border), ``d_u - t`` there with its mean removed, ``r = d_c - d_u``
    there, and the whole ``d_c``; None when the truth or a disparity is missing."""
    disp = results / "disparity" / pair
    d_c_path, d_u_path = disp / table / "disparity.tif", disp / "uncompressed" / "disparity.tif"
    if not (truth_path.is_file() and d_c_path.is_file() and d_u_path.is_file()):
        return None
    t = read_raster(str(truth_path))
    d_u, d_c = read_raster(str(d_u_path)), read_raster(str(d_c_path))
    ok = np.isfinite(t) & np.isfinite(d_u) & np.isfinite(d_c)
    ok[:BORDER_PX] = ok[-BORDER_PX:] = False
    ok[:, :BORDER_PX] = ok[:, -BORDER_PX:] = False
    e_u = (d_u - t)[ok]
    return ok, e_u - e_u.mean(), (d_c - d_u)[ok], d_c


def score_pair(
    results: Path, pair: str, table: str, truth_path: Path, methods: list[str]
) -> dict[str, object] | None:
    """The row of one (pair, table), or None when it lacks a truth or a disparity."""
    loaded = load_pair(results, pair, table, truth_path)
    if loaded is None:
        return None
    ok, e_u, r, _ = loaded
    sd_e_u, sd_none = _sd(e_u), _sd(e_u + r)
    excess = sd_none**2 - sd_e_u**2  # what compression added against the truth
    row: dict[str, object] = {
        "pair": pair,
        "table": table,
        "n_pixels": int(ok.sum()),
        "sd_e_u_px": sd_e_u,
        "sd_none_px": sd_none,
        "corr_r_e_u": _corr(r, e_u),
    }
    for method in methods:
        path = results / "predictions" / method / "scenes" / pair / f"{table}.tif"
        if not path.is_file():
            continue
        r_hat = applied_residual(read_raster(str(path)))[ok]
        sd = _sd(e_u + r - r_hat)
        row[f"sd_{method}_px"] = sd
        row[f"excess_removed_{method}"] = (
            1.0 - (sd**2 - sd_e_u**2) / excess if excess > 0 else float("nan")
        )
        row[f"corr_{method}_e_u"] = _corr(r_hat, e_u) if np.std(r_hat) > 0 else float("nan")
    return row


#: the planes of :func:`kaguyadem.dequant.weights.predictor_planes`, in its order
PLANE_NAMES = ("p", "p_m", "p_smooth", "p_m_smooth", "p_x", "p_x_smooth")


def plane_rows(results: Path, pair: str, table: str, truth_path: Path) -> list[dict[str, object]]:
    """Per dequant predictor plane: SD, corr with ``r`` and with ``e_u`` (see ``--planes``)."""
    from kaguyadem.dequant.weights import predictor_planes_of_files

    dq = results / "dequant" / pair / table
    loaded = load_pair(results, pair, table, truth_path)
    if loaded is None or not all(
        (dq / f).is_file() for f in ("disparity.tif", "disparity_mean.tif")
    ):
        return []
    ok, e_u, r, d_c = loaded
    planes = [plane[ok] for plane in predictor_planes_of_files(d_c, dq)]
    both = np.isfinite(np.stack(planes)).all(axis=0)  # the pixels every plane has
    rows = []
    for name, x in zip(PLANE_NAMES, planes, strict=True):
        rows.append(
            {
                "pair": pair,
                "table": table,
                "plane": name,
                "sd_px": _sd(x[both]),
                "corr_r": _corr(x[both], r[both]),
                "corr_e_u": _corr(x[both], e_u[both]),
            }
        )
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--results", type=Path, default=Path("results"))
    ap.add_argument("--planes", action="store_true", help="also each dequant predictor plane")
    args = ap.parse_args(argv)
    res = args.results
    pairs_csv, index_csv = res / "pairs.csv", res / "tiles" / "index.csv"
    for path in (pairs_csv, index_csv):
        if not path.is_file():
            print(f"{path}: missing (run the workflow first)", file=sys.stderr)
            return 1
    pairs = pd.read_csv(pairs_csv, dtype={"pair_id": str})
    index = pd.read_csv(index_csv, dtype={"pair": str})
    test = sorted(set(index.loc[index["split"] == "test", "pair"]))
    methods = sorted(p.name for p in (res / "predictions").iterdir() if (p / "scenes").is_dir())
    rows: list[dict[str, object]] = []
    plane_table: list[dict[str, object]] = []
    for pair in test:
        truth = pairs.loc[pairs["pair_id"] == pair, "truth_disparity_path"]
        if truth.empty or not isinstance(truth.iloc[0], str) or not truth.iloc[0]:
            print(f"{pair}: no truth disparity in {pairs_csv} (not a synthetic pair)")
            continue
        scenes = res / "predictions" / methods[0] / "scenes" / pair if methods else None
        tables = sorted(p.stem for p in scenes.glob("*.tif")) if scenes else []
        truth_path = Path(truth.iloc[0])  # relative to the run's folder, as written
        if not truth_path.is_absolute():
            truth_path = res.resolve().parent / truth_path
        for table in tables:
            row = score_pair(res, pair, table, truth_path, methods)
            if row is not None:
                rows.append(row)
            if args.planes:
                plane_table += plane_rows(res, pair, table, truth_path)
    if not rows:
        print(f"{res}: no test pair with a truth disparity", file=sys.stderr)
        return 1
    print(f"\n{res}: d_c - r_hat - t on the test pairs (px; the offset of d_u - t removed)\n")
    print(markdown_table(pd.DataFrame(rows)))
    if args.planes:
        print("\nThe dequant predictor planes: SD and correlation with r = d_c - d_u and e_u\n")
        print(markdown_table(pd.DataFrame(plane_table)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
