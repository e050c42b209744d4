"""Tiny synthetic tile datasets in the documented shard format (test helper, not a test).

Each toy "pair" is a small scene whose TC1 texture drives both the terrain detail and the
compression residual: ``residual`` = smooth noise modulated by the image texture, larger at low
DN and for coarse quantization tables; ``disp_c = disp_u + residual``. Shards also hold the
optional matcher ``quality`` plane. Shards, index.csv and stats.json follow ``docs/tiles.md``.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pandas as pd
from scipy import ndimage

TOY_TABLES = {"q10": 4, "q50": 12}  # name -> table scale (bigger = coarser)


def toy_scene(rng: np.random.Generator, size: int, scale: float, mean_dn: float) -> dict:
    """One toy (pair, table) scene of ``size`` x ``size`` px."""
    tex = ndimage.gaussian_filter(rng.normal(size=(size, size)), 1.5)
    tex /= tex.std() + 1e-9
    tc1 = np.clip(mean_dn * (1.0 + 0.25 * tex), 1.0, None).astype(np.float32)
    tc2r = (tc1 + rng.normal(0, 0.02 * mean_dn, tc1.shape)).astype(np.float32)
    yy, xx = np.mgrid[0:size, 0:size] / size
    disp_u = 3.0 + 2.0 * yy + 1.0 * np.sin(4 * xx) + 0.05 * tex  # terrain detail seen in tc1
    amp = 0.15 * (scale / 8.0) * np.sqrt(200.0 / mean_dn)
    noise = ndimage.gaussian_filter(rng.normal(size=(size, size)), 1.0)
    residual = amp * (noise / (noise.std() + 1e-9)) * (0.5 + np.abs(tex))
    disp_c = disp_u + residual
    disp_true = disp_u + rng.normal(0, 0.02, disp_u.shape)
    out = {
        "tc1": tc1,
        "tc2r": tc2r,
        "disp_c": disp_c.astype(np.float32),
        "disp_u": disp_u.astype(np.float32),
        "residual": residual.astype(np.float32),
        "disp_true": disp_true.astype(np.float32),
        "residual_true": (disp_c - disp_true).astype(np.float32),
        # no draw from rng here: the other arrays stay what they were before this plane
        "quality": np.clip(0.95 - 0.1 * np.abs(tex), 0.0, 1.0).astype(np.float32),
    }
    # a few invalid pixels
    hole = rng.random((size, size)) < 0.01
    for k in ("tc1", "disp_c", "residual", "residual_true"):
        out[k][hole] = np.nan
    return out


def write_toy_dataset(
    root: Path,
    pairs: tuple[str, ...] = ("pA", "pB", "pC", "pD"),
    test_pairs: tuple[str, ...] = ("pD",),
    tables: dict[str, int] | None = None,
    scene: int = 96,
    tile: int = 32,
    seed: int = 0,
) -> dict:
    """Write shards, index.csv and stats.json under ``root``; return their paths and frames."""
    tables = TOY_TABLES if tables is None else tables
    tiles_dir = Path(root) / "tiles"
    rows = []
    for ip, pair in enumerate(pairs):
        mean_dn = [80.0, 500.0, 900.0, 150.0, 250.0, 600.0][ip % 6]
        for table, scale in tables.items():
            sc = toy_scene(np.random.default_rng([seed, ip]), scene, scale, mean_dn)
            # compression noise differs per table: rescale the residual
            origins = [
                (r, c)
                for r in range(0, scene - tile + 1, tile)
                for c in range(0, scene - tile + 1, tile)
            ]
            arrays = {
                k: np.stack([v[r : r + tile, c : c + tile] for r, c in origins])
                for k, v in sc.items()
            }
            arrays["mask"] = (
                np.isfinite(arrays["tc1"])
                & np.isfinite(arrays["tc2r"])
                & np.isfinite(arrays["residual"])
                & np.isfinite(arrays["disp_c"])
            ).astype(np.uint8)
            arrays["rows"] = np.array([r for r, _ in origins], np.int32)
            arrays["cols"] = np.array([c for _, c in origins], np.int32)
            arrays["table_q"] = (np.arange(1, 65) * scale // 4 + 1).astype(np.int32)
            arrays["pair"] = np.array(pair)
            arrays["table"] = np.array(table)
            shard = f"shards/{pair}/{table}.npz"
            (tiles_dir / shard).parent.mkdir(parents=True, exist_ok=True)
            np.savez_compressed(tiles_dir / shard, **arrays)
            for k, (r, c) in enumerate(origins):
                m = arrays["mask"][k].astype(bool)
                rows.append(
                    {
                        "tile_id": f"{pair}/{table}/{r}_{c}",
                        "pair": pair,
                        "table": table,
                        "shard": shard,
                        "shard_index": k,
                        "row": r,
                        "col": c,
                        "mean_dn": float(np.nanmean(arrays["tc1"][k])),
                        "std_dn": float(np.nanstd(arrays["tc1"][k])),
                        "valid_fraction": float(m.mean()),
                        "residual_sd": float(np.std(arrays["residual"][k][m])),
                        "split": "test" if pair in test_pairs else "train",
                    }
                )
    index = pd.DataFrame(rows)
    index_csv = tiles_dir / "index.csv"
    index.to_csv(index_csv, index=False)
    dn, res = [], []
    for shard in index.loc[index["split"] == "train", "shard"].unique():
        with np.load(tiles_dir / shard) as d:
            m = d["mask"].astype(bool)
            dn.append(d["tc1"][m])
            res.append(d["residual"][m])
    dn_all, res_all = np.concatenate(dn), np.concatenate(res)
    stats = {
        "dn_median": float(np.median(dn_all)),
        "dn_log_mean": float(np.log(dn_all).mean()),
        "dn_log_std": float(np.log(dn_all).std()),
        "residual_mean": float(res_all.mean()),
        "residual_sd": float(res_all.std()),
        "tile_size": tile,
        "n_train": int((index["split"] == "train").sum()),
        "n_test": int((index["split"] == "test").sum()),
    }
    stats_json = tiles_dir / "stats.json"
    stats_json.write_text(json.dumps(stats))
    return {
        "index_csv": index_csv,
        "tiles_dir": tiles_dir,
        "stats_json": stats_json,
        "index": index,
        "stats": stats,
    }
