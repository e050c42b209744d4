"""A compact IGEV-style residual stereo network (method ``"stereonet"``).

The compressed TC2 image has already been rectified into TC1 geometry with the compressed
disparity ``d_c`` (``tc2r[y] = tc2[y - d_c[y]]``). With the disparity convention
``left[y] ~= right[y - d]`` (left = TC1, right = TC2, axis 0 = line), the uncompressed
disparity ``d_u`` satisfies ``tc1[y] ~= tc2[y - d_u]``; the remaining shift ``delta`` between
TC1 and the rectified TC2, ``tc1[y] ~= tc2r[y - delta]``, is therefore
``tc2[y - delta - d_c] = tc2[y - d_u]``, i.e. ``delta = d_u - d_c = -r``. The network estimates
``delta`` in px along the line axis and reports ``residual = -delta / residual_sd``
(normalised units, as every model; ``residual_sd`` in px is a config value, see below).

Architecture (all from scratch, ~0.39 M parameters with the defaults):

1. a shared feature extractor (GroupNorm ResNet, stride ``downsample`` = 2 by default) applied
   to the TC1 and rectified-TC2 detail planes (``cond[:, 0]``, ``cond[:, 1]``);
2. a local group-wise correlation volume over ``delta`` in [-2, 2] px in 0.25 px steps (17
   hypotheses, full-resolution px) along the LINE axis, built by warping the right features by
   each hypothesis with ``grid_sample`` (bilinear): ``V[g, k, y, x] = <L_g(y, x),
   R_g(y - delta_k, x)>`` (mean over the channels of group g);
3. light 3-D regularisation (three Conv3d) into a geometry encoding volume, a 1-channel cost
   and a soft-argmin over the hypotheses for the initial ``delta_0``;
4. a context network on all conditioning planes + mask (initial hidden state and per-gate
   context biases, as RAFT/IGEV) and a ConvGRU that, ``iters`` times (6 by default), looks up the
   geometry and correlation volumes around the current ``delta`` (1-D linear interpolation,
   radius ``lookup_radius`` hypotheses), encodes them with ``delta`` and predicts an update;
5. convex upsampling (3x3 neighbourhood, learned weights) of each estimate to full resolution.

Loss: IGEV's sequence loss - smooth-L1 (``loss_beta``) on valid pixels in normalised units
(``-delta / residual_sd`` against the target) for the initial estimate (weight
``init_weight``) and each GRU iteration (weight ``loss_gamma ** (iters - 1 - i)``), divided by
the sum of the weights.

Differences from IGEV++ (Xu et al.): no pretrained MobileNetV2 trunk (a 3-stage GroupNorm
ResNet trained from scratch, nothing downloaded), volumes at 1/2 (or full) instead of 1/4
resolution, a single +-2 px local range with 0.25 px sub-pixel hypotheses instead of
multi-range volumes up to 768 px at integer disparities, no adaptive patch matching or
selective geometry-feature fusion, one single-scale ConvGRU (IGEV++ uses three scales), search
along axis 0 (TC parallax is along track) instead of axis 1, and ~0.39 M instead of 14.5 M
parameters. ``delta`` is detached between iterations as in RAFT/IGEV.

``residual_sd``: the px size of one normalised unit (``stats["residual_sd"]`` of the tile
set). The trainer must put it into the config (``build_model("stereonet", {"residual_sd":
stats["residual_sd"], ...})``); without it the model warns and uses 1.0, i.e. treats
normalised units as px (it still trains, but the +-2 px search range is then in the wrong
units).
"""

from __future__ import annotations

import warnings
from typing import Any, ClassVar

import torch
import torch.nn.functional as F
from torch import nn

from ...errors import ConfigError
from .base import ResidualModel, loss_mask, pad_to_multiple
from .features import N_COND

_DEFAULTS: dict[str, Any] = {
    "residual_sd": None,
    "max_delta_px": 2.0,
    "delta_step_px": 0.25,
    "downsample": 2,
    "feat_channels": (24, 48),
    "feat_dim": 64,
    "groups": 8,
    "volume_channels": 16,
    "context_dim": 32,
    "hidden_dim": 32,
    "iters": 6,
    "lookup_radius": 4,
    "norm_groups": 8,
    "loss_gamma": 0.9,
    "loss_beta": 1.0,
    "init_weight": 1.0,
}


def _gn(channels: int, max_groups: int) -> nn.GroupNorm:
    g = min(max_groups, channels)
    while channels % g:
        g -= 1
    return nn.GroupNorm(g, channels)


class _ResBlock(nn.Module):
    """conv3x3-GN-SiLU-conv3x3-GN + skip, SiLU."""

    def __init__(self, c_in: int, c_out: int, stride: int, groups: int) -> None:
        super().__init__()
        self.conv1 = nn.Conv2d(c_in, c_out, 3, stride=stride, padding=1)
        self.norm1 = _gn(c_out, groups)
        self.conv2 = nn.Conv2d(c_out, c_out, 3, padding=1)
        self.norm2 = _gn(c_out, groups)
        self.skip = (
            nn.Identity()
            if stride == 1 and c_in == c_out
            else nn.Sequential(nn.Conv2d(c_in, c_out, 1, stride=stride), _gn(c_out, groups))
        )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        h = F.silu(self.norm1(self.conv1(x)))
        h = self.norm2(self.conv2(h))
        return F.silu(h + self.skip(x))


class _Encoder(nn.Module):
    """Stem + one block at full resolution, then blocks at 1/``downsample``, then a 1x1 head."""

    def __init__(
        self, c_in: int, channels: tuple[int, int], c_out: int, downsample: int, groups: int
    ) -> None:
        super().__init__()
        c0, c1 = channels
        self.stem = nn.Sequential(nn.Conv2d(c_in, c0, 3, padding=1), _gn(c0, groups), nn.SiLU())
        self.block0 = _ResBlock(c0, c0, 1, groups)
        self.block1 = _ResBlock(c0, c1, downsample, groups)
        self.block2 = _ResBlock(c1, c1, 1, groups)
        self.head = nn.Conv2d(c1, c_out, 1)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.head(self.block2(self.block1(self.block0(self.stem(x)))))


def delta_hypotheses(max_delta_px: float, step_px: float) -> torch.Tensor:
    """The line-shift hypotheses ``-max .. +max`` in ``step`` px (float32, ascending)."""
    n = int(round(max_delta_px / step_px))
    return torch.arange(-n, n + 1, dtype=torch.float32) * float(step_px)


def shift_lines(feat: torch.Tensor, shift: float | torch.Tensor) -> torch.Tensor:
    """``out[..., y, x] = feat[..., y - shift, x]`` (bilinear ``grid_sample``, zeros outside).

    ``shift`` is in pixels of ``feat`` along axis -2 (lines): a scalar or a (B, 1, H, W) map.
    """
    b, _, h, w = feat.shape
    ys = torch.arange(h, device=feat.device, dtype=feat.dtype).view(1, h, 1)
    xs = torch.arange(w, device=feat.device, dtype=feat.dtype).view(1, 1, w)
    if isinstance(shift, torch.Tensor):
        src_y = ys - shift.to(feat.dtype)[:, 0]
    else:
        src_y = (ys - float(shift)).expand(b, h, w)
    gy = 2.0 * src_y / max(h - 1, 1) - 1.0
    gx = (2.0 * xs / max(w - 1, 1) - 1.0).expand_as(gy)
    grid = torch.stack([gx, gy], dim=-1)
    return F.grid_sample(feat, grid, mode="bilinear", padding_mode="zeros", align_corners=True)


def groupwise_correlation_volume(
    left: torch.Tensor, right: torch.Tensor, deltas_px: torch.Tensor, groups: int, scale: int = 1
) -> torch.Tensor:
    """(B, G, D, H, W) volume ``V[:, g, k] = mean_c∈g L * R(y - deltas_px[k] / scale)``.

    ``left``/``right``: (B, C, H, W) features at 1/``scale`` of the image resolution;
    ``deltas_px``: hypotheses in full-resolution px.
    """
    b, c, h, w = left.shape
    if c % groups:
        raise ValueError(f"feature channels {c} not divisible by groups {groups}")
    lg = left.view(b, groups, c // groups, h, w)
    vols = []
    for d in deltas_px.tolist():
        rg = shift_lines(right, d / scale).view(b, groups, c // groups, h, w)
        vols.append((lg * rg).mean(dim=2))
    return torch.stack(vols, dim=2)


def soft_argmin(cost_logits: torch.Tensor, deltas_px: torch.Tensor) -> torch.Tensor:
    """Expected hypothesis under ``softmax`` over axis 2 of (B, 1, D, H, W) -> (B, 1, H, W).

    (IGEV's "soft-argmin" is a soft-argmax of the matching score; larger logit = better match.)
    """
    prob = torch.softmax(cost_logits, dim=2)
    d = deltas_px.to(prob).view(1, 1, -1, 1, 1)
    return (prob * d).sum(dim=2)


def lookup_volume(
    volume: torch.Tensor,
    delta_px: torch.Tensor,
    deltas_px: torch.Tensor,
    radius: int,
) -> torch.Tensor:
    """Sample (B, C, D, H, W) at ``delta + k * step`` for k in -radius..radius -> (B, C*K, H, W).

    1-D linear interpolation between neighbouring hypotheses; positions outside the volume
    give 0. ``deltas_px`` must be evenly spaced.
    """
    b, c, n_d, h, w = volume.shape
    d0 = float(deltas_px[0])
    step = float(deltas_px[1] - deltas_px[0]) if n_d > 1 else 1.0
    offs = torch.arange(-radius, radius + 1, device=volume.device, dtype=volume.dtype)
    pos = (delta_px.to(volume.dtype) - d0) / step + offs.view(1, -1, 1, 1)  # (B, K, H, W)
    i0 = torch.floor(pos)
    frac = (pos - i0).unsqueeze(1)
    k = pos.shape[1]
    out = torch.zeros((b, c, k, h, w), device=volume.device, dtype=volume.dtype)
    for idx, wgt in ((i0, 1.0 - frac), (i0 + 1.0, frac)):
        inside = ((idx >= 0) & (idx <= n_d - 1)).unsqueeze(1).to(volume.dtype)
        gidx = idx.clamp(0, n_d - 1).long().unsqueeze(1).expand(b, c, k, h, w)
        out = out + torch.gather(volume, 2, gidx) * wgt * inside
    return out.reshape(b, c * k, h, w)


def convex_upsample(delta_px: torch.Tensor, mask: torch.Tensor, factor: int) -> torch.Tensor:
    """RAFT convex upsampling of (B, 1, h, w) by ``factor`` with (B, 9 f^2, h, w) logits.

    ``delta_px`` is already in full-resolution px, so values are not rescaled. The 3x3
    neighbourhood uses replicate padding (no pull towards 0 at the borders).
    """
    if factor == 1:
        return delta_px
    b, _, h, w = delta_px.shape
    wts = torch.softmax(mask.view(b, 1, 9, factor, factor, h, w), dim=2)
    nb = F.unfold(F.pad(delta_px, (1, 1, 1, 1), mode="replicate"), 3).view(b, 1, 9, 1, 1, h, w)
    up = (wts * nb).sum(dim=2)  # (B, 1, f, f, h, w)
    return up.permute(0, 1, 4, 2, 5, 3).reshape(b, 1, h * factor, w * factor)


class _ConvGRU(nn.Module):
    """RAFT ConvGRU with additive context biases for the z, r, q gates."""

    def __init__(self, hidden: int, inp: int) -> None:
        super().__init__()
        self.convzr = nn.Conv2d(hidden + inp, 2 * hidden, 3, padding=1)  # z and r gates fused
        self.convq = nn.Conv2d(hidden + inp, hidden, 3, padding=1)

    def forward(
        self, h: torch.Tensor, x: torch.Tensor, cz: torch.Tensor, cr: torch.Tensor, cq: torch.Tensor
    ) -> torch.Tensor:
        zr = self.convzr(torch.cat([h, x], dim=1))
        z = torch.sigmoid(zr[:, : h.shape[1]] + cz)
        r = torch.sigmoid(zr[:, h.shape[1] :] + cr)
        q = torch.tanh(self.convq(torch.cat([r * h, x], dim=1)) + cq)
        return (1 - z) * h + z * q


class _MotionEncoder(nn.Module):
    """Encode the looked-up volume features and the current delta (RAFT-Stereo style)."""

    def __init__(self, corr_channels: int, out_dim: int) -> None:
        super().__init__()
        self.c1 = nn.Conv2d(corr_channels, 2 * out_dim, 1)
        self.c2 = nn.Conv2d(2 * out_dim, out_dim, 3, padding=1)
        self.d1 = nn.Conv2d(1, 16, 7, padding=3)
        self.d2 = nn.Conv2d(16, 16, 3, padding=1)
        self.out = nn.Conv2d(out_dim + 16, out_dim - 1, 3, padding=1)

    def forward(self, corr: torch.Tensor, delta: torch.Tensor) -> torch.Tensor:
        c = F.silu(self.c2(F.silu(self.c1(corr))))
        d = F.silu(self.d2(F.silu(self.d1(delta))))
        return torch.cat([F.silu(self.out(torch.cat([c, d], dim=1))), delta], dim=1)


class StereoNetResidual(ResidualModel):
    """Compact IGEV-style stereo refinement predicting the residual (method ``"stereonet"``).

    Parameters (JSON-serialisable, stored resolved in ``self.config``)
    ----------
    residual_sd : px per normalised unit (``stats["residual_sd"]``); None warns and uses 1.
    max_delta_px, delta_step_px : hypothesis range and spacing (full-resolution px).
    downsample : feature/volume/GRU resolution factor (1 or 2).
    feat_channels, feat_dim, groups : encoder widths, matching-feature width, correlation groups.
    volume_channels : Conv3d width of the regularisation.
    context_dim, hidden_dim : context-feature and GRU widths.
    iters : GRU iterations (``predict(iters=...)`` may override).
    lookup_radius : hypotheses looked up on each side of the current delta.
    norm_groups : maximum GroupNorm groups.
    loss_gamma, loss_beta, init_weight : sequence-loss decay, smooth-L1 beta (normalised units)
        and the weight of the soft-argmin initial estimate.
    """

    method: ClassVar[str] = "stereonet"
    uses_table: ClassVar[bool] = False
    default_train_config: ClassVar[dict[str, Any]] = {"batch_size": 4}

    def __init__(self, **config: Any) -> None:
        unknown = sorted(set(config) - set(_DEFAULTS))
        if unknown:
            raise ConfigError(f"unknown stereonet config keys: {', '.join(unknown)}")
        cfg = {**_DEFAULTS, **config}
        cfg["feat_channels"] = [int(c) for c in cfg["feat_channels"]]
        if len(cfg["feat_channels"]) != 2:
            raise ConfigError("stereonet feat_channels must list two widths")
        if int(cfg["downsample"]) not in (1, 2):
            raise ConfigError("stereonet downsample must be 1 or 2")
        if int(cfg["feat_dim"]) % int(cfg["groups"]):
            raise ConfigError("stereonet feat_dim must be divisible by groups")
        if cfg["residual_sd"] is not None and not float(cfg["residual_sd"]) > 0:
            raise ConfigError("stereonet residual_sd must be > 0 px")
        super().__init__(**cfg)
        if cfg["residual_sd"] is None:
            warnings.warn(
                "stereonet: no residual_sd in the config; using 1.0 px per normalised unit "
                "(pass stats['residual_sd'])",
                stacklevel=2,
            )
        self.residual_sd = float(cfg["residual_sd"] or 1.0)
        self.ds = int(cfg["downsample"])
        self.register_buffer(
            "deltas_px",
            delta_hypotheses(float(cfg["max_delta_px"]), float(cfg["delta_step_px"])),
            persistent=False,
        )
        g, ng = int(cfg["groups"]), int(cfg["norm_groups"])
        fc = tuple(cfg["feat_channels"])
        hid, ctx, vc = int(cfg["hidden_dim"]), int(cfg["context_dim"]), int(cfg["volume_channels"])
        self.fnet = _Encoder(1, fc, int(cfg["feat_dim"]), self.ds, ng)
        self.cnet = _Encoder(N_COND + 1, fc, ctx, self.ds, ng)
        self.reg = nn.Sequential(
            nn.Conv3d(g, vc, 3, padding=1),
            _gn(vc, ng),
            nn.SiLU(),
            nn.Conv3d(vc, vc, 3, padding=1),
            _gn(vc, ng),
            nn.SiLU(),
            nn.Conv3d(vc, g, 3, padding=1),
        )
        self.cost = nn.Conv3d(g, 1, 3, padding=1)
        self.to_hidden = nn.Conv2d(ctx, hid, 3, padding=1)
        self.to_gates = nn.Conv2d(ctx, 3 * hid, 3, padding=1)
        k = 2 * int(cfg["lookup_radius"]) + 1
        self.motion = _MotionEncoder(2 * g * k, hid)
        self.gru = _ConvGRU(hid, hid + ctx)
        self.delta_head = nn.Sequential(
            nn.Conv2d(hid, 2 * hid, 3, padding=1), nn.SiLU(), nn.Conv2d(2 * hid, 1, 3, padding=1)
        )
        self.mask_head = nn.Sequential(
            nn.Conv2d(hid, 2 * hid, 3, padding=1), nn.SiLU(), nn.Conv2d(2 * hid, 9 * self.ds**2, 1)
        )
        nn.init.zeros_(self.delta_head[-1].weight)  # start as "init + no update"
        nn.init.zeros_(self.delta_head[-1].bias)

    # ------------------------------------------------------------------ forward
    def forward(
        self, cond: torch.Tensor, mask: torch.Tensor, iters: int | None = None
    ) -> list[torch.Tensor]:
        """Full-resolution ``delta`` (px) estimates: [soft-argmin init, GRU 1, ..., GRU iters].

        ``delta`` is the line shift with ``tc1[y] ~= tc2r[y - delta]`` (residual = -delta).
        """
        n_iter = int(self.config["iters"] if iters is None else iters)
        h, w = cond.shape[-2:]
        x = torch.cat([cond * mask, mask], dim=1)
        x, _ = pad_to_multiple(x, self.ds)
        left, right = x[:, 0:1], x[:, 1:2]
        feats = self.fnet(torch.cat([left, right], dim=0))
        f_l, f_r = feats.chunk(2, dim=0)
        g = int(self.config["groups"])
        deltas = self.deltas_px.to(cond.dtype)
        gwc = groupwise_correlation_volume(f_l, f_r, deltas, g, self.ds)
        geo = self.reg(gwc) + gwc
        delta = soft_argmin(self.cost(geo), deltas)  # (B, 1, h', w') full-res px
        volume = torch.cat([geo, gwc], dim=1)

        ctx = self.cnet(x)
        hidden = torch.tanh(self.to_hidden(ctx))
        cz, cr, cq = self.to_gates(ctx).chunk(3, dim=1)
        inp = F.silu(ctx)
        size = (x.shape[-2], x.shape[-1])
        outs = [F.interpolate(delta, size=size, mode="bilinear", align_corners=False)]
        radius = int(self.config["lookup_radius"])
        for _ in range(n_iter):
            delta = delta.detach()
            corr = lookup_volume(volume, delta, deltas, radius)
            motion = self.motion(corr, delta)
            hidden = self.gru(hidden, torch.cat([motion, inp], dim=1), cz, cr, cq)
            delta = delta + self.delta_head(hidden)
            outs.append(convex_upsample(delta, 0.25 * self.mask_head(hidden), self.ds))
        return [o[..., :h, :w] for o in outs]

    def delta_to_residual(self, delta_px: torch.Tensor) -> torch.Tensor:
        """Normalised residual ``-delta / residual_sd`` (r = d_c - d_u = -delta)."""
        return -delta_px / self.residual_sd

    # ------------------------------------------------------------------ interface
    def training_loss(self, batch: dict[str, Any]) -> torch.Tensor:
        """Gamma-weighted smooth-L1 sequence loss on valid pixels (normalised units)."""
        cond, mask = batch["cond"], batch["mask"]
        target = batch["target"].to(cond.dtype)
        outs = self(cond, mask)
        n = len(outs) - 1
        gamma = float(self.config["loss_gamma"])
        weights = [float(self.config["init_weight"])] + [gamma ** (n - 1 - i) for i in range(n)]
        w_mask = loss_mask(batch).to(cond.dtype)
        denom = w_mask.sum().clamp_min(1.0)
        total = cond.new_zeros(())
        for wt, delta in zip(weights, outs, strict=True):
            err = F.smooth_l1_loss(
                self.delta_to_residual(delta),
                target,
                reduction="none",
                beta=float(self.config["loss_beta"]),
            )
            total = total + wt * (err * w_mask).sum() / denom
        return total / sum(weights)

    @torch.no_grad()
    def predict(
        self, batch: dict[str, Any], iters: int | None = None, **kw: Any
    ) -> dict[str, torch.Tensor | None]:
        """``{"residual": (B, 1, H, W) float32 normalised, "uncertainty": None}``.

        ``iters`` overrides the number of GRU iterations; other keywords are ignored.
        Invalid pixels (mask 0) get residual 0.
        """
        was_training = self.training
        self.eval()
        try:
            ref = next(self.parameters())
            cond = batch["cond"].to(device=ref.device, dtype=ref.dtype)
            mask = batch["mask"].to(device=ref.device, dtype=ref.dtype)
            delta = self(cond, mask, iters)[-1]
        finally:
            self.train(was_training)
        residual = (self.delta_to_residual(delta) * mask).float().contiguous()
        return {"residual": residual, "uncertainty": None}


def build(config: dict[str, Any] | None = None) -> StereoNetResidual:
    """Build a :class:`StereoNetResidual` from its JSON config (``{"residual_sd": ...}``)."""
    return StereoNetResidual(**(config or {}))
