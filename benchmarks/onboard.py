"""The onboard compression chain against the paper's: count recovery, table estimation, dequant.

Synthetic pairs with the ground calibration on (``ground_calibration=True``: per-column dark
and flat, a mild nonlinearity, one exposure mode per scene; :mod:`kaguyadem.scene.sensor`),
at each exposure mode, dark (200 DN) and bright (1500 DN). Each view is compressed the
onboard way (its raw counts through the table, decoded, calibrated again, rounded DN:
``jpeg.compress(..., calibration=)``) and, for comparison, the paper's way (the table on the
DN of the same scene). Printed, one row per mode x band x table:

- ``resid_sd_px``: SD of ``d_c - d_u`` (compression residual of the disparity), onboard and
  paper;
- ``exact_pct`` / ``col_pct``: raw counts recovered from the compressed image alone
  (:func:`kaguyadem.compression.recover.estimate_calibration` with the table), exactly and
  up to one integer per column (the dark's integer part, which the DN do not hold);
- ``tab``: of the 15 lowest-frequency entries, confident (>= 0.9) and right, and confident
  and wrong over all 64, estimated from the DN (the paper's assumption) / from counts
  recovered without the table (top row capped, as ``apply`` does for an unregistered table:
  :func:`kaguyadem.compression.estimate.cap_column_row`) / with the registered table;
- ``cut_*``: the cut of the residual SD by ``dequant`` (conditional mean, rematched): the
  table applied to the DN (today), in counts with the estimated calibration, in counts with
  the true calibration (the oracle); and on the paper chain;
- ``rms``: RMS against the uncompressed DN of the dequantized product over the compressed
  product's (estimated calibration).

Run: ``.venv/bin/python benchmarks/onboard.py [--size 320] [--seeds 1 2] [--tables ...]``
(2 cores: about 1 min per row at 320 px). ``docs/onboard.md`` holds a run's table.
"""

from __future__ import annotations

import argparse
import sys
import time

import numpy as np

from kaguyadem import stereo
from kaguyadem.compression import jpeg
from kaguyadem.compression.estimate import ZIGZAG, cap_column_row, estimate_table
from kaguyadem.compression.recover import estimate_calibration
from kaguyadem.dequant.rematch import dequantize
from kaguyadem.io.radiometry import radiometry_of
from kaguyadem.scene.synth import make_pair

MODES = ("LONG", "MIDDLE", "SHORT")
BANDS = {"dark": 200.0, "bright": 1500.0}


def _sd(d: np.ndarray, ref: np.ndarray, mask: np.ndarray) -> float:
    r = (d - ref)[mask]
    return float(np.std(r)) if r.size else float("nan")


def _table_score(est: object, q: np.ndarray) -> str:
    conf = est.confidence.reshape(64) >= 0.9
    tab = est.table.reshape(64)
    right = conf & (tab == q.reshape(64))
    wrong = conf & (tab != q.reshape(64))
    return f"{int(right[ZIGZAG[:15]].sum())}/{int(wrong.sum())}"


def row(seed: int, size: int, mode: str, band: str, table: str, params: object) -> dict:
    pair = make_pair(
        seed,
        (size, size),
        ground_calibration=True,
        exposure_mode=mode,
        target_mean_dn=BANDS[band],
        incidence_deg=55.0,
        scene_type="mare" if seed % 2 else "highland",
    )
    q = jpeg.table(table).astype(np.float64)
    views = {"TC1": pair.tc1_dn, "TC2": pair.tc2_dn}
    labels = {"TC1": pair.tc1_label, "TC2": pair.tc2_label}
    true_cal = pair.calibrations
    onboard = {n: jpeg.compress(v, table, calibration=true_cal[n]) for n, v in views.items()}
    paper = {n: jpeg.compress(v, table) for n, v in views.items()}
    d_u = stereo.match_pair(views["TC1"], views["TC2"], params).disparity_px
    est_cal, exact, col = {}, [], []
    for n in views:
        k = radiometry_of(labels[n]).dn_per_count
        cal, _ = estimate_calibration(onboard[n], k, table=q)
        est_cal[n] = cal
        diff = cal.to_counts(onboard[n]) - true_cal[n].to_counts(onboard[n])
        exact.append(float(np.mean(diff == 0)))
        col.append(float(np.mean(diff - np.median(diff, axis=0)[None, :] == 0)))
    k1 = radiometry_of(labels["TC1"]).dn_per_count
    t_dn = estimate_table(onboard["TC1"])
    free = estimate_calibration(onboard["TC1"], k1)[0].to_counts(onboard["TC1"])
    t_free = cap_column_row(estimate_table(free, max_dn=1023))
    t_reg = estimate_table(est_cal["TC1"].to_counts(onboard["TC1"]), max_dn=1023)

    def cut(images: dict, d_c: np.ndarray, mask: np.ndarray, cal: dict | None) -> float:
        dq = {
            n: dequantize(images[n], q, calibration=None if cal is None else cal[n]) for n in views
        }
        d = stereo.match_pair(dq["TC1"], dq["TC2"], params).disparity_px
        m = mask & np.isfinite(d)
        return 100.0 * (1.0 - _sd(d, d_u, m) / _sd(d_c, d_u, m))

    out: dict = {"seed": seed, "mode": mode, "band": band, "table": table}
    for chain, images in (("onboard", onboard), ("paper", paper)):
        d_c = stereo.match_pair(images["TC1"], images["TC2"], params).disparity_px
        mask = np.isfinite(d_u) & np.isfinite(d_c)
        out[f"resid_sd_{chain}"] = _sd(d_c, d_u, mask)
        if chain == "onboard":
            out["cut_dn"] = cut(images, d_c, mask, None)
            out["cut_est"] = cut(images, d_c, mask, est_cal)
            out["cut_oracle"] = cut(images, d_c, mask, true_cal)
            dq1 = dequantize(onboard["TC1"], q, calibration=est_cal["TC1"])
            out["rms_ratio"] = float(
                np.sqrt(np.mean((dq1 - views["TC1"]) ** 2))
                / np.sqrt(np.mean((onboard["TC1"] - views["TC1"]) ** 2))
            )
        else:
            out["cut_paper"] = cut(images, d_c, mask, None)
    out["exact_pct"] = 100 * float(np.mean(exact))
    out["col_pct"] = 100 * float(np.mean(col))
    out["tab_dn"], out["tab_free"], out["tab_reg"] = (
        _table_score(t, q) for t in (t_dn, t_free, t_reg)
    )
    return out


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=320)
    ap.add_argument("--seeds", type=int, nargs="+", default=[1])
    ap.add_argument("--tables", nargs="+", default=["SF008S_A", "DRV_S050"])
    ap.add_argument("--modes", nargs="+", default=list(MODES))
    args = ap.parse_args(argv)
    params = stereo.MatchParams(threads=2)
    cols = (
        "seed mode band table resid_sd_onboard resid_sd_paper exact_pct col_pct tab_dn tab_free "
        "tab_reg cut_dn cut_est cut_oracle cut_paper rms_ratio"
    ).split()
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    t0 = time.time()
    for table in args.tables:
        for mode in args.modes:
            for band in BANDS:
                for seed in args.seeds:
                    r = row(seed, args.size, mode, band, table, params)
                    cells = [
                        f"{r[c]:.4f}" if c.startswith("resid") or c == "rms_ratio"
                        else f"{r[c]:.1f}" if isinstance(r[c], float) else str(r[c])
                        for c in cols
                    ]
                    print("| " + " | ".join(cells) + " |", flush=True)
    print(f"({time.time() - t0:.0f} s)", file=sys.stderr)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
