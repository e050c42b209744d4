"""Conditional denoising diffusion for the disparity residual (method ``"diffusion"``, as Palette).

The model learns ``p(r | cond)``: the residual field ``r`` (in normalised units, the target of
:func:`kaguyadem.learn.models.features.make_target`) given the conditioning planes of
:func:`kaguyadem.learn.models.features.make_inputs` (TC1 detail, rectified TC2 detail, compressed
disparity high-pass, DN level) and the validity mask. Everything comes from HuggingFace
``diffusers`` (built offline from the config, never ``from_pretrained``):

* network: ``UNet2DModel`` whose input is the noisy residual concatenated with the condition
  channels and the mask (Palette conditioning: ``in_channels = 1 + 4 + 1``), predicting the noise
  epsilon; plain ResNet blocks at every level, self-attention only in the middle block;
* training: ``DDPMScheduler`` with 2000 cosine (``squaredcos_cap_v2``) timesteps; loss = MSE
  between predicted and true noise on valid pixels only;
* sampling: ``sampler="ddpm"`` is the paper's ancestral sampler (1000 steps by default, the
  Palette setting); the fast default is deterministic DDIM (eta 0, ``timestep_spacing="leading"``,
  20 steps in the demo preset, 50 in the paper preset); DPM-Solver++ (2M, 25 steps,
  ``DPMSolverMultistepScheduler(lambda_min_clipped=-5.1)``) is the other fast option;
* EMA weights via ``diffusers.training_utils.EMAModel`` (warm-up schedule, power 2/3), kept as
  buffers of this module (so ``state_dict()`` holds them) and used for sampling.

Scaling. The diffusion runs on ``x0 = target_scale * target`` with ``target_scale = 1``: the
target ``residual / residual_sd`` already has unit variance, which is what the N(0, 1) prior of
the forward process assumes. ``clip_sample`` is off in every scheduler, so heavy-tailed
residuals (|x0| of 5-10) are never clipped to the [-1, 1] image range.

Start of the reverse process. With the cosine schedule the last training timestep has
``alpha_bar ~ 6e-10``; a sampler that starts there (DDIM/DPM-Solver with ``"trailing"`` or
``"linspace"`` spacing) divides the epsilon error by ``sqrt(alpha_bar)`` in its first x0
estimate. Measured with a Gaussian-oracle epsilon (posterior N(mu, 0.5^2), K = 16) plus 1 %
random error: DDIM-20 trailing returned samples with SD 14 instead of 0.5, DPM-Solver++-25
linspace SD 12; DDIM-50 ``"leading"`` (first t = 1961), DPM-Solver++ with
``lambda_min_clipped=-5.1`` and DDPM-1000 matched their error-free runs within 0.01 (SD
0.48-0.50). With 20 % error DDIM (20 or 50 steps) and DDPM still gave SD 0.48-0.50, but
DPM-Solver++-25 gave 0.99 (50 steps: 0.65); hence DDIM as the fast default (checked in
``tests/test_diffusion.py``).

Invalid pixels. The loss is masked to valid pixels and x0 is 0 at invalid ones; during
sampling the invalid pixels are pinned to the forward-noised state of x0 = 0 before every
network call (see :func:`sample_loop`), so they look as in training to their neighbours.

Estimate and uncertainty. :meth:`DiffusionResidual.predict` draws ``n_samples`` (K, default 4)
samples per tile and returns their mean as ``"residual"`` (the posterior-mean estimate: about
half the MSE of one sample when the samples scatter like the truth does) and their per-pixel SD
(``correction=1``) as ``"uncertainty"`` (None for K = 1). Sampling is deterministic given
``seed`` (or a CPU ``torch.Generator``) and the batch composition. Invalid pixels (mask 0) get
residual 0 and uncertainty 0.

Trainer hooks. :meth:`DiffusionResidual.after_step` must run after every ``optimizer.step()``
(it updates the EMA weights; :mod:`kaguyadem.learn.train` calls it and, because this class overrides
it, switches its own generic EMA off, so the trainer's ``ema_decay`` option does not apply;
the model's ``ema_decay`` kwarg does). ``state_dict()`` / ``load_state_dict()`` carry the EMA
weights (buffers ``ema.w__*``) and the EMA update counter, so ``model.safetensors`` needs
nothing else. Until ``after_step`` has run once, :meth:`predict` uses the raw weights.
:meth:`ema_state_dict` returns the EMA weights under the ``UNet2DModel`` parameter names (for
a bare ``UNet2DModel``). The trainer's validation loss uses the raw weights.

Presets (:data:`PRESETS`, pick with ``preset=``; explicit kwargs override): ``"demo"`` is a
~1 M-parameter UNet (16, 32, 64, 64) for 128 x 128 crops on a CPU, ``"paper"`` the Palette-size
UNet (64, 128, 256, 512), two ResNet blocks per level, dropout 0.2, ~57 M parameters, for 256 x
256 tiles on a GPU. :data:`TRAIN_PRESETS` holds the matching training settings.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar

import torch
from diffusers import DDIMScheduler, DDPMScheduler, DPMSolverMultistepScheduler, UNet2DModel
from diffusers.training_utils import EMAModel
from torch import nn

from ...errors import ConfigError
from .base import ResidualModel, masked_loss, pad_to_multiple
from .features import N_COND

#: Constructor settings of the two model sizes (see the module docstring).
PRESETS: dict[str, dict[str, Any]] = {
    "demo": {
        "block_out_channels": [16, 32, 64, 64],
        "layers_per_block": 1,
        "norm_num_groups": 8,
        "attention_head_dim": 16,
        "mid_attention": True,
        "dropout": 0.0,
        "ema_decay": 0.999,
        "n_samples": 4,
        "sampler": "ddim",
        "steps": 20,
    },
    "paper": {
        "block_out_channels": [64, 128, 256, 512],
        "layers_per_block": 2,
        "norm_num_groups": 32,
        "attention_head_dim": 32,
        "mid_attention": True,
        "dropout": 0.2,
        "ema_decay": 0.9999,
        "n_samples": 4,
        "sampler": "ddim",
        "steps": 50,
    },
}

#: Suggested training settings per preset (crop = tile crop size in px; Palette: Adam 5e-5).
TRAIN_PRESETS: dict[str, dict[str, Any]] = {
    "demo": {"crop": 128, "batch_size": 4, "lr": 2e-4, "weight_decay": 0.0},
    "paper": {"crop": 256, "batch_size": 16, "lr": 5e-5, "weight_decay": 0.0},
}

#: Sampler name -> default number of denoising steps.
SAMPLER_STEPS: dict[str, int] = {"ddpm": 1000, "ddim": 50, "dpmsolver": 25}

#: DPM-Solver++ lambda clip recommended by diffusers for the cosine schedule.
DPM_LAMBDA_MIN_CLIPPED: float = -5.1

#: An epsilon predictor ``eps(x_t, t)`` with x_t (N, 1, H, W) and integer timestep t.
EpsFn = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]


def make_scheduler(
    sampler: str,
    num_train_timesteps: int = 2000,
    beta_schedule: str = "squaredcos_cap_v2",
    timestep_spacing: str | None = None,
) -> DDPMScheduler | DDIMScheduler | DPMSolverMultistepScheduler:
    """A fresh diffusers scheduler for ``sampler`` (``"ddpm"``, ``"ddim"`` or ``"dpmsolver"``).

    ``clip_sample`` is always off. ``timestep_spacing`` defaults to ``"leading"`` for DDPM/DDIM
    (DDIM with ``steps_offset=1``) and ``"linspace"`` with ``lambda_min_clipped=-5.1`` for
    DPM-Solver++; see the module docstring for why ``"trailing"`` is a bad idea here.
    """
    common = {"num_train_timesteps": int(num_train_timesteps), "beta_schedule": beta_schedule}
    if sampler == "ddpm":
        return DDPMScheduler(
            **common,
            clip_sample=False,
            variance_type="fixed_small",
            timestep_spacing=timestep_spacing or "leading",
        )
    if sampler == "ddim":
        spacing = timestep_spacing or "leading"
        return DDIMScheduler(
            **common,
            clip_sample=False,
            set_alpha_to_one=True,
            steps_offset=1 if spacing == "leading" else 0,
            timestep_spacing=spacing,
        )
    if sampler == "dpmsolver":
        return DPMSolverMultistepScheduler(
            **common,
            algorithm_type="dpmsolver++",
            solver_order=2,
            lambda_min_clipped=DPM_LAMBDA_MIN_CLIPPED,
            final_sigmas_type="zero",
            timestep_spacing=timestep_spacing or "linspace",
        )
    raise ConfigError(f"unknown diffusion sampler {sampler!r} (use ddpm, ddim or dpmsolver)")


def sample_loop(
    eps_fn: EpsFn,
    shape: tuple[int, ...],
    scheduler: DDPMScheduler | DDIMScheduler | DPMSolverMultistepScheduler,
    steps: int,
    generator: torch.Generator | None = None,
    device: torch.device | str = "cpu",
    dtype: torch.dtype = torch.float32,
    progress: bool = False,
    zero_where: torch.Tensor | None = None,
) -> torch.Tensor:
    """Run a reverse diffusion from N(0, I) noise of ``shape`` with ``eps_fn``; return x0.

    The initial noise is drawn on the CPU from ``generator`` (so results do not depend on the
    device), DDPM's ancestral noise from the same generator. ``eps_fn(x_t, t)`` gets the
    (scheduler-scaled) sample and a (N,) int64 timestep tensor. Where the boolean
    ``zero_where`` (broadcastable to ``shape``) is True, the sample is pinned before every
    network call to the forward-noised state of x0 = 0, ``sqrt(1 - alpha_bar_t) * n`` (fixed
    noise ``n``), as in training, so those pixels never feed off-distribution values to their
    neighbours (RePaint-style known region).
    """
    scheduler.set_timesteps(int(steps), device=device)
    x = torch.randn(shape, generator=generator, dtype=torch.float32).to(device=device, dtype=dtype)
    x = x * scheduler.init_noise_sigma
    pin_noise = None
    if zero_where is not None:
        zero_where = zero_where.to(device=device, dtype=torch.bool)
        pin_noise = torch.randn(shape, generator=generator, dtype=torch.float32)
        pin_noise = pin_noise.to(device=device, dtype=dtype)
        alphas_cumprod = scheduler.alphas_cumprod.to(device=device, dtype=torch.float32)
    step_kw: dict[str, Any] = {}
    if isinstance(scheduler, DDPMScheduler):
        step_kw["generator"] = generator
    timesteps = scheduler.timesteps
    if progress:
        from tqdm.auto import tqdm

        timesteps = tqdm(timesteps, desc="diffusion", unit="step", leave=False)
    for t in timesteps:
        if pin_noise is not None:
            sigma = torch.sqrt(1.0 - alphas_cumprod[int(t)]).to(dtype)
            x = torch.where(zero_where, sigma * pin_noise, x)
        tt = torch.full((shape[0],), int(t), device=device, dtype=torch.long)
        eps = eps_fn(scheduler.scale_model_input(x, t), tt)
        x = scheduler.step(eps.to(x.dtype), t, x, **step_kw).prev_sample
    return x


class _EmaWeights(nn.Module):
    """EMA copies of a module's parameters, held as buffers (so they travel in ``state_dict``)."""

    def __init__(self, module: nn.Module) -> None:
        super().__init__()
        self.names: list[str] = [n for n, _ in module.named_parameters()]
        for name, p in module.named_parameters():
            self.register_buffer(self.key(name), p.detach().clone())
        self.register_buffer("num_updates", torch.zeros((), dtype=torch.long))

    @staticmethod
    def key(name: str) -> str:
        """Buffer name of parameter ``name`` (dots are not allowed in buffer names)."""
        return "w__" + name.replace(".", "__")

    def tensors(self) -> list[torch.Tensor]:
        """The EMA tensors in the module's parameter order."""
        return [getattr(self, self.key(n)) for n in self.names]

    def as_dict(self) -> dict[str, torch.Tensor]:
        """``{parameter name: EMA tensor}`` (live tensors, not copies)."""
        return dict(zip(self.names, self.tensors(), strict=True))


class DiffusionResidual(ResidualModel):
    """Palette-style conditional diffusion for the normalised residual (method ``"diffusion"``).

    Parameters (all JSON-serialisable, stored resolved in ``self.config``)
    ----------
    preset : ``"demo"`` or ``"paper"`` (:data:`PRESETS`); other kwargs override it.
    cond_channels : number of condition planes (4, :data:`features.N_COND`).
    block_out_channels, layers_per_block, norm_num_groups, attention_head_dim, dropout :
        ``UNet2DModel`` settings; ``mid_attention`` toggles the middle-block self-attention.
    num_train_timesteps, beta_schedule : training noise schedule (2000, cosine).
    target_scale : x0 = target_scale * target (1.0; see module docstring).
    sampler, steps : default sampler (``"ddim"``, ``"dpmsolver"``, ``"ddpm"``) and its step count
        (None: :data:`SAMPLER_STEPS`).
    n_samples : samples averaged per tile by :meth:`predict` (K).
    ema_decay, ema_power : EMAModel maximum decay and warm-up power (decay after n updates is
        ``min(ema_decay, 1 - (1 + n)^-ema_power)``).
    """

    method: ClassVar[str] = "diffusion"
    uses_table: ClassVar[bool] = False
    default_train_config: ClassVar[dict[str, Any]] = dict(TRAIN_PRESETS["demo"])

    def __init__(self, preset: str = "demo", **overrides: Any) -> None:
        if preset not in PRESETS:
            raise ConfigError(f"unknown diffusion preset {preset!r} (use {', '.join(PRESETS)})")
        cfg: dict[str, Any] = {
            "cond_channels": N_COND,
            "num_train_timesteps": 2000,
            "beta_schedule": "squaredcos_cap_v2",
            "target_scale": 1.0,
            "ema_power": 2.0 / 3.0,
            **PRESETS[preset],
        }
        unknown = sorted(set(overrides) - set(cfg))
        if unknown:
            raise ConfigError(f"unknown diffusion config keys: {', '.join(unknown)}")
        cfg.update(overrides)
        cfg["block_out_channels"] = [int(c) for c in cfg["block_out_channels"]]
        if cfg["sampler"] not in SAMPLER_STEPS:
            raise ConfigError(f"unknown diffusion sampler {cfg['sampler']!r}")
        if int(cfg["n_samples"]) < 1:
            raise ConfigError("diffusion n_samples must be >= 1")
        super().__init__(preset=preset, **cfg)
        # instance override of the class default: kaguyadem.learn.train reads it after building
        self.default_train_config = dict(TRAIN_PRESETS[preset])
        levels = len(cfg["block_out_channels"])
        self.multiple = 2 ** (levels - 1)
        self.unet = UNet2DModel(
            sample_size=None,
            in_channels=1 + int(cfg["cond_channels"]) + 1,
            out_channels=1,
            block_out_channels=tuple(cfg["block_out_channels"]),
            layers_per_block=int(cfg["layers_per_block"]),
            down_block_types=("DownBlock2D",) * levels,
            up_block_types=("UpBlock2D",) * levels,
            norm_num_groups=int(cfg["norm_num_groups"]),
            attention_head_dim=int(cfg["attention_head_dim"]),
            add_attention=bool(cfg["mid_attention"]),
            dropout=float(cfg["dropout"]),
            num_train_timesteps=int(cfg["num_train_timesteps"]),
        )
        self.train_scheduler = DDPMScheduler(
            num_train_timesteps=int(cfg["num_train_timesteps"]),
            beta_schedule=cfg["beta_schedule"],
            clip_sample=False,
        )
        self.ema = _EmaWeights(self.unet)
        self._ema_rule = EMAModel(
            [],
            decay=float(cfg["ema_decay"]),
            use_ema_warmup=True,
            inv_gamma=1.0,
            power=float(cfg["ema_power"]),
        )

    # ------------------------------------------------------------------ network
    def _net_input(self, x_t: torch.Tensor, cond: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        return torch.cat([x_t, cond * mask, mask], dim=1)

    def _prepare(self, batch: dict[str, Any]) -> tuple[torch.Tensor, torch.Tensor, tuple[int, int]]:
        """Cond and mask on the model's device/dtype, padded to a multiple of 2^(levels-1)."""
        ref = next(self.unet.parameters())
        cond = batch["cond"].to(device=ref.device, dtype=ref.dtype)
        mask = batch["mask"].to(device=ref.device, dtype=ref.dtype)
        h, w = cond.shape[-2:]
        cond, _ = pad_to_multiple(cond, self.multiple)
        mask_p = torch.zeros(
            (mask.shape[0], 1, cond.shape[-2], cond.shape[-1]), device=ref.device, dtype=ref.dtype
        )
        mask_p[..., :h, :w] = mask
        return cond, mask_p, (h, w)

    def eps(
        self,
        x_t: torch.Tensor,
        t: torch.Tensor,
        cond: torch.Tensor,
        mask: torch.Tensor,
        use_ema: bool = False,
    ) -> torch.Tensor:
        """Predicted noise (N, 1, H, W) for noisy residual ``x_t`` at timesteps ``t`` (N,)."""
        inp = self._net_input(x_t, cond, mask)
        if use_ema:
            out = torch.func.functional_call(self.unet, self.ema.as_dict(), (inp, t))
        else:
            out = self.unet(inp, t)
        return out.sample

    # ------------------------------------------------------------------ training
    def training_loss(self, batch: dict[str, Any]) -> torch.Tensor:
        """Masked epsilon-MSE at a uniformly drawn timestep per tile (uses the global RNG)."""
        cond, mask, (h, w) = self._prepare(batch)
        target = batch["target"].to(device=cond.device, dtype=cond.dtype)
        x0 = torch.zeros_like(mask)
        x0[..., :h, :w] = target * float(self.config["target_scale"])
        x0 = x0 * mask  # invalid pixels: x0 = 0, as pinned during sampling
        noise = torch.randn_like(x0)
        t = torch.randint(
            0, int(self.config["num_train_timesteps"]), (x0.shape[0],), device=x0.device
        )
        x_t = self.train_scheduler.add_noise(x0, noise, t)
        pred = self.eps(x_t, t, cond, mask)
        return masked_loss(pred, noise, mask, "l2")

    @torch.no_grad()
    def after_step(self) -> None:
        """Update the EMA weights; call once after every ``optimizer.step()``."""
        rule = self._ema_rule
        rule.shadow_params = self.ema.tensors()  # rebind: .to()/load may have replaced buffers
        rule.optimization_step = int(self.ema.num_updates)
        rule.step(self.unet.parameters())
        self.ema.num_updates.fill_(rule.optimization_step)

    def ema_state_dict(self) -> dict[str, torch.Tensor]:
        """EMA weights keyed by ``UNet2DModel`` parameter names (detached copies)."""
        return {k: v.detach().clone() for k, v in self.ema.as_dict().items()}

    @torch.no_grad()
    def load_ema_state_dict(self, state: dict[str, torch.Tensor], num_updates: int = 1) -> None:
        """Load EMA weights from :meth:`ema_state_dict` output (sets the update counter)."""
        live = self.ema.as_dict()
        missing = sorted(set(live) - set(state))
        if missing:
            raise KeyError(f"EMA state lacks {len(missing)} weights, e.g. {missing[0]}")
        for k, v in live.items():
            v.copy_(state[k])
        self.ema.num_updates.fill_(int(num_updates))

    @property
    def ema_updates(self) -> int:
        """Number of :meth:`after_step` calls so far (restored from checkpoints)."""
        return int(self.ema.num_updates)

    # ------------------------------------------------------------------ inference
    @torch.no_grad()
    def predict(
        self,
        batch: dict[str, Any],
        n_samples: int | None = None,
        sampler: str | None = None,
        steps: int | None = None,
        seed: int = 0,
        generator: torch.Generator | None = None,
        use_ema: bool | None = None,
        timestep_spacing: str | None = None,
        progress: bool = False,
        **kw: Any,
    ) -> dict[str, torch.Tensor | None]:
        """Mean of K reverse-diffusion samples and their per-pixel SD, normalised units.

        Parameters
        ----------
        batch : ``{"cond": (B, C, H, W), "mask": (B, 1, H, W), ...}`` (any H, W).
        n_samples : K (default ``config["n_samples"]``).
        sampler, steps : override ``config["sampler"]`` / ``config["steps"]``; ``"ddpm"`` with
            1000 steps is the paper's ancestral sampler.
        seed, generator : a CPU ``torch.Generator`` (used as is) or a seed for a fresh one.
        use_ema : sample with the EMA weights (default: yes once :meth:`after_step` ran).
        timestep_spacing : scheduler spacing override (see :func:`make_scheduler`).
        progress : tqdm bar over the denoising steps.

        Returns
        -------
        ``{"residual": (B, 1, H, W) float32, "uncertainty": (B, 1, H, W) float32 or None}``.
        """
        k = int(n_samples if n_samples is not None else self.config["n_samples"])
        if k < 1:
            raise ValueError("n_samples must be >= 1")
        name = sampler or self.config["sampler"]
        if steps is None:
            same = name == self.config["sampler"] and self.config.get("steps") is not None
            steps = int(self.config["steps"]) if same else SAMPLER_STEPS.get(name, 0)
        scheduler = make_scheduler(
            name,
            self.config["num_train_timesteps"],
            self.config["beta_schedule"],
            timestep_spacing,
        )
        if generator is None:
            generator = torch.Generator().manual_seed(int(seed))
        ema = self.ema_updates > 0 if use_ema is None else bool(use_ema)
        cond, mask, (h, w) = self._prepare(batch)
        b = cond.shape[0]
        cond_k = cond.repeat_interleave(k, dim=0)
        mask_k = mask.repeat_interleave(k, dim=0)
        was_training = self.training
        self.eval()
        try:
            x0 = sample_loop(
                lambda x, t: self.eps(x, t, cond_k, mask_k, use_ema=ema),
                (b * k, 1, cond.shape[-2], cond.shape[-1]),
                scheduler,
                int(steps),
                generator=generator,
                device=cond.device,
                dtype=cond.dtype,
                progress=progress,
                zero_where=mask_k < 0.5,
            )
        finally:
            self.train(was_training)
        x0 = x0.float().reshape(b, k, cond.shape[-2], cond.shape[-1])[..., :h, :w]
        x0 = x0 / float(self.config["target_scale"])
        valid = mask[..., :h, :w].float()
        residual = x0.mean(dim=1, keepdim=True) * valid
        uncertainty = x0.std(dim=1, keepdim=True, correction=1) * valid if k > 1 else None
        return {"residual": residual.contiguous(), "uncertainty": uncertainty}


def build(config: dict[str, Any] | None = None) -> DiffusionResidual:
    """Build a :class:`DiffusionResidual` from its JSON config (``{"preset": "demo", ...}``)."""
    return DiffusionResidual(**(config or {}))
