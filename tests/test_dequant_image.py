"""A compressed image decoded once (:mod:`kaguyadem.dequant.image`): each image is checked and
mapped to its raw counts once per rematch, and the decoded path gives the array path's arrays."""

from __future__ import annotations

from collections import Counter

import numpy as np
import pytest

from kaguyadem.compression import jpeg
from kaguyadem.compression.calibration import Calibration
from kaguyadem.dequant import blocks, cross, image, rematch, sample
from kaguyadem.dequant.image import CompressedImage, compressed_image, compressed_pair
from kaguyadem.dequant.pipeline import DequantSettings, decoded_pair, rematch_pair
from kaguyadem.dequant.prior import laplace_prior
from kaguyadem.errors import ImageError
from kaguyadem.scene.synth import make_pair

NOISE = {"dn_per_count": 1.0, "gain_e_per_count": 20.0, "read_noise_e": 30.0}
CROSS = {"enabled": True, "tau_scale": 0.5, "iterations": 2}


@pytest.fixture(scope="module")
def onboard() -> tuple[np.ndarray, np.ndarray, tuple[Calibration, Calibration]]:
    """A small pair compressed on the onboard chain (each image in its own raw counts)."""
    pair = make_pair(3, (96, 96), ground_calibration=True, d0_px=5.5, target_mean_dn=600.0)
    cals = (pair.calibrations["TC1"], pair.calibrations["TC2"])
    dn1, dn2 = (
        jpeg.compress(dn, "SF008S_A", calibration=c)
        for dn, c in zip((pair.tc1_dn, pair.tc2_dn), cals, strict=True)
    )
    return dn1, dn2, cals


def _count(monkeypatch, calls: Counter, refs: tuple[np.ndarray, np.ndarray]) -> None:
    """Count ``as_dn_image`` and ``Calibration.to_counts`` calls on the two compressed images."""

    def which(a: object) -> str:
        a = np.asarray(a)
        for name, ref in zip(("tc1", "tc2"), refs, strict=True):
            if a.shape == ref.shape and np.array_equal(a, ref, equal_nan=True):
                return name
        return "other"

    as_dn, to_counts = blocks.as_dn_image, Calibration.to_counts

    def counted_as_dn(dn, name="image"):
        calls["as_dn_image", which(dn)] += 1
        return as_dn(dn, name)

    def counted_to_counts(self, dn, *, rounded=True):
        calls["to_counts", which(dn)] += 1
        return to_counts(self, dn, rounded=rounded)

    for module in (blocks, image, rematch, sample, cross):
        if getattr(module, "as_dn_image", None) is as_dn:
            monkeypatch.setattr(module, "as_dn_image", counted_as_dn)
    monkeypatch.setattr(Calibration, "to_counts", counted_to_counts)


def test_each_image_decoded_once_per_rematch(onboard, monkeypatch):
    # Monte Carlo draws, the noise model and two cross-view rounds: every path that once
    # checked the image again and mapped it to counts again now reads the decoded image
    dn1, dn2, cals = onboard
    calls: Counter = Counter()
    _count(monkeypatch, calls, (dn1, dn2))
    settings = DequantSettings(n_samples=1, seed=4, noise=NOISE, cross_view=CROSS)
    rematch_pair(dn1, dn2, "SF008S_A", stereo=None, prior=laplace_prior(4), settings=settings,
                 calibration=cals)  # fmt: skip
    for name in ("tc1", "tc2"):
        assert calls["as_dn_image", name] == 1, calls
        assert calls["to_counts", name] == 1, calls
    assert calls["as_dn_image", "other"] == 0, calls  # nothing made inside is checked again


def test_levels_made_once_and_kept(onboard, monkeypatch):
    dn1, _, cals = onboard
    img = compressed_image(dn1, "SF008S_A", calibration=cals[0])
    made = []
    levels = blocks.BlockGrid.levels
    monkeypatch.setattr(
        blocks.BlockGrid, "levels", lambda self, *a, **k: made.append(1) or levels(self, *a, **k)
    )
    for _ in range(3):
        sample.posterior_draw(img, np.random.default_rng(0))
        rematch.conditional_mean(img)
    assert len(made) == 1
    assert not img.levels.flags.writeable and not img.counts.flags.writeable


@pytest.mark.parametrize("chain", ["onboard", "dn", "dn_per_count"])
def test_decoded_path_equals_array_path(onboard, chain):
    dn1, dn2, cals = onboard
    kw = {
        "onboard": {"calibration": cals},
        "dn": {},
        "dn_per_count": {"dn_per_count": 1.0},
    }[chain]
    prior = laplace_prior(4)
    arrays = {k: v for k, v in kw.items() if k == "calibration"}
    scale = {k: v for k, v in kw.items() if k == "dn_per_count"}
    settings = DequantSettings(n_samples=1, seed=2, noise=NOISE, cross_view=CROSS, **scale)
    d_a, x_a = rematch_pair(dn1, dn2, "SF008S_A", stereo=None, prior=prior, settings=settings,
                            **arrays)  # fmt: skip
    pair = decoded_pair(dn1, dn2, "SF008S_A", prior=prior, settings=settings, **arrays)
    d_o, x_o = rematch_pair(*pair, "SF008S_A", stereo=None, settings=settings, **arrays)
    np.testing.assert_array_equal(d_a, d_o)
    for key in ("disparity_mean_px", "disparity_cross_px", "tc1_dq_dn", "tc2_x_dn", "sigma_px"):
        np.testing.assert_array_equal(x_a[key], x_o[key], err_msg=key)
    # one image, each function: the decoded image gives the array's result
    c1 = cals[0] if chain == "onboard" else None
    dpc = kw.get("dn_per_count")
    img = compressed_image(dn1, "SF008S_A", prior=prior, calibration=c1, dn_per_count=dpc)
    plain = {"prior": prior, "calibration": c1, "dn_per_count": dpc}
    np.testing.assert_array_equal(
        rematch.dequantize(dn1, "SF008S_A", **plain), rematch.dequantize(img, "SF008S_A")
    )
    a = sample.posterior_pair(dn1, "SF008S_A", np.random.default_rng(5), **plain)
    b = sample.posterior_pair(img, "SF008S_A", np.random.default_rng(5))
    for u, v in zip(a, b, strict=True):
        np.testing.assert_array_equal(u, v)


def test_the_image_carries_what_it_was_made_with(onboard):
    dn1, dn2, cals = onboard
    prior = laplace_prior(4)
    img1, img2 = compressed_pair(dn1, dn2, "SF008S_A", priors=(prior, None), calibration=cals,
                                 phases=((0, 0), (0, 0)))  # fmt: skip
    assert isinstance(img1, CompressedImage) and img1.dn.dtype == np.float32
    assert img1.prior is prior and img2.prior is None and img1.calibration is cals[0]
    np.testing.assert_array_equal(img1.counts, cals[0].to_counts(dn1))
    np.testing.assert_array_equal(img1.table_q, jpeg.table("SF008S_A"))
    assert img1.phase_yx == (0, 0) and img1.hi == float(jpeg.MAX_COUNT) and img1.shift == 512.0
    levels, usable, _ = blocks.quantization_levels(
        img1.counts, "SF008S_A", max_dn=float(jpeg.MAX_COUNT), level_shift=512.0
    )
    np.testing.assert_array_equal(img1.levels, levels)
    np.testing.assert_array_equal(img1.usable, usable)
    on_dn = compressed_image(dn1[5:], "SF008S_A", phase_yx=(3, 0))
    assert on_dn.counts is None and on_dn.coded is on_dn.dn and on_dn.phase_yx == (3, 0)
    # an image given decoded is returned as it is; what the call says must agree with it
    assert compressed_image(img1, "SF008S_A", prior=prior, calibration=cals[0]) is img1
    for bad in (
        {"table": "DRV_S050"},
        {"phase_yx": (1, 0)},
        {"prior": laplace_prior(2)},
        {"calibration": cals[1]},
        {"dn_per_count": 2.0},
    ):
        table = bad.pop("table", "SF008S_A")
        with pytest.raises(ImageError, match="is a CompressedImage of another"):
            compressed_image(img1, table, **bad)
    with pytest.raises(ImageError, match="2-D"):
        compressed_image(dn1[0], "SF008S_A")
    with pytest.raises(ImageError, match="DequantPrior"):
        compressed_image(dn1, "SF008S_A", prior="laplace")
    with pytest.raises(ImageError, match="columns"):
        compressed_image(dn1[:, 1:], "SF008S_A", calibration=cals[0])
