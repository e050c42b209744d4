"""Benchmark U-Net training / inference throughput and the crop pipeline on the CPU.

Run as ``.venv/bin/python benchmarks/train.py [--threads 2] [--steps 6] [--batch 8]``. Prints a
table of images/s for one AdamW training step (forward + backward + step) on 128 x 128 crops
and for inference on 256 x 256 tiles, for ``unet`` and ``unet_tablecond`` with the default and
a small channel set, plus crops/s of the data pipeline (feature computation of
:func:`kaguyadem.models.tiledata.tile_sample` on 256-px tiles). Timings on a shared machine are
noisy: the median of ``--steps`` timed steps after two warm-up steps is reported.
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np
import torch
from scipy import ndimage

from kaguyadem.models import build_model
from kaguyadem.models.tiledata import tile_sample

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


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--threads", type=int, default=2, help="torch threads (default 2)")
    parser.add_argument("--steps", type=int, default=6, help="timed steps (default 6)")
    parser.add_argument("--batch", type=int, default=8, help="batch size (default 8)")
    args = parser.parse_args()
    torch.set_num_threads(args.threads)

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
