"""Validation on the held-out pair and the choice of the weights a training keeps.

:func:`validate` scores a model on the validation batches (loss and
:func:`prediction_metrics` over the clean pixels), :func:`validate_ema` with the EMA weights
the model file would hold. With ``keep_best`` (the default) :func:`validate_untrained`
scores the model before its first step and :func:`consider_best` keeps, after every epoch,
the weights of the highest validation R^2 so far: a training that learns nothing ends where
it started (with ``base: disp_dq``, at ``dequant``) instead of below it.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from typing import Any

import numpy as np
import torch

from .models.base import ResidualModel, loss_mask
from .train_state import Loop, RunState


def to_device(batch: Mapping[str, Any], device: torch.device) -> dict[str, Any]:
    """The batch with its tensors on ``device`` (other values as they are)."""
    return {
        k: (v.to(device, non_blocking=True) if torch.is_tensor(v) else v) for k, v in batch.items()
    }


def prediction_metrics(pred: np.ndarray, target: np.ndarray) -> dict[str, float]:
    """``r``, ``r2`` (1 - var(t - p) / var(t)), ``slope`` (of p regressed on t) and
    ``slope_target_on_pred`` (of t on p; 1 for a calibrated predictor) over paired values."""
    p = np.asarray(pred, np.float64).ravel()
    t = np.asarray(target, np.float64).ravel()
    nan = float("nan")
    if p.size < 2 or t.var() <= 0:
        return {"r": nan, "r2": nan, "slope": nan, "slope_target_on_pred": nan}
    cov = float(np.mean((p - p.mean()) * (t - t.mean())))
    vp, vt = float(p.var()), float(t.var())
    return {
        "r": cov / math.sqrt(vp * vt) if vp > 0 else 0.0,
        "r2": 1.0 - float((t - p).var()) / vt,
        "slope": cov / vt,
        "slope_target_on_pred": cov / vp if vp > 0 else nan,
    }


def validate(
    model: ResidualModel,
    batches: list[dict[str, Any]],
    device: torch.device,
    amp: bool,
    seed: int,
) -> dict[str, float]:
    """Mean validation loss and :func:`prediction_metrics` over the batches' clean pixels."""
    nan = float("nan")
    if not batches:
        return {"loss": nan, "r": nan, "r2": nan, "slope": nan, "slope_target_on_pred": nan}
    model.eval()
    total, count = 0.0, 0
    preds, targets = [], []
    cuda_ids = [torch.cuda.current_device()] if device.type == "cuda" else []
    with torch.random.fork_rng(devices=cuda_ids):
        torch.manual_seed(seed)
        with torch.no_grad(), torch.autocast(device.type, torch.bfloat16, enabled=amp):
            for b in batches:
                b = to_device(b, device)
                loss = model.training_loss(b)
                n = int(b["cond"].shape[0])
                total += float(loss) * n
                count += n
                pred = model.predict(b)["residual"].float()
                keep = loss_mask(b) > 0
                preds.append(pred[keep].cpu().numpy())
                targets.append(b["target"].float()[keep].cpu().numpy())
    model.train()
    out = {"loss": total / max(count, 1)}
    out.update(prediction_metrics(np.concatenate(preds), np.concatenate(targets)))
    return out


def validate_ema(loop: Loop) -> dict[str, float]:
    """:func:`validate` with the weights the model file would hold (the EMA's when on); the
    model's own weights are restored afterwards."""
    seed = int(loop.cfg["seed"])
    if loop.ema is None:
        return validate(loop.model, loop.val_batches, loop.dev, loop.amp, seed)
    current = {k: v.detach().clone() for k, v in loop.model.state_dict().items()}
    loop.model.load_state_dict(loop.ema.state_with(loop.model))
    try:
        return validate(loop.model, loop.val_batches, loop.dev, loop.amp, seed)
    finally:
        loop.model.load_state_dict(current)


def weights_now(loop: Loop) -> dict[str, torch.Tensor]:
    """A copy of the weights a model file would hold now (the EMA's when on)."""
    sd = loop.ema.state_with(loop.model) if loop.ema is not None else loop.model.state_dict()
    return {k: v.detach().clone() for k, v in sd.items()}


def consider_best(loop: Loop, state: RunState) -> bool:
    """Keep the current weights as the selected ones if their validation R^2 is the highest
    so far by more than ``keep_best_min_gain`` (``keep_best``); True when they were kept.

    The margin keeps a gain at the validation's own noise level from replacing the weights:
    in the demo an epoch 0.0008 above the untrained model's R^2 on the validation pair was
    0.13 points of cut worse on the test pairs."""
    if not loop.cfg.get("keep_best", True):
        return False
    r2 = state.val.get("r2", float("nan"))
    if not np.isfinite(r2):
        return False
    best = state.best.get("val", {}).get("r2", -math.inf)
    margin = float(loop.cfg.get("keep_best_min_gain", 0.0) or 0.0)
    if state.best_state is not None and not r2 > best + margin:
        return False
    state.best = {"epoch": state.epoch, "val": dict(state.val)}
    state.best_state = weights_now(loop)
    return True


def validate_untrained(loop: Loop, state: RunState) -> None:
    """Validate the model before its first step, so that :func:`consider_best` can keep it
    (with ``base: disp_dq`` it equals ``dequant``): training then never ends worse than its
    start on the validation pair. A no-op on resumed runs and without ``keep_best``."""
    if state.epoch or state.already_done or not loop.cfg.get("keep_best", True):
        return
    state.val = validate_ema(loop)
    if consider_best(loop, state) and loop.progress:
        print(
            f"{loop.method} before training: val r {state.val['r']:.3f} R^2 {state.val['r2']:.3f}",
            flush=True,
        )
