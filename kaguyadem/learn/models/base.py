"""The interface every learned residual model implements (see ``docs/tiles.md``).

A model maps the conditioning tensors of :func:`kaguyadem.learn.models.features.make_inputs`
(``batch["cond"]`` (B, 4, H, W), ``batch["mask"]`` (B, 1, H, W), ``batch["table"]`` (B, 64) or
None, ``batch["aux"]`` (B, C, H, W) with its group names ``batch["aux_names"]``) to a residual
in normalised units (multiply by ``stats["residual_sd"]`` for px). Training batches add
``batch["target"]`` and ``batch["loss_mask"]`` (the valid pixels whose target is clean, see
:func:`kaguyadem.learn.tiles.clean_mask`; losses use it, falling back to ``mask``).
``kaguyadem.learn.train`` only talks to models through this class.
"""

from __future__ import annotations

from typing import Any, ClassVar

import torch
import torch.nn.functional as F
from torch import nn


class ResidualModel(nn.Module):
    """Base class of the learned methods.

    Subclasses set ``method`` (registry name) and ``uses_table``, store their JSON-serialisable
    constructor kwargs in ``self.config`` (so ``build_model(method, config)`` recreates them) and
    implement :meth:`training_loss` and :meth:`predict`. ``default_train_config`` holds
    per-method overrides of the training defaults in :mod:`kaguyadem.learn.train` (epochs, batch,
    lr, ...; an instance attribute of the same name, set in ``__init__``, wins over the class
    one); the user's config overrides both.
    """

    method: ClassVar[str] = ""
    uses_table: ClassVar[bool] = False
    default_train_config: ClassVar[dict[str, Any]] = {}

    def __init__(self, **config: Any) -> None:
        super().__init__()
        self.config: dict[str, Any] = dict(config)

    def training_loss(self, batch: dict[str, Any]) -> torch.Tensor:
        """Scalar training loss for a batch with ``cond``, ``mask``, ``table``, ``target``."""
        raise NotImplementedError

    @torch.no_grad()
    def predict(self, batch: dict[str, Any], **kw: Any) -> dict[str, torch.Tensor | None]:
        """``{"residual": (B,1,H,W) normalised, "uncertainty": (B,1,H,W) or None}``."""
        raise NotImplementedError

    def after_step(self) -> None:
        """Hook the trainer calls after every ``optimizer.step()`` (default: nothing).

        A model that overrides it (e.g. to update its own EMA weights) manages its EMA itself:
        the trainer's generic EMA is then disabled and ``model.safetensors`` holds the model's
        state dict as is.
        """

    def n_parameters(self) -> int:
        """Number of trainable parameters."""
        return sum(p.numel() for p in self.parameters() if p.requires_grad)


def masked_loss(
    pred: torch.Tensor,
    target: torch.Tensor,
    mask: torch.Tensor,
    kind: str = "l1",
    eps: float = 1e-3,
) -> torch.Tensor:
    """Mean of a pixel loss over valid pixels (``mask`` > 0).

    ``kind``: ``"l1"``, ``"l2"`` (squared error) or ``"charbonnier"``
    (``sqrt(e^2 + eps^2) - eps``). Returns 0 (with a gradient path) when no pixel is valid.
    """
    err = pred.float() - target.float()
    if kind == "l1":
        loss = err.abs()
    elif kind == "l2":
        loss = err.square()
    elif kind == "charbonnier":
        loss = torch.sqrt(err.square() + eps * eps) - eps
    else:
        raise ValueError(f"unknown loss {kind!r} (use l1, l2 or charbonnier)")
    w = mask.float()
    return (loss * w).sum() / w.sum().clamp_min(1.0)


def loss_mask(batch: dict[str, Any]) -> torch.Tensor:
    """The pixels a training loss averages over: ``loss_mask`` when present, else ``mask``."""
    m = batch.get("loss_mask")
    return batch["mask"] if m is None else m


def select_aux(batch: dict[str, Any], names: list[str] | tuple[str, ...]) -> torch.Tensor | None:
    """The channels of the aux groups ``names`` from ``batch["aux"]`` (None when none asked).

    Raises ``ValueError`` naming the first group the batch lacks.
    """
    from .features import aux_channel_slices

    if not names:
        return None
    aux, have = batch.get("aux"), batch.get("aux_names")
    if aux is None or have is None:
        raise ValueError("this model needs aux planes: build the batch with features.make_inputs")
    have = tuple(have[0]) if have and isinstance(have[0], (list, tuple)) else tuple(have)
    slices = aux_channel_slices(have)
    missing = [n for n in names if n not in slices]
    if missing:
        raise ValueError(
            f"the batch lacks aux plane(s) {', '.join(missing)} (shard arrays missing or not "
            "passed to make_inputs(planes=...))"
        )
    return torch.cat([aux[:, slices[n]] for n in names], dim=1)


def pad_to_multiple(x: torch.Tensor, multiple: int) -> tuple[torch.Tensor, tuple[int, int]]:
    """Pad (B, C, H, W) on the bottom/right to multiples of ``multiple``.

    Uses reflect padding (replicate where the image is too small to reflect). Returns the padded
    tensor and the original ``(H, W)`` to crop back with ``y[..., :H, :W]``.
    """
    h, w = x.shape[-2:]
    ph = (-h) % multiple
    pw = (-w) % multiple
    if ph == 0 and pw == 0:
        return x, (h, w)
    mode = "reflect" if (ph < h and pw < w) else "replicate"
    return F.pad(x, (0, pw, 0, ph), mode=mode), (h, w)
