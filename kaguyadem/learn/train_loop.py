"""The training loop's parts: config, learning rate, batches, validation, the steps.

:func:`kaguyadem.learn.train.train` runs them in order (see its module docstring for the files
and the rules of resuming): :func:`setup_model`, :func:`training_tiles`,
:func:`make_optimizer`, :func:`crop_stream`, :func:`resume_state`, :func:`validation_batches`,
:func:`kaguyadem.learn.train_val.validate_untrained`, :func:`run_epoch` (per epoch) and
:func:`finish`.
"""

from __future__ import annotations

import logging
import math
import random
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch

from ..errors import ConfigError
from .models import LEARNED, build_model, model_class
from .models.base import ResidualModel
from .models.tiledata import (
    ShardCache,
    TileCropStream,
    split_train_val,
    steps_per_epoch,
    tile_sample,
)
from .train_io import (
    EMA,
    FORMAT_CHECKPOINT,
    checkpoint_meta,
    checkpoint_paths,
    load_checkpoint,
    plot_loss,
    save_model,
    stale_reason,
    write_log,
)
from .train_state import Loop, RunState
from .train_val import consider_best, to_device, validate_ema

log = logging.getLogger("kaguyadem.learn.train")

#: Training defaults; a model class's ``default_train_config`` and the user's config override.
DEFAULT_TRAIN_CONFIG: dict[str, Any] = {
    "epochs": 10,
    "batch": 8,
    "lr": 1e-3,
    "min_lr_fraction": 0.02,
    "schedule": "cosine",  # or "const"
    "warmup_steps": 50,
    "weight_decay": 1e-4,
    "grad_clip": 1.0,
    "ema_decay": 0.999,  # 0 disables the EMA
    "crop": 128,
    "crops_per_tile": 1,
    "crop_align": 8,
    "min_valid_fraction": 0.5,
    "flip_lines": True,
    "flip_samples": True,
    "max_steps_per_epoch": None,
    "time_budget_min": None,
    # the model file holds the weights of the validation with the highest R^2 (the untrained
    # model, validated before the first step, included); False: the last epoch's
    "keep_best": True,
    # ... and later weights replace the selected ones only if their validation R^2 is higher
    # by more than this (a gain at the validation pair's noise level is not kept)
    "keep_best_min_gain": 0.005,
    "val_fraction": 0.1,
    "max_val_tiles": 32,
    "clean_max_mad": 5.0,  # loss mask: |r - median| <= this x 1.4826 MAD (inf: off)
    "clean_min_quality": 0.55,  # loss mask: matcher ZNCC >= this (None: off)
    "tables": None,  # restrict training to these table names
    "seed": 0,
    "amp": "auto",  # bf16 autocast: "auto" = on CUDA only; True / False
    "shard_cache": 3,
    "num_workers": 0,
    "model": {},  # model constructor config
}


@dataclass
class TrainResult:
    """Outcome of :func:`train`."""

    out_dir: Path
    model_path: Path
    meta_path: Path
    epochs_done: int
    train_loss: float
    val_loss: float
    images_per_s: float
    seconds: float
    stopped: str  # "epochs", "time_budget" or "already_done"
    log: pd.DataFrame = field(default_factory=pd.DataFrame)


#: Accepted spellings of training options (model files may use them in default_train_config).
ALIASES: dict[str, str] = {"batch_size": "batch", "crop_size": "crop"}


def _canonical(cfg: Mapping[str, Any]) -> dict[str, Any]:
    return {ALIASES.get(k, k): v for k, v in cfg.items()}


def resolve_config(
    method: str, config: Mapping[str, Any] | None, model: ResidualModel | None = None
) -> dict[str, Any]:
    """Full training config: defaults < the model's ``default_train_config`` < ``config``.

    The model's defaults are the class attribute, or the instance attribute when ``model`` is
    given. Keys the trainer does not know are ignored when they come from a model's defaults
    and refused (:class:`ConfigError`) when they come from ``config``.
    """
    if method not in LEARNED:
        raise ConfigError(
            f"method {method!r} is not trainable (learned methods: {', '.join(LEARNED)})"
        )
    source = model if model is not None else model_class(method)
    cfg = dict(DEFAULT_TRAIN_CONFIG)
    model_defaults = _canonical(getattr(source, "default_train_config", {}) or {})
    cfg.update({k: v for k, v in model_defaults.items() if k in DEFAULT_TRAIN_CONFIG})
    user = _canonical(config or {})
    unknown = sorted(set(user) - set(DEFAULT_TRAIN_CONFIG))
    if unknown:
        raise ConfigError(f"unknown training option(s) for {method}: {', '.join(unknown)}")
    cfg.update(user)
    cfg["model"] = dict(cfg.get("model") or {})
    if cfg["schedule"] not in ("cosine", "const"):
        raise ConfigError(f"schedule must be 'cosine' or 'const', got {cfg['schedule']!r}")
    return cfg


def has_own_ema(model: ResidualModel) -> bool:
    """True when the model overrides :meth:`ResidualModel.after_step` (it keeps its own EMA)."""
    return type(model).after_step is not ResidualModel.after_step


def pick_device(device: str = "auto") -> torch.device:
    """``"auto"`` -> CUDA when available, else CPU; otherwise ``torch.device(device)``."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(device)


def seed_everything(seed: int) -> None:
    """Seed python, numpy and torch."""
    random.seed(seed)
    np.random.seed(seed % (2**32))
    torch.manual_seed(seed)


def learning_rate(cfg: Mapping[str, Any], step: int, total_steps: int, elapsed_s: float) -> float:
    """Learning rate at optimizer step ``step`` (warmup, then cosine or constant)."""
    lr = float(cfg["lr"])
    warm = int(cfg.get("warmup_steps") or 0)
    factor = min(1.0, (step + 1) / warm) if warm > 0 else 1.0
    if cfg["schedule"] == "cosine":
        progress = step / max(1, total_steps)
        budget = cfg.get("time_budget_min")
        if budget:
            progress = max(progress, elapsed_s / (60.0 * float(budget)))
        progress = min(1.0, progress)
        lo = float(cfg.get("min_lr_fraction", 0.0))
        factor *= lo + (1.0 - lo) * 0.5 * (1.0 + math.cos(math.pi * progress))
    return lr * factor


# --- batches and validation ------------------------------------------------------------------
def collate(samples: list[dict[str, Any]]) -> dict[str, Any]:
    """Stack the tensors of samples; other values (``aux_names``) are taken from the first."""
    return {
        k: torch.stack([s[k] for s in samples]) if torch.is_tensor(v) else v
        for k, v in samples[0].items()
    }


def _clean_kw(cfg: Mapping[str, Any]) -> dict[str, Any]:
    q = cfg.get("clean_min_quality")
    return {
        "clean_max_mad": float(cfg["clean_max_mad"]),
        "clean_min_quality": None if q is None else float(q),
    }


def validation_batches(
    val: pd.DataFrame, tiles_dir: Path, stats: Mapping[str, Any], cfg: Mapping[str, Any]
) -> list[dict[str, Any]]:
    """Full-tile validation batches (no augmentation) of at most ``max_val_tiles`` tiles
    spread evenly over ``val``, held in memory."""
    if val.empty:
        return []
    n = min(len(val), int(cfg["max_val_tiles"]))
    pick = np.unique(np.linspace(0, len(val) - 1, n).round().astype(int))
    rows = val.iloc[pick].sort_values(["shard", "shard_index"], kind="stable")
    cache = ShardCache(tiles_dir, int(cfg["shard_cache"]))
    samples = [
        tile_sample(cache.get(str(r.shard)), int(r.shard_index), stats, **_clean_kw(cfg))
        for r in rows.itertuples(index=False)
    ]
    b = int(cfg["batch"])
    return [collate(samples[i : i + b]) for i in range(0, len(samples), b)]


# --- the steps of train() --------------------------------------------------------------------
def setup_model(
    method: str, config: Mapping[str, Any] | None, threads: int | None, device: str
) -> tuple[ResidualModel, dict[str, Any], torch.device, bool]:
    """Seeded model on its device, the resolved config (with the model's instance defaults),
    the device and whether bf16 autocast is on."""
    cfg = resolve_config(method, config)
    if threads:
        torch.set_num_threads(int(threads))
    dev = pick_device(device)
    seed_everything(int(cfg["seed"]))
    model = build_model(method, cfg["model"]).to(dev)
    model.train()
    cfg = resolve_config(method, config, model)  # instance defaults (e.g. a preset) apply
    amp = (dev.type == "cuda") if cfg["amp"] == "auto" else bool(cfg["amp"])
    return model, cfg, dev, amp


def training_tiles(
    index: pd.DataFrame, stats: Mapping[str, Any], cfg: Mapping[str, Any], where: Any = None
) -> tuple[pd.DataFrame, pd.DataFrame]:
    """Training and validation tiles: the ``val`` split when the index has one (whole
    held-out pairs; training keeps every ``train`` tile), else :func:`split_train_val`."""
    tables = cfg["tables"]
    if (index["split"] == "val").any():

        def pick(split: str) -> pd.DataFrame:
            t = index[index["split"] == split]
            if tables:
                t = t[t["table"].isin([str(x) for x in tables])]
            return t.sort_values("tile_id", kind="stable").reset_index(drop=True)

        train_tiles, val_tiles = pick("train"), pick("val")
    else:
        train_tiles, val_tiles = split_train_val(
            index,
            float(cfg["val_fraction"]),
            int(cfg["seed"]),
            tables,
            tile_size=int(stats.get("tile_size", 256)),
        )
    if train_tiles.empty:
        raise ConfigError("no training tiles (split 'train' is empty for these tables)", where)
    return train_tiles, val_tiles


def make_optimizer(
    model: ResidualModel, cfg: Mapping[str, Any]
) -> tuple[torch.optim.Optimizer, EMA | None]:
    """AdamW (no weight decay on biases and norms) and the generic EMA (or None)."""
    decay_params = [p for _, p in model.named_parameters() if p.ndim > 1]
    other_params = [p for _, p in model.named_parameters() if p.ndim <= 1]
    opt = torch.optim.AdamW(
        [
            {"params": decay_params, "weight_decay": float(cfg["weight_decay"])},
            {"params": other_params, "weight_decay": 0.0},
        ],
        lr=float(cfg["lr"]),
    )
    use_ema = float(cfg["ema_decay"]) > 0 and not has_own_ema(model)
    return opt, (EMA(model, cfg["ema_decay"]) if use_ema else None)


def crop_stream(
    train_tiles: pd.DataFrame, tiles_dir: Path, stats: Mapping[str, Any], cfg: Mapping[str, Any]
) -> tuple[TileCropStream, int]:
    """The augmented crop stream of the training tiles and its optimizer steps per epoch."""
    stream = TileCropStream(
        train_tiles,
        tiles_dir,
        stats,
        crop=int(cfg["crop"]),
        crops_per_tile=int(cfg["crops_per_tile"]),
        min_valid_fraction=float(cfg["min_valid_fraction"]),
        align=int(cfg["crop_align"]),
        flip_lines=bool(cfg["flip_lines"]),
        flip_samples=bool(cfg["flip_samples"]),
        seed=int(cfg["seed"]),
        shard_cache=int(cfg["shard_cache"]),
        **_clean_kw(cfg),
    )
    batch = int(cfg["batch"])
    n_steps = steps_per_epoch(len(stream), batch, cfg["max_steps_per_epoch"])
    stream.max_samples = n_steps * batch
    return stream, n_steps


def resume_state(
    out: Path,
    resume: bool | str,
    method: str,
    model: ResidualModel,
    opt: torch.optim.Optimizer,
    ema: EMA | None,
    data_fp: str,
    epochs: int,
    budget_s: float | None,
) -> tuple[RunState, dict[str, Any] | None]:
    """The run state, from ``out``'s checkpoint when it is continued (see :func:`train`)."""
    if resume not in (True, False, "auto"):
        raise ConfigError(f"resume must be True, False or 'auto', not {resume!r}")
    state = RunState()
    meta = checkpoint_meta(out) if resume else None
    if meta is not None and resume == "auto":
        why = stale_reason(meta, method, model, data_fp, epochs, budget_s)
        if why is not None:  # set it aside: this run trains afresh
            log.warning("%s: %s; training afresh", checkpoint_paths(out)[1], why)
            for path in checkpoint_paths(out):
                path.unlink(missing_ok=True)
            meta = None
    if meta is not None:
        state.best_state = load_checkpoint(out, meta, method, model, opt, ema, data_fp)
        state.best = dict(meta.get("best") or {}) if state.best_state is not None else {}
        state.epoch = int(meta["epoch"])
        state.global_step = int(meta["global_step"])
        state.elapsed_prev_s = float(meta.get("elapsed_s", 0.0))
        state.log_rows = list(meta.get("log", []))
        state.val = dict(meta.get("val") or {})
    state.already_done = state.epoch >= epochs or (
        budget_s is not None and state.elapsed_prev_s >= budget_s
    )
    if state.already_done and meta is not None:
        # keep why the training ended: a rerun must not change the model's metadata
        state.stopped = str(meta.get("stopped") or "epochs")
    return state, meta


def run_epoch(loop: Loop, state: RunState) -> dict[str, Any]:
    """Train one epoch (or until the time budget ends), validate; return its log row."""
    from tqdm.auto import tqdm

    cfg, model, epochs = loop.cfg, loop.model, int(loop.cfg["epochs"])
    loop.stream.set_epoch(state.epoch)
    torch.manual_seed(int(cfg["seed"]) * 100_003 + state.epoch + 1)
    t0 = time.perf_counter()
    loss_sum, n_images, lr = 0.0, 0, float(cfg["lr"])
    bar = tqdm(
        total=loop.n_steps,
        desc=f"{loop.method} {state.epoch + 1}/{epochs}",
        disable=not loop.progress,
        leave=False,
        dynamic_ncols=True,
    )
    for b in loop.loader:
        lr = learning_rate(
            cfg, state.global_step, loop.total_steps, state.elapsed_s + time.perf_counter() - t0
        )
        for g in loop.opt.param_groups:
            g["lr"] = lr
        b = to_device(b, loop.dev)
        with torch.autocast(loop.dev.type, torch.bfloat16, enabled=loop.amp):
            loss = model.training_loss(b)
        loop.opt.zero_grad(set_to_none=True)
        loss.backward()
        if cfg["grad_clip"]:
            torch.nn.utils.clip_grad_norm_(model.parameters(), float(cfg["grad_clip"]))
        loop.opt.step()
        model.after_step()
        state.global_step += 1
        if loop.ema is not None:
            loop.ema.update(model, state.global_step)
        n = int(b["cond"].shape[0])
        loss_sum += float(loss.detach()) * n
        n_images += n
        bar.update(1)
        bar.set_postfix(loss=f"{loss_sum / n_images:.4f}", lr=f"{lr:.2e}")
        if (
            loop.budget_s is not None
            and state.elapsed_s + time.perf_counter() - t0 >= loop.budget_s
        ):
            state.stopped = "time_budget"
            break
    bar.close()
    train_seconds = time.perf_counter() - t0
    state.val = validate_ema(loop)
    epoch_seconds = time.perf_counter() - t0
    state.run_s += epoch_seconds
    ips = n_images / max(train_seconds, 1e-9)
    row = {
        "epoch": state.epoch + 1,
        "train_loss": loss_sum / max(n_images, 1),
        "val_loss": state.val["loss"],
        "val_r": state.val["r"],
        "val_slope": state.val["slope"],
        "lr": lr,
        "seconds": round(epoch_seconds, 3),
        "images_per_s": round(ips, 3),
    }
    state.log_rows.append(row)
    state.epoch += 1
    consider_best(loop, state)
    if loop.progress:
        print(
            f"{loop.method} epoch {row['epoch']}/{epochs}: train {row['train_loss']:.4f} "
            f"val {row['val_loss']:.4f} r {row['val_r']:.3f} slope {row['val_slope']:.3f} "
            f"lr {lr:.2e} {ips:.1f} images/s ({loop.dev.type})",
            flush=True,
        )
    return row


def checkpoint_meta_of(
    loop: Loop, state: RunState, data_fp: str, tables: list[str], n_tiles: tuple[int, int]
) -> dict[str, Any]:
    last = state.log_rows[-1] if state.log_rows else {}
    return {
        "format": FORMAT_CHECKPOINT,
        "method": loop.method,
        "model_config": loop.model.config,
        "train_config": loop.cfg,
        "data_fingerprint": data_fp,
        "epoch": state.epoch,
        "global_step": state.global_step,
        "elapsed_s": state.elapsed_s,
        "stopped": state.stopped,
        "log": state.log_rows,
        "val": state.val,
        "best": state.best,
        "tables": tables,
        "n_train_tiles": n_tiles[0],
        "n_val_tiles": n_tiles[1],
        "train_loss": last.get("train_loss"),
        "val_loss": last.get("val_loss"),
    }


def finish(
    out: Path,
    loop: Loop,
    state: RunState,
    stats: Mapping[str, Any],
    tables: list[str],
    train_tiles: pd.DataFrame,
    val_tiles: pd.DataFrame,
) -> TrainResult:
    """Write the log, the loss plot and the model files; the :class:`TrainResult`."""
    frame = write_log(out, state.log_rows)
    if state.log_rows:
        plot_loss(out / "loss.png", frame, title=loop.method)
    final_state = loop.ema.state_with(loop.model) if loop.ema is not None else None
    selected = {"epoch": state.epoch, "val": state.val, "rule": "last epoch"}
    if loop.cfg.get("keep_best", True) and state.best_state is not None:
        final_state = state.best_state
        selected = {**state.best, "rule": "highest validation R^2"}
    val = selected["val"]
    last = state.log_rows[-1] if state.log_rows else {}
    slope, r = val.get("slope"), val.get("r")
    # a calibrated predictor (E[target | prediction] = prediction) has slope = r^2 < 1: the
    # issue's "slope >= 0.5" needs r >= 0.71; "collapsed" = less than half the calibrated
    # amplitude (shrunk towards zero)
    finite = slope is not None and r is not None and np.isfinite(slope) and np.isfinite(r)
    info = {
        "epoch": state.epoch,
        "stats": dict(stats),
        "tables": tables,
        "ema": loop.ema is not None,
        "train": {
            "config": loop.cfg,
            "device": loop.dev.type,
            "amp": loop.amp,
            "threads": torch.get_num_threads(),
            "n_train_tiles": len(train_tiles),
            "n_val_tiles": len(val_tiles),
            "train_pairs": sorted(train_tiles["pair"].astype(str).unique()),
            "val_pairs": sorted(val_tiles["pair"].astype(str).unique()),
            "steps_per_epoch": loop.n_steps,
            "global_step": state.global_step,
            "seconds": state.elapsed_s,
            "stopped": state.stopped,
            "train_loss": last.get("train_loss"),
            "val_loss": last.get("val_loss"),
            "val": val,
            "last_val": state.val,
            "selected_epoch": selected["epoch"],
            "selected_by": selected["rule"],
            "slope_at_least_0_5": bool(finite and slope >= 0.5),
            "collapsed": bool(finite and slope < 0.5 * r * r),
            "images_per_s": last.get("images_per_s"),
        },
    }
    st_path, js_path = save_model(out, loop.model, info, final_state)
    if info["train"]["collapsed"]:
        log.warning(
            "%s: validation slope %.3f < r^2 / 2 = %.3f (prediction shrunk towards zero)",
            js_path,
            slope,
            0.5 * r * r,
        )
    return TrainResult(
        out_dir=out,
        model_path=st_path,
        meta_path=js_path,
        epochs_done=state.epoch,
        train_loss=float(last.get("train_loss", float("nan")) or float("nan")),
        val_loss=float(last.get("val_loss", float("nan")) or float("nan")),
        images_per_s=float(last.get("images_per_s", float("nan")) or float("nan")),
        seconds=state.run_s,
        stopped="already_done" if state.already_done else state.stopped,
        log=frame,
    )
