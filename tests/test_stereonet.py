"""Tests of kaguyadem.learn.models.stereonet (sign convention, volume ops, tiny training)."""

from __future__ import annotations

import json
import math

import pytest
import torch
from safetensors.torch import load_file, save_file

from kaguyadem.errors import ConfigError
from kaguyadem.learn.models import build_model
from kaguyadem.learn.models.stereonet import (
    StereoNetResidual,
    build,
    convex_upsample,
    delta_hypotheses,
    groupwise_correlation_volume,
    lookup_volume,
    shift_lines,
    soft_argmin,
)

SD = 0.5


@pytest.fixture(autouse=True)
def _threads():
    n = torch.get_num_threads()
    torch.set_num_threads(1)  # 2 cores shared: 1 thread is far faster under load
    yield
    torch.set_num_threads(n)


def _texture(y: torch.Tensor, x: torch.Tensor, gen: torch.Generator, n: int = 10) -> torch.Tensor:
    """Sum of random separable sinusoids evaluated exactly at (y, x) (float64 grids)."""
    fy = torch.rand(n, generator=gen, dtype=torch.float64) * 0.2 + 0.04
    fx = torch.rand(n, generator=gen, dtype=torch.float64) * 0.2 + 0.04
    ph = torch.rand(n, 2, generator=gen, dtype=torch.float64) * 2 * math.pi
    out = torch.zeros(y.shape[0], x.shape[1], dtype=torch.float64)
    for i in range(n):
        out += torch.sin(2 * math.pi * fy[i] * y + ph[i, 0]) * torch.cos(
            2 * math.pi * fx[i] * x + ph[i, 1]
        )
    return (out / math.sqrt(n / 4)).float()


def _pair(shift_px: float, n: int = 40, seed: int = 0) -> tuple[torch.Tensor, torch.Tensor]:
    """(left, right) with left[y] = right[y - shift] exactly, each (1, 1, n, n)."""
    y = torch.arange(n, dtype=torch.float64)[:, None]
    x = torch.arange(n, dtype=torch.float64)[None, :]
    left = _texture(y, x, torch.Generator().manual_seed(seed))
    right = _texture(y + shift_px, x, torch.Generator().manual_seed(seed))
    return left[None, None], right[None, None]


def _shift_batch(gen: torch.Generator, b: int, n: int) -> dict[str, torch.Tensor]:
    """Toy tiles: a constant shift s ~ U(-1, 1) px per tile; target = -s / SD."""
    conds, targets = [], []
    y = torch.arange(n, dtype=torch.float64)[:, None]
    x = torch.arange(n, dtype=torch.float64)[None, :]
    for _ in range(b):
        s = float(torch.rand((), generator=gen, dtype=torch.float64) * 2 - 1)
        seed = int(torch.randint(0, 2**31 - 1, (), generator=gen))
        left = _texture(y, x, torch.Generator().manual_seed(seed))
        right = _texture(y + s, x, torch.Generator().manual_seed(seed))
        zero = torch.zeros_like(left)
        conds.append(torch.stack([left, right, zero, zero]))
        targets.append(torch.full((1, n, n), -s / SD))
    return {
        "cond": torch.stack(conds),
        "mask": torch.ones(b, 1, n, n),
        "table": None,
        "target": torch.stack(targets),
    }


def test_shift_lines_follows_the_disparity_convention():
    feat = torch.randn(1, 3, 12, 7, generator=torch.Generator().manual_seed(0))
    out = shift_lines(feat, 2.0)  # out[y] = feat[y - 2]
    assert torch.allclose(out[:, :, 2:], feat[:, :, :-2], atol=1e-5)
    assert float(out[:, :, :2].abs().max()) == 0.0
    half = shift_lines(feat, 0.5)
    assert torch.allclose(half[:, :, 1:], 0.5 * (feat[:, :, 1:] + feat[:, :, :-1]), atol=1e-5)
    per_pixel = shift_lines(feat, torch.full((1, 1, 12, 7), 2.0))
    assert torch.allclose(per_pixel, out, atol=1e-6)


def _ncc_profile(left: torch.Tensor, right: torch.Tensor, deltas: torch.Tensor) -> torch.Tensor:
    """Image-level normalised correlation for each hypothesis (an 'ideal' cost volume)."""
    vol = groupwise_correlation_volume(left, right, deltas, groups=1)[..., 8:-8, :]
    l2 = (left[..., 8:-8, :] ** 2).mean()
    r2 = torch.stack([(shift_lines(right, float(d))[..., 8:-8, :] ** 2).mean() for d in deltas])
    return vol.mean(dim=(0, 1, 3, 4)) / torch.sqrt(l2 * r2)


@pytest.mark.parametrize("shift", [0.75, -1.25, 0.5])
def test_ideal_volume_peaks_at_the_true_shift(shift):
    deltas = delta_hypotheses(2.0, 0.25)
    left, right = _pair(shift, n=96)
    ncc = _ncc_profile(left, right, deltas)
    assert float(deltas[int(ncc.argmax())]) == pytest.approx(shift)


@pytest.mark.parametrize("shift", [0.3, -0.6, 1.1])
def test_soft_argmin_of_ideal_volume_recovers_subpixel_shift_and_sign(shift):
    deltas = delta_hypotheses(2.0, 0.25)
    left, right = _pair(shift, n=96)
    ncc = _ncc_profile(left, right, deltas)
    est = float(soft_argmin((30.0 * ncc).view(1, 1, -1, 1, 1), deltas))
    assert est == pytest.approx(shift, abs=0.03)
    model = StereoNetResidual(residual_sd=SD)
    r = model.delta_to_residual(torch.tensor(est))
    assert float(r) == pytest.approx(-shift / SD, abs=0.1)  # r = d_c - d_u = -delta


def test_lookup_volume_interpolates_and_zero_pads():
    deltas = delta_hypotheses(2.0, 0.25)
    vol = torch.randn(2, 3, deltas.numel(), 4, 5, generator=torch.Generator().manual_seed(1))
    delta = torch.full((2, 1, 4, 5), 0.6)  # index (0.6 + 2) / 0.25 = 10.4
    out = lookup_volume(vol, delta, deltas, radius=1).view(2, 3, 3, 4, 5)
    expect = 0.6 * vol[:, :, 10] + 0.4 * vol[:, :, 11]
    assert torch.allclose(out[:, :, 1], expect, atol=1e-5)
    assert torch.allclose(out[:, :, 0], 0.6 * vol[:, :, 9] + 0.4 * vol[:, :, 10], atol=1e-5)
    edge = lookup_volume(vol, torch.full((2, 1, 4, 5), 2.0), deltas, radius=1).view(2, 3, 3, 4, 5)
    assert torch.allclose(edge[:, :, 1], vol[:, :, -1], atol=1e-5)
    assert float(edge[:, :, 2].abs().max()) == 0.0


def test_convex_upsample_keeps_constant_fields():
    delta = torch.full((1, 1, 6, 5), 0.37)
    mask = torch.randn(1, 36, 6, 5, generator=torch.Generator().manual_seed(2))
    up = convex_upsample(delta, mask, 2)
    assert up.shape == (1, 1, 12, 10)
    assert torch.allclose(up, torch.full_like(up, 0.37), atol=1e-6)


@pytest.mark.parametrize("downsample", [1, 2])
def test_predict_shapes_dtypes_and_mask(downsample):
    model = StereoNetResidual(residual_sd=SD, downsample=downsample, iters=2)
    batch = _shift_batch(torch.Generator().manual_seed(0), 2, 33)
    batch["cond"] = batch["cond"][..., :29]
    batch["mask"] = batch["mask"][..., :29].clone()
    batch["mask"][:, :, :4, :4] = 0
    out = model.predict(batch)
    assert out["residual"].shape == (2, 1, 33, 29) and out["residual"].dtype == torch.float32
    assert out["uncertainty"] is None
    assert float(out["residual"][:, :, :4, :4].abs().max()) == 0.0
    seq = model(batch["cond"], batch["mask"], iters=3)
    assert len(seq) == 4 and all(s.shape == (2, 1, 33, 29) for s in seq)


def test_checkpoint_round_trip(tmp_path):
    torch.manual_seed(0)
    model = StereoNetResidual(residual_sd=SD, iters=2)
    batch = _shift_batch(torch.Generator().manual_seed(3), 2, 24)
    opt = torch.optim.Adam(model.parameters(), 1e-3)
    loss = model.training_loss(batch)
    loss.backward()
    opt.step()
    path = tmp_path / "stereonet.safetensors"
    save_file(model.state_dict(), str(path))
    clone = build(json.loads(json.dumps(model.config)))
    clone.load_state_dict(load_file(str(path)))
    assert torch.equal(model.predict(batch)["residual"], clone.predict(batch)["residual"])


def test_parameter_count_in_documented_range():
    model = build_model("stereonet", {"residual_sd": SD})
    assert isinstance(model, StereoNetResidual)
    assert 0.3e6 <= model.n_parameters() <= 1.0e6


def test_training_loss_masked_and_finite():
    model = StereoNetResidual(residual_sd=SD, iters=2)
    batch = _shift_batch(torch.Generator().manual_seed(4), 2, 24)
    batch["mask"][:, :, :, :6] = 0
    changed = dict(batch)
    changed["target"] = batch["target"] + 40.0 * (1 - batch["mask"])
    a = model.training_loss(batch)
    b = model.training_loss(changed)
    assert torch.isfinite(a) and float(a.detach()) > 0
    assert float(a.detach()) == pytest.approx(float(b.detach()), rel=1e-6)


def test_short_training_recovers_a_constant_subpixel_shift():
    torch.manual_seed(0)
    model = StereoNetResidual(residual_sd=SD, iters=2)
    opt = torch.optim.AdamW(model.parameters(), 2e-3)
    gen = torch.Generator().manual_seed(0)
    test = _shift_batch(torch.Generator().manual_seed(99), 6, 32)
    zero_mae = float(test["target"].abs().mean())
    for _ in range(20):
        loss = model.training_loss(_shift_batch(gen, 4, 32))
        opt.zero_grad()
        loss.backward()
        opt.step()
    mae = float((model.predict(test)["residual"] - test["target"]).abs().mean())
    assert mae < 0.6 * zero_mae  # measured 0.22 x


def test_config_errors_and_missing_residual_sd_warning():
    with pytest.warns(UserWarning, match="residual_sd"):
        model = StereoNetResidual()
    assert model.residual_sd == 1.0 and model.config["residual_sd"] is None
    with pytest.raises(ConfigError):
        StereoNetResidual(residual_sd=SD, bogus=1)
    with pytest.raises(ConfigError):
        StereoNetResidual(residual_sd=SD, downsample=4)
    with pytest.raises(ConfigError):
        StereoNetResidual(residual_sd=-1.0)
