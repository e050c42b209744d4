"""Deterministic residual U-Nets: ``unet`` and the table-conditioned ``unet_tablecond``.

Input: the 4 conditioning channels of :func:`kaguyadem.learn.models.features.make_inputs` (masked to 0
at invalid pixels), the mask itself, and the aux plane groups named in ``aux`` (default none,
the behaviour of model files written before the aux planes; :data:`PHYSICS_AUX` are the
always-present physics planes: both images' 8x8 grid phases, the line gradient and the image
difference). Output: the residual in normalised units; with ``base="disp_dq"`` the network
predicts what is left after the ``dequant`` correction (the aux plane ``disp_dq`` is added to
its output, so the untrained model equals ``dequant``).
Fully convolutional: any H x W is padded (reflect) to a multiple of ``2**(levels-1)`` and
cropped back. Residual blocks use GroupNorm + SiLU; downsampling is a stride-2 conv, upsampling
is nearest-neighbour x2 + conv, with skip concatenation. The output conv is zero-initialised so
an untrained model predicts 0 (= the "none" method).

``unet_tablecond`` embeds the 64 log quantization values with a small MLP and modulates every
residual block by FiLM (``h * (1 + scale) + shift`` after its first GroupNorm; scale/shift
projections zero-initialised), in the spirit of QGAC / FBCNN, so one model serves every table.
"""

from __future__ import annotations

from typing import Any, ClassVar

import torch
import torch.nn.functional as F
from torch import nn

from .base import ResidualModel, loss_mask, masked_loss, pad_to_multiple, select_aux
from .features import AUX_ALWAYS, AUX_CHANNELS, N_COND, N_TABLE

#: The physics aux groups computable from any shard (``model: {aux: [...]}`` in the config).
PHYSICS_AUX: tuple[str, ...] = AUX_ALWAYS

#: log(q) is standardised with these before the table MLP (q ranges ~1..255).
_LOGQ_CENTER = 3.0
_LOGQ_SCALE = 1.5


def _groups(channels: int, max_groups: int) -> int:
    g = min(max_groups, channels)
    while channels % g:
        g -= 1
    return g


class ResBlock(nn.Module):
    """GN-SiLU-conv3x3-GN-[FiLM]-SiLU-conv3x3 with a (1x1 when needed) skip connection."""

    def __init__(self, c_in: int, c_out: int, groups: int, emb_dim: int = 0) -> None:
        super().__init__()
        self.norm1 = nn.GroupNorm(_groups(c_in, groups), c_in)
        self.conv1 = nn.Conv2d(c_in, c_out, 3, padding=1)
        self.norm2 = nn.GroupNorm(_groups(c_out, groups), c_out)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, padding=1)
        self.skip = nn.Identity() if c_in == c_out else nn.Conv2d(c_in, c_out, 1)
        self.film = nn.Linear(emb_dim, 2 * c_out) if emb_dim > 0 else None
        if self.film is not None:
            nn.init.zeros_(self.film.weight)
            nn.init.zeros_(self.film.bias)

    def forward(self, x: torch.Tensor, emb: torch.Tensor | None = None) -> torch.Tensor:
        h = self.conv1(F.silu(self.norm1(x)))
        h = self.norm2(h)
        if self.film is not None and emb is not None:
            scale, shift = self.film(emb)[:, :, None, None].chunk(2, dim=1)
            h = h * (1.0 + scale) + shift
        h = self.conv2(F.silu(h))
        return h + self.skip(x)


class ResidualUNet(ResidualModel):
    """Residual regression U-Net (method ``"unet"``).

    Parameters (all JSON-serialisable, stored in ``self.config``)
    ----------
    channels : feature channels per level (the number of levels is ``len(channels)``).
    blocks : residual blocks per level in the encoder and in the decoder.
    groups : maximum GroupNorm groups.
    loss : ``"l1"``, ``"l2"`` or ``"charbonnier"`` (masked on valid pixels). The default,
        Charbonnier with ``loss_eps = 1`` (normalised units: one residual SD), is a pseudo-Huber
        loss: quadratic (mean-seeking, so calibrated for R^2) for the bulk of the pixels and
        linear (robust) for matching outliers.
    loss_eps : Charbonnier epsilon in normalised residual units.
    table_cond : FiLM conditioning on the quantization table (set by ``unet_tablecond``).
    emb_dim : table-embedding width (only with ``table_cond``).
    aux : aux plane groups (:data:`kaguyadem.learn.models.features.AUX_CHANNELS`) fed beside
        ``cond``, e.g. :data:`PHYSICS_AUX`; default none (as model files written before
        this option, which therefore load unchanged).
    base : None, or ``"disp_dq"``: predict the residual left after ``dequant`` (that aux
        plane, times a learned gain that starts at 1, is added to the output; it must then be
        listed in ``aux``).
    """

    method: ClassVar[str] = "unet"
    uses_table: ClassVar[bool] = False
    default_train_config: ClassVar[dict[str, Any]] = {}

    def __init__(
        self,
        channels: tuple[int, ...] | list[int] = (24, 48, 96, 192),
        blocks: int = 1,
        groups: int = 8,
        loss: str = "charbonnier",
        loss_eps: float = 1.0,
        table_cond: bool = False,
        emb_dim: int = 64,
        aux: tuple[str, ...] | list[str] = (),
        base: str | None = None,
    ) -> None:
        channels = [int(c) for c in channels]
        aux = [str(a) for a in aux]
        super().__init__(
            channels=channels,
            blocks=int(blocks),
            groups=int(groups),
            loss=str(loss),
            loss_eps=float(loss_eps),
            table_cond=bool(table_cond),
            emb_dim=int(emb_dim),
            aux=aux,
            base=base,
        )
        if len(channels) < 1:
            raise ValueError("channels must list at least one level")
        unknown = [a for a in aux if a not in AUX_CHANNELS]
        if unknown:
            raise ValueError(f"unknown aux plane group(s) {', '.join(unknown)}")
        if base is not None and (base != "disp_dq" or base not in aux):
            raise ValueError(f"base must be None or 'disp_dq' (listed in aux), got {base!r}")
        self.aux = aux
        n_aux = sum(AUX_CHANNELS[a] for a in aux)
        # a learned gain on the base correction (starts at 1: the untrained model = dequant);
        # one scalar calibrates an over- or under-correcting dequant within a few steps
        self.base_gain = nn.Parameter(torch.ones(())) if base is not None else None
        self.multiple = 2 ** (len(channels) - 1)
        e = int(emb_dim) if table_cond else 0
        if table_cond:
            self.table_mlp = nn.Sequential(
                nn.Linear(N_TABLE, 2 * e), nn.SiLU(), nn.Linear(2 * e, e), nn.SiLU()
            )
        else:
            self.table_mlp = None
        self.stem = nn.Conv2d(N_COND + 1 + n_aux, channels[0], 3, padding=1)
        self.enc = nn.ModuleList()
        self.down = nn.ModuleList()
        for i, c in enumerate(channels):
            self.enc.append(nn.ModuleList([ResBlock(c, c, groups, e) for _ in range(blocks)]))
            if i + 1 < len(channels):
                self.down.append(nn.Conv2d(c, channels[i + 1], 3, stride=2, padding=1))
        self.mid = ResBlock(channels[-1], channels[-1], groups, e)
        self.up = nn.ModuleList()
        self.dec = nn.ModuleList()
        for i in range(len(channels) - 2, -1, -1):
            c = channels[i]
            self.up.append(nn.Conv2d(channels[i + 1], c, 3, padding=1))
            blocks_i = [ResBlock(2 * c, c, groups, e)]
            blocks_i += [ResBlock(c, c, groups, e) for _ in range(blocks - 1)]
            self.dec.append(nn.ModuleList(blocks_i))
        self.out_norm = nn.GroupNorm(_groups(channels[0], groups), channels[0])
        self.out = nn.Conv2d(channels[0], 1, 3, padding=1)
        nn.init.zeros_(self.out.weight)
        nn.init.zeros_(self.out.bias)

    def embed_table(self, table: torch.Tensor | None, batch: int) -> torch.Tensor | None:
        """Table embedding (B, emb_dim), or None without table conditioning."""
        if self.table_mlp is None:
            return None
        if table is None:
            raise ValueError(f"{self.method} needs the quantization table (batch['table'])")
        t = table.to(self.stem.weight.dtype)
        if t.shape[0] != batch:
            t = t.expand(batch, -1)
        return self.table_mlp((t - _LOGQ_CENTER) / _LOGQ_SCALE)

    def forward(
        self,
        cond: torch.Tensor,
        mask: torch.Tensor,
        table: torch.Tensor | None = None,
        aux: torch.Tensor | None = None,
    ) -> torch.Tensor:
        """Normalised residual (B, 1, H, W) for any H, W (padded internally).

        ``aux``: the channels of the configured aux groups, in ``config["aux"]`` order
        (:func:`kaguyadem.learn.models.base.select_aux`).
        """
        parts = [cond * mask, mask]
        if self.aux:
            if aux is None:
                raise ValueError(f"{self.method} needs its aux planes ({', '.join(self.aux)})")
            parts.append(aux.to(cond.dtype) * mask)
        x = torch.cat(parts, dim=1)
        x, (h, w) = pad_to_multiple(x, self.multiple)
        # channels-last runs the oneDNN convolutions 4-7x faster on CPU
        x = x.contiguous(memory_format=torch.channels_last)
        emb = self.embed_table(table, x.shape[0])
        x = self.stem(x)
        skips = []
        for i, blocks in enumerate(self.enc):
            for blk in blocks:
                x = blk(x, emb)
            if i < len(self.down):
                skips.append(x)
                x = self.down[i](x)
        x = self.mid(x, emb)
        for up, blocks in zip(self.up, self.dec, strict=True):
            skip = skips.pop()
            x = up(F.interpolate(x, size=skip.shape[-2:], mode="nearest"))
            x = torch.cat([x, skip], dim=1)
            for blk in blocks:
                x = blk(x, emb)
        y = self.out(F.silu(self.out_norm(x)))[..., :h, :w]
        if self.config["base"] == "disp_dq" and aux is not None:
            k = sum(AUX_CHANNELS[a] for a in self.aux[: self.aux.index("disp_dq")])
            y = y + self.base_gain.to(y.dtype) * aux[:, k : k + 1].to(y.dtype) * mask
        return y.contiguous()

    def _run(self, batch: dict[str, Any]) -> torch.Tensor:
        aux = select_aux(batch, self.aux)
        return self(batch["cond"], batch["mask"], batch.get("table"), aux)

    def training_loss(self, batch: dict[str, Any]) -> torch.Tensor:
        """Masked pixel loss (``config["loss"]``) of the prediction against ``batch["target"]``
        over :func:`kaguyadem.learn.models.base.loss_mask` (clean valid pixels)."""
        return masked_loss(
            self._run(batch),
            batch["target"],
            loss_mask(batch),
            self.config["loss"],
            self.config["loss_eps"],
        )

    @torch.no_grad()
    def predict(self, batch: dict[str, Any], **kw: Any) -> dict[str, torch.Tensor | None]:
        """``{"residual": (B,1,H,W) normalised, "uncertainty": None}`` (deterministic)."""
        return {"residual": self._run(batch), "uncertainty": None}


class TableCondUNet(ResidualUNet):
    """The residual U-Net with FiLM conditioning on the quantization table (``unet_tablecond``)."""

    method: ClassVar[str] = "unet_tablecond"
    uses_table: ClassVar[bool] = True

    def __init__(self, **config: Any) -> None:
        config["table_cond"] = True
        super().__init__(**config)
