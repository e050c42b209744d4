"""The state of one training: where it stands (:class:`RunState`) and what an epoch needs
(:class:`Loop`). Shared by :mod:`.train_loop` (which builds and advances them) and
:mod:`.train_val` (which validates and keeps the best weights)."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import torch

from .models.base import ResidualModel
from .models.tiledata import TileCropStream
from .train_io import EMA


@dataclass
class RunState:
    """Where a training stands (restored from a checkpoint on resume)."""

    epoch: int = 0
    global_step: int = 0
    elapsed_prev_s: float = 0.0
    run_s: float = 0.0
    log_rows: list[dict[str, Any]] = field(default_factory=list)
    stopped: str = "epochs"
    already_done: bool = False
    val: dict[str, float] = field(default_factory=dict)
    #: the selected validation (``keep_best``): ``{"epoch": n, "val": {...}}``, epoch 0 = the
    #: untrained model; ``best_state`` its weights (EMA when on)
    best: dict[str, Any] = field(default_factory=dict)
    best_state: dict[str, torch.Tensor] | None = None

    @property
    def elapsed_s(self) -> float:
        """Training seconds over all runs so far."""
        return self.elapsed_prev_s + self.run_s



@dataclass
class Loop:
    """What :func:`run_epoch` needs besides the run state."""

    method: str
    model: ResidualModel
    cfg: dict[str, Any]
    dev: torch.device
    amp: bool
    opt: torch.optim.Optimizer
    ema: EMA | None
    loader: Any
    stream: TileCropStream
    n_steps: int
    total_steps: int
    budget_s: float | None
    val_batches: list[dict[str, Any]]
    progress: bool
