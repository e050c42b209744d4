"""Tests of kaguyadem.stereo: sign convention, sub-pixel accuracy, invalid regions, offsets."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from kaguyadem import stereo as st
from kaguyadem.errors import ConfigError, ImageError
from kaguyadem.evaluate.shift import fourier_shift_lines
from kaguyadem.smoothing import nan_box


def _fractal(shape: tuple[int, int], beta: float, rng: np.random.Generator) -> np.ndarray:
    h, w = shape
    f = np.hypot(np.fft.fftfreq(h)[:, None], np.fft.rfftfreq(w)[None, :])
    f[0, 0] = 1.0
    spec = rng.standard_normal((h, w // 2 + 1)) + 1j * rng.standard_normal((h, w // 2 + 1))
    z = np.fft.irfft2(spec * f ** (-beta / 2), s=shape)
    return z / z.std()


def textured(shape: tuple[int, int], seed: int = 0, mean_dn: float = 1200.0) -> np.ndarray:
    """Shaded fractal relief (image power ~ 1/f^2), 0.6 px PSF, shot noise, integer DN."""
    rng = np.random.default_rng(seed)
    height = _fractal(shape, 4.0, rng) * 12.0
    gy, gx = np.gradient(height)
    img = np.clip(0.5 - 0.7 * gx - 0.3 * gy, 0.02, None) / np.sqrt(1 + gx**2 + gy**2)
    img = cv2.GaussianBlur(img.astype(np.float32), (0, 0), 0.6)
    img = img * (mean_dn / img.mean())
    img = img + rng.standard_normal(shape) * np.sqrt(img / 6.0 + 4.0)
    return np.round(np.clip(img, 0, None)).astype(np.float32)


def _errors(d: np.ndarray, truth: float, border: int = 12) -> np.ndarray:
    e = (d - truth)[border:-border, border:-border]
    return e[np.isfinite(e)]


def _assert_exact_shift(d: np.ndarray, sigma: np.ndarray, truth: float, min_valid: float) -> None:
    """An exact (integer) shift: at least ``min_valid`` of the pixels valid, all but 0.1 % of
    them within 0.05 px of the shift and within 3 sigma_px + 0.01 px, none beyond 0.15 px.
    (The 9-px window leaves a handful of low-texture pixels per 10^4 at 0.03-0.13 px, 2-3
    sigma_px at most; the 15-px window had none above 0.04 px.)"""
    e = (d - truth)[12:-12, 12:-12]
    sig = sigma[12:-12, 12:-12]
    ok = np.isfinite(e)
    assert ok.sum() > min_valid * d.size
    err = np.abs(e[ok])
    assert float(np.quantile(err, 0.999)) < 0.05 and float(err.max()) < 0.15
    assert float(np.mean(err >= 3 * sig[ok] + 0.01)) < 0.001


@pytest.fixture(scope="module")
def image() -> np.ndarray:
    return textured((300, 200), seed=1)


def test_integer_shift_sign_convention(image: np.ndarray) -> None:
    s = 23
    d = st.match(image[:-s], image[s:])  # left[y] = right[y - s] -> d = +s
    e = _errors(d, s)
    assert e.size > 0.6 * d.size
    assert abs(float(np.median(e))) < 0.01
    assert float(e.std()) < 0.013
    d_rev = st.match(image[s:], image[:-s])  # left[y] = right[y + s] -> d = -s
    e_rev = _errors(d_rev, -s)
    assert e_rev.size > 0.6 * d_rev.size
    assert abs(float(np.median(e_rev))) < 0.01
    # the convention itself: the right image sampled at y - d reproduces the left image
    y, x = 150, 100
    assert np.isclose(image[s:][y - int(round(d[y, x])), x], image[:-s][y, x])


def test_fractional_shift_subpixel(image: np.ndarray) -> None:
    n, f = 31, 0.3
    shifted = fourier_shift_lines(image, f)  # shifted(y) = image(y + f)
    m = image.shape[0] - n - 1
    left, right = image[:m], shifted[n : n + m]
    d = st.match(left, right)
    e = _errors(d, n + f)
    assert e.size > 0.6 * d.size
    assert abs(float(e.mean())) < 0.01
    assert float(e.std()) < 0.02


def test_nan_and_flat_blocks_are_invalid(image: np.ndarray) -> None:
    s = 17
    left = image[:-s].copy()
    right = image[s:].copy()
    left[120:160, 40:80] = np.nan  # missing data in the left image
    right[60:100, 120:170] = 700.0  # a texture-less block, in both images (same ground)
    left[60 + s : 100 + s, 120:170] = 700.0
    d, q = st.match_with_quality(left, right)
    assert np.isnan(d[125:155, 45:75]).all()
    assert np.isnan(d[68 + s : 92 + s, 128:162]).all()  # windows fully inside the block
    assert (q[np.isnan(d)] == 0).all()
    ok = np.isfinite(d)
    assert ((q[ok] > 0) & (q[ok] <= 1)).all()
    # elsewhere the match is still good
    clean = np.zeros(d.shape, bool)
    clean[40:-12, 12:-12] = True
    clean[100:180, 20:100] = False
    clean[40 + s : 120 + s, 100:190] = False
    assert ok[clean].mean() > 0.95
    assert np.abs(d[clean & ok] - s).max() < 0.05


def test_nan_in_right_image_propagates(image: np.ndarray) -> None:
    s = 17
    left, right = image[:-s], image[s:].copy()
    right[100:130, 50:90] = np.nan  # seen by left rows 117..146
    d = st.match(left, right)
    assert np.isnan(d[120:144, 55:85]).all()
    assert np.isfinite(d[200:260, 50:90]).mean() > 0.9


def test_compression_adds_noise_at_low_dn(image: np.ndarray) -> None:
    from kaguyadem.compression import jpeg

    s = 21
    dark = np.round(image * 0.08)
    left, right = dark[:-s], dark[s:]
    e_unc = _errors(st.match(left, right), s)
    e_cmp = _errors(st.match(jpeg.compress(left, "SF008S_A"), jpeg.compress(right, "SF008S_A")), s)
    assert e_unc.size > 0.5 * left.size and e_cmp.size > 0.3 * left.size
    assert float(e_cmp.std()) > 3 * float(e_unc.std())
    assert float(e_cmp.std()) > 0.002


def test_estimate_offset_and_cross_track() -> None:
    base = textured((600, 220), seed=3)
    lines, samples = 230, 0.37
    # right(y', x') = base(y' + lines, x' + samples) -> left[y, x] = right[y - lines, x - samples]
    spec = np.fft.rfft(base.astype(np.float64), axis=1)
    k = np.fft.rfftfreq(base.shape[1])[None, :]
    moved = np.fft.irfft(spec * np.exp(2j * np.pi * k * samples), n=base.shape[1], axis=1)
    left = base[:360]  # overlaps right over left lines 230..359
    right = moved[lines : lines + 360].astype(np.float32)
    off = st.estimate_offset(left, right)
    assert abs(off.lines - lines) < 0.1
    assert abs(off.samples - samples) < 0.03
    assert off.score > 0.9
    res = st.match_pair(left, right)
    assert abs(res.info["cross_track_px"] - samples) < 0.03
    assert res.info["offset_lines_int"] == lines
    e = _errors(res.disparity_px, lines, border=20)
    assert e.size > 0.2 * left.size
    assert np.isnan(res.disparity_px[:lines]).all()  # no counterpart in the right image
    assert abs(float(np.median(e))) < 0.01 and float(e.std()) < 0.02


def test_crop_to_overlap_maps_back() -> None:
    img = textured((400, 160), seed=4)
    left, right = img[120:320], img[:250]  # left[y] = right[y + 120] -> offset -120
    off = st.Offset(lines=-120.0, samples=0.0, score=1.0)
    lc, rc, meta = st.crop_to_overlap(left, right, off)
    assert lc.shape == rc.shape
    base = meta.left_line0 - meta.right_line0
    assert base == -120
    np.testing.assert_array_equal(lc, rc)  # the integer offset is removed exactly
    lc2, rc2, meta2 = st.crop_to_overlap(left, right, off, margin=10)
    assert rc2.shape[0] > lc2.shape[0]
    y = 50  # left_c[y] == right_c[y - d_c] with d_c = D - base
    d_c = -120 - (meta2.left_line0 - meta2.right_line0)
    np.testing.assert_array_equal(lc2[y], rc2[y - d_c])


def test_different_heights_and_shape(image: np.ndarray) -> None:
    left, right = image[:200], image[9:290]
    res = st.match_pair(left, right)
    assert res.disparity_px.shape == left.shape and res.disparity_px.dtype == np.float32
    assert res.quality.shape == left.shape and res.sigma_px.shape == left.shape
    _assert_exact_shift(res.disparity_px, res.sigma_px, 9, 0.7)
    assert 0 < res.info["valid_fraction"] <= 1
    d, q, sigma = st.match_with_sigma(left, right)
    np.testing.assert_array_equal(d, res.disparity_px)
    np.testing.assert_array_equal(sigma, res.sigma_px)
    # sigma_px of this bright, textured image: < 0.085 px everywhere (it grows as 1 / window)
    assert (np.isfinite(sigma) == np.isfinite(d)).all() and float(np.nanmax(sigma)) < 0.085


def test_params_validation() -> None:
    with pytest.raises(ConfigError, match="unknown stereo parameter"):
        st.make_params(windwo=11)
    with pytest.raises(ConfigError):
        st.make_params(window=10)
    with pytest.raises(ConfigError):
        st.make_params(lr_check="sometimes")
    with pytest.raises(ConfigError):
        st.make_params(iterations="many")
    p = st.make_params({"window": 11}, iterations=3)
    assert p.window == 11 and p.iterations == 3
    with pytest.raises(ConfigError):
        st.match(np.zeros((64, 64)), np.zeros((64, 64)), bogus=1)
    with pytest.raises(ImageError):
        st.match(np.zeros((64, 64, 3)), np.zeros((64, 64)))


def test_refined_lr_check_and_refine_disparity(image: np.ndarray) -> None:
    s = 12
    left, right = image[:-s], image[s:]
    res = st.match_pair(left, right, lr_check="refined")
    _assert_exact_shift(res.disparity_px, res.sigma_px, s, 0.6)
    # refinement from a rough initial field recovers the shift
    init = np.full(left.shape, s + 0.6, np.float32)
    ref, quality, sigma = st.refine_disparity(left, right, init)
    _assert_exact_shift(ref, sigma, s, 0.6)
    assert float(np.median(np.abs(_errors(ref, s)))) < 0.002
    assert np.nanmax(sigma) < 0.25 and quality.max() <= 1.0


def test_shift_columns() -> None:
    img = textured((64, 128), seed=5)
    out = st.shift_columns(img, 2.0)
    np.testing.assert_allclose(out[:, 10:-10], img[:, 8:-12], atol=1e-3)
    half = st.shift_columns(img, 0.5)
    assert np.isnan(half[:, :4]).all() and np.isfinite(half[:, 8:-8]).all()


def test_unmatchable_inputs_raise_pair_error() -> None:
    from kaguyadem.errors import PairError

    flat = np.full((96, 96), 500.0, np.float32)
    with pytest.raises(PairError, match="no texture"):
        st.match_pair(flat, flat)
    with pytest.raises(PairError, match="no valid pixels"):
        st.match_pair(np.full((64, 64), np.nan), np.full((64, 64), np.nan))
    # two independent noise images: nothing corresponds, (almost) everything is rejected as
    # wrong (coarse left-right check, refinement limit, gain, ZNCC, isolated specks)
    rng = np.random.default_rng(0)
    a, b = (rng.random((256, 256)).astype(np.float32) * 100 for _ in range(2))
    res = st.match_pair(a, b, estimate_offset=False)
    assert res.info["valid_fraction"] < 0.01  # measured 0.0059 (9-px window, min_zncc 0.2)
    assert sum(res.rejected.values()) + np.isfinite(res.disparity_px).sum() == a.size
    # two unrelated textured scenes: chance matches fail the noise-relative ZNCC test; the
    # workflow refuses pairs with under 5 % matched
    res = st.match_pair(textured((256, 256), seed=1), textured((256, 256), seed=2))
    assert res.info["valid_fraction"] < 0.05  # measured 0.015
    assert res.rejected["low_zncc"] > 0


# ------------------------------------------------------------------ slopes, sigma, darkness
def _slanted_pair(
    shape: tuple[int, int],
    *,
    amp_px: float,
    period_px: float,
    d0_px: float = 12.4,
    mean_dn: float = 1200.0,
    contrast: float = 1.0,
    noise: bool = True,
    seed: int = 1,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A consistent pair with a smooth, sloped disparity field and its truth.

    ``left = T`` (a shaded fractal texture, 0.7 px PSF), ``right[y', x] = T(y' + dR(y', x), x)``
    sampled by a quintic spline (band-limited texture: exact to ~1e-4 px) with
    ``dR = d0 + amp sin(2 pi y' / P) cos(2 pi x / 1.3 P)``; the truth in the left geometry
    solves ``y = y' + dR(y')``. Shot + read noise (``DN / 6 + 4``) and integer DN when
    ``noise``.
    """
    from scipy import ndimage

    h, w = shape
    pad = int(d0_px + amp_px) + 20
    rng = np.random.default_rng(seed)
    height = _fractal((h + 2 * pad, w + 2 * pad), 4.0, rng) * 12.0
    gy, gx = np.gradient(height)
    tex = np.clip(0.5 - 0.7 * gx - 0.3 * gy, 0.02, None) / np.sqrt(1 + gx**2 + gy**2)
    tex = cv2.GaussianBlur(tex, (0, 0), 0.7)
    tex = mean_dn * (1.0 + contrast * (tex / tex.mean() - 1.0))
    coef = ndimage.spline_filter(tex, order=5)
    yy, xx = np.mgrid[0:h, 0:w].astype(np.float64)

    def d_right(y2: np.ndarray) -> np.ndarray:
        return d0_px + amp_px * np.sin(2 * np.pi * y2 / period_px) * np.cos(
            2 * np.pi * xx / (1.3 * period_px)
        )

    left = tex[pad : pad + h, pad : pad + w].copy()
    right = ndimage.map_coordinates(
        coef, [yy + d_right(yy) + pad, xx + pad], order=5, prefilter=False
    )
    y2 = yy - d0_px
    for _ in range(30):
        y2 = yy - d_right(y2)
    truth = d_right(y2)
    if noise:
        for img in (left, right):
            img += rng.standard_normal(img.shape) * np.sqrt(np.maximum(img, 0) / 6.0 + 4.0)
            np.round(img, out=img)
    return left.astype(np.float32), right.astype(np.float32), truth.astype(np.float32)


def _band_stats(
    res: st.MatchResult, truth: np.ndarray, bands: tuple[float, ...], border: int = 24
) -> list[tuple[float, float, float, float]]:
    """Per |grad d| band: (valid fraction, RMS error, RMS sigma, share |e| < 2 sigma).

    The error is taken against the truth averaged over the matching window (the default,
    :func:`kaguyadem.smoothing.nan_box`): the curvature of the field (up to 0.0035 px/px^2
    here, ~0.03 px over a 15-px window) is a resolution limit of any window matcher, not the
    slope error tested here.
    """
    gy, gx = np.gradient(truth.astype(np.float64))
    grad = np.hypot(gy, gx)[border:-border, border:-border]
    box = nan_box(truth, st.MatchParams().window)
    e = (res.disparity_px - box)[border:-border, border:-border]
    s = res.sigma_px[border:-border, border:-border]
    out = []
    for lo, hi in zip(bands[:-1], bands[1:], strict=True):
        m = (grad >= lo) & (grad < hi)
        ok = m & np.isfinite(e)
        ee, ss = e[ok], s[ok]
        out.append(
            (
                ok.sum() / m.sum(),
                float(np.sqrt(np.mean(ee**2))),
                float(np.sqrt(np.mean(ss**2))),
                float(np.mean(np.abs(ee) < 2 * ss)),
            )
        )
    return out


BANDS = (0.0, 0.05, 0.1, 0.2)


def test_affine_windows_follow_slopes() -> None:
    # demo-sized pair, |grad d| up to ~0.2 px/px, noise-free
    left, right, truth = _slanted_pair((320, 320), amp_px=8.0, period_px=300.0, noise=False)
    aff = _band_stats(st.match_pair(left, right, estimate_offset=False), truth, BANDS)
    flat = _band_stats(
        st.match_pair(left, right, estimate_offset=False, affine=False), truth, BANDS
    )
    for valid, rms, _, _ in aff:
        assert valid > 0.95
        assert rms < 0.012  # measured 0.0039, 0.0039, 0.0036 px (bands 0-0.05-0.1-0.2)
    assert flat[-1][1] > 5 * aff[-1][1]  # fronto-parallel windows: 0.099 px at 0.1-0.2 px/px


def test_sigma_is_calibrated_on_noisy_slopes() -> None:
    # noise-limited: the error is within 1.5 x the predicted sigma in every slope band and
    # ~95 % of the errors are within 2 sigma (bright and dark, faint texture)
    for mean_dn, contrast in ((1200.0, 1.0), (200.0, 0.3)):
        left, right, truth = _slanted_pair(
            (320, 320), amp_px=8.0, period_px=300.0, mean_dn=mean_dn, contrast=contrast
        )
        res = st.match_pair(left, right, estimate_offset=False)
        for valid, rms, rms_sigma, within in _band_stats(res, truth, BANDS):
            assert valid > 0.95
            assert rms < 1.5 * rms_sigma  # measured ratio 0.99-1.06 (DN 1200), 0.93-1.06 (200)
            assert 0.9 < within < 0.98  # measured 0.935-0.951 (DN 1200), 0.944-0.949 (DN 200)


@pytest.mark.parametrize("presmooth_sigma", [0.5, 1.0])
def test_sigma_is_calibrated_with_presmoothing(presmooth_sigma: float) -> None:
    # smoothing both images correlates their noise within the window; sigma_px counts it
    # (without: error / sigma 1.17-2.58 and 52-88 % within 2 sigma at 0.5-1.0 px)
    for mean_dn, contrast in ((1200.0, 1.0), (200.0, 0.3)):
        left, right, truth = _slanted_pair(
            (320, 320), amp_px=8.0, period_px=300.0, mean_dn=mean_dn, contrast=contrast
        )
        res = st.match_pair(left, right, estimate_offset=False, presmooth_sigma=presmooth_sigma)
        for valid, rms, rms_sigma, within in _band_stats(res, truth, BANDS):
            assert valid > 0.95
            assert 0.7 * rms_sigma < rms < 1.25 * rms_sigma  # measured 0.82-1.09
            assert 0.9 < within < 0.98  # measured 0.929-0.968


def test_dark_faint_pixels_are_kept() -> None:
    # DN 200 and a faint texture (window SNR ~1, as dark mare): kept, with a larger sigma
    left, right, truth = _slanted_pair(
        (320, 320), amp_px=4.0, period_px=300.0, mean_dn=200.0, contrast=0.17
    )
    res = st.match_pair(left, right, estimate_offset=False)
    e = (res.disparity_px - truth)[24:-24, 24:-24]
    assert np.isfinite(e).mean() > 0.85  # measured 0.949 (0.997 with the 15-px window)
    # measured RMS error 0.207 px, RMS sigma 0.225 px (9-px window)
    assert float(np.sqrt(np.nanmean(e**2))) < 1.5 * float(np.sqrt(np.nanmean(res.sigma_px**2)))
    assert sum(res.rejected.values()) + np.isfinite(res.disparity_px).sum() == left.size


def test_dark_rendered_mare_is_matched() -> None:
    from kaguyadem.scene import synth

    pair = synth.make_pair(
        11, (256, 256), scene_type="mare", target_mean_dn=200.0, incidence_deg=45.0
    )
    res = st.match_pair(pair.tc1_dn, pair.tc2_dn)
    top = int(np.ceil(pair.d0_px)) + 8
    region = np.zeros(pair.tc1_dn.shape, bool)
    region[top:-24, 24:-24] = True
    region &= np.isfinite(pair.disparity_px)
    assert np.isfinite(res.disparity_px[region]).mean() > 0.85  # measured 0.98
    assert set(res.rejected) >= {"no_overlap", "no_data", "left_right_coarse", "outlier"}
    assert res.info["rejected"] == res.rejected
