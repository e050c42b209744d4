"""Inference: residual predictions for test tiles and for whole scenes.

* :func:`predict_tiles` predicts every tile of a split and writes one prediction file per tile
  shard, ``{out_dir}/{shard}`` (the same relative path as the tile shard), holding
  ``tile_id`` (n,), ``shard_index`` (n,), ``residual_px`` (n, T, T) float32 (NaN where the
  tile is invalid) and, for methods that have it, ``uncertainty_px``; plus ``{out_dir}/index.csv``
  (tile_id, shard, row in the prediction file) and ``{out_dir}/meta.json``. Per-shard files
  keep memory bounded at paper scale (tens of thousands of test tiles).
* :func:`predict_scene` predicts a full scene by overlapping tiles blended with a raised-cosine
  weight window normalised by the summed weights (no seams). Features of each tile are computed
  with :func:`kaguyadem.learn.models.features.feature_halo_px` of scene context, so they equal the
  full-scene features; only the network's own border effects remain, and those are blended away.

``model_or_method`` is a loaded :class:`~kaguyadem.learn.models.base.ResidualModel`, a model folder /
``model.json`` path (loaded with :func:`kaguyadem.learn.train_io.load_model`), or ``"none"`` / ``"lpf"``.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch

from ..errors import ConfigError
from ..io import atomic
from ..methods import NON_LEARNED
from .models import predict_residual_px
from .models.base import ResidualModel
from .models.features import feature_halo_px, make_inputs, residual_to_px, table_features
from .models.tiledata import ShardCache, read_index, read_stats
from .tiles import OPTIONAL_ARRAYS

PRED_FORMAT = "kaguyadem-tile-predictions-1"


def resolve_model(model_or_method: Any, device: str | torch.device = "cpu") -> tuple[Any, str]:
    """``(model or method name, method name)`` from a model, a model path or a method name."""
    if isinstance(model_or_method, ResidualModel):
        return model_or_method, model_or_method.method
    if isinstance(model_or_method, str) and model_or_method in NON_LEARNED:
        return model_or_method, model_or_method
    from .train_io import load_model

    model, meta = load_model(model_or_method, device=device)
    return model, meta["method"]


def _planes(model: Any) -> tuple[str, ...]:
    """Extra tile planes a non-learned method reads (:data:`kaguyadem.methods.INPUTS`)."""
    from ..methods import INPUTS

    return INPUTS.get(model, ()) if isinstance(model, str) else ()


def _model_device(model: torch.nn.Module) -> torch.device:
    p = next(iter(model.parameters()), None)
    return p.device if p is not None else torch.device("cpu")


def _predict_batch(
    model: ResidualModel, feats: Mapping[str, Any], stats: Mapping[str, Any], **kw: Any
) -> tuple[np.ndarray, np.ndarray | None]:
    """(B, H, W) residual px and uncertainty px (or None) for a feature batch."""
    dev = _model_device(model)
    batch = {k: (v.to(dev) if torch.is_tensor(v) else v) for k, v in feats.items()}
    was_training = model.training
    model.eval()
    with torch.no_grad():
        out = model.predict(batch, **kw)
    model.train(was_training)
    res = residual_to_px(out["residual"][:, 0], stats)
    unc = out.get("uncertainty")
    unc_px = None if unc is None else np.abs(residual_to_px(unc[:, 0], stats))
    return res, unc_px


def predict_tiles(
    model_or_method: Any,
    index_csv: str | os.PathLike | pd.DataFrame,
    tiles_dir: str | os.PathLike,
    stats: str | os.PathLike | Mapping[str, Any],
    split: str = "test",
    out_dir: str | os.PathLike | None = None,
    *,
    batch: int = 8,
    tables: list[str] | None = None,
    device: str | torch.device = "cpu",
    progress: bool = True,
    **predict_kw: Any,
) -> Path:
    """Predict the residual (px) of every tile of ``split`` and write per-shard files.

    Returns ``out_dir`` (see the module docstring for its layout). ``predict_kw`` is passed to
    the model's ``predict`` (e.g. sampling steps of a generative model).
    """
    from tqdm.auto import tqdm

    if out_dir is None:
        raise ConfigError("predict_tiles needs out_dir (a folder for the per-shard predictions)")
    out = Path(out_dir)
    st = read_stats(stats)
    index = read_index(index_csv)
    model, method = resolve_model(model_or_method, device)
    tiles = index[index["split"] == split]
    if tables:
        tiles = tiles[tiles["table"].isin([str(t) for t in tables])]
    tiles = tiles.sort_values(["shard", "shard_index"], kind="stable")
    cache = ShardCache(tiles_dir, 1)
    rows: list[pd.DataFrame] = []
    bar = tqdm(total=len(tiles), desc=f"predict {method}", disable=not progress, leave=False)
    for shard, group in tiles.groupby("shard", sort=True):
        arrays = cache.get(
            str(shard), ("tc1", "tc2r", "disp_c", "mask", "rows", "cols", *OPTIONAL_ARRAYS)
        )
        ks = group["shard_index"].to_numpy().astype(int)
        res_all = np.empty((len(ks), *arrays["tc1"].shape[1:]), np.float32)
        unc_all: np.ndarray | None = None
        for i in range(0, len(ks), max(1, batch)):
            kb = ks[i : i + batch]
            mask = arrays["mask"][kb].astype(bool)
            if isinstance(model, str):
                lacking = [p for p in _planes(model) if p not in arrays]
                if lacking:
                    raise ConfigError(
                        f"{model} needs the tile plane(s) {', '.join(lacking)}, which shard "
                        f"{shard} lacks (rerun the tile stage with the method in the run)"
                    )
                extra = {p: arrays[p][kb] for p in _planes(model)}
                res = predict_residual_px(model, arrays["disp_c"][kb], **extra)
                unc = None
            else:
                origin = (
                    np.stack([arrays["rows"][kb], arrays["cols"][kb]], 1)
                    if "rows" in arrays
                    else None
                )
                feats = make_inputs(
                    arrays["tc1"][kb],
                    arrays["tc2r"][kb],
                    arrays["disp_c"][kb],
                    arrays["mask"][kb],
                    st,
                    arrays["table_q"] if model.uses_table else None,
                    origin_yx=origin,
                    planes={n: arrays[n][kb] for n in OPTIONAL_ARRAYS if n in arrays},
                )
                res, unc = _predict_batch(model, feats, st, **predict_kw)
            res = np.where(mask, res, np.nan).astype(np.float32)
            res_all[i : i + len(kb)] = res
            if unc is not None:
                if unc_all is None:
                    unc_all = np.full_like(res_all, np.nan)
                unc_all[i : i + len(kb)] = np.where(mask, unc, np.nan)
            bar.update(len(kb))
        payload = {
            "tile_id": np.array(group["tile_id"].astype(str).tolist(), dtype=np.str_),
            "shard_index": ks.astype(np.int32),
            "residual_px": res_all,
            "method": np.array(method),
        }
        if unc_all is not None:
            payload["uncertainty_px"] = unc_all.astype(np.float32)
        atomic.save_npz(out / str(shard), **payload)
        rows.append(
            pd.DataFrame(
                {
                    "tile_id": payload["tile_id"],
                    "shard": str(shard),
                    "pred_index": np.arange(len(ks)),
                }
            )
        )
    bar.close()
    pred_index = (
        pd.concat(rows, ignore_index=True)
        if rows
        else pd.DataFrame(columns=["tile_id", "shard", "pred_index"])
    )
    atomic.write_csv(out / "index.csv", pred_index)
    atomic.write_json(
        out / "meta.json",
        {"format": PRED_FORMAT, "method": method, "split": split, "n_tiles": len(pred_index)},
    )
    return out


def load_tile_predictions(pred_dir: str | os.PathLike, shard: str) -> dict[str, np.ndarray]:
    """The prediction arrays of one tile shard written by :func:`predict_tiles`."""
    from ..errors import KaguyaDemError

    path = Path(pred_dir) / shard
    try:
        with np.load(path, allow_pickle=False) as data:
            return {k: data[k] for k in data.files}
    except FileNotFoundError as exc:
        raise KaguyaDemError("prediction file not found", path) from exc
    except Exception as exc:
        raise KaguyaDemError(f"corrupt prediction file ({type(exc).__name__})", path) from exc


def blend_window(size: int, overlap: int, taper_start: bool, taper_end: bool) -> np.ndarray:
    """1-D raised-cosine weights: ``sin^2`` ramps over ``overlap`` px on tapered ends, else 1.

    Weights stay strictly positive, so normalising by the summed weights is always defined.
    """
    w = np.ones(size, np.float64)
    n = min(int(overlap), size // 2)
    if n > 0:
        ramp = np.sin(0.5 * np.pi * (np.arange(n) + 0.5) / n) ** 2
        if taper_start:
            w[:n] = ramp
        if taper_end:
            w[size - n :] = ramp[::-1]
    return w


def tile_spans(length: int, tile: int, stride: int, align: int = 8) -> list[tuple[int, int]]:
    """``(start, size)`` of overlapping tiles covering ``[0, length)``.

    Starts are multiples of ``align`` (the JPEG block grid, assuming scene pixel 0 is a block
    corner) ``stride`` apart (rounded down to a multiple of ``align``); the last tile starts
    at the last aligned position and is extended to the end (up to ``align - 1`` px longer).
    """
    if length <= tile:
        return [(0, length)]
    align = max(1, int(align))
    step = max(align, (int(stride) // align) * align)
    starts = list(range(0, length - tile + 1, step))
    last = ((length - tile) // align) * align
    if last > starts[-1]:
        starts.append(last)
    return [(s, tile if s != starts[-1] else length - s) for s in starts]


def predict_scene(
    model_or_method: Any,
    tc1: np.ndarray,
    tc2r: np.ndarray,
    disp_c: np.ndarray,
    mask: np.ndarray | None,
    stats: str | os.PathLike | Mapping[str, Any],
    table_q: Any = None,
    tile: int = 256,
    overlap: int = 64,
    batch: int = 4,
    *,
    align: int = 8,
    device: str | torch.device = "cpu",
    progress: bool = True,
    planes: Mapping[str, np.ndarray] | None = None,
    **predict_kw: Any,
) -> dict[str, np.ndarray | None]:
    """Full-scene residual (px) by overlapping tiles with raised-cosine blending.

    Parameters
    ----------
    tc1, tc2r, disp_c : (H, W) compressed TC1 DN, rectified TC2 DN and compressed disparity px.
    mask : (H, W) validity (1 valid) or None (validity = all inputs finite).
    stats : the training normaliser stats (path or mapping).
    table_q : the scene's quantization table (needed by table-conditioned models).
    tile, overlap : tile size and overlap (px); tiles are ``tile - overlap`` apart (see
        :func:`tile_spans`), the last one flush with the scene edge.
    batch : tiles per forward pass.
    align : tile starts are multiples of this (8: the JPEG block grid, so every tile sees the
        blocks in the phase seen in training, where crops are aligned the same way).
    planes : extra full-scene planes in TC1 geometry: those a non-learned method reads
        (``disp_dq`` for ``dequant``) and the optional aux planes of a learned model
        (:data:`kaguyadem.learn.tiles.OPTIONAL_ARRAYS`: ``quality``, ``sigma_px``, ``tc1_dq``,
        ``tc2r_dq``, ``disp_dq``).

    Returns
    -------
    ``{"residual_px": (H, W) float32, "uncertainty_px": (H, W) float32 or None}``, NaN at
    invalid pixels.
    """
    from tqdm.auto import tqdm

    st = read_stats(stats)
    model, method = resolve_model(model_or_method, device)
    d = np.asarray(disp_c, np.float32)
    t1 = np.asarray(tc1, np.float32)
    t2 = np.asarray(tc2r, np.float32)
    valid = np.isfinite(t1) & np.isfinite(t2) & np.isfinite(d)
    if mask is not None:
        valid &= np.asarray(mask).astype(bool)
    if isinstance(model, str):
        extra = {}
        for name in _planes(model):
            if planes is None or planes.get(name) is None:
                raise ConfigError(f"method {model} needs the scene plane {name!r}")
            extra[name] = np.asarray(planes[name], np.float32)
        res = predict_residual_px(model, d, **extra)
        return {
            "residual_px": np.where(valid, res, np.nan).astype(np.float32),
            "uncertainty_px": None,
        }
    if model.uses_table and table_q is None:
        raise ConfigError(f"method {method} needs the scene's quantization table (table_q)")
    # optional full-scene planes the model's aux groups may read (tiles.OPTIONAL_ARRAYS)
    scene_planes = {
        n: v for n, v in (planes or {}).items() if n in OPTIONAL_ARRAYS and v is not None
    }
    h, w = d.shape
    if overlap >= tile:
        raise ConfigError(f"overlap ({overlap}) must be smaller than the tile size ({tile})")
    boxes = [
        (y0, hh, x0, ww)
        for y0, hh in tile_spans(h, tile, tile - overlap, align)
        for x0, ww in tile_spans(w, tile, tile - overlap, align)
    ]
    boxes.sort(key=lambda b: (b[1], b[3]))  # batch tiles of equal shape together
    halo = feature_halo_px(st)
    acc = np.zeros((h, w), np.float64)
    acc_u: np.ndarray | None = None
    wsum = np.zeros((h, w), np.float64)
    mask_u8 = valid.astype(np.uint8)
    chunks: list[list[tuple[int, int, int, int]]] = []
    for b in boxes:
        if chunks and len(chunks[-1]) < max(1, batch) and chunks[-1][0][1::2] == b[1::2]:
            chunks[-1].append(b)
        else:
            chunks.append([b])
    bar = tqdm(total=len(boxes), desc=f"scene {method}", disable=not progress, leave=False)
    for chunk in chunks:
        conds, masks, auxs = [], [], []
        for y0, hh, x0, ww in chunk:
            wy0, wx0 = max(0, y0 - halo), max(0, x0 - halo)
            wy1, wx1 = min(h, y0 + hh + halo), min(w, x0 + ww + halo)
            win = (slice(wy0, wy1), slice(wx0, wx1))
            f = make_inputs(
                t1[win],
                t2[win],
                d[win],
                mask_u8[win],
                st,
                None,
                origin_yx=(wy0, wx0),
                planes={n: np.asarray(v)[win] for n, v in scene_planes.items()},
            )
            sy, sx = slice(y0 - wy0, y0 - wy0 + hh), slice(x0 - wx0, x0 - wx0 + ww)
            conds.append(f["cond"][:, :, sy, sx])
            masks.append(f["mask"][:, :, sy, sx])
            auxs.append(f["aux"][:, :, sy, sx])
        feats: dict[str, Any] = {
            "cond": torch.cat(conds),
            "mask": torch.cat(masks),
            "aux": torch.cat(auxs),
            "aux_names": f["aux_names"],
            "table": table_features(table_q, len(chunk)) if model.uses_table else None,
        }
        res, unc = _predict_batch(model, feats, st, **predict_kw)
        for j, (y0, hh, x0, ww) in enumerate(chunk):
            wy = blend_window(hh, overlap, y0 > 0, y0 + hh < h)
            wx = blend_window(ww, overlap, x0 > 0, x0 + ww < w)
            wt = wy[:, None] * wx[None, :]
            sl = (slice(y0, y0 + hh), slice(x0, x0 + ww))
            acc[sl] += wt * res[j]
            wsum[sl] += wt
            if unc is not None:
                if acc_u is None:
                    acc_u = np.zeros((h, w), np.float64)
                acc_u[sl] += wt * unc[j]
        bar.update(len(chunk))
    bar.close()
    out = (acc / wsum).astype(np.float32)
    out[~valid] = np.nan
    unc_out = None
    if acc_u is not None:
        unc_out = (acc_u / wsum).astype(np.float32)
        unc_out[~valid] = np.nan
    return {"residual_px": out, "uncertainty_px": unc_out}


def resolve_device(name: str | None) -> str:
    """``"auto"`` (or None) -> ``"cuda"`` when a GPU is available, else ``"cpu"``."""
    want = str(name or "auto")
    if want == "auto":
        return "cuda" if torch.cuda.is_available() else "cpu"
    return want


def predict_scene_residual(
    method_or_model: Any,
    tc1_dn: np.ndarray,
    tc2r_dn: np.ndarray,
    disparity_px: np.ndarray,
    table: str | np.ndarray | None,
    stats: str | os.PathLike | Mapping[str, Any],
    infer_config: Mapping[str, Any] | None = None,
    planes: Mapping[str, np.ndarray] | None = None,
) -> dict[str, np.ndarray | None]:
    """Full-scene residual (px) of one compressed pair with a method, model or model folder.

    ``infer_config`` holds the workflow's ``infer`` options: ``device``, ``tile``,
    ``overlap``, ``batch`` and the model's own prediction options (e.g. the diffusion
    sampler's ``n_samples`` and ``steps``); the tile-evaluation keys (``max_tiles``) are
    ignored. ``table`` is the pair's quantization table (registry name or 8x8 array);
    ``planes`` the
    extra scene planes of :func:`predict_scene`.
    """
    from ..compression import jpeg

    cfg = dict(infer_config or {})
    device = resolve_device(cfg.pop("device", None))
    cfg.pop("max_tiles", None)
    tile = int(cfg.pop("tile", 256))
    overlap = int(cfg.pop("overlap", 64))
    batch = int(cfg.pop("batch", 4))
    if table is None:
        table_q = None
    elif isinstance(table, str):
        table_q = jpeg.table(table)
    else:
        table_q = np.asarray(table)
    return predict_scene(
        method_or_model,
        tc1_dn,
        tc2r_dn,
        disparity_px,
        None,
        stats,
        table_q,
        tile=tile,
        overlap=overlap,
        batch=batch,
        device=device,
        planes=planes,
        **cfg,
    )
