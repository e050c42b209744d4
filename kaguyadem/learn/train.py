"""Train a learned residual model on the tile shards (``docs/tiles.md``).

:func:`train` writes into ``out_dir``:

* ``model.safetensors`` - the selected weights (the EMA weights when ``ema_decay`` > 0): with
  ``keep_best`` (default) those of the validation with the highest R^2, the untrained model
  (validated before the first step: with ``base: disp_dq`` it is ``dequant``) included, so a
  training that finds nothing ends where it started instead of below it (later weights must
  beat the selected ones by ``keep_best_min_gain``, default 0.005 in R^2, a gain at the
  validation pair's noise level does not count); else the last epoch's,
* ``model.json`` - method, model config, normaliser stats (with the tiles' matcher settings,
  ``stats.stereo``, that ``apply`` checks), epochs, training info (with the
  validation metrics of the selected weights ``train.val``: loss, r, R^2 and both regression
  slopes; ``train.selected_epoch``, 0 for the untrained model, ``train.selected_by`` and the
  last epoch's ``train.last_val``), tables,
* ``checkpoints/last.safetensors`` + ``checkpoints/last.json`` - after every epoch (atomic):
  model, EMA, optimizer and selected (``best.``) tensors in safetensors, everything else
  (optimizer param groups, schedule position, log, elapsed time) in JSON; no pickles
  (:mod:`kaguyadem.learn.train_io`).
  ``resume=True`` continues from them (the epoch counter continues; on a deterministic CPU
  run the result equals an uninterrupted run because crops are seeded by
  ``(seed, epoch, sample)`` and the torch RNG by ``(seed, epoch)``),
* ``train_log.csv`` (:data:`kaguyadem.learn.train_io.LOG_COLUMNS`) and ``loss.png``.

Validation: the tiles of the ``val`` split (whole pairs held out by
:func:`kaguyadem.learn.tiles.assign_split` with ``val_pairs``) when the index has them, else a
held-out part of the TRAIN split (:func:`kaguyadem.learn.models.tiledata.split_train_val`); never
the test split. Every epoch logs the validation loss, the correlation ``val_r`` of
prediction and target and the slope of the prediction regressed on the target
(``val_slope``; 0 for a model collapsed to zero, r^2 for a calibrated one). ``model.json``
flags ``slope_at_least_0_5`` (the issue's criterion; a calibrated model meets it only with
r >= 0.71) and ``collapsed`` (slope below r^2 / 2: shrunk to less than half the calibrated
amplitude; also logged as a warning).

Target hygiene: the loss averages over the clean pixels only (``loss_mask``:
:func:`kaguyadem.learn.tiles.clean_mask` with ``clean_max_mad`` and ``clean_min_quality``); the
inputs still see every valid pixel.

Time budget (``time_budget_min``): the total training time over all (resumed) runs. When it
runs out the current epoch stops mid-way, is validated, logged and checkpointed as a completed
(short) epoch, and training ends; the cosine schedule then follows
``max(step / total_steps, elapsed / budget)`` so the learning rate is annealed within the
budget. A rerun with a larger budget or more epochs continues from the checkpoint.

Which checkpoint may be continued: one of the same method, model config and training data
(a fingerprint of the tile index and the normaliser stats, kept in the checkpoint). With
``resume="auto"`` (what the workflow's ``train`` rule uses) a checkpoint of another training,
or one whose training already finished, is set aside and training starts afresh: so a rerun
after new tiles, a changed model config or ``--forcerun train`` retrains, while a job that was
interrupted mid-training continues where it stopped.

The steps of :func:`train` live in :mod:`kaguyadem.learn.train_loop` (config, schedule, one
function per step), the validation and the choice of the kept weights in
:mod:`kaguyadem.learn.train_val` and the files in :mod:`kaguyadem.learn.train_io`.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pandas as pd
import torch

from .models.tiledata import read_index, read_stats
from .train_io import (
    data_fingerprint,
    plot_loss,
    save_checkpoint,
    write_log,
)
from .train_loop import (
    TrainResult,
    checkpoint_meta_of,
    collate,
    crop_stream,
    finish,
    make_optimizer,
    resume_state,
    run_epoch,
    setup_model,
    training_tiles,
    validation_batches,
)
from .train_state import Loop
from .train_val import validate_untrained


def train(
    method: str,
    index_csv: str | os.PathLike | pd.DataFrame,
    tiles_dir: str | os.PathLike,
    stats_json: str | os.PathLike | Mapping[str, Any],
    out_dir: str | os.PathLike,
    *,
    config: Mapping[str, Any] | None = None,
    threads: int | None = None,
    device: str = "auto",
    resume: bool | str = True,
    progress: bool = True,
) -> TrainResult:
    """Train ``method`` on the TRAIN split tiles and write the model files into ``out_dir``.

    Parameters
    ----------
    method : a learned method (``unet``, ``unet_tablecond``, ``diffusion``, ``stereonet``).
    index_csv, tiles_dir, stats_json : the tile index, the folder its ``shard`` paths are
        relative to, and the normaliser stats (path or mapping).
    out_dir : output folder (see the module docstring for its contents).
    config : training options (:data:`DEFAULT_TRAIN_CONFIG`; ``"model"`` holds the model kwargs).
    threads : ``torch.set_num_threads`` (None leaves torch's default).
    device : ``"auto"`` (CUDA if available), ``"cpu"``, ``"cuda"``, ...
    resume : ``True``: continue from ``out_dir/checkpoints/last.*`` when present (a corrupt
        checkpoint, or one of another model config or training data, raises
        :class:`CheckpointError`); ``False``: ignore it; ``"auto"``: continue only an unfinished
        checkpoint of this very training, else train afresh (see the module docstring).
    progress : show a tqdm bar per epoch.
    """
    model, cfg, dev, amp = setup_model(method, config, threads, device)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tiles_dir = Path(tiles_dir)
    stats = read_stats(stats_json)
    index = read_index(index_csv)
    where = None if isinstance(index_csv, pd.DataFrame) else index_csv
    train_tiles, val_tiles = training_tiles(index, stats, cfg, where)
    tables = sorted(train_tiles["table"].astype(str).unique())
    opt, ema = make_optimizer(model, cfg)
    stream, n_steps = crop_stream(train_tiles, tiles_dir, stats, cfg)
    epochs = int(cfg["epochs"])
    budget_s = 60.0 * float(cfg["time_budget_min"]) if cfg["time_budget_min"] else None
    data_fp = data_fingerprint(index, stats)
    state, _ = resume_state(out, resume, method, model, opt, ema, data_fp, epochs, budget_s)
    loader = torch.utils.data.DataLoader(
        stream,
        batch_size=int(cfg["batch"]),
        collate_fn=collate,
        num_workers=int(cfg["num_workers"]),
        persistent_workers=False,
        pin_memory=dev.type == "cuda",
    )
    loop = Loop(
        method=method,
        model=model,
        cfg=cfg,
        dev=dev,
        amp=amp,
        opt=opt,
        ema=ema,
        loader=loader,
        stream=stream,
        n_steps=n_steps,
        total_steps=n_steps * epochs,
        budget_s=budget_s,
        val_batches=validation_batches(val_tiles, tiles_dir, stats, cfg),
        progress=progress,
    )
    validate_untrained(loop, state)
    while not state.already_done and state.stopped == "epochs" and state.epoch < epochs:
        run_epoch(loop, state)
        meta = checkpoint_meta_of(loop, state, data_fp, tables, (len(train_tiles), len(val_tiles)))
        save_checkpoint(out, model, opt, ema, meta, state.best_state)
        plot_loss(out / "loss.png", write_log(out, state.log_rows), title=method)
    return finish(out, loop, state, stats, tables, train_tiles, val_tiles)
