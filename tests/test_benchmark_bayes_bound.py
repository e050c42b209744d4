"""benchmarks/bayes_bound.py: the posterior draws its bound rests on, and its command line."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import load_benchmark
from scipy.ndimage import gaussian_filter

from kaguyadem.compression import jpeg
from kaguyadem.dequant.blocks import block_dct, quantization_levels

NOISE_VAR = (0.133, 1.5)  # var = a * DN + b: ~5.3 DN at 200 DN


def _module():
    return load_benchmark("bayes_bound")


def _scene(seed: int = 0, shape=(64, 72)) -> tuple[np.ndarray, np.ndarray]:
    """A noise-free textured scene around 200 DN and one noisy, integer exposure of it."""
    rng = np.random.default_rng(seed)
    clean = 200.0 + 25.0 * gaussian_filter(rng.standard_normal(shape), 1.2) / 0.23
    sigma = np.sqrt(NOISE_VAR[0] * clean + NOISE_VAR[1])
    return clean, np.rint(clean + sigma * rng.standard_normal(shape))


@pytest.mark.parametrize("table", ["SF008S_A", "DRV_S100"])
def test_scene_known_draws_stay_in_every_observed_bin(table):
    draw = _module().scene_known_draw
    clean, noisy = _scene()
    comp = jpeg.compress(noisy, table)
    levels, usable, _ = quantization_levels(comp, table)
    assert usable.mean() > 0.9
    rng = np.random.default_rng(1)
    for _ in range(3):
        image = draw(comp, clean, table, rng, NOISE_VAR)
        again, _, _ = quantization_levels(image, table)
        np.testing.assert_array_equal(again[usable], levels[usable])
        assert not np.allclose(image, comp)  # a draw, not the decoded image


def test_scene_known_draws_carry_the_sensor_noise_where_the_bins_do_not_cut_it():
    draw = _module().scene_known_draw
    clean, noisy = _scene(2)
    q = np.full((8, 8), 400.0)  # AC bins ~75 sigma wide around a scene of +-40 DN
    q[0, 0] = 2.0
    comp = jpeg.compress(noisy, q)
    rng = np.random.default_rng(3)
    noise = block_dct(draw(comp, clean, q, rng, NOISE_VAR)) - block_dct(clean)
    ac = noise.reshape(*noise.shape[:2], 64)[..., 1:]
    sigma = np.sqrt(NOISE_VAR[0] * clean.mean() + NOISE_VAR[1])
    assert float(ac.std()) == pytest.approx(sigma, rel=0.05)
    assert abs(float(ac.mean())) < 0.1 * sigma


def test_true_prior_draws_are_true_coefficients_of_their_level_and_the_mean_their_average():
    pair = _module().true_prior_pair
    clean, noisy = _scene(4)
    table = "DRV_S050"
    comp = jpeg.compress(noisy, table)
    levels, usable, _ = quantization_levels(comp, table)
    true_f = block_dct(noisy)
    mean, dev = pair(comp, noisy, table, np.random.default_rng(5))
    mean_f, draw_f = block_dct(mean), block_dct(mean + dev)
    for u, v in ((0, 1), (3, 2), (7, 7)):
        lv, f = levels[..., u, v][usable], true_f[..., u, v][usable]
        for k in np.unique(lv):
            group = lv == k
            np.testing.assert_allclose(mean_f[..., u, v][usable][group], f[group].mean(), atol=1e-3)
            drawn = draw_f[..., u, v][usable][group]
            assert np.min(np.abs(drawn[:, None] - f[group][None, :]), axis=1).max() < 1e-3
    assert float(np.abs(dev).max()) > 1.0
    np.testing.assert_allclose(mean_f[..., 0, 0][~usable], block_dct(comp)[..., 0, 0][~usable])


def test_command_line_refuses_odd_draws_and_a_missing_run(tmp_path, capsys):
    main = _module().main
    with pytest.raises(SystemExit) as odd:
        main(["--results", str(tmp_path), "--draws", "3"])
    assert odd.value.code == 2
    with pytest.raises(SystemExit) as missing:
        main(["--results", str(tmp_path)])
    assert missing.value.code == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert err[-1] == f"{tmp_path / 'pairs.csv'}: missing (run the workflow first)"


def test_scene_known_draws_of_bins_far_in_the_noise_tail_stay_in_them():
    draw = _module().scene_known_draw
    q = np.full((8, 8), 16.0)
    for base_dn in (0.0, 600.0):  # DC levels below and above the level shift (512)
        clean, noisy = _scene(6, (16, 16))
        clean, noisy = clean + base_dn, noisy + base_dn
        comp = jpeg.compress(noisy, q)
        levels, usable, _ = quantization_levels(comp, q)
        sigma = np.sqrt(NOISE_VAR[0] * clean.mean() + NOISE_VAR[1])
        # the scene's DC coefficient 9 and 60 sigma off its observed bin, on both sides (the
        # DC of an 8x8 block is 8 x its mean)
        for off in (9.0, -9.0, 60.0, -60.0):
            image = draw(comp, clean + off * sigma / 8.0, q, np.random.default_rng(7), NOISE_VAR)
            again, _, _ = quantization_levels(image, q)
            assert np.isfinite(image).all()
            np.testing.assert_array_equal(again[usable], levels[usable])


def test_mc_corrected_r_takes_the_draws_noise_out():
    corrected = _module().mc_corrected_r
    rng = np.random.default_rng(8)
    t = rng.standard_normal(200_000)
    even, odd = t + rng.standard_normal(t.size), t + rng.standard_normal(t.size)
    pred = 0.5 * (even + odd)  # the target plus Monte Carlo noise of variance 1/2
    assert np.corrcoef(pred, t)[0, 1] == pytest.approx(np.sqrt(1 / 1.5), abs=0.01)
    assert corrected(t, pred, even, odd) == pytest.approx(1.0, abs=0.01)
    # plus an error of its own (variance 1): only the Monte Carlo part is taken out
    worse = pred + rng.standard_normal(t.size)
    assert corrected(t, worse, even, odd) == pytest.approx(np.sqrt(1 / 2), abs=0.01)


def test_the_figure_has_a_panel_per_pair_and_a_bar_per_series(tmp_path, monkeypatch):
    import pandas as pd

    plot = _module().plot_bounds
    frame = pd.DataFrame(
        {
            "pair": ["a", "a", "a", "b", "all pairs"],
            "mean_dn": [200.0, 200.0, 200.0, 250.0, float("nan")],
            "table": ["SF008S_A", "DRV_S100", "all", "SF008S_A", "all"],
            "dequant_cut_pct": [15.0, 20.0, 18.0, 11.0, 16.0],
            "blur1_cut_pct": [13.0, 21.0, 17.0, 9.0, 15.0],
            "bound_cut_mc_pct": [20.0, 45.0, 36.0, 17.0, 35.0],
            "two_view_cut_pct": [8.0, 6.0, 7.0, 10.0, 8.0],
        }
    )
    import matplotlib.pyplot as plt

    saved, real = [], plt.Figure.savefig
    monkeypatch.setattr(
        plt.Figure, "savefig", lambda fig, *a, **k: saved.append(fig) or real(fig, *a, **k)
    )
    plot(tmp_path / "bound.png", frame)
    assert (tmp_path / "bound.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    (fig,) = saved
    axes = [ax for ax in fig.axes if ax.get_title()]
    assert [ax.get_title() for ax in axes] == ["a (mean DN 200)", "b (mean DN 250)"]
    # tables x (dequant, blur, two-view, bound)
    assert [len(ax.patches) for ax in axes] == [12, 4]
    labels = [t.get_text() for t in axes[0].get_legend().get_texts()]
    assert labels == ["dequant", "scene to 1 px", "two-view posterior", "bound (scene known)"]


def test_scene_known_draws_on_the_count_scale_stay_in_the_count_coders_bins():
    draw = _module().scene_known_draw
    clean, _ = _scene(9)
    rng = np.random.default_rng(10)
    k = 4.0  # DN per raw count; the sensor's noise on the DN scale
    noisy = k * np.rint(
        (clean + np.sqrt(NOISE_VAR[0] * clean + NOISE_VAR[1]) * rng.standard_normal(clean.shape))
        / k
    )
    comp = jpeg.compress(noisy, "SF008S_A", dn_per_count=k)
    counts = np.rint(comp / k)
    levels, usable, _ = quantization_levels(counts, "SF008S_A", max_dn=float(jpeg.MAX_COUNT))
    assert usable.mean() > 0.9
    image = draw(comp, clean, "SF008S_A", rng, NOISE_VAR, dn_per_count=k)
    again, _, _ = quantization_levels(image / k, "SF008S_A", max_dn=float(jpeg.MAX_COUNT))
    np.testing.assert_array_equal(again[usable], levels[usable])
    # the noise comes back on the DN scale: about the sensor's sigma (a variance not divided
    # by k^2 on the count scale would give 1.7x that here)
    noise = (image - clean)[8:-8, 8:-8]
    assert float(noise.std()) == pytest.approx(np.sqrt(NOISE_VAR[0] * 200 + NOISE_VAR[1]), rel=0.3)


@pytest.mark.parametrize("table", ["SF008S_A", "DRV_S100"])
def test_two_view_draws_share_one_texture_and_keep_both_views_bins(table):
    from scipy.ndimage import shift as shift_image

    from kaguyadem.dequant.rematch import dequantize
    from kaguyadem.stereo.transfer import to_left_geometry

    bb = _module()
    rng = np.random.default_rng(11)
    ground = 200.0 + 25.0 * gaussian_filter(rng.standard_normal((96, 72)), 1.0) / 0.28
    d_px = 3.5  # TC2's grid falls half a line off TC1's on the ground
    clean1 = ground[8:72]
    clean2 = shift_image(ground, (-d_px, 0.0), order=3)[8:72]  # to_left_geometry's convention
    noisy = [
        np.rint(c + np.sqrt(NOISE_VAR[0] * c + NOISE_VAR[1]) * rng.standard_normal(c.shape))
        for c in (clean1, clean2)
    ]
    comp = [jpeg.compress(n, table) for n in noisy]
    start = [dequantize(c, table) for c in comp]
    disparity = np.full(clean1.shape, d_px, np.float32)

    def inconsistency(tc1, tc2):  # var(TC1 - TC2 in TC1's geometry), inner pixels
        diff = (tc1 - to_left_geometry(tc2, disparity))[8:-8, 8:-8]
        return float(np.nanvar(diff))

    draws = bb.two_view_draws(
        comp, start, disparity, table, np.random.default_rng(12), NOISE_VAR, 4, 10
    )
    assert len(draws) == 4
    for view in (0, 1):
        levels, usable, _ = quantization_levels(comp[view], table)
        assert usable.mean() > 0.9
        for pair in draws:
            again, _, _ = quantization_levels(pair[view], table)
            np.testing.assert_array_equal(again[usable], levels[usable])
    # the draws differ between the views by what the two exposures of one ground differ by
    # (the sensor noise of both), not more, as each view's own draws around its own estimate do
    truth = inconsistency(*noisy)
    two_view = np.mean([inconsistency(*pair) for pair in draws])

    def own_draw(view):  # a view's draw around its own estimate, the other view unused
        return bb.scene_known_draw(comp[view], start[view], table, rng, NOISE_VAR)

    own = np.mean([inconsistency(own_draw(0), own_draw(1)) for _ in range(4)])
    assert two_view == pytest.approx(truth, rel=0.15)
    assert two_view < 0.85 * own
