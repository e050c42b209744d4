"""Benchmark U-Net training: throughput on the CPU, and what a budget learns in the paper's regime.

Throughput: ``.venv/bin/python benchmarks/train.py [--threads 2] [--steps 6] [--batch 8]``. Prints a
table of images/s for one AdamW training step (forward + backward + step) on 128 x 128 crops
and for inference on 256 x 256 tiles, for ``unet`` and ``unet_tablecond`` with the default and
a small channel set, plus crops/s of the data pipeline (feature computation of
:func:`kaguyadem.learn.models.tiledata.tile_sample` on 256-px tiles). Timings on a shared machine are
noisy: the median of ``--steps`` timed steps after two warm-up steps is reported.

Learning in the paper's regime: ``benchmarks/train.py --regime DIR [--size 768] [--budget-s 60]
[--methods unet,unet_tablecond] [--config JSON]``. Builds four synthetic dark-highland scenes
(:func:`kaguyadem.scene.synth.make_pair` seeds 1-4, ``target_mean_dn=200``, incidence 45 deg),
compresses both images with SF008S_A, matches the uncompressed and the compressed pair with
relaxed filters (``converge_px=1``, ``min_texture_snr=0``) and cuts 128-px tiles with the
matcher's quality and sigma planes: seeds 1 and 2 train (stride 64), seed 4 validates, seed 3
is the test scene (stride 128). Each method then trains for ``--budget-s`` seconds and is
scored on the test scene's tiles: r, R^2 (1 - var(r - r_hat) / var(r)), the cut of the
error SD and the slope of r_hat on r, over all valid pixels and over the clean ones
(:func:`kaguyadem.learn.tiles.clean_mask`); ``lpf`` is scored beside. Results go to
``DIR/results.json``.
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import numpy as np
import torch
from scipy import ndimage

from kaguyadem.learn.models import build_model
from kaguyadem.learn.models.tiledata import tile_sample

STATS = {"dn_median": 300.0, "dn_log_mean": 5.6, "dn_log_std": 0.6, "residual_sd": 0.2}
CHANNELS = {"default": (24, 48, 96, 192), "small": (16, 32, 64, 128)}


def _median_time(fn, steps: int, warmup: int = 2) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(steps):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _model_rates(method: str, channels, batch: int, steps: int) -> tuple[int, float, float]:
    torch.manual_seed(0)
    model = build_model(method, {"channels": list(channels)})
    opt = torch.optim.AdamW(model.parameters(), 1e-3)
    table = torch.log(torch.arange(1, 65).float()).expand(batch, 64).contiguous()
    train_batch = {
        "cond": torch.randn(batch, 4, 128, 128),
        "mask": torch.ones(batch, 1, 128, 128),
        "table": table,
        "target": torch.randn(batch, 1, 128, 128),
    }

    def step() -> None:
        loss = model.training_loss(train_batch)
        opt.zero_grad()
        loss.backward()
        opt.step()

    t_train = _median_time(step, steps)
    infer_batch = {
        "cond": torch.randn(batch, 4, 256, 256),
        "mask": torch.ones(batch, 1, 256, 256),
        "table": table,
    }
    t_infer = _median_time(lambda: model.predict(infer_batch), max(2, steps // 2), warmup=1)
    return model.n_parameters(), batch / t_train, batch / t_infer


def _pipeline_rate(n: int = 64) -> float:
    rng = np.random.default_rng(0)
    size = 256
    tex = ndimage.gaussian_filter(rng.normal(size=(4, size, size)), (0, 1.5, 1.5))
    arrays = {
        "tc1": (300 + 500 * tex).clip(5, None).astype(np.float32),
        "tc2r": (300 + 500 * tex).clip(5, None).astype(np.float32),
        "disp_c": rng.normal(size=(4, size, size)).astype(np.float32),
        "residual": rng.normal(size=(4, size, size)).astype(np.float32),
        "mask": np.ones((4, size, size), np.uint8),
        "table_q": np.arange(1, 65, dtype=np.int32),
    }
    t0 = time.perf_counter()
    for i in range(n):
        tile_sample(arrays, i % 4, STATS, 64, 64, 128, flip_lines=bool(i % 2))
    return n / (time.perf_counter() - t0)


# --- learning in the paper's regime -----------------------------------------------------------
REGIME_ROLES = {1: "train", 2: "train", 4: "val", 3: "test"}
REGIME_TABLE = "SF008S_A"


def regime_scene(seed: int, size: int) -> dict[str, np.ndarray]:
    """One dark-highland scene: compressed images, both disparities, quality and sigma."""
    from kaguyadem import stereo
    from kaguyadem.compression import jpeg
    from kaguyadem.scene import synth

    pair = synth.make_pair(
        seed, (size, size), scene_type="highland", target_mean_dn=200.0, incidence_deg=45.0
    )
    tc1_c = jpeg.compress(pair.tc1_dn, REGIME_TABLE)
    tc2_c = jpeg.compress(pair.tc2_dn, REGIME_TABLE)
    relaxed = {"converge_px": 1.0, "min_texture_snr": 0.0, "threads": 2}
    res_u = stereo.match_pair(pair.tc1_dn, pair.tc2_dn, **relaxed)
    res_c = stereo.match_pair(tc1_c, tc2_c, **relaxed)
    return {
        "tc1_c": tc1_c,
        "tc2_c": tc2_c,
        "disp_u": res_u.disparity_px,
        "disp_c": res_c.disparity_px,
        "quality": res_c.quality,
        "sigma_px": res_c.sigma_px,
        "table_q": jpeg.table(REGIME_TABLE).reshape(64),
    }


def regime_tiles(out: Path, size: int, tile: int = 128) -> tuple:
    """Write the regime's shards, ``index.csv`` and ``stats.json`` under ``out``."""
    import json

    import pandas as pd

    from kaguyadem.learn import tiles

    frames = []
    for seed, role in REGIME_ROLES.items():
        sc = regime_scene(seed, size)
        arrays, _ = tiles.make_tiles(
            sc["tc1_c"],
            sc["tc2_c"],
            sc["disp_c"],
            sc["disp_u"],
            size=tile,
            stride=tile if role == "test" else tile // 2,
            min_valid_fraction=0.7,
            table_q=sc["table_q"],
            pair=f"s{seed}",
            table=REGIME_TABLE,
            quality=sc["quality"],
            sigma_px=sc["sigma_px"],
        )
        shard = f"s{seed}/{REGIME_TABLE}.npz"
        tiles.write_shard(out / shard, arrays)
        rows = tiles.tile_rows(arrays, shard)
        rows["split"] = role
        frames.append(rows)
    index = pd.concat(frames, ignore_index=True)
    index.to_csv(out / "index.csv", index=False)
    stats = tiles.compute_stats(index, out, tile)
    (out / "stats.json").write_text(json.dumps(stats))
    return index, stats


def score(residual: np.ndarray, predicted: np.ndarray, quality: np.ndarray) -> dict:
    """r, R^2, SD cut and slope over all valid pixels and over the clean ones."""
    from kaguyadem.learn.tiles import clean_mask

    out = {}
    ok = np.isfinite(residual) & np.isfinite(predicted)
    for name, keep in (("all", ok), ("clean", ok & clean_mask(residual, quality))):
        r, p = residual[keep].astype(np.float64), predicted[keep].astype(np.float64)
        e = r - p
        out[name] = {
            "r": float(np.corrcoef(r, p)[0, 1]) if p.std() > 0 else 0.0,
            "r2": float(1 - e.var() / r.var()),
            "sd_cut": float(1 - e.std() / r.std()),
            "slope": float(np.cov(p, r)[0, 1] / r.var()),
            "n": int(keep.sum()),
        }
    return out


def regime_predict(model, tiles_dir: Path, test, stats) -> tuple[np.ndarray, ...]:
    """Residual, prediction (px) and quality of every test tile (features from the shards)."""
    from kaguyadem.learn.models.features import residual_to_px
    from kaguyadem.learn.models.tiledata import ShardCache, tile_sample
    from kaguyadem.learn.train_loop import collate

    cache = ShardCache(tiles_dir, 1)
    res, pred, qual = [], [], []
    for row in test.itertuples(index=False):
        arrays = cache.get(str(row.shard))
        k = int(row.shard_index)
        m = arrays["mask"][k].astype(bool)
        if model == "lpf":
            from kaguyadem.learn.models.lpf import lpf_residual

            p = lpf_residual(arrays["disp_c"][k])
        else:
            with torch.no_grad():
                batch = collate([tile_sample(arrays, k, stats)])
                p = residual_to_px(model.predict(batch)["residual"][0, 0], stats)
        res.append(np.where(m, arrays["residual"][k], np.nan))
        pred.append(p)
        qual.append(arrays["quality"][k])
    return np.stack(res), np.stack(pred), np.stack(qual)


def regime(args: argparse.Namespace) -> None:
    """Build the regime's tiles (or reuse them), train each method, score the test scene."""
    import json

    from kaguyadem.learn.train import train
    from kaguyadem.learn.train_io import load_model

    out = Path(args.regime)
    tiles_dir = out / "tiles"
    if (tiles_dir / "index.csv").is_file():
        import pandas as pd

        index = pd.read_csv(tiles_dir / "index.csv")
        stats = json.loads((tiles_dir / "stats.json").read_text())
    else:
        t0 = time.perf_counter()
        index, stats = regime_tiles(tiles_dir, args.size)
        print(
            f"tiles in {time.perf_counter() - t0:.0f} s: {index['split'].value_counts().to_dict()}"
        )
    test = index[index["split"] == "test"]
    results = {"lpf": score(*regime_predict("lpf", tiles_dir, test, stats))}
    print("lpf", json.dumps(results["lpf"]), flush=True)
    for method in [m for m in args.methods.split(",") if m]:
        cfg = {"epochs": 10_000, "time_budget_min": args.budget_s / 60.0, **json.loads(args.config)}
        t0 = time.perf_counter()
        res = train(
            method,
            tiles_dir / "index.csv",
            tiles_dir,
            tiles_dir / "stats.json",
            out / method,
            config=cfg,
            threads=args.threads,
            device="cpu",
            progress=False,
            resume=False,
        )
        wall = time.perf_counter() - t0
        model, meta = load_model(out / method)
        results[method] = score(*regime_predict(model, tiles_dir, test, stats))
        results[method]["train"] = {
            "wall_s": wall,
            "steps": meta["train"]["global_step"],
            "stopped": res.stopped,
            "val": meta["train"]["val"],
        }
        print(method, json.dumps(results[method]), flush=True)
    (out / "results.json").write_text(json.dumps(results, indent=1))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    parser.add_argument("--steps", type=int, default=6, help="timed steps (default 6)")
    parser.add_argument("--batch", type=int, default=8, help="batch size (default 8)")
    parser.add_argument("--regime", default=None, help="folder: run the regime benchmark")
    parser.add_argument("--size", type=int, default=768, help="regime scene size (px)")
    parser.add_argument("--budget-s", type=float, default=60.0, help="regime training budget")
    parser.add_argument("--methods", default="unet,unet_tablecond", help="regime methods")
    parser.add_argument("--config", default="{}", help="regime training config (JSON)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)
    if args.regime:
        regime(args)
        return

    print(f"torch {torch.__version__}, {torch.get_num_threads()} threads, batch {args.batch}")
    print(
        f"{'method':<15} {'channels':<10} {'params':>9} {'train img/s (128^2)':>20} "
        f"{'infer img/s (256^2)':>20}"
    )
    for method in ("unet", "unet_tablecond"):
        for name, channels in CHANNELS.items():
            n, train_rate, infer_rate = _model_rates(method, channels, args.batch, args.steps)
            print(f"{method:<15} {name:<10} {n:>9,d} {train_rate:>20.1f} {infer_rate:>20.1f}")
    print(
        f"crop pipeline (features of 128^2 crops from 256^2 tiles): {_pipeline_rate():.0f} crops/s"
    )


if __name__ == "__main__":
    main()
