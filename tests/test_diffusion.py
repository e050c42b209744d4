"""Tests of kaguyadem.learn.models.diffusion (tiny sizes, oracle epsilon predictors)."""

from __future__ import annotations

import json
import math

import pytest
import torch
from diffusers import DDPMScheduler, UNet2DModel
from safetensors.torch import load_file, save_file

from kaguyadem.errors import ConfigError
from kaguyadem.learn.models import build_model
from kaguyadem.learn.models.diffusion import (
    PRESETS,
    DiffusionResidual,
    build,
    make_scheduler,
    sample_loop,
)

T = 2000
TINY = {
    "block_out_channels": [8, 16],
    "norm_num_groups": 4,
    "attention_head_dim": 8,
    "n_samples": 3,
    "steps": 4,
}


@pytest.fixture(autouse=True)
def _threads():
    n = torch.get_num_threads()
    torch.set_num_threads(1)  # 2 cores shared: 1 thread is far faster under load
    yield
    torch.set_num_threads(n)


def _alphas_cumprod() -> torch.Tensor:
    return DDPMScheduler(num_train_timesteps=T, beta_schedule="squaredcos_cap_v2").alphas_cumprod


def _field(h: int = 24, w: int = 20) -> torch.Tensor:
    yy = torch.linspace(0, 6, h)[:, None]
    xx = torch.linspace(0, 4, w)[None, :]
    return 2.0 * torch.sin(yy) * torch.cos(xx)


def _gaussian_oracle(mu: torch.Tensor, s: float, err: float = 0.0, seed: int = 5):
    """Bayes-optimal epsilon for x0 ~ N(mu, s^2) per pixel (+ optional random error)."""
    ac = _alphas_cumprod()
    gen = torch.Generator().manual_seed(seed)

    def eps(x: torch.Tensor, t: torch.Tensor) -> torch.Tensor:
        a = ac[int(t[0])]
        sa, s1 = a.sqrt(), (1 - a).sqrt()
        ex0 = mu + sa * s * s / (a * s * s + 1 - a) * (x - sa * mu)
        e = (x - sa * ex0) / s1
        if err:
            e = e + err * torch.randn(e.shape, generator=gen)
        return e

    return eps


def _batch(b: int = 2, h: int = 20, w: int = 28, seed: int = 0) -> dict[str, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    mask = torch.ones(b, 1, h, w)
    mask[:, :, :3, :5] = 0
    return {
        "cond": torch.randn(b, 4, h, w, generator=g),
        "mask": mask,
        "table": None,
        "target": torch.randn(b, 1, h, w, generator=g) * mask,
    }


def _train(model: DiffusionResidual, steps: int = 2) -> None:
    opt = torch.optim.Adam(model.parameters(), 1e-3)
    torch.manual_seed(0)
    for _ in range(steps):
        loss = model.training_loss(_batch())
        opt.zero_grad()
        loss.backward()
        opt.step()
        model.after_step()


@pytest.mark.parametrize("sampler,steps", [("ddim", 20), ("dpmsolver", 25), ("ddpm", 1000)])
def test_oracle_that_knows_x0_is_reproduced(sampler, steps):
    x0 = _field()[None, None].repeat(2, 1, 1, 1)
    ac = _alphas_cumprod()

    def eps(x, t):
        a = ac[int(t[0])]
        return (x - a.sqrt() * x0) / (1 - a).sqrt()

    out = sample_loop(eps, tuple(x0.shape), make_scheduler(sampler), steps, torch.Generator())
    tol = 1e-3 if sampler != "ddpm" else 1e-2
    assert float((out - x0).abs().max()) < tol


def test_k_sample_mean_beats_one_sample_and_sd_matches_posterior():
    mu, s, k = _field(), 0.5, 8
    x = sample_loop(
        _gaussian_oracle(mu, s), (k, 1, *mu.shape), make_scheduler("ddim"), 50, torch.Generator()
    )
    rmse_one = float(((x[:, 0] - mu) ** 2).mean(dim=(1, 2)).sqrt().mean())
    rmse_mean = float(((x.mean(0)[0] - mu) ** 2).mean().sqrt())
    assert rmse_one == pytest.approx(s, rel=0.1)
    assert rmse_mean < 0.5 * rmse_one  # 1/sqrt(8) = 0.35 expected
    assert float(x.std(0, correction=1).mean()) == pytest.approx(s, rel=0.1)


def test_default_sampler_tolerates_epsilon_error_but_trailing_does_not():
    mu, s, k = _field(16, 16), 0.5, 8
    shape = (k, 1, 16, 16)
    good = sample_loop(
        _gaussian_oracle(mu, s, err=0.01), shape, make_scheduler("ddim"), 20, torch.Generator()
    )
    bad = sample_loop(
        _gaussian_oracle(mu, s, err=0.01),
        shape,
        make_scheduler("ddim", timestep_spacing="trailing"),
        20,
        torch.Generator(),
    )
    assert float(good.std(0).mean()) == pytest.approx(s, rel=0.15)
    assert float(bad.std(0).mean()) > 4 * s


def test_predict_shapes_dtypes_mask_and_single_sample():
    model = DiffusionResidual(**TINY)
    batch = _batch(2, 21, 27)
    out = model.predict(batch)
    assert out["residual"].shape == (2, 1, 21, 27)
    assert out["residual"].dtype == torch.float32
    unc = out["uncertainty"]
    assert unc is not None and unc.shape == (2, 1, 21, 27) and unc.dtype == torch.float32
    assert float(unc.min()) >= 0.0 and float(unc[:, :, 5:, 5:].min()) > 0.0
    assert float(out["residual"][:, :, :3, :5].abs().max()) == 0.0
    assert torch.isfinite(out["residual"]).all()
    one = model.predict(batch, n_samples=1, sampler="dpmsolver", steps=3)
    assert one["uncertainty"] is None and one["residual"].shape == (2, 1, 21, 27)


def test_sampling_is_deterministic_given_seed():
    model = DiffusionResidual(**TINY)
    batch = _batch()
    a = model.predict(batch, seed=3, sampler="ddpm", steps=5)["residual"]
    b = model.predict(batch, seed=3, sampler="ddpm", steps=5)["residual"]
    c = model.predict(batch, seed=4, sampler="ddpm", steps=5)["residual"]
    assert torch.equal(a, b)
    assert not torch.equal(a, c)


def test_checkpoint_round_trip_with_ema(tmp_path):
    model = DiffusionResidual(**TINY)
    _train(model, 2)
    assert model.ema_updates == 2
    path = tmp_path / "diffusion.safetensors"
    save_file(model.state_dict(), str(path))
    (tmp_path / "config.json").write_text(json.dumps(model.config))
    clone = build(json.loads((tmp_path / "config.json").read_text()))
    clone.load_state_dict(load_file(str(path)))
    assert clone.ema_updates == 2
    batch = _batch(1, 16, 16, seed=7)
    ref = model.predict(batch, seed=11)
    got = clone.predict(batch, seed=11)
    assert torch.equal(ref["residual"], got["residual"])
    assert torch.equal(ref["uncertainty"], got["uncertainty"])


def test_ema_tracks_weights_and_is_used_for_sampling():
    model = DiffusionResidual(**TINY)
    before = model.ema_state_dict()
    _train(model, 3)
    name = next(iter(before))
    raw = dict(model.unet.named_parameters())[name].detach()
    ema = model.ema_state_dict()[name]
    assert not torch.equal(ema, before[name])  # moved
    assert not torch.equal(ema, raw)  # but lags the raw weights (decay > 0 after step 1)
    batch = _batch(1, 16, 16)
    with_ema = model.predict(batch, seed=1)["residual"]
    assert torch.equal(with_ema, model.predict(batch, seed=1, use_ema=True)["residual"])
    assert not torch.equal(with_ema, model.predict(batch, seed=1, use_ema=False)["residual"])
    # EMA weights load into a bare UNet2DModel and give the same epsilon
    bare = UNet2DModel.from_config(model.unet.config)
    bare.load_state_dict(model.ema_state_dict())
    x, t = torch.randn(1, 1, 16, 16), torch.tensor([500])
    cond, mask, _ = model._prepare(batch)
    with torch.no_grad():
        e1 = model.eps(x, t, cond, mask, use_ema=True)
        e2 = bare(torch.cat([x, cond * mask, mask], 1), t).sample
    assert torch.allclose(e1, e2, atol=1e-6)


def test_untrained_ema_falls_back_to_raw_weights():
    model = DiffusionResidual(**TINY)
    with torch.no_grad():
        for p in model.unet.parameters():
            p.add_(0.01)
    batch = _batch(1, 16, 16)
    assert model.ema_updates == 0
    assert torch.equal(
        model.predict(batch, seed=2)["residual"],
        model.predict(batch, seed=2, use_ema=False)["residual"],
    )


def test_training_loss_ignores_invalid_pixels():
    model = DiffusionResidual(**TINY)
    batch = _batch()
    changed = dict(batch)
    changed["target"] = batch["target"] + 50.0 * (1 - batch["mask"])
    torch.manual_seed(1)
    a = model.training_loss(batch)
    torch.manual_seed(1)
    b = model.training_loss(changed)
    assert torch.isfinite(a) and float(a.detach()) > 0
    assert float(a.detach()) == pytest.approx(float(b.detach()), rel=1e-6)
    a.backward()
    assert all(p.grad is not None for p in model.unet.parameters() if p.requires_grad)


def test_parameter_counts_and_presets():
    demo = build({"preset": "demo"})
    paper = build({"preset": "paper"})
    assert 0.5e6 < demo.n_parameters() < 2e6
    assert 50e6 < paper.n_parameters() < 65e6
    assert paper.config["block_out_channels"] == PRESETS["paper"]["block_out_channels"]
    # EMA copies are buffers, not trainable parameters
    assert sum(b.numel() for b in demo.ema.tensors()) == demo.n_parameters()


def test_config_round_trip_and_errors():
    model = build_model("diffusion", {"preset": "demo", "n_samples": 2})
    assert isinstance(model, DiffusionResidual) and model.method == "diffusion"
    again = build(json.loads(json.dumps(model.config)))
    assert again.config == model.config
    assert model.config["num_train_timesteps"] == T
    assert model.train_scheduler.config.beta_schedule == "squaredcos_cap_v2"
    with pytest.raises(ConfigError):
        build({"preset": "huge"})
    with pytest.raises(ConfigError):
        build({"no_such_key": 1})
    with pytest.raises(ConfigError):
        make_scheduler("euler")
    assert math.isclose(float(model.config["target_scale"]), 1.0)


def test_trainer_calls_after_step_and_model_file_keeps_ema(tmp_path):
    """kaguyadem.learn.train drives the EMA through after_step; model.safetensors round-trips it."""
    from _toy_tiles import write_toy_dataset

    from kaguyadem.learn.train import train
    from kaguyadem.learn.train_io import load_model

    toy = write_toy_dataset(tmp_path / "toy")
    cfg = {"epochs": 1, "crop": 32, "batch": 2, "max_steps_per_epoch": 3, "model": TINY}
    train(
        "diffusion",
        toy["index_csv"],
        toy["tiles_dir"],
        toy["stats_json"],
        tmp_path / "m",
        config=cfg,
        threads=1,
        device="cpu",
        progress=False,
    )
    model, meta = load_model(tmp_path / "m")
    assert isinstance(model, DiffusionResidual)
    assert model.ema_updates == 3
    assert meta["ema"] is False  # the trainer's generic EMA is off: the model keeps its own
    out = model.predict(_batch(1, 16, 16), seed=0)
    assert torch.isfinite(out["residual"]).all()
