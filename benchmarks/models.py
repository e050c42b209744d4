"""Benchmark the learned residual models on the CPU: size, training step and inference time.

Run as ``.venv/bin/python benchmarks/models.py [--threads 2] [--steps 3] [--paper-256]``.
Prints one row per model: trainable parameters, seconds per AdamW training step (forward +
backward + step + the model's ``after_step``) for a batch of 4 crops of 128 x 128 and 256 x
256, and seconds of inference per 256 x 256 tile. Models: ``unet`` (default config, if its
module imports), ``diffusion`` demo and paper presets, ``stereonet``.

Diffusion inference is timed as one denoising step of the K = ``n_samples`` batch (one UNet
call on K x 256 x 256) and reported per tile for the preset's default sampler
(``steps`` x that time) and for the paper's 1000-step DDPM. The paper preset is trained for
one step only (``--steps`` is ignored) and at 256 x 256 only with ``--paper-256`` (~1-2 min a
step on 2 cores). Timings on a shared machine are noisy: the median of the timed repeats
after one warm-up is reported.
"""

from __future__ import annotations

import argparse
import statistics
import time
import warnings
from collections.abc import Callable
from typing import Any

import torch

from kaguyadem.learn.models import build_model

BATCH = 4


def _median_time(fn: Callable[[], Any], repeat: int, warmup: int = 1) -> float:
    for _ in range(warmup):
        fn()
    times = []
    for _ in range(repeat):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def _batch(b: int, size: int) -> dict[str, torch.Tensor | None]:
    g = torch.Generator().manual_seed(0)
    return {
        "cond": torch.randn(b, 4, size, size, generator=g),
        "mask": torch.ones(b, 1, size, size),
        "table": None,
        "target": torch.randn(b, 1, size, size, generator=g),
    }


def _train_step_time(model: torch.nn.Module, size: int, repeat: int, warmup: int = 1) -> float:
    opt = torch.optim.AdamW(model.parameters(), 1e-4)
    batch = _batch(BATCH, size)
    model.train()

    def step() -> None:
        loss = model.training_loss(batch)
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        model.after_step()

    return _median_time(step, repeat, warmup)


def _predict_time(model: torch.nn.Module, repeat: int, **kw: Any) -> float:
    batch = _batch(1, 256)
    model.eval()
    return _median_time(lambda: model.predict(batch, **kw), repeat)


def _diffusion_step_time(model: Any, repeat: int) -> float:
    """Seconds of one denoising network call for the K samples of one 256 x 256 tile."""
    k = int(model.config["n_samples"])
    batch = _batch(1, 256)
    cond, mask, _ = model._prepare(batch)
    cond, mask = cond.repeat(k, 1, 1, 1), mask.repeat(k, 1, 1, 1)
    x = torch.randn(k, 1, 256, 256)
    t = torch.full((k,), 500, dtype=torch.long)
    model.eval()
    with torch.no_grad():
        return _median_time(lambda: model.eps(x, t, cond, mask, use_ema=False), repeat)


def main() -> None:
    """Parse the arguments, time every model and print the table."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--steps", type=int, default=3, help="timed repeats per measurement")
    ap.add_argument("--paper-256", action="store_true", help="also train the paper preset at 256")
    args = ap.parse_args()
    torch.set_num_threads(args.threads)
    warnings.simplefilter("ignore")
    rows: list[tuple[str, int, str, str, str, str]] = []

    def fmt(v: float | None) -> str:
        return "-" if v is None else f"{v:.3g}"

    try:
        torch.manual_seed(0)
        unet = build_model("unet", {})
        rows.append(
            (
                "unet",
                unet.n_parameters(),
                fmt(_train_step_time(unet, 128, args.steps)),
                fmt(_train_step_time(unet, 256, args.steps)),
                fmt(_predict_time(unet, args.steps)),
                "default config",
            )
        )
    except ImportError as exc:  # the unet module is optional here
        rows.append(("unet", 0, "-", "-", "-", f"not importable: {exc}"))

    for preset in ("demo", "paper"):
        torch.manual_seed(0)
        model = build_model("diffusion", {"preset": preset})
        paper = preset == "paper"
        rep = 1 if paper else args.steps
        t128 = _train_step_time(model, 128, rep, warmup=0 if paper else 1)
        t256 = (
            _train_step_time(model, 256, rep, warmup=0 if paper else 1)
            if (not paper or args.paper_256)
            else None
        )
        step = _diffusion_step_time(model, rep)
        n_steps, k = int(model.config["steps"]), int(model.config["n_samples"])
        rows.append(
            (
                f"diffusion/{preset}",
                model.n_parameters(),
                fmt(t128),
                fmt(t256),
                fmt(step * n_steps),
                f"{model.config['sampler']}-{n_steps}, K={k}: {step:.3g} s/step; "
                f"ddpm-1000 {step * 1000:.0f} s/tile",
            )
        )
        del model

    torch.manual_seed(0)
    stereo = build_model("stereonet", {"residual_sd": 0.2})
    rows.append(
        (
            "stereonet",
            stereo.n_parameters(),
            fmt(_train_step_time(stereo, 128, args.steps)),
            fmt(_train_step_time(stereo, 256, args.steps)),
            fmt(_predict_time(stereo, args.steps)),
            f"iters={stereo.config['iters']}, downsample={stereo.config['downsample']}",
        )
    )

    print(f"CPU, {args.threads} threads, batch {BATCH}; seconds (median of {args.steps})")
    head = ("model", "params", "train128 s", "train256 s", "infer256 s/tile", "note")
    print(f"{head[0]:<17} {head[1]:>11} {head[2]:>11} {head[3]:>11} {head[4]:>15}  {head[5]}")
    for name, n, a, b, c, note in rows:
        print(f"{name:<17} {n:>11,} {a:>11} {b:>11} {c:>15}  {note}")


if __name__ == "__main__":
    main()
