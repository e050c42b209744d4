"""Benchmark the kaguyadem matcher against OpenCV's StereoSGBM / StereoBM (and Pandora).

Run as ``.venv/bin/python benchmarks/stereo.py [--size H W] [--quick] [--threads N]``;
``--bands`` prints only the per-|grad d| and per-DN table of :func:`band_table` (rendered
dark and bright mare and highland, with and without noise); ``--windows W ...`` only the
matching-window trade-off of :func:`window_table` (with ``--adaptive GAMMA ...``: against a
per-pixel window choice, :func:`adaptive_table`); ``--resolution`` only the noise-free error
budget against the point truth of :func:`resolution_table`.
Prints ONE table: per test case and method the error SD, RMS, median and 99th percentile of
|error|, the invalid share, wall seconds and Mpix/s. Cases (all in one run):

* ``int 97``: a textured test image ``I`` (fractal relief + craters, Lambertian shading, mean
  DN ~1500, shot + read noise, integer DN) as ``left = I[:-97]``, ``right = I[97:]``: true
  disparity +97 everywhere (``left[y] = right[y - 97]``);
* ``frac 97.3``: the same with the right image Fourier-shifted by 0.3 lines (true 97.3);
* ``frac 97.3 + noise``: as before with independent noise (sigma 10 DN) added to both;
* ``synth pair``: a rendered pair from :func:`kaguyadem.scene.synth.make_pair` with its truth
  disparity (if that module is importable; size ``--synth-size``), and ``synth (box
  truth)``: the same against the truth averaged over the matching window (box, the
  matcher's default size), which removes the sub-window relief no window matcher can
  resolve;
* ``synth 7``: ``make_pair(7, shape=(1024, 1024))`` (its seed-drawn scene: dark, DN ~240).

After the table, a comparison with OpenCV SGBM (5 paths) per case: the time ratio
(kaguyadem / SGBM, same threads), the RMS error of both on the pixels valid in both and its
ratio (SGBM / kaguyadem), and the valid fractions; kaguyadem's RMS predicted sigma_px and
its rejection counts.

The OpenCV matchers get the same global line offset as kaguyadem (the right image is shifted
by it and they search +-32 px around it, 64 disparities) on transposed 8-bit images (lines
become OpenCV's horizontal axis); their disparity is the sub-pixel ``int16 / 16`` output.
``OpenCV SGBM`` is the 5-path mode, ``SGBM 3way`` the faster 3-way mode (block 5, P1/P2 =
8/32 * 25, uniqueness 5, speckle filter 100/2), StereoBM uses 15 x 15 blocks. Pandora (CNES) is
used only if ``import pandora`` works (it is not installed by default: its numba/xarray
stack is heavy). Timings are wall clock, the median of ``--repeat`` runs (default 3) of each
matcher on each case, so that one-off costs (thread-pool start, a busy core) do not decide the
ratio; they are still noisy on a shared machine.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

import cv2  # noqa: E402
import numpy as np  # noqa: E402

from kaguyadem import stereo  # noqa: E402
from kaguyadem.constants import TC_LOOK_ANGLE_DEG  # noqa: E402
from kaguyadem.evaluate.shift import fourier_shift_lines  # noqa: E402
from kaguyadem.smoothing import nan_box  # noqa: E402

SEARCH_PX = 32


# ------------------------------------------------------------------------------ test images
def _fractal(shape: tuple[int, int], beta: float, rng: np.random.Generator) -> np.ndarray:
    h, w = shape
    fy = np.fft.fftfreq(h)[:, None]
    fx = np.fft.rfftfreq(w)[None, :]
    f = np.sqrt(fy**2 + fx**2)
    f[0, 0] = 1.0
    spec = rng.standard_normal((h, w // 2 + 1)) + 1j * rng.standard_normal((h, w // 2 + 1))
    spec *= f ** (-beta / 2)
    spec[0, 0] = 0
    z = np.fft.irfft2(spec, s=shape)
    return (z / z.std()).astype(np.float32)


def make_test_image(shape: tuple[int, int], seed: int = 0, mean_dn: float = 1500.0) -> np.ndarray:
    """A lunar-like textured DN image: fractal relief + bowl craters, Lambertian shading
    (incidence 60 deg), mild albedo, 0.6 px blur, shot + read noise, integer DN."""
    rng = np.random.default_rng(seed)
    h, w = shape
    height = _fractal(shape, 3.0, rng) * 4.0
    n_craters = int(h * w / 4000)
    radius = np.minimum(3.0 * (1 - rng.random(n_craters)) ** (-1 / 1.8), min(h, w) / 4)
    cy = rng.random(n_craters) * h
    cx = rng.random(n_craters) * w
    for k in np.argsort(-radius):
        r = radius[k]
        y0, y1 = int(max(0, cy[k] - 2 * r)), int(min(h, cy[k] + 2 * r + 1))
        x0, x1 = int(max(0, cx[k] - 2 * r)), int(min(w, cx[k] + 2 * r + 1))
        if y1 <= y0 or x1 <= x0:
            continue
        yy, xx = np.mgrid[y0:y1, x0:x1]
        rho = np.hypot(yy - cy[k], xx - cx[k]) / r
        prof = np.where(
            rho < 1, 0.2 * r * (rho**2 - 1) + 0.04 * r, 0.04 * r * np.exp(-(rho - 1) * 4)
        )
        height[y0:y1, x0:x1] += prof.astype(np.float32)
    gy, gx = np.gradient(height)
    inc = math.radians(60.0)
    sx, sy = math.sin(inc) * 0.9, math.sin(inc) * 0.436
    cosi = (math.cos(inc) - sx * gx - sy * gy) / np.sqrt(1 + gx**2 + gy**2)
    albedo = 1 + 0.15 * _fractal(shape, 3.5, rng)
    img = cv2.GaussianBlur((np.clip(cosi, 0, None) * albedo + 0.01).astype(np.float32), (0, 0), 0.6)
    img *= mean_dn / img.mean()
    img += rng.standard_normal(shape).astype(np.float32) * np.sqrt(img / 6.0 + 4.0)
    return np.round(np.clip(img, 0, None)).astype(np.float32)


# ------------------------------------------------------------------------------ methods
def _to8(img: np.ndarray) -> np.ndarray:
    v = img[np.isfinite(img)]
    lo, hi = np.percentile(v[:: max(1, v.size // 200_000)], [0.5, 99.5])
    g = 255.0 / max(hi - lo, 1e-6)
    return cv2.addWeighted(np.nan_to_num(img, nan=lo), g, img, 0.0, -lo * g, dtype=cv2.CV_8U)


def opencv_match(left: np.ndarray, right: np.ndarray, offset: int, method: str) -> np.ndarray:
    """OpenCV SGBM/BM on transposed 8-bit images around a known integer line offset."""
    h, w = left.shape
    rs = np.zeros_like(left)
    if offset >= 0:
        rs[offset:] = right[: h - offset]
    else:
        rs[: h + offset] = right[-offset:]
    lt = np.ascontiguousarray(_to8(left).T)
    rt = np.ascontiguousarray(_to8(rs).T)
    ndisp = 2 * SEARCH_PX
    if method in ("sgbm", "sgbm3"):
        bs = 5
        matcher = cv2.StereoSGBM.create(
            minDisparity=-SEARCH_PX,
            numDisparities=ndisp,
            blockSize=bs,
            P1=8 * bs * bs,
            P2=32 * bs * bs,
            disp12MaxDiff=1,
            uniquenessRatio=5,
            speckleWindowSize=100,
            speckleRange=2,
            mode=cv2.STEREO_SGBM_MODE_SGBM if method == "sgbm" else cv2.STEREO_SGBM_MODE_SGBM_3WAY,
        )
    else:
        matcher = cv2.StereoBM.create(numDisparities=ndisp, blockSize=15)
        matcher.setMinDisparity(-SEARCH_PX)
        matcher.setUniquenessRatio(5)
        matcher.setTextureThreshold(10)
    raw = matcher.compute(lt, rt).T
    d = raw.astype(np.float32) / 16.0 + offset
    d[raw <= (-SEARCH_PX - 1) * 16] = np.nan
    return d


def pandora_available() -> bool:
    try:
        import pandora  # noqa: F401
    except ImportError:
        return False
    return True


# ------------------------------------------------------------------------------ evaluation
def _row(
    case: str, method: str, est: np.ndarray, truth: np.ndarray, region: np.ndarray, seconds: float
) -> dict:
    err = (est - truth)[region]
    ok = np.isfinite(err)
    e = err[ok].astype(np.float64)
    ae = np.abs(e)
    return {
        "case": case,
        "method": method,
        "sd": float(e.std()) if e.size else math.nan,
        "rms": float(np.sqrt(np.mean(e**2))) if e.size else math.nan,
        "med": float(np.median(ae)) if e.size else math.nan,
        "p99": float(np.percentile(ae, 99)) if e.size else math.nan,
        "invalid": 100.0 * (1.0 - ok.mean()),
        "seconds": seconds,
        "mpix_s": est.size / 1e6 / seconds,
    }


def _region(shape: tuple[int, int], truth: np.ndarray, top: int, border: int = 24) -> np.ndarray:
    reg = np.zeros(shape, bool)
    reg[top + border : shape[0] - border, border : shape[1] - border] = True
    return reg & np.isfinite(truth)


def _versus_sgbm(
    case: str,
    res: stereo.MatchResult,
    seconds: float,
    sgbm: np.ndarray,
    sgbm_seconds: float,
    truth: np.ndarray,
    region: np.ndarray,
) -> dict:
    ek = (res.disparity_px - truth)[region]
    es = (sgbm - truth)[region]
    both = np.isfinite(ek) & np.isfinite(es)
    rk = float(np.sqrt(np.mean(ek[both].astype(np.float64) ** 2))) if both.any() else math.nan
    rs = float(np.sqrt(np.mean(es[both].astype(np.float64) ** 2))) if both.any() else math.nan
    sig = res.sigma_px[region]
    return {
        "case": case,
        "time_ratio": seconds / sgbm_seconds,
        "rms_k": rk,
        "rms_s": rs,
        "rms_ratio": rs / rk if rk > 0 else math.inf,
        "valid_k": float(np.isfinite(ek).mean()),
        "valid_s": float(np.isfinite(es).mean()),
        "valid_both": float(both.mean()),
        "rms_sigma": float(np.sqrt(np.nanmean(sig.astype(np.float64) ** 2))),
        "rejected": res.rejected,
    }


#: how many times each matcher runs per case (``--repeat``); its time is the median run
REPEAT = [3]


def _timed(run: Callable[[], Any]) -> tuple[Any, float]:
    """``run()``'s result and its median wall time over :data:`REPEAT` runs."""
    seconds = []
    out = None
    for _ in range(max(1, REPEAT[0])):
        t0 = time.perf_counter()
        out = run()
        seconds.append(time.perf_counter() - t0)
    return out, float(np.median(seconds))


def run_case(
    case: str,
    left: np.ndarray,
    right: np.ndarray,
    truth: np.ndarray,
    top: int,
    threads: int,
    versus: list[dict] | None = None,
) -> list[dict]:
    rows = []
    region = _region(left.shape, truth, top)
    res, kag_seconds = _timed(lambda: stereo.match_pair(left, right, threads=threads))
    rows.append(_row(case, "kaguyadem", res.disparity_px, truth, region, kag_seconds))
    offset = int(res.info["offset_lines_int"])
    for method, name in (
        ("sgbm", "OpenCV SGBM"),
        ("sgbm3", "OpenCV SGBM 3way"),
        ("bm", "OpenCV StereoBM"),
    ):
        d, seconds = _timed(lambda m=method: opencv_match(left, right, offset, m))
        rows.append(_row(case, name, d, truth, region, seconds))
        if method == "sgbm" and versus is not None:
            versus.append(
                _versus_sgbm(case, res, kag_seconds, d, rows[-1]["seconds"], truth, region)
            )
    return rows


#: the scenes of ``--bands``: (name, seed, shape, make_pair keywords)
BAND_SCENES = (
    ("mare DN 200", 11, (768, 768), {"scene_type": "mare", "target_mean_dn": 200.0}),
    ("highland DN 200", 12, (768, 768), {"scene_type": "highland", "target_mean_dn": 200.0}),
    ("mare DN 1500", 3, (512, 512), {"scene_type": "mare", "target_mean_dn": 1500.0}),
    ("highland DN 1500", 4, (512, 512), {"scene_type": "highland", "target_mean_dn": 1500.0}),
)
GRAD_BANDS = (0.0, 0.02, 0.05, 0.1, 0.2, math.inf)
DN_BANDS = (0.0, 150.0, 250.0, 400.0, 800.0, math.inf)


def _band_row(
    label: str, m: np.ndarray, e: np.ndarray, e0: np.ndarray, en: np.ndarray, sig: np.ndarray
) -> None:
    v = m & np.isfinite(e) & np.isfinite(en)
    if m.sum() < 100 or v.sum() < 10:
        return

    def rms(a: np.ndarray) -> float:
        return float(np.sqrt(np.mean(a[v].astype(np.float64) ** 2)))

    within = float(np.mean(np.abs(en[v]) < 2 * sig[v]))
    print(
        f"{label:<19} {int(m.sum()):7d} {np.isfinite(e[m]).mean():6.3f} {rms(e):7.4f} "
        f"{rms(e0):8.4f} {rms(en):9.4f} {rms(sig):7.4f} {within:6.3f}"
    )


def band_table(threads: int) -> None:
    """Per |grad d| and DN band on rendered scenes, each matched with and without noise.

    Dark scenes at incidence 45 deg, bright ones at 60 deg. Columns: valid fraction of the
    pixels with a truth, RMS(d - truth) with noise and without (the noise-free error is the
    matcher's model + resolution error), RMS(d - d_noise-free) (the noise-induced error),
    RMS sigma_px and the share of |d - d_noise-free| < 2 sigma_px. DN band: 15 x 15 mean.
    """
    from kaguyadem.scene import synth

    for name, seed, shape, kw in BAND_SCENES:
        inc = 45.0 if kw["target_mean_dn"] < 500 else 60.0
        pair = synth.make_pair(seed, shape, incidence_deg=inc, **kw)
        clean = synth.make_pair(seed, shape, incidence_deg=inc, noise=False, **kw)
        res = stereo.match_pair(pair.tc1_dn, pair.tc2_dn, threads=threads)
        res0 = stereo.match_pair(clean.tc1_dn, clean.tc2_dn, threads=threads)
        t = pair.disparity_px
        gy, gx = np.gradient(t.astype(np.float64))
        grad = np.hypot(gy, gx)
        mean_dn = cv2.blur(pair.tc1_dn, (15, 15))
        region = _region(t.shape, t, int(math.ceil(pair.d0_px)) + 8)
        e, e0 = res.disparity_px - t, res0.disparity_px - t
        en, sig = res.disparity_px - res0.disparity_px, res.sigma_px
        print(f"\n{name} ({shape[0]}x{shape[1]}, incidence {inc:g}): rejected {res.rejected}")
        print(
            f"{'band':<19} {'pixels':>7} {'valid':>6} {'RMS e':>7} {'RMS e nf':>8} "
            f"{'RMS noise':>9} {'RMS sig':>7} {'<2sig':>6}"
        )

        arrays = (e, e0, en, sig)
        _band_row("all", region, *arrays)
        for lo, hi in zip(GRAD_BANDS[:-1], GRAD_BANDS[1:], strict=True):
            _band_row(f"|grad d| {lo:g}-{hi:g}", region & (grad >= lo) & (grad < hi), *arrays)
        for lo, hi in zip(DN_BANDS[:-1], DN_BANDS[1:], strict=True):
            _band_row(f"DN {lo:g}-{hi:g}", region & (mean_dn >= lo) & (mean_dn < hi), *arrays)


#: the scenes of ``--windows``: (name, seed, make_pair keywords), 512^2, incidence 45 deg
WINDOW_SCENES = (
    ("mare DN 200", 11, {"scene_type": "mare", "target_mean_dn": 200.0}),
    ("highland DN 200", 12, {"scene_type": "highland", "target_mean_dn": 200.0}),
    ("mare DN 600", 5, {"scene_type": "mare", "target_mean_dn": 600.0}),
    ("mare DN 1500", 3, {"scene_type": "mare", "target_mean_dn": 1500.0}),
    ("highland DN 1500", 4, {"scene_type": "highland", "target_mean_dn": 1500.0}),
)


def _rms(a: np.ndarray) -> float:
    """RMS of the finite entries of ``a`` (NaN when there are none)."""
    a = a[np.isfinite(a)].astype(np.float64)
    return float(np.sqrt(np.mean(a**2))) if a.size else math.nan


def _window_scene(
    seed: int, kw: dict[str, Any], size: int
) -> tuple[Any, Any, np.ndarray, list[np.ndarray]]:
    """A scene of :data:`WINDOW_SCENES`: the pair with sensor noise, the same pair noise-free,
    the inner region (clear of the edges and of the line offset) and its |grad d| bands below
    0.2 px/px with at least 100 pixels (issue 15's per-band criteria)."""
    from kaguyadem.scene import synth

    pair = synth.make_pair(seed, (size, size), incidence_deg=45.0, **kw)
    clean = synth.make_pair(seed, (size, size), incidence_deg=45.0, noise=False, **kw)
    truth = pair.disparity_px
    inner = _region(truth.shape, truth, int(math.ceil(pair.d0_px)) + 8)
    gy, gx = np.gradient(truth.astype(np.float64))
    grad = np.hypot(gy, gx)
    bands = [
        inner & (grad >= lo) & (grad < hi)
        for lo, hi in zip(GRAD_BANDS[:-1], GRAD_BANDS[1:], strict=True)
        if hi <= 0.2
    ]
    return pair, clean, inner, [b for b in bands if b.sum() >= 100]


def window_table(
    windows: list[int], threads: int, size: int = 512, presmooth: list[float] | None = None
) -> None:
    """The matching window's trade-off, per rendered scene, window size (px) and pre-smoothing.

    Columns: valid share of the inner region; RMS(d - truth) with noise and without (the
    noise-free error is the model + resolution error: relief inside the window); RMS of the
    noise-induced error ``d - d_noise-free`` and of ``sigma_px``, and the share of that error
    within 2 sigma; ``SD(dc-du)``: the compression residual at SF008S_A (the quantity the
    correction removes). Smaller windows resolve more relief and see more of the compression
    noise, at the price of more image noise. ``worst e/sigma`` and ``worst e nf``: issue 15's
    two per-band criteria, the largest over the |grad d| bands below 0.2 px/px of
    RMS(d - truth) / RMS(sigma_px) (noise-limited: <= 1.5) and of the noise-free RMS(d - truth)
    (model error: <= 0.03 px). ``presmooth``: the matcher's ``presmooth_sigma`` values (px;
    default 0, the matcher's default), a row each: smoothing both images trades the
    compression residual (high-frequency) against resolution.
    """
    from kaguyadem.compression import jpeg

    presmooth = presmooth or [0.0]

    print(f"matching window sweep, {size}^2, incidence 45, SF008S_A, {threads} threads")
    print(
        "| scene | window | presmooth | valid | RMS e | RMS e noise-free | RMS noise | RMS sigma "
        "| <2 sigma | SD(dc-du) | worst e/sigma | worst e nf |"
    )
    print("|" + "---|" * 12)

    for name, seed, kw in WINDOW_SCENES:
        pair, clean, inner, bands = _window_scene(seed, kw, size)
        c1, c2 = jpeg.compress(pair.tc1_dn, "SF008S_A"), jpeg.compress(pair.tc2_dn, "SF008S_A")
        truth = pair.disparity_px
        for w, ps in [(w, ps) for w in windows for ps in presmooth]:
            mp = {"window": w, "presmooth_sigma": ps, "threads": threads}
            res = stereo.match_pair(pair.tc1_dn, pair.tc2_dn, mp)
            d0 = stereo.match(clean.tc1_dn, clean.tc2_dn, mp)
            dc = stereo.match(c1, c2, mp)
            d = res.disparity_px
            noise = (d - d0)[inner]
            sig = res.sigma_px[inner]
            ok = np.isfinite(noise) & np.isfinite(sig)
            within = float(np.mean(np.abs(noise[ok]) < 2 * sig[ok])) if ok.any() else math.nan
            both = np.isfinite(d) & np.isfinite(res.sigma_px)
            ratio = max(_rms((d - truth)[b & both]) / _rms(res.sigma_px[b & both]) for b in bands)
            worst_nf = max(_rms((d0 - truth)[b]) for b in bands)
            print(
                f"| {name} | {w} | {ps:g} | {np.isfinite(d[inner]).mean():.3f} | "
                f"{_rms((d - truth)[inner]):.4f} | {_rms((d0 - truth)[inner]):.4f} | "
                f"{_rms(noise):.4f} | {_rms(sig):.4f} | {within:.3f} | "
                f"{np.nanstd((dc - d)[inner]):.4f} | {ratio:.2f} | {worst_nf:.4f} |",
                flush=True,
            )


def ici_select(
    disparities: list[np.ndarray], sigmas: list[np.ndarray], gamma: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-pixel window choice by the intersection of confidence intervals (ICI) rule.

    ``disparities`` / ``sigmas``: the matches of one pair with windows of increasing size and
    their ``sigma_px``. At each pixel the largest window is kept whose interval
    ``d_k +- gamma sigma_k`` still intersects the intervals of every smaller window (the
    Goldenshluger-Nemirovski / Katkovnik rule of adaptive smoothing: grow the window while its
    bias stays below its noise). Returns the chosen disparity, its sigma and the chosen index
    (-1 where the smallest window is invalid).
    """
    shape = disparities[0].shape
    lo, hi = np.full(shape, -np.inf), np.full(shape, np.inf)
    alive = np.ones(shape, bool)
    chosen = np.full(shape, -1, np.int16)
    for k, (d, s) in enumerate(zip(disparities, sigmas, strict=True)):
        ok = np.isfinite(d) & np.isfinite(s)
        new_lo = np.maximum(lo, np.where(ok, d - gamma * s, -np.inf))
        new_hi = np.minimum(hi, np.where(ok, d + gamma * s, np.inf))
        alive &= ok & (new_lo <= new_hi)
        chosen[alive] = k
        lo, hi = np.where(alive, new_lo, lo), np.where(alive, new_hi, hi)
    pick = np.maximum(chosen, 0)[None]
    d_out = np.take_along_axis(np.stack(disparities), pick, 0)[0]
    s_out = np.take_along_axis(np.stack(sigmas), pick, 0)[0]
    bad = chosen < 0
    return np.where(bad, np.nan, d_out), np.where(bad, np.nan, s_out), chosen


def adaptive_table(windows: list[int], gammas: list[float], threads: int, size: int = 512) -> None:
    """Fixed windows against a per-pixel adaptive window (:func:`ici_select`), on the scenes of
    :func:`window_table` (512^2, incidence 45, with sensor noise and noise-free).

    Columns as there: valid share, RMS(d - truth), RMS sigma_px, the worst |grad d| band's
    RMS(d - truth) / RMS(sigma_px) (issue 15 asks <= 1.5) and its worst noise-free RMS (asks
    <= 0.03 px); ``mean window``: the mean chosen window size. The ICI rule applies the same
    ``gamma`` to the noise-free matches (with their own, smaller, sigma_px).
    """
    windows = sorted(windows)
    print(
        f"adaptive window (ICI over windows {' '.join(map(str, windows))}), {size}^2, "
        f"incidence 45, {threads} threads"
    )
    print(
        "| scene | window | valid | RMS e | RMS sigma | worst e/sigma | worst e nf | mean window |"
    )
    print("|" + "---|" * 8)
    for name, seed, kw in WINDOW_SCENES:
        pair, clean, inner, bands = _window_scene(seed, kw, size)
        truth = pair.disparity_px
        noisy, free = [], []
        for w in windows:
            mp = {"window": w, "threads": threads}
            noisy.append(stereo.match_pair(pair.tc1_dn, pair.tc2_dn, mp))
            free.append(stereo.match_pair(clean.tc1_dn, clean.tc2_dn, mp))

        rows = [
            (str(w), r.disparity_px, r.sigma_px, r0.disparity_px, float(w))
            for w, r, r0 in zip(windows, noisy, free, strict=True)
        ]
        for g in gammas:
            d, s, k = ici_select([r.disparity_px for r in noisy], [r.sigma_px for r in noisy], g)
            d0, _, _ = ici_select([r.disparity_px for r in free], [r.sigma_px for r in free], g)
            sizes = np.asarray(windows, np.float64)[k[inner & (k >= 0)]]
            rows.append(
                (f"ICI gamma {g:g}", d, s, d0, float(sizes.mean()) if sizes.size else math.nan)
            )
        for label, d, s, d0, mean_w in rows:
            both = np.isfinite(d) & np.isfinite(s)
            ratio = max(_rms((d - truth)[b & both]) / _rms(s[b & both]) for b in bands)
            worst_nf = max(_rms((d0 - truth)[b]) for b in bands)
            print(
                f"| {name} | {label} | {np.isfinite(d[inner]).mean():.3f} | "
                f"{_rms((d - truth)[inner]):.4f} | {_rms(s[inner]):.4f} | {ratio:.2f} | "
                f"{worst_nf:.4f} | {mean_w:.1f} |",
                flush=True,
            )


def _window_fit_error(truth: np.ndarray, window: int, degree: int) -> np.ndarray:
    """``truth`` minus its least-squares polynomial of ``degree`` (0 or 2) over each
    ``window`` x ``window`` box, at the box centre (uniform weights; the affine fit gives the
    degree-0 value on a symmetric box). The error of an ideal window matcher of that model on
    uniform texture."""
    from scipy.ndimage import correlate

    h = window // 2
    ys, xs = np.mgrid[-h : h + 1, -h : h + 1].astype(np.float64)
    cols = [np.ones_like(ys)] + ([ys**2, ys * xs, xs**2] if degree == 2 else [])
    design = np.stack([c.ravel() for c in cols], axis=1)
    centre = np.linalg.pinv(design)[0].reshape(window, window)
    t = np.asarray(truth, np.float64)
    filled = np.where(np.isfinite(t), t, np.nanmedian(t))
    return (filled - correlate(filled, centre, mode="reflect")).astype(np.float32)


#: the scenes of ``--resolution``: issue 14's acceptance scenes (DN 200, incidence 45)
RESOLUTION_SCENES = (("mare", 1), ("mare", 2), ("highland", 1), ("highland", 2))


def resolution_table(threads: int, size: int = 768, windows: list[int] | None = None) -> None:
    """Where the noise-free error against the point truth comes from, per |grad d| band.

    Noise-free renders (``make_pair(seed, (size, size), target_mean_dn=200,
    incidence_deg=45, scene_type=S, noise=False)``). Columns, RMS against the point truth:
    ``rendered``: the matcher on the rendered pair; ``warp``: the matcher on TC1 and TC1
    warped by the truth (:func:`kaguyadem.evaluate.shift.warp_lines`: one scene seen twice, no
    renderer or photometric difference); ``box w`` / ``quad w``: the truth minus its
    constant (the affine window's centre value) / quadratic least-squares fit over the
    matcher's window, the error of an ideal window matcher on uniform texture; ``box 3``:
    the same over 3 x 3 px, the relief a matcher of about pixel resolution would still miss.
    When ``rendered`` ~ ``warp``, the renderer is consistent to well below the matcher's
    error, and what is left is the window's resolution on the terrain's relief;
    ``rendered - warp``: RMS of the difference of the two matches, the part of the error that
    the fore and aft views' photometry adds; ``one radiance``: the matcher on the same scene
    rendered with the Lunar-Lambert emission cosine held at the nominal 15 deg look's for both
    views (one radiance field seen twice: the error a perfect photometric model would leave,
    as ``tests/test_synth.py`` renders it). ``windows``: the matcher's window sizes (default:
    the default window), one block of rows each.
    """
    from kaguyadem.evaluate.shift import warp_lines
    from kaguyadem.scene import render, synth

    windows = windows or [stereo.MatchParams().window]
    print(
        f"noise-free resolution, {size}^2, DN 200, incidence 45, windows "
        f"{' '.join(map(str, windows))}, {threads} threads"
    )
    print(
        "| scene | window | |grad d| band | share | rendered | warp | box w | quad w | box 3 "
        "| rendered - warp | one radiance |"
    )
    print("|" + "---|" * 11)
    lunar_lambert = render.lunar_lambert
    nominal_mu = np.float32(math.cos(math.radians(TC_LOOK_ANGLE_DEG)))

    def one_radiance(mu0: Any, mu: Any, phase: float) -> np.ndarray:
        return lunar_lambert(mu0, np.full_like(np.asarray(mu), nominal_mu), phase)

    def render_clean(scene: str, seed: int) -> Any:
        return synth.make_pair(
            seed,
            (size, size),
            target_mean_dn=200.0,
            incidence_deg=45.0,
            scene_type=scene,
            noise=False,
        )

    cases = [(scene, seed, w) for w in windows for scene, seed in RESOLUTION_SCENES]
    for scene, seed, window in cases:
        clean = render_clean(scene, seed)
        t = clean.disparity_px
        filled = np.where(np.isfinite(t), t, np.nanmedian(t))
        mp = {"window": window, "threads": threads}
        d_render = stereo.match(clean.tc1_dn, clean.tc2_dn, mp)
        d_warp = stereo.match(clean.tc1_dn, warp_lines(clean.tc1_dn, filled), mp)
        render.lunar_lambert = one_radiance
        try:
            one = render_clean(scene, seed)
        finally:
            render.lunar_lambert = lunar_lambert
        d_one = stereo.match(one.tc1_dn, one.tc2_dn, mp)
        floors = (
            _window_fit_error(t, window, 0),
            _window_fit_error(t, window, 2),
            _window_fit_error(t, 3, 0),
        )
        gy, gx = np.gradient(t.astype(np.float64))
        grad = np.hypot(gy, gx)
        region = _region(t.shape, t, int(math.ceil(clean.d0_px)) + 8)
        region &= np.isfinite(d_render) & np.isfinite(d_warp) & np.isfinite(d_one)
        bands = ((0.0, 0.02), (0.0, 0.05), (0.05, 0.1), (0.1, 0.2), (0.0, math.inf))
        for lo, hi in bands:
            m = region & (grad >= lo) & (grad < hi)
            if m.sum() < 100:
                continue

            def rms(a: np.ndarray, m: np.ndarray = m) -> float:
                return float(np.sqrt(np.mean(a[m].astype(np.float64) ** 2)))

            cells = [rms(d_render - t), rms(d_warp - filled)] + [rms(f) for f in floors]
            cells += [rms(d_render - d_warp), rms(d_one - t)]
            print(
                f"| {scene} {seed} | {window} | {lo:g}-{hi:g} | {m.mean() / region.mean():.2f} | "
                + " | ".join(f"{c:.4f}" for c in cells)
                + " |",
                flush=True,
            )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", type=int, nargs=2, default=(3208, 4656), metavar=("H", "W"))
    parser.add_argument("--synth-size", type=int, nargs=2, default=(1024, 1024), metavar=("H", "W"))
    parser.add_argument("--quick", action="store_true", help="1024x1024 images, 512x512 synth")
    parser.add_argument("--threads", type=int, default=2)
    parser.add_argument(
        "--bands", action="store_true", help="only the per-band table on rendered scenes"
    )
    parser.add_argument(
        "--repeat", type=int, default=3, help="runs per matcher and case; the median is timed"
    )
    parser.add_argument(
        "--windows",
        type=int,
        nargs="+",
        metavar="W",
        help="only the matching-window sweep (window_table) over these window sizes",
    )
    parser.add_argument(
        "--presmooth",
        type=float,
        nargs="+",
        metavar="SIGMA",
        help="with --windows: also sweep the matcher's presmooth_sigma over these values (px)",
    )
    parser.add_argument(
        "--adaptive",
        type=float,
        nargs="+",
        metavar="GAMMA",
        help="with --windows: fixed windows against the per-pixel ICI window choice "
        "(adaptive_table) for these interval widths gamma",
    )
    parser.add_argument(
        "--resolution",
        action="store_true",
        help="only the noise-free error budget against the point truth (resolution_table; "
        "with --windows, for each of those windows)",
    )
    args = parser.parse_args()
    REPEAT[0] = args.repeat
    os.environ.setdefault("OMP_NUM_THREADS", str(args.threads))
    cv2.setNumThreads(args.threads)
    if args.bands:
        band_table(args.threads)
        return
    if args.resolution:
        resolution_table(args.threads, windows=args.windows)
        return
    if (args.presmooth or args.adaptive) and not args.windows:
        parser.error("--presmooth and --adaptive need --windows")
    if args.adaptive:
        adaptive_table(args.windows, args.adaptive, args.threads)
        return
    if args.windows:
        window_table(args.windows, args.threads, presmooth=args.presmooth)
        return
    h, w = (1024, 1024) if args.quick else tuple(args.size)
    sh, sw = (512, 512) if args.quick else tuple(args.synth_size)
    s = 97
    t0 = time.perf_counter()
    image = make_test_image((h + s + 1, w), seed=1)
    print(f"test image {h + s + 1}x{w} generated in {time.perf_counter() - t0:.1f} s", flush=True)
    rows: list[dict] = []
    left, right = image[:h], image[s : s + h]
    versus: list[dict] = []
    rows += run_case(
        f"int {s}", left, right, np.full((h, w), float(s), np.float32), s, args.threads, versus
    )
    shifted = fourier_shift_lines(image, 0.3)
    right_f = shifted[s : s + h]
    rows += run_case(
        f"frac {s}.3",
        left,
        right_f,
        np.full((h, w), s + 0.3, np.float32),
        s + 1,
        args.threads,
        versus,
    )
    rng = np.random.default_rng(2)
    noise_l = rng.standard_normal((h, w)).astype(np.float32) * 10.0
    noise_r = rng.standard_normal((h, w)).astype(np.float32) * 10.0
    rows += run_case(
        f"frac {s}.3 + noise",
        left + noise_l,
        right_f + noise_r,
        np.full((h, w), s + 0.3, np.float32),
        s + 1,
        args.threads,
        versus,
    )
    del image, shifted
    try:
        from kaguyadem.scene import synth
    except ImportError:
        synth = None
    if synth is not None and hasattr(synth, "make_pair"):
        t0 = time.perf_counter()
        pair = synth.make_pair(
            3, (sh, sw), scene_type="mare", target_mean_dn=1500.0, incidence_deg=60.0
        )
        print(f"synthetic pair {sh}x{sw} rendered in {time.perf_counter() - t0:.1f} s", flush=True)
        top = int(math.ceil(pair.d0_px)) + 8
        rows += run_case(
            "synth pair", pair.tc1_dn, pair.tc2_dn, pair.disparity_px, top, args.threads, versus
        )
        # the same against the truth averaged over the matching window: separates the
        # resolution error (sub-window relief) from the matching error
        t = pair.disparity_px
        box = np.where(np.isfinite(t), nan_box(t, stereo.MatchParams().window), np.nan)
        rows += run_case("synth (box truth)", pair.tc1_dn, pair.tc2_dn, box, top, args.threads)
        t0 = time.perf_counter()
        pair7 = synth.make_pair(7, (1024, 1024))
        print(f"synthetic pair 7 (1024x1024) rendered in {time.perf_counter() - t0:.1f} s")
        top7 = int(math.ceil(pair7.d0_px)) + 8
        rows += run_case(
            "synth 7", pair7.tc1_dn, pair7.tc2_dn, pair7.disparity_px, top7, args.threads, versus
        )
    else:
        print("kaguyadem.scene.synth.make_pair not available: no rendered-pair case")
    if not pandora_available():
        print("Pandora (CNES) not installed (heavy numba/xarray stack): not benchmarked")
    print(
        f"\nimages {h}x{w} (synth {sh}x{sw}), {args.threads} threads, wall-clock seconds "
        f"(median of {args.repeat} runs per matcher)"
    )
    head = (
        f"{'case':<18} {'method':<18} {'err SD':>8} {'RMS':>8} {'med|e|':>8} {'p99|e|':>8} "
        f"{'invalid%':>8} {'seconds':>8} {'Mpix/s':>7}"
    )
    print(head)
    print("-" * len(head))
    for r in rows:
        print(
            f"{r['case']:<18} {r['method']:<18} {r['sd']:8.4f} {r['rms']:8.4f} {r['med']:8.4f} "
            f"{r['p99']:8.4f} {r['invalid']:8.1f} {r['seconds']:8.2f} {r['mpix_s']:7.2f}"
        )
    print("\nkaguyadem vs OpenCV SGBM (RMS on the pixels valid in both; ratio = SGBM / kaguyadem)")
    head = (
        f"{'case':<18} {'time x':>7} {'RMS kag':>8} {'RMS SGBM':>9} {'RMS x':>7} "
        f"{'valid kag':>9} {'valid SGBM':>10} {'both':>6} {'RMS sigma':>9}"
    )
    print(head)
    print("-" * len(head))
    for v in versus:
        print(
            f"{v['case']:<18} {v['time_ratio']:7.2f} {v['rms_k']:8.4f} {v['rms_s']:9.4f} "
            f"{v['rms_ratio']:7.1f} {v['valid_k']:9.3f} {v['valid_s']:10.3f} "
            f"{v['valid_both']:6.3f} {v['rms_sigma']:9.4f}"
        )
    for v in versus:
        print(f"{v['case']}: kaguyadem rejected {v['rejected']}")


if __name__ == "__main__":
    main()
