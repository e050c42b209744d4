"""Stages of ``learn.smk``: train a learned method, predict the test tiles, score them."""

from __future__ import annotations

import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from ..errors import KaguyaDemError
from ..io import atomic

#: The files :func:`kaguyadem.learn.train.train` writes into its folder, by output name.
TRAIN_FILES: dict[str, str] = {
    "model": "model.json",
    "weights": "model.safetensors",
    "log_csv": "train_log.csv",
    "loss": "loss.png",
}
#: The file :func:`kaguyadem.learn.infer.predict_tiles` writes beside the per-shard predictions.
PREDICTIONS_META = "meta.json"


def _train_folder(outputs: Mapping[str, str | os.PathLike]) -> Path:
    """The one folder of the ``train`` outputs; refuse paths that train would not write."""
    folders = {Path(p).parent for p in outputs.values()}
    if len(folders) != 1:
        raise KaguyaDemError(
            "train outputs must share one folder, got " + ", ".join(sorted(map(str, folders)))
        )
    for name, path in outputs.items():
        want = TRAIN_FILES[name]
        if Path(path).name != want:
            raise KaguyaDemError(f"train writes {name} as {want}, not {Path(path).name}", path)
    return folders.pop()


def train_stage(
    *,
    method: str,
    index: str,
    stats: str,
    model: str,
    weights: str,
    log_csv: str,
    loss: str,
    train_config: Mapping[str, Any] | None = None,
    threads: int | None = None,
) -> Any:
    """Train one learned method on the training split into the folder of ``model``.

    An interrupted training continues from its last checkpoint; a checkpoint of other tiles,
    another model config or a finished training is set aside (``resume="auto"``), so a rerun
    retrains.
    """
    from ..learn.train import train

    out_dir = _train_folder({"model": model, "weights": weights, "log_csv": log_csv, "loss": loss})
    cfg = dict(train_config or {})
    device = cfg.pop("device", "auto")
    if method == "stereonet":  # its +-2 px search range is in px: give it the residual scale
        model_cfg = dict(cfg.get("model") or {})
        model_cfg.setdefault(
            "residual_sd", float(json.loads(Path(stats).read_text())["residual_sd"])
        )
        cfg["model"] = model_cfg
    return train(
        method,
        index,
        Path(index).parent,
        stats,
        out_dir,
        config=cfg,
        threads=threads,
        device=device,
        resume="auto",
    )


def infer_stage(
    *,
    method: str,
    index: str,
    stats: str,
    predictions: str,
    model: str | None = None,
    infer_config: Mapping[str, Any] | None = None,
) -> Path:
    """Predict the residual of the evaluation tiles (:func:`tiles.evaluation_tiles`).

    ``predictions`` is the output folder's ``meta.json`` (the per-shard predictions go beside
    it); ``model`` a learned method's ``model.json``; ``infer_config`` may hold ``max_tiles``
    (the same subset for every method), ``batch``, ``device`` and the model's own prediction
    options (e.g. ``n_samples``, ``steps`` of the diffusion sampler).
    """
    from ..learn.infer import predict_tiles, resolve_device
    from ..learn.models.tiledata import read_index
    from ..learn.tiles import evaluation_tiles

    if Path(predictions).name != PREDICTIONS_META:
        raise KaguyaDemError(f"infer writes its index as {PREDICTIONS_META}", predictions)
    cfg = dict(infer_config or {})
    device = resolve_device(cfg.pop("device", None))
    batch = int(cfg.pop("batch", 8))
    tiles = evaluation_tiles(read_index(index), cfg.pop("max_tiles", None))
    target = model if model else method
    return predict_tiles(
        target,
        tiles,
        Path(index).parent,
        stats,
        split="test",
        out_dir=Path(predictions).parent,
        batch=batch,
        device=device,
        **cfg,
    )


def _m_per_px_by_pair(pairs_csv: str) -> dict[str, float]:
    """Metres of height per px of disparity of each pair (its TC1 label's geometry); NaN
    (no metre columns) for a pair whose label has no usable geometry."""
    from ..evaluate.residuals import metres_per_px
    from ..io import pds
    from ..io.pairs import read_pairs

    out = {}
    for _, row in read_pairs(pairs_csv).iterrows():
        try:
            out[row["pair_id"]] = metres_per_px(pds.read_label(row["tc1_path"]))
        except KaguyaDemError:
            out[row["pair_id"]] = float("nan")
    return out


def evaluate_stage(
    *,
    index: str,
    stats: str,
    predictions: Sequence[str],
    pairs: str,
    methods: Sequence[str],
    per_pair: str,
    overall: str,
    markdown: str,
    residual_maps: str,
    hist2d: str,
    overall_clean: str | None = None,
    max_tiles: int | None = None,
) -> tuple[Any, Any]:
    """The paper's Tables III-IV for every method, and the figures.

    ``overall_clean``: the overall table again, on the clean-target pixels only (residual
    outliers and low-quality matches masked, as in training; same columns)."""
    from ..evaluate import residuals as ev
    from ..learn.models.tiledata import read_index
    from ..learn.tiles import evaluation_tiles

    folders = {m: str(Path(p).parent) for m, p in zip(methods, predictions, strict=True)}
    tiles_dir = Path(index).parent
    hists: dict = {}
    tiles = evaluation_tiles(read_index(index), max_tiles)
    per_pair_df, overall_df = ev.evaluate(
        folders, tiles, tiles_dir, _m_per_px_by_pair(pairs), histograms=hists
    )
    if overall_clean:
        _, clean_df = ev.evaluate(
            folders, tiles, tiles_dir, _m_per_px_by_pair(pairs), progress=False, clean=True
        )
        atomic.write_csv(overall_clean, clean_df)
    atomic.write_csv(per_pair, per_pair_df)
    atomic.write_csv(overall, overall_df)
    atomic.write_text(markdown, ev.metrics_markdown(overall_df, per_pair_df))
    ev.plot_residual_maps(residual_maps, ev.residual_examples(folders, tiles, tiles_dir, n=3))
    ev.plot_prediction_hist2d(hist2d, hists, overall_df)
    return per_pair_df, overall_df
