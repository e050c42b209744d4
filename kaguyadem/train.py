"""Train a learned residual model on the tile shards (``.agents/TILES.md``).

:func:`train` writes into ``out_dir``:

* ``model.safetensors`` - final weights (the EMA weights when ``ema_decay`` > 0),
* ``model.json`` - method, model config, normaliser stats, epochs, training info, tables,
* ``checkpoints/last.safetensors`` + ``checkpoints/last.json`` - after every epoch (atomic):
  model, EMA and optimizer tensors in safetensors, everything else (optimizer param groups,
  schedule position, log, elapsed time) in JSON; no pickles. ``resume=True`` continues from
  them (the epoch counter continues; on a deterministic CPU run the result equals an
  uninterrupted run because crops are seeded by ``(seed, epoch, sample)`` and the torch RNG
  by ``(seed, epoch)``),
* ``train_log.csv`` (epoch, train_loss, val_loss, lr, seconds, images_per_s) and ``loss.png``.

Validation uses a held-out part of the TRAIN split (grouped by pair when there are enough
pairs, see :func:`kaguyadem.models.tiledata.split_train_val`), never the test split.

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
"""

from __future__ import annotations

import hashlib
import json
import logging
import math
import os
import random
import time
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
import torch

from . import atomic
from .errors import CheckpointError, ConfigError
from .models import LEARNED, build_model, model_class
from .models.base import ResidualModel
from .models.tiledata import (
    TileCropStream,
    read_index,
    read_stats,
    split_train_val,
    steps_per_epoch,
    tile_sample,
)

#: Training defaults; a model class's ``default_train_config`` and the user's config override.
log = logging.getLogger(__name__)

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
    "val_fraction": 0.1,
    "max_val_tiles": 32,
    "tables": None,  # restrict training to these table names
    "seed": 0,
    "amp": "auto",  # bf16 autocast: "auto" = on CUDA only; True / False
    "shard_cache": 3,
    "num_workers": 0,
    "model": {},  # model constructor config
}

FORMAT_CHECKPOINT = "kaguyadem-checkpoint-1"
FORMAT_MODEL = "kaguyadem-model-1"
LOG_COLUMNS = ["epoch", "train_loss", "val_loss", "lr", "seconds", "images_per_s"]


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


# --- tensors <-> safetensors ----------------------------------------------------------------
def _save_tensors(path: Path, tensors: dict[str, torch.Tensor], metadata: dict[str, str]) -> None:
    from safetensors.torch import save

    data = {k: v.detach().to("cpu").contiguous() for k, v in tensors.items()}
    atomic.write_bytes(path, save(data, metadata=metadata))


def _load_tensors(path: Path) -> tuple[dict[str, torch.Tensor], dict[str, str]]:
    from safetensors import safe_open

    if not path.is_file():
        raise CheckpointError("weights file not found", path)
    try:
        out: dict[str, torch.Tensor] = {}
        with safe_open(str(path), framework="pt", device="cpu") as fh:
            meta = dict(fh.metadata() or {})
            for k in fh.keys():
                out[k] = fh.get_tensor(k)
        return out, meta
    except Exception as exc:  # SafetensorError, OSError, ...
        raise CheckpointError(
            f"corrupt or unreadable weights file ({type(exc).__name__}: {exc})", path
        ) from exc


def _read_json(path: Path) -> dict[str, Any]:
    if not path.is_file():
        raise CheckpointError("file not found", path)
    try:
        obj = json.loads(path.read_text())
    except (OSError, ValueError, UnicodeDecodeError) as exc:
        raise CheckpointError(f"corrupt JSON ({type(exc).__name__}: {exc})", path) from exc
    if not isinstance(obj, dict):
        raise CheckpointError("corrupt JSON (not an object)", path)
    return obj


def _load_state(model: torch.nn.Module, state: Mapping[str, torch.Tensor], path: Path) -> None:
    try:
        model.load_state_dict(dict(state), strict=True)
    except (RuntimeError, KeyError, ValueError) as exc:
        msg = str(exc).split("\n")
        raise CheckpointError(
            f"weights do not fit the model ({' '.join(m.strip() for m in msg)[:300]})", path
        ) from exc


def _optimizer_to_tensors(opt: torch.optim.Optimizer) -> tuple[dict[str, torch.Tensor], dict]:
    sd = opt.state_dict()
    tensors: dict[str, torch.Tensor] = {}
    scalars: dict[str, Any] = {}
    for pid, st in sd["state"].items():
        for k, v in st.items():
            if torch.is_tensor(v):
                tensors[f"opt.{pid}.{k}"] = v
            else:
                scalars[f"{pid}.{k}"] = v
    return tensors, {"param_groups": sd["param_groups"], "scalars": scalars}


def _optimizer_from_tensors(
    opt: torch.optim.Optimizer, tensors: Mapping[str, torch.Tensor], meta: Mapping[str, Any]
) -> None:
    state: dict[int, dict[str, Any]] = {}
    for key, v in tensors.items():
        if key.startswith("opt."):
            _, pid, name = key.split(".", 2)
            state.setdefault(int(pid), {})[name] = v
    for key, v in (meta.get("scalars") or {}).items():
        pid, name = key.split(".", 1)
        state.setdefault(int(pid), {})[name] = v
    opt.load_state_dict({"state": state, "param_groups": meta["param_groups"]})


# --- EMA ----------------------------------------------------------------------------------
class _EMA:
    """Exponential moving average of a model's floating-point state (with warmup)."""

    def __init__(self, model: torch.nn.Module, decay: float) -> None:
        self.decay = float(decay)
        self.shadow = {
            k: v.detach().clone().float()
            for k, v in model.state_dict().items()
            if v.dtype.is_floating_point
        }

    @torch.no_grad()
    def update(self, model: torch.nn.Module, step: int) -> None:
        d = min(self.decay, (1.0 + step) / (10.0 + step))
        for k, v in model.state_dict().items():
            if k in self.shadow:
                self.shadow[k].lerp_(v.detach().float(), 1.0 - d)

    def state_with(self, model: torch.nn.Module) -> dict[str, torch.Tensor]:
        """The model's state dict with the EMA values substituted."""
        sd = model.state_dict()
        return {k: (self.shadow[k].to(v.dtype) if k in self.shadow else v) for k, v in sd.items()}


# --- checkpoints and model files -------------------------------------------------------------
def _checkpoint_paths(out_dir: Path) -> tuple[Path, Path]:
    ck = out_dir / "checkpoints"
    return ck / "last.safetensors", ck / "last.json"


def _save_checkpoint(
    out_dir: Path,
    model: ResidualModel,
    opt: torch.optim.Optimizer,
    ema: _EMA | None,
    meta: dict[str, Any],
) -> None:
    st_path, js_path = _checkpoint_paths(out_dir)
    tensors = {f"model.{k}": v for k, v in model.state_dict().items()}
    if ema is not None:
        tensors.update({f"ema.{k}": v for k, v in ema.shadow.items()})
    opt_tensors, opt_meta = _optimizer_to_tensors(opt)
    tensors.update(opt_tensors)
    token = f"{meta['epoch']}:{meta['global_step']}"
    _save_tensors(st_path, tensors, {"format": FORMAT_CHECKPOINT, "token": token})
    atomic.write_json(js_path, {**meta, "optimizer": opt_meta, "token": token})


def data_fingerprint(index: pd.DataFrame, stats: Mapping[str, Any]) -> str:
    """A SHA-256 of the tile index (rows and values) and the normaliser stats."""
    digest = hashlib.sha256()
    digest.update(pd.util.hash_pandas_object(index, index=False).to_numpy().tobytes())
    digest.update(",".join(map(str, index.columns)).encode())
    digest.update(json.dumps(stats, sort_keys=True, default=str).encode())
    return digest.hexdigest()


def _checkpoint_mismatch(
    meta: Mapping[str, Any], method: str, model: ResidualModel, data_fp: str
) -> str | None:
    """Why the checkpoint ``meta`` is not of this training (None when it is)."""
    now_config = json.loads(json.dumps(model.config))
    if meta.get("method") != method or meta.get("model_config") != now_config:
        return (
            f"checkpoint is for method {meta.get('method')!r} with model config "
            f"{meta.get('model_config')} (now {method!r} {model.config})"
        )
    if meta.get("data_fingerprint") != data_fp:
        return "checkpoint was trained on other tiles (the tile index or stats changed)"
    return None


def _checkpoint_meta(out_dir: Path) -> dict[str, Any] | None:
    """The checkpoint's JSON, or None when there is none (a foreign file raises)."""
    js_path = _checkpoint_paths(out_dir)[1]
    if not js_path.exists():
        return None
    meta = _read_json(js_path)
    if meta.get("format") != FORMAT_CHECKPOINT:
        raise CheckpointError(f"not a {FORMAT_CHECKPOINT} checkpoint", js_path)
    return meta


def _stale_reason(
    meta: Mapping[str, Any],
    method: str,
    model: ResidualModel,
    data_fp: str,
    epochs: int,
    budget_s: float | None,
) -> str | None:
    """``resume="auto"``: why the checkpoint must not be continued (None: continue it)."""
    why = _checkpoint_mismatch(meta, method, model, data_fp)
    finished = int(meta.get("epoch", 0)) >= epochs or (
        budget_s is not None and float(meta.get("elapsed_s", 0.0)) >= budget_s
    )
    return "its training had finished" if why is None and finished else why


def _load_checkpoint(
    out_dir: Path,
    meta: dict[str, Any],
    method: str,
    model: ResidualModel,
    opt: torch.optim.Optimizer,
    ema: _EMA | None,
    data_fp: str,
) -> None:
    """Load the checkpoint described by ``meta`` into model, EMA and optimizer."""
    st_path, js_path = _checkpoint_paths(out_dir)
    why = _checkpoint_mismatch(meta, method, model, data_fp)
    if why is not None:
        raise CheckpointError(f"{why}; remove it or train with resume=False", js_path)
    tensors, st_meta = _load_tensors(st_path)
    if st_meta.get("token") != meta.get("token"):
        raise CheckpointError("checkpoint weights and JSON are from different epochs", st_path)
    _load_state(model, {k[6:]: v for k, v in tensors.items() if k.startswith("model.")}, st_path)
    if ema is not None:
        dev = next(iter(ema.shadow.values())).device if ema.shadow else torch.device("cpu")
        shadow = {k[4:]: v.float().to(dev) for k, v in tensors.items() if k.startswith("ema.")}
        if set(shadow) == set(ema.shadow):
            ema.shadow = shadow
        else:  # EMA newly enabled: start it from the weights
            ema.shadow = _EMA(model, ema.decay).shadow
    try:
        _optimizer_from_tensors(opt, tensors, meta["optimizer"])
    except (KeyError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"optimizer state does not fit ({exc})", st_path) from exc


def save_model(
    out_dir: str | os.PathLike, model: ResidualModel, meta: Mapping[str, Any], state=None
) -> tuple[Path, Path]:
    """Write ``model.safetensors`` (``state`` or the model's weights) and ``model.json``."""
    out = Path(out_dir)
    st_path, js_path = out / "model.safetensors", out / "model.json"
    sd = state if state is not None else model.state_dict()
    _save_tensors(st_path, dict(sd), {"format": FORMAT_MODEL, "method": model.method})
    atomic.write_json(
        js_path,
        {
            "format": FORMAT_MODEL,
            "method": model.method,
            "model_config": model.config,
            "uses_table": model.uses_table,
            "weights": st_path.name,
            **dict(meta),
        },
    )
    return st_path, js_path


def load_model(
    model_dir_or_json: str | os.PathLike, device: str | torch.device = "cpu"
) -> tuple[ResidualModel, dict[str, Any]]:
    """Load a trained model for inference: ``(model in eval mode, meta from model.json)``.

    Accepts the training ``out_dir``, its ``model.json`` or ``model.safetensors``. A missing,
    corrupt or incompatible file raises :class:`CheckpointError` naming it.
    """
    p = Path(model_dir_or_json)
    if p.is_dir():
        js_path = p / "model.json"
    elif p.suffix == ".safetensors":
        js_path = p.with_suffix(".json")
    else:
        js_path = p
    meta = _read_json(js_path)
    if meta.get("format") != FORMAT_MODEL or "method" not in meta:
        raise CheckpointError(f"not a {FORMAT_MODEL} file", js_path)
    try:
        model = build_model(meta["method"], meta.get("model_config") or {})
    except (TypeError, ValueError, ConfigError) as exc:
        raise CheckpointError(f"cannot build the model ({exc})", js_path) from exc
    st_path = js_path.parent / meta.get("weights", "model.safetensors")
    tensors, _ = _load_tensors(st_path)
    _load_state(model, tensors, st_path)
    return model.to(device).eval(), meta


# --- logging ---------------------------------------------------------------------------------
def _write_log(out_dir: Path, rows: list[dict[str, Any]]) -> pd.DataFrame:
    frame = pd.DataFrame(rows, columns=LOG_COLUMNS)
    atomic.write_csv(out_dir / "train_log.csv", frame)
    return frame


def plot_loss(path: str | os.PathLike, log: pd.DataFrame, title: str = "") -> None:
    """Training / validation loss per epoch (PNG, atomic)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5, 3.2))
    ax.plot(log["epoch"], log["train_loss"], "o-", label="train")
    if log["val_loss"].notna().any():
        ax.plot(log["epoch"], log["val_loss"], "s-", label="validation")
    ax.set_xlabel("epoch")
    ax.set_ylabel("loss (normalised residual)")
    if (log[["train_loss"]].to_numpy() > 0).all():
        ax.set_yscale("log")
    ax.set_title(title)
    ax.grid(alpha=0.3)
    ax.legend()
    atomic.save_figure(path, fig)


def _collate(samples: list[dict[str, torch.Tensor]]) -> dict[str, torch.Tensor]:
    return {k: torch.stack([s[k] for s in samples]) for k in samples[0]}


def _to(batch: Mapping[str, Any], device: torch.device) -> dict[str, Any]:
    return {
        k: (v.to(device, non_blocking=True) if torch.is_tensor(v) else v) for k, v in batch.items()
    }


def _val_batches(
    val: pd.DataFrame, tiles_dir: Path, stats: Mapping[str, Any], cfg: Mapping[str, Any]
) -> list[dict[str, torch.Tensor]]:
    """Full-tile validation batches (no augmentation), held in memory."""
    from .models.tiledata import ShardCache

    if val.empty:
        return []
    n = min(len(val), int(cfg["max_val_tiles"]))
    pick = np.unique(np.linspace(0, len(val) - 1, n).round().astype(int))
    rows = val.iloc[pick].sort_values(["shard", "shard_index"], kind="stable")
    cache = ShardCache(tiles_dir, int(cfg["shard_cache"]))
    samples = [
        tile_sample(cache.get(str(r.shard)), int(r.shard_index), stats)
        for r in rows.itertuples(index=False)
    ]
    b = int(cfg["batch"])
    return [_collate(samples[i : i + b]) for i in range(0, len(samples), b)]


def _validate(
    model: ResidualModel,
    batches: list[dict[str, torch.Tensor]],
    device: torch.device,
    amp: bool,
    seed: int,
) -> float:
    if not batches:
        return float("nan")
    model.eval()
    total, count = 0.0, 0
    cuda_ids = [torch.cuda.current_device()] if device.type == "cuda" else []
    with torch.random.fork_rng(devices=cuda_ids):
        torch.manual_seed(seed)
        with torch.no_grad(), torch.autocast(device.type, torch.bfloat16, enabled=amp):
            for b in batches:
                loss = model.training_loss(_to(b, device))
                n = int(b["cond"].shape[0])
                total += float(loss) * n
                count += n
    model.train()
    return total / max(count, 1)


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
    from tqdm.auto import tqdm

    cfg = resolve_config(method, config)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    tiles_dir = Path(tiles_dir)
    if threads:
        torch.set_num_threads(int(threads))
    dev = pick_device(device)
    seed = int(cfg["seed"])
    seed_everything(seed)
    model = build_model(method, cfg["model"]).to(dev)
    model.train()
    cfg = resolve_config(method, config, model)  # instance defaults (e.g. a preset) apply
    amp = (dev.type == "cuda") if cfg["amp"] == "auto" else bool(cfg["amp"])
    stats = read_stats(stats_json)
    index = read_index(index_csv)
    train_tiles, val_tiles = split_train_val(
        index,
        float(cfg["val_fraction"]),
        seed,
        cfg["tables"],
        tile_size=int(stats.get("tile_size", 256)),
    )
    if train_tiles.empty:
        where = None if isinstance(index_csv, pd.DataFrame) else index_csv
        raise ConfigError("no training tiles (split 'train' is empty for these tables)", where)
    tables = sorted(train_tiles["table"].astype(str).unique())
    decay_params = [p for n, p in model.named_parameters() if p.ndim > 1]
    other_params = [p for n, p in model.named_parameters() if p.ndim <= 1]
    opt = torch.optim.AdamW(
        [
            {"params": decay_params, "weight_decay": float(cfg["weight_decay"])},
            {"params": other_params, "weight_decay": 0.0},
        ],
        lr=float(cfg["lr"]),
    )
    use_ema = float(cfg["ema_decay"]) > 0 and not has_own_ema(model)
    ema = _EMA(model, cfg["ema_decay"]) if use_ema else None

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
        seed=seed,
        shard_cache=int(cfg["shard_cache"]),
    )
    batch = int(cfg["batch"])
    n_steps = steps_per_epoch(len(stream), batch, cfg["max_steps_per_epoch"])
    stream.max_samples = n_steps * batch
    epochs = int(cfg["epochs"])
    total_steps = n_steps * epochs

    start_epoch, global_step, elapsed_prev = 0, 0, 0.0
    log_rows: list[dict[str, Any]] = []
    budget_s = 60.0 * float(cfg["time_budget_min"]) if cfg["time_budget_min"] else None
    data_fp = data_fingerprint(index, stats)
    if resume not in (True, False, "auto"):
        raise ConfigError(f"resume must be True, False or 'auto', not {resume!r}")
    meta = _checkpoint_meta(out) if resume else None
    if meta is not None and resume == "auto":
        why = _stale_reason(meta, method, model, data_fp, epochs, budget_s)
        if why is not None:  # set it aside: this run trains afresh
            log.warning("%s: %s; training afresh", _checkpoint_paths(out)[1], why)
            for path in _checkpoint_paths(out):
                path.unlink(missing_ok=True)
            meta = None
    if meta is not None:
        _load_checkpoint(out, meta, method, model, opt, ema, data_fp)
        start_epoch = int(meta["epoch"])
        global_step = int(meta["global_step"])
        elapsed_prev = float(meta.get("elapsed_s", 0.0))
        log_rows = list(meta.get("log", []))
    val_batches = _val_batches(val_tiles, tiles_dir, stats, cfg)
    loader = torch.utils.data.DataLoader(
        stream,
        batch_size=batch,
        collate_fn=_collate,
        num_workers=int(cfg["num_workers"]),
        persistent_workers=False,
        pin_memory=dev.type == "cuda",
    )

    def base_meta(epoch: int, stopped: str) -> dict[str, Any]:
        last = log_rows[-1] if log_rows else {}
        return {
            "format": FORMAT_CHECKPOINT,
            "method": method,
            "model_config": model.config,
            "train_config": cfg,
            "data_fingerprint": data_fp,
            "epoch": epoch,
            "global_step": global_step,
            "elapsed_s": elapsed_prev + run_seconds,
            "stopped": stopped,
            "log": log_rows,
            "tables": tables,
            "n_train_tiles": len(train_tiles),
            "n_val_tiles": len(val_tiles),
            "train_loss": last.get("train_loss"),
            "val_loss": last.get("val_loss"),
        }

    run_seconds = 0.0
    stopped = "epochs"
    already_done = start_epoch >= epochs or (budget_s is not None and elapsed_prev >= budget_s)
    if already_done:  # keep why the training ended: a rerun must not change the model's metadata
        stopped = str(meta.get("stopped") or "epochs")
    epoch = start_epoch
    while not already_done and stopped == "epochs" and epoch < epochs:
        stream.set_epoch(epoch)
        torch.manual_seed(seed * 100_003 + epoch + 1)
        t0 = time.perf_counter()
        loss_sum, n_images, lr = 0.0, 0, float(cfg["lr"])
        bar = tqdm(
            total=n_steps,
            desc=f"{method} {epoch + 1}/{epochs}",
            disable=not progress,
            leave=False,
            dynamic_ncols=True,
        )
        for b in loader:
            elapsed = elapsed_prev + run_seconds + (time.perf_counter() - t0)
            lr = learning_rate(cfg, global_step, total_steps, elapsed)
            for g in opt.param_groups:
                g["lr"] = lr
            b = _to(b, dev)
            with torch.autocast(dev.type, torch.bfloat16, enabled=amp):
                loss = model.training_loss(b)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            if cfg["grad_clip"]:
                torch.nn.utils.clip_grad_norm_(model.parameters(), float(cfg["grad_clip"]))
            opt.step()
            model.after_step()
            global_step += 1
            if ema is not None:
                ema.update(model, global_step)
            n = int(b["cond"].shape[0])
            loss_sum += float(loss.detach()) * n
            n_images += n
            bar.update(1)
            bar.set_postfix(loss=f"{loss_sum / n_images:.4f}", lr=f"{lr:.2e}")
            if (
                budget_s is not None
                and elapsed_prev + run_seconds + (time.perf_counter() - t0) >= budget_s
            ):
                stopped = "time_budget"
                break
        bar.close()
        train_seconds = time.perf_counter() - t0
        if ema is not None:
            current = {k: v.detach().clone() for k, v in model.state_dict().items()}
            model.load_state_dict(ema.state_with(model))
            val_loss = _validate(model, val_batches, dev, amp, seed)
            model.load_state_dict(current)
        else:
            val_loss = _validate(model, val_batches, dev, amp, seed)
        epoch_seconds = time.perf_counter() - t0
        run_seconds += epoch_seconds
        ips = n_images / max(train_seconds, 1e-9)
        log_rows.append(
            {
                "epoch": epoch + 1,
                "train_loss": loss_sum / max(n_images, 1),
                "val_loss": val_loss,
                "lr": lr,
                "seconds": round(epoch_seconds, 3),
                "images_per_s": round(ips, 3),
            }
        )
        if progress:
            print(
                f"{method} epoch {epoch + 1}/{epochs}: train {log_rows[-1]['train_loss']:.4f} "
                f"val {val_loss:.4f} lr {lr:.2e} {ips:.1f} images/s ({dev.type})",
                flush=True,
            )
        epoch += 1
        _save_checkpoint(out, model, opt, ema, base_meta(epoch, stopped))
        frame = _write_log(out, log_rows)
        plot_loss(out / "loss.png", frame, title=method)

    frame = _write_log(out, log_rows)
    if log_rows:
        plot_loss(out / "loss.png", frame, title=method)
    final_state = ema.state_with(model) if ema is not None else model.state_dict()
    last = log_rows[-1] if log_rows else {}
    info = {
        "epoch": epoch,
        "stats": stats,
        "tables": tables,
        "ema": ema is not None,
        "train": {
            "config": cfg,
            "device": dev.type,
            "amp": amp,
            "threads": torch.get_num_threads(),
            "n_train_tiles": len(train_tiles),
            "n_val_tiles": len(val_tiles),
            "val_pairs": sorted(val_tiles["pair"].astype(str).unique()),
            "steps_per_epoch": n_steps,
            "global_step": global_step,
            "seconds": elapsed_prev + run_seconds,
            "stopped": stopped,
            "train_loss": last.get("train_loss"),
            "val_loss": last.get("val_loss"),
            "images_per_s": last.get("images_per_s"),
        },
    }
    st_path, js_path = save_model(out, model, info, final_state)
    return TrainResult(
        out_dir=out,
        model_path=st_path,
        meta_path=js_path,
        epochs_done=epoch,
        train_loss=float(last.get("train_loss", float("nan")) or float("nan")),
        val_loss=float(last.get("val_loss", float("nan")) or float("nan")),
        images_per_s=float(last.get("images_per_s", float("nan")) or float("nan")),
        seconds=run_seconds,
        stopped="already_done" if already_done else stopped,
        log=frame,
    )
