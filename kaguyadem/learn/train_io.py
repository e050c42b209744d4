"""Files of a training: safetensors tensors, checkpoints, model files, the loss log.

Used by :mod:`kaguyadem.learn.train` (which re-exports :func:`load_model`, :func:`save_model`,
:func:`data_fingerprint` and :func:`plot_loss`). No pickles: tensors go to safetensors, the
rest to JSON. A checkpoint is ``checkpoints/last.safetensors`` (``model.*``, ``ema.*`` and
``opt.*`` tensors) + ``checkpoints/last.json`` (config, schedule position, log, optimizer
param groups); both carry the same ``token`` (epoch:step), so a torn pair is refused.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import pandas as pd
import torch

from ..errors import CheckpointError, ConfigError
from ..io import atomic
from .models import build_model
from .models.base import ResidualModel

FORMAT_CHECKPOINT = "kaguyadem-checkpoint-1"
FORMAT_MODEL = "kaguyadem-model-1"
#: Columns of ``train_log.csv`` (``val_r``: correlation of prediction and target on the
#: validation tiles; ``val_slope``: regression slope of the prediction on the target).
LOG_COLUMNS = [
    "epoch",
    "train_loss",
    "val_loss",
    "val_r",
    "val_slope",
    "lr",
    "seconds",
    "images_per_s",
]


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
class EMA:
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
def checkpoint_paths(out_dir: Path) -> tuple[Path, Path]:
    ck = out_dir / "checkpoints"
    return ck / "last.safetensors", ck / "last.json"


def save_checkpoint(
    out_dir: Path,
    model: ResidualModel,
    opt: torch.optim.Optimizer,
    ema: EMA | None,
    meta: dict[str, Any],
    best_state: Mapping[str, torch.Tensor] | None = None,
) -> None:
    """Write ``checkpoints/last.*``: model, EMA, optimizer and the selected (``best.``)
    weights in safetensors, the rest in JSON."""
    st_path, js_path = checkpoint_paths(out_dir)
    tensors = {f"model.{k}": v for k, v in model.state_dict().items()}
    if ema is not None:
        tensors.update({f"ema.{k}": v for k, v in ema.shadow.items()})
    if best_state is not None:
        tensors.update({f"best.{k}": v for k, v in best_state.items()})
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


def checkpoint_meta(out_dir: Path) -> dict[str, Any] | None:
    """The checkpoint's JSON, or None when there is none (a foreign file raises)."""
    js_path = checkpoint_paths(out_dir)[1]
    if not js_path.exists():
        return None
    meta = _read_json(js_path)
    if meta.get("format") != FORMAT_CHECKPOINT:
        raise CheckpointError(f"not a {FORMAT_CHECKPOINT} checkpoint", js_path)
    return meta


def stale_reason(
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


def load_checkpoint(
    out_dir: Path,
    meta: dict[str, Any],
    method: str,
    model: ResidualModel,
    opt: torch.optim.Optimizer,
    ema: EMA | None,
    data_fp: str,
) -> dict[str, torch.Tensor] | None:
    """Load the checkpoint described by ``meta`` into model, EMA and optimizer; returns the
    selected weights it holds (``best.`` tensors, see ``keep_best``), or None."""
    st_path, js_path = checkpoint_paths(out_dir)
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
            ema.shadow = EMA(model, ema.decay).shadow
    try:
        _optimizer_from_tensors(opt, tensors, meta["optimizer"])
    except (KeyError, ValueError, RuntimeError) as exc:
        raise CheckpointError(f"optimizer state does not fit ({exc})", st_path) from exc
    best = {k[5:]: v for k, v in tensors.items() if k.startswith("best.")}
    return best or None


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


def model_json_path(model_dir_or_json: str | os.PathLike) -> Path:
    """The ``model.json`` of a training ``out_dir``, of its ``model.safetensors``, or the path."""
    p = Path(model_dir_or_json)
    if p.is_dir():
        return p / "model.json"
    return p.with_suffix(".json") if p.suffix == ".safetensors" else p


def load_model(
    model_dir_or_json: str | os.PathLike, device: str | torch.device = "cpu"
) -> tuple[ResidualModel, dict[str, Any]]:
    """Load a trained model for inference: ``(model in eval mode, meta from model.json)``.

    Accepts the training ``out_dir``, its ``model.json`` or ``model.safetensors``. A missing,
    corrupt or incompatible file raises :class:`CheckpointError` naming it.
    """
    js_path = model_json_path(model_dir_or_json)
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
def write_log(out_dir: Path, rows: list[dict[str, Any]]) -> pd.DataFrame:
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
