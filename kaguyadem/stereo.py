"""Sub-pixel stereo matching of Terrain Camera pairs along the line (y) direction.

Conventions (see ``.agents/COMMON.md``): image axis 0 is the line (y, along-track) axis, where
the stereo parallax lies; disparity ``d`` is in the left (TC1) image geometry with
``left[y, x] ~= right[y - d, x]``; float32, NaN where invalid.

Pipeline of :func:`match_pair` (the workflow's entry point):

1. :func:`estimate_offset`: the global (lines, samples) offset of the pair by phase
   correlation on a downsampled pair, refined at full resolution by a Fourier-shift
   least-squares fit (TC1/TC2 scenes are offset by hundreds to thousands of lines).
2. :func:`crop_to_overlap`: remove the integer offset (with a search margin).
3. Coarse disparity: OpenCV StereoSGBM on transposed (lines become OpenCV's horizontal
   axis), 8-bit scaled, block-averaged (``coarse_scale``) images, searched
   +-``search_px`` around the global offset, with SGBM's own left-right check; holes are
   filled smoothly for the refinement's start (and stay invalid).
4. Cross-track offset: a central crop is refined (step 5) with the phase-correlation
   offset and the global cross-track offset is re-fitted jointly with the along-track terms
   (``cross_track_rounds``); the right image is resampled across track by it (8-tap
   Lanczos) when it exceeds ``min_cross_track_px``.
5. Sub-pixel refinement on the full-precision DN (:func:`refine_disparity`): dense
   Lucas-Kanade along y with per-window brightness gain and offset (a ZNCC-like model
   ``right(y - d) = alpha * left(y) + beta``), box-filtered closed-form normal equations,
   exact B-spline warping of the right image (quintic by default; no 1/32-px quantization
   as in ``cv2.remap``) with the matching B-spline derivative of the left image (so
   Gauss-Newton steps neither over- nor undershoot), a first-order term that makes every
   window behave as if warped by its centre pixel's disparity, step clamping
   (``max_step_px``), a +-``max_refine_px`` cap around the coarse value and validity tests
   (window fully valid, texture over noise, gain, convergence, ZNCC, predicted precision,
   optional refined left-right consistency). It runs in cache-sized tiles on ``threads``
   threads, a handful of whole-tile OpenCV/numpy operations per iteration.

The returned disparity is relative to the original (uncropped) frames: for a valid pixel,
``left[Y, X] ~= right[Y - disparity_px[Y, X], X - info["cross_track_px"]]``.
"""

from __future__ import annotations

import dataclasses
import math
import time
from collections.abc import Mapping
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from .errors import ConfigError, ImageError, PairError

__all__ = [
    "MatchParams",
    "MatchResult",
    "Offset",
    "Overlap",
    "crop_to_overlap",
    "estimate_offset",
    "make_params",
    "match",
    "match_pair",
    "match_with_quality",
    "refine_disparity",
    "shift_columns",
]


# --------------------------------------------------------------------------------------------
# parameters and results
# --------------------------------------------------------------------------------------------
@dataclass(frozen=True)
class MatchParams:
    """Parameters of the matcher (all keyword arguments of :func:`match_pair`).

    Attributes:
        window: side (px, odd) of the square refinement window.
        weighting: ``"box"`` (uniform window, fast) or ``"gaussian"`` (sigma = window / 5).
        search_px: along-track search range (+- px, full resolution) of the coarse matcher
            around the global offset; must cover the terrain-induced disparity variation.
        coarse_scale: downsampling factor of the coarse SGBM (1, 2 or 4).
        sgbm_block: SGBM block size (odd, at the coarse scale).
        sgbm_uniqueness: SGBM uniqueness ratio (percent).
        sgbm_mode: ``"3way"``, ``"sgbm"`` (5 paths) or ``"hh"`` (8 paths, slow).
        coarse_lr_px: SGBM ``disp12MaxDiff`` (coarse px) for its internal left-right check;
            negative disables it.
        iterations: refinement iterations.
        max_step_px: clamp of each refinement step (damping).
        max_refine_px: cap on |refined - coarse|; pixels that hit it are invalid.
        converge_px: a pixel is valid only if its last step was below this.
        min_zncc: minimum ZNCC of the refined window.
        min_texture_snr: minimum window DN standard deviation over the image noise.
        max_sigma_px: maximum predicted 1-sigma precision of the refined disparity.
        lr_check: ``"coarse"`` (SGBM internal check only), ``"refined"`` (also refine
            right->left and compare at full precision) or ``"none"``.
        lr_tolerance_px: tolerance of the refined left-right check.
        estimate_offset: estimate the global offset (False: search around 0).
        cross_track: estimate and compensate the global cross-track offset.
        min_cross_track_px: fractional cross-track offsets below this are not resampled.
        cross_track_rounds: alternations of (refine a central crop of at most 768 x 768 px,
            fit the global cross-track offset jointly with the along-track terms) that refine
            the phase-correlation offset before the full refinement; skipped when that offset
            is below min_cross_track_px / 4 (e.g. synthetic shifted pairs). 0 = keep it.
        max_cross_track_px: a larger estimated cross-track offset raises PairError.
        presmooth_sigma: Gaussian pre-smoothing (px) of both images before refinement
            (0 = none).
        spline_order: B-spline order (3 or 5) of the right image's interpolation (5: about
            3x less sub-pixel bias on rough texture, ~15% slower).
        tile_lines, tile_samples: size of the refinement's processing tiles (cache-sized).
        tile_margin: overlap of the tiles (px; None: window // 2 + 2).
        threads: worker threads (OpenCV and the tile pool).
    """

    window: int = 15
    weighting: str = "box"
    search_px: int = 32
    coarse_scale: int = 2
    sgbm_block: int = 5
    sgbm_uniqueness: int = 5
    sgbm_mode: str = "3way"
    coarse_lr_px: float = 1.0
    iterations: int = 4
    max_step_px: float = 0.5
    max_refine_px: float = 1.0
    converge_px: float = 0.01
    min_zncc: float = 0.5
    min_texture_snr: float = 1.5
    max_sigma_px: float = 0.25
    lr_check: str = "coarse"
    lr_tolerance_px: float = 0.25
    estimate_offset: bool = True
    cross_track: bool = True
    min_cross_track_px: float = 0.05
    cross_track_rounds: int = 1
    max_cross_track_px: float = 64.0
    presmooth_sigma: float = 0.0
    spline_order: int = 5
    tile_lines: int = 128
    tile_samples: int = 512
    tile_margin: int | None = None
    threads: int = 2

    def __post_init__(self) -> None:
        def bad(msg: str) -> ConfigError:
            return ConfigError(f"stereo parameter {msg}")

        if self.window < 3 or self.window % 2 == 0:
            raise bad(f"window must be an odd integer >= 3, got {self.window}")
        if self.weighting not in ("box", "gaussian"):
            raise bad(f"weighting must be 'box' or 'gaussian', got {self.weighting!r}")
        if self.search_px < 1:
            raise bad(f"search_px must be >= 1, got {self.search_px}")
        if self.coarse_scale not in (1, 2, 4):
            raise bad(f"coarse_scale must be 1, 2 or 4, got {self.coarse_scale}")
        if self.sgbm_block < 1 or self.sgbm_block % 2 == 0:
            raise bad(f"sgbm_block must be odd and >= 1, got {self.sgbm_block}")
        if self.sgbm_mode not in _SGBM_MODES:
            raise bad(f"sgbm_mode must be one of {sorted(_SGBM_MODES)}, got {self.sgbm_mode!r}")
        if self.iterations < 1:
            raise bad(f"iterations must be >= 1, got {self.iterations}")
        for name in ("max_step_px", "max_refine_px", "converge_px", "max_sigma_px"):
            if not getattr(self, name) > 0:
                raise bad(f"{name} must be > 0, got {getattr(self, name)}")
        if self.lr_check not in ("coarse", "refined", "none"):
            raise bad(f"lr_check must be 'coarse', 'refined' or 'none', got {self.lr_check!r}")
        if self.spline_order not in (3, 5):
            raise bad(f"spline_order must be 3 or 5, got {self.spline_order}")
        if self.presmooth_sigma < 0:
            raise bad(f"presmooth_sigma must be >= 0, got {self.presmooth_sigma}")
        if self.tile_lines < 16 or self.tile_samples < 16:
            raise bad(
                f"tile_lines and tile_samples must be >= 16, got {self.tile_lines}, {self.tile_samples}"
            )
        if self.threads < 1:
            raise bad(f"threads must be >= 1, got {self.threads}")


_SGBM_MODES = {
    "sgbm": cv2.STEREO_SGBM_MODE_SGBM,
    "3way": cv2.STEREO_SGBM_MODE_SGBM_3WAY,
    "hh": cv2.STEREO_SGBM_MODE_HH,
}


def make_params(
    params: MatchParams | Mapping[str, Any] | None = None, **overrides: Any
) -> MatchParams:
    """Build :class:`MatchParams` from a dataclass or mapping plus keyword overrides.

    Raises :class:`~kaguyadem.errors.ConfigError` for unknown keys or invalid values.
    """
    if isinstance(params, MatchParams):
        base = dataclasses.asdict(params)
    elif params is None:
        base = {}
    elif isinstance(params, Mapping):
        base = dict(params)
    else:
        raise ConfigError(f"stereo parameters must be a mapping, got {type(params).__name__}")
    base.update(overrides)
    known = {f.name for f in dataclasses.fields(MatchParams)}
    unknown = sorted(set(base) - known)
    if unknown:
        raise ConfigError(
            f"unknown stereo parameter(s): {', '.join(unknown)} (known: {', '.join(sorted(known))})"
        )
    types = {f.name: f.type for f in dataclasses.fields(MatchParams)}
    clean: dict[str, Any] = {}
    for key, value in base.items():
        kind = types[key]
        if kind == "int | None" and value is None:
            clean[key] = None
            continue
        try:
            if kind in ("int", int, "int | None"):
                if isinstance(value, bool) or float(value) != int(value):
                    raise ValueError
                clean[key] = int(value)
            elif kind in ("float", float):
                clean[key] = float(value)
            elif kind in ("bool", bool):
                if not isinstance(value, (bool, np.bool_)):
                    raise ValueError
                clean[key] = bool(value)
            else:
                clean[key] = str(value)
        except (TypeError, ValueError):
            raise ConfigError(f"stereo parameter {key} has an invalid value {value!r}") from None
    return MatchParams(**clean)


@dataclass(frozen=True)
class Offset:
    """Global offset of a pair: ``left[y, x] ~= right[y - lines, x - samples]``.

    ``score`` is the ZNCC of the aligned full-resolution check crop (in [-1, 1]; NaN when
    not computed).
    """

    lines: float
    samples: float
    score: float


@dataclass(frozen=True)
class Overlap:
    """Where the crops of :func:`crop_to_overlap` lie in the original images.

    ``left_c = left[left_line0:left_line0+lines_n, left_sample0:left_sample0+samples_n]``,
    ``right_c = right[right_line0:right_line0+right_lines_n, right_sample0:...]``. A
    disparity ``d_c`` measured on the crops (``left_c[y, x] ~= right_c[y - d_c, x]``) is
    ``D = d_c + (left_line0 - right_line0)`` in the original frames, i.e.
    ``left[Y, X] ~= right[Y - D, X - (left_sample0 - right_sample0) - residual_samples]``.
    """

    left_line0: int
    left_sample0: int
    right_line0: int
    right_sample0: int
    lines_n: int
    samples_n: int
    right_lines_n: int
    offset_lines: int
    offset_samples: int
    residual_lines: float
    residual_samples: float

    def as_dict(self) -> dict[str, Any]:
        """The fields as a plain dict (JSON-serialisable)."""
        return dataclasses.asdict(self)


@dataclass
class MatchResult:
    """Output of :func:`match_pair`.

    Attributes:
        disparity_px: float32 disparity in the left geometry (NaN invalid), in the original
            frames: ``left[Y, X] ~= right[Y - d, X - info["cross_track_px"]]``.
        quality: float32 in [0, 1]: the ZNCC between the left window and the right image
            warped by the refined disparity (0 where invalid).
        sigma_px: float32 predicted 1-sigma precision of the disparity (px) from the
            least-squares fit: residual variance times the inverse normal matrix (NaN
            where invalid). It ignores the correlation of the residuals, so it is a lower
            bound for compression noise.
        info: offset_lines, offset_samples, offset_score (:func:`estimate_offset`),
            offset_lines_int (the integer line offset removed), cross_track_px (the sample
            offset applied), valid_fraction, coarse_valid_fraction, noise_dn, gain, overlap
            (:class:`Overlap` as dict), seconds, params.
    """

    disparity_px: np.ndarray
    quality: np.ndarray
    sigma_px: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)


# --------------------------------------------------------------------------------------------
# small helpers
# --------------------------------------------------------------------------------------------
def _as_image(a: np.ndarray, name: str) -> np.ndarray:
    arr = np.asarray(a)
    if arr.ndim != 2 or min(arr.shape) < 8:
        raise ImageError(f"{name} must be a 2-D image of at least 8x8 pixels, got {arr.shape}")
    if not np.issubdtype(arr.dtype, np.number) or np.iscomplexobj(arr):
        raise ImageError(f"{name} must be real-valued, got dtype {arr.dtype}")
    out = np.ascontiguousarray(arr, dtype=np.float32)
    if not np.isfinite(out).all():
        out = np.where(np.isfinite(out), out, np.float32(np.nan)).astype(np.float32)
    return out


def _filled(a: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(copy with NaN replaced by the valid mean, validity mask)."""
    valid = np.isfinite(a)
    if valid.all():
        return a, valid
    fill = float(np.mean(a[valid])) if valid.any() else 0.0
    return np.where(valid, a, np.float32(fill)).astype(np.float32), valid


def _robust_noise(dn: np.ndarray, valid: np.ndarray) -> float:
    """Noise sigma (DN) from the MAD of the cross-track second difference."""
    step = max(1, dn.size // 400_000)
    rows = dn[::step]
    vrows = valid[::step]
    d2 = rows[:, :-2] - 2.0 * rows[:, 1:-1] + rows[:, 2:]
    ok = vrows[:, :-2] & vrows[:, 1:-1] & vrows[:, 2:]
    vals = d2[ok]
    if vals.size < 16:
        return 1.0
    mad = float(np.median(np.abs(vals - np.median(vals))))
    return max(1.4826 * mad / math.sqrt(6.0), 1e-3)


class _NumThreads:
    """Temporarily set OpenCV's thread count."""

    def __init__(self, n: int) -> None:
        self.n = n

    def __enter__(self) -> None:
        self.old = cv2.getNumThreads()
        cv2.setNumThreads(self.n)

    def __exit__(self, *exc: object) -> None:
        cv2.setNumThreads(self.old)


def shift_columns(image: np.ndarray, shift: float) -> np.ndarray:
    """Resample across track: ``out[:, x] = image[:, x - shift]`` (8-tap Lanczos).

    NaN marks invalid pixels; output pixels whose taps touch NaN or fall outside are NaN.
    """
    img = np.asarray(image, dtype=np.float32)
    k = math.floor(shift)
    f = shift - k
    filled, valid = _filled(img)
    if f > 1e-6:
        # out(x) = img(x - f) = sum_j w_j img(x + j), j = -4..3, w_j = lanczos4(f + j)
        j = np.arange(-4, 4, dtype=np.float64)
        u = f + j
        w = np.sinc(u) * np.sinc(u / 4.0)
        w = (w / w.sum()).astype(np.float32)
        res = cv2.filter2D(
            filled, -1, w.reshape(1, -1), anchor=(4, 0), borderType=cv2.BORDER_REFLECT_101
        )
        bad = cv2.dilate(
            (~valid).astype(np.uint8), np.ones((1, 8), np.uint8), anchor=(4, 0)
        ).astype(bool)
        bad[:, :4] = True
        bad[:, -4:] = True
    else:
        res = filled.copy()
        bad = ~valid
    out = np.full_like(res, np.nan)
    outbad = np.ones(res.shape, bool)
    w_ = res.shape[1]
    if k >= 0:
        out[:, k:] = res[:, : w_ - k]
        outbad[:, k:] = bad[:, : w_ - k]
    else:
        out[:, : w_ + k] = res[:, -k:]
        outbad[:, : w_ + k] = bad[:, -k:]
    out[outbad] = np.nan
    return out


# --------------------------------------------------------------------------------------------
# global offset
# --------------------------------------------------------------------------------------------
def _taper(shape: tuple[int, int], frac: float = 0.1) -> np.ndarray:
    def one(n: int) -> np.ndarray:
        w = np.ones(n)
        m = max(1, int(n * frac))
        ramp = 0.5 - 0.5 * np.cos(np.pi * (np.arange(m) + 0.5) / m)
        w[:m] = ramp
        w[n - m :] = ramp[::-1]
        return w

    return (one(shape[0])[:, None] * one(shape[1])[None, :]).astype(np.float32)


def _phase_correlation(a: np.ndarray, b: np.ndarray) -> tuple[float, float, float]:
    """Shift (dy, dx) with ``a[y, x] ~= b[y - dy, x - dx]`` and the peak height."""
    ha, wa = a.shape
    hb, wb = b.shape
    ph = cv2.getOptimalDFTSize(ha + hb)
    pw = cv2.getOptimalDFTSize(wa + wb)
    fa = np.zeros((ph, pw), np.float32)
    fb = np.zeros((ph, pw), np.float32)
    fa[:ha, :wa] = (a - a.mean()) * _taper(a.shape)
    fb[:hb, :wb] = (b - b.mean()) * _taper(b.shape)
    spec = np.fft.rfft2(fa) * np.conj(np.fft.rfft2(fb))
    mag = np.abs(spec)
    top = float(mag.max())
    if not top > 0:
        return 0.0, 0.0, 0.0
    spec /= mag + 1e-12 * top
    corr = np.fft.irfft2(spec, s=(ph, pw))
    py, px = np.unravel_index(int(np.argmax(corr)), corr.shape)
    peak = float(corr[py, px])

    def sub(c_m: float, c_0: float, c_p: float) -> float:
        den = c_m - 2.0 * c_0 + c_p
        return 0.0 if den >= 0 else float(np.clip(0.5 * (c_m - c_p) / den, -0.5, 0.5))

    dy = py + sub(corr[(py - 1) % ph, px], peak, corr[(py + 1) % ph, px])
    dx = px + sub(corr[py, (px - 1) % pw], peak, corr[py, (px + 1) % pw])
    if dy > ph / 2:
        dy -= ph
    if dx > pw / 2:
        dx -= pw
    return float(dy), float(dx), peak


def _fourier_shift(img: np.ndarray, dy: float, dx: float) -> np.ndarray:
    """``out[y, x] = img(y - dy, x - dx)`` (periodic)."""
    h, w = img.shape
    ky = np.fft.fftfreq(h)[:, None]
    kx = np.fft.rfftfreq(w)[None, :]
    spec = np.fft.rfft2(img) * np.exp(-2j * np.pi * (ky * dy + kx * dx))
    return np.fft.irfft2(spec, s=(h, w)).astype(np.float32)


def _refine_translation(
    a: np.ndarray, b: np.ndarray, dy: float, dx: float, iterations: int = 5
) -> tuple[float, float, float]:
    """Least-squares refinement of ``a[y, x] ~= g * b[y - dy, x - dx] + o`` (same-size crops).

    Returns (dy, dx, zncc) with the Fourier-shifted ``b``; border weights taper to 0.
    """
    w = _taper(a.shape, 0.15)
    gy, gx = np.gradient(a.astype(np.float64))
    a64 = a.astype(np.float64)
    design = np.stack([a64, np.ones_like(a64), gy, gx], -1).reshape(-1, 4)
    wd = design * w.reshape(-1, 1)
    normal = wd.T @ design
    zncc = float("nan")
    for _ in range(iterations):
        bs = _fourier_shift(b, dy, dx).astype(np.float64)
        rhs = wd.T @ bs.ravel()
        try:
            alpha, _, gam_y, gam_x = np.linalg.solve(normal, rhs)
        except np.linalg.LinAlgError:
            break
        if not abs(alpha) > 1e-6:
            break
        sy, sx = gam_y / alpha, gam_x / alpha
        dy += float(np.clip(sy, -1, 1))
        dx += float(np.clip(sx, -1, 1))
        if abs(sy) < 1e-4 and abs(sx) < 1e-4:
            break
    bs = _fourier_shift(b, dy, dx).astype(np.float64)
    am = a64 - np.average(a64, weights=w)
    bm = bs - np.average(bs, weights=w)
    den = math.sqrt(float(np.sum(w * am * am) * np.sum(w * bm * bm)))
    if den > 0:
        zncc = float(np.sum(w * am * bm) / den)
    return dy, dx, zncc


def estimate_offset(
    left: np.ndarray,
    right: np.ndarray,
    *,
    downsample: int = 8,
    refine: bool = True,
    refine_size: int = 512,
) -> Offset:
    """Global offset of a pair, ``left[y, x] ~= right[y - lines, x - samples]``.

    Phase correlation (zero-padded, tapered, whitened) of the pair downsampled by
    ``downsample`` (reduced automatically for small images) gives the integer offset; with
    ``refine`` a least-squares Fourier-shift fit on a central ``refine_size`` crop of the
    overlap at full resolution makes it sub-pixel (lines and samples) and gives ``score``
    (ZNCC of the aligned crop). For a real pair ``lines`` is a mean over the crop's
    terrain; ``samples`` is the cross-track misregistration. Raises
    :class:`~kaguyadem.errors.PairError` when the images do not overlap.
    """
    lf, lv = _filled(_as_image(left, "left"))
    rf, rv = _filled(_as_image(right, "right"))
    for name, img, valid in (("left", lf, lv), ("right", rf, rv)):
        if not valid.any():
            raise PairError(f"the {name} image has no valid pixels")
        if float(np.ptp(img[valid])) == 0.0:
            raise PairError(f"the {name} image has no texture (constant DN)")
    f = int(max(1, min(downsample, min(*lf.shape, *rf.shape) // 64)))
    if f > 1:
        ls = cv2.resize(lf, (lf.shape[1] // f, lf.shape[0] // f), interpolation=cv2.INTER_AREA)
        rs = cv2.resize(rf, (rf.shape[1] // f, rf.shape[0] // f), interpolation=cv2.INTER_AREA)
    else:
        ls, rs = lf, rf
    dy, dx, _ = _phase_correlation(ls, rs)
    lines, samples = dy * f, dx * f
    score = float("nan")
    if refine:
        n, m = int(round(lines)), int(round(samples))
        y0, y1 = max(0, n), min(lf.shape[0], rf.shape[0] + n)
        x0, x1 = max(0, m), min(lf.shape[1], rf.shape[1] + m)
        if y1 - y0 < 16 or x1 - x0 < 16:
            raise PairError(
                f"images do not overlap (offset {lines:.0f} lines, {samples:.0f} samples)"
            )
        hh = min(refine_size, y1 - y0)
        ww = min(refine_size, x1 - x0)
        cy0 = y0 + (y1 - y0 - hh) // 2
        cx0 = x0 + (x1 - x0 - ww) // 2
        a = lf[cy0 : cy0 + hh, cx0 : cx0 + ww]
        b = rf[cy0 - n : cy0 - n + hh, cx0 - m : cx0 - m + ww]
        ry, rx, _ = _phase_correlation(a, b)
        if abs(ry) > 2 * f or abs(rx) > 2 * f:
            ry, rx = 0.0, 0.0
        ry, rx, score = _refine_translation(a, b, ry, rx)
        if abs(ry) < hh / 4 and abs(rx) < ww / 4:
            lines, samples = n + ry, m + rx
    return Offset(lines=float(lines), samples=float(samples), score=float(score))


def crop_to_overlap(
    left: np.ndarray, right: np.ndarray, offset: Offset, *, margin: int = 0
) -> tuple[np.ndarray, np.ndarray, Overlap]:
    """Crop a pair to its overlap with the integer part of ``offset`` removed.

    ``left_c`` holds the left lines/samples that have a counterpart in ``right`` at the
    integer offset (n, m) = (round(offset.lines), round(offset.samples)); ``right_c`` the
    matching right lines, extended by ``margin`` lines on both ends where available (so
    that a matcher can search +-margin; then heights differ). With ``margin=0``
    ``left_c[y, x] ~= right_c[y - r, x - s]`` where ``r = offset.lines - n`` and
    ``s = offset.samples - m`` are the residual (sub-pixel) offsets; in general a crop
    disparity ``d_c`` maps back as ``D = d_c + meta.left_line0 - meta.right_line0``.
    """
    hl, wl = left.shape
    hr, wr = right.shape
    n, m = int(round(offset.lines)), int(round(offset.samples))
    y0, y1 = max(0, n), min(hl, hr + n)
    x0, x1 = max(0, m), min(wl, wr + m)
    if y1 - y0 < 8 or x1 - x0 < 8:
        raise PairError(
            f"images do not overlap at offset {offset.lines:.1f} lines, {offset.samples:.1f} samples"
        )
    ry0 = max(0, y0 - n - margin)
    ry1 = min(hr, y1 - n + margin)
    meta = Overlap(
        left_line0=y0,
        left_sample0=x0,
        right_line0=ry0,
        right_sample0=x0 - m,
        lines_n=y1 - y0,
        samples_n=x1 - x0,
        right_lines_n=ry1 - ry0,
        offset_lines=n,
        offset_samples=m,
        residual_lines=float(offset.lines - n),
        residual_samples=float(offset.samples - m),
    )
    return left[y0:y1, x0:x1], right[ry0:ry1, x0 - m : x1 - m], meta


# --------------------------------------------------------------------------------------------
# coarse matching (SGBM)
# --------------------------------------------------------------------------------------------
def _to_uint8(img: np.ndarray, valid: np.ndarray) -> np.ndarray:
    step = max(1, img.size // 200_000)
    vals = img[valid].ravel()[::step] if not valid.all() else img.ravel()[::step]
    if vals.size == 0:
        return np.zeros(img.shape, np.uint8)
    lo, hi = (float(v) for v in np.percentile(vals, [0.5, 99.5]))
    if hi <= lo:
        hi = lo + 1.0
    gain = 255.0 / (hi - lo)
    # saturating a * img + b -> uint8
    return cv2.addWeighted(img, gain, img, 0.0, -lo * gain, dtype=cv2.CV_8U)


def _fill_holes(d: np.ndarray, valid: np.ndarray) -> np.ndarray:
    """Fill invalid entries smoothly from the valid ones (normalized convolution pyramid)."""
    if valid.all():
        return d
    if not valid.any():
        return np.zeros_like(d, dtype=np.float32)
    v = valid.astype(np.float32)
    num = np.where(valid, d, 0).astype(np.float32)
    out = d.astype(np.float32, copy=True)
    # small holes: a 7x7 normalized box
    s_num = cv2.blur(num, (7, 7), borderType=cv2.BORDER_CONSTANT)
    s_den = cv2.blur(v, (7, 7), borderType=cv2.BORDER_CONSTANT)
    todo = ~valid
    ok = todo & (s_den > 1e-3)
    out[ok] = s_num[ok] / s_den[ok]
    todo &= ~ok
    if todo.any():
        # large holes: normalized averages on a pyramid, from the finest level that has data
        levels = []
        n_, v_ = num, v
        while min(n_.shape) > 2:
            size = (max(1, n_.shape[1] // 2), max(1, n_.shape[0] // 2))
            n_ = cv2.resize(n_, size, interpolation=cv2.INTER_AREA)
            v_ = cv2.resize(v_, size, interpolation=cv2.INTER_AREA)
            levels.append((n_, v_))
        fill = None
        for n_, v_ in reversed(levels):
            est = n_ / np.maximum(v_, 1e-6)
            if fill is not None:
                up = cv2.resize(fill, (n_.shape[1], n_.shape[0]), interpolation=cv2.INTER_LINEAR)
                est = np.where(v_ > 1e-3, est, up)
            elif not (v_ > 1e-3).all():
                est = np.where(v_ > 1e-3, est, float(np.median(d[valid])))
            fill = est.astype(np.float32)
        up = cv2.resize(fill, (d.shape[1], d.shape[0]), interpolation=cv2.INTER_LINEAR)
        out[todo] = up[todo]
    return out


def _block_valid(valid: np.ndarray, s: int, hs: int, ws: int) -> np.ndarray:
    """Downsampled validity: a coarse pixel is valid when all its s x s pixels are."""
    if s == 1:
        return valid[:hs, :ws].copy()
    blocks = valid[: hs * s, : ws * s].reshape(hs, s, ws, s)
    return blocks.all(axis=(1, 3))


def _coarse_sgbm(
    left: np.ndarray,
    lvalid: np.ndarray,
    right: np.ndarray,
    rvalid: np.ndarray,
    center_px: float,
    p: MatchParams,
) -> tuple[np.ndarray, np.ndarray]:
    """Coarse disparity (full resolution, holes filled) and its validity mask.

    ``left[y] ~= right[y - d]``, searched over ``center_px +- search_px``. Both images are
    block-averaged by ``coarse_scale`` first (the right one shifted by a multiple of the
    scale so that the blocks stay aligned), so only a few full-resolution passes remain.
    """
    h, w = left.shape
    hr = right.shape[0]
    s = p.coarse_scale
    hs, ws = max(1, h // s), max(1, w // s)
    cint = s * int(round(center_px / s))

    def down(img: np.ndarray) -> np.ndarray:
        n = img.shape[0] // s
        img = img[: n * s, : ws * s]
        return img.copy() if s == 1 else cv2.resize(img, (ws, n), interpolation=cv2.INTER_AREA)

    l_small = down(left)
    lv_small = np.ones((hs, ws), bool) if lvalid.all() else _block_valid(lvalid, s, hs, ws)
    # right shifted so that the search is centred on 0: rs[y] = right[y - cint]
    r_small = np.zeros((hs, ws), np.float32)
    rv_small = np.zeros((hs, ws), bool)
    y0 = max(0, cint)
    y1 = min(hs * s, hr + cint) // s * s
    if y1 > y0:
        part = right[y0 - cint : y1 - cint]
        r_small[y0 // s : y1 // s] = down(part)
        pv = rvalid[y0 - cint : y1 - cint]
        rv_small[y0 // s : y1 // s] = (
            True if rvalid.all() else _block_valid(pv, s, (y1 - y0) // s, ws)
        )
    l8 = _to_uint8(l_small, lv_small)
    r8 = _to_uint8(r_small, rv_small)
    l8[~lv_small] = 0
    r8[~rv_small] = 0
    ndisp = 16 * max(1, math.ceil(2 * math.ceil(p.search_px / s) / 16))
    mind = -ndisp // 2
    pad = ndisp + p.sgbm_block
    # transpose: lines become OpenCV's horizontal axis; left^T[x, y] ~= right^T[x, y - d]
    lt = cv2.copyMakeBorder(np.ascontiguousarray(l8.T), 0, 0, pad, pad, cv2.BORDER_REFLECT_101)
    rt = cv2.copyMakeBorder(np.ascontiguousarray(r8.T), 0, 0, pad, pad, cv2.BORDER_REFLECT_101)
    bs = p.sgbm_block
    sgbm = cv2.StereoSGBM.create(
        minDisparity=mind,
        numDisparities=ndisp,
        blockSize=bs,
        P1=8 * bs * bs,
        P2=32 * bs * bs,
        disp12MaxDiff=int(round(p.coarse_lr_px)) if p.coarse_lr_px >= 0 else -1,
        uniquenessRatio=p.sgbm_uniqueness,
        speckleWindowSize=100,
        speckleRange=2,
        mode=_SGBM_MODES[p.sgbm_mode],
    )
    raw = sgbm.compute(lt, rt)[:, pad:-pad].T
    small_valid = (raw > (mind - 1) * 16) & lv_small
    small = raw.astype(np.float32)
    small *= np.float32(s / 16.0)
    small = _fill_holes(small, small_valid)
    small += np.float32(cint)
    cv8 = small_valid.view(np.uint8)
    if s == 1:
        return small, small_valid
    # one replicated row/column so that the exact s-times upsampling covers the image
    ext_h, ext_w = (1 if hs * s < h else 0), (1 if ws * s < w else 0)
    if ext_h or ext_w:
        small = cv2.copyMakeBorder(small, 0, ext_h, 0, ext_w, cv2.BORDER_REPLICATE)
        cv8 = cv2.copyMakeBorder(cv8, 0, ext_h, 0, ext_w, cv2.BORDER_REPLICATE)
    size = ((ws + ext_w) * s, (hs + ext_h) * s)
    d = cv2.resize(small, size, interpolation=cv2.INTER_LINEAR)[:h, :w]
    cvalid = cv2.resize(cv8, size, interpolation=cv2.INTER_NEAREST)[:h, :w]
    return d, cvalid.view(bool)


# --------------------------------------------------------------------------------------------
# sub-pixel refinement
# --------------------------------------------------------------------------------------------
def _bspline(order: int, x: np.ndarray) -> np.ndarray:
    """Centred B-spline of odd ``order`` (3 or 5)."""
    out = np.zeros_like(x, dtype=np.float64)
    for k in range(order + 2):
        out += (-1) ** k * math.comb(order + 1, k) * np.maximum(x + (order + 1) / 2 - k, 0) ** order
    return out / math.factorial(order)


def _spline_tables(order: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(prefilter FIR, polynomial matrix, derivative FIR) of the B-spline of ``order``.

    Interpolation at ``n + t`` (0 <= t < 1) from coefficients ``c``:
    ``v(t) = sum_m t**m * sum_i poly[m, i] * c[n - h + i]`` with ``h = (order - 1) // 2``,
    ``i = 0..order``; the derivative at an integer ``n`` is ``sum_i deriv[i] c[n - h' + i]``.
    """
    half = (order - 1) // 2
    taps = np.arange(-half, half + 2)  # k: c[n + k]
    # sampled B-spline and its inverse (the prefilter), truncated where it is below 1e-7
    n_fft = 512
    kk = np.arange(-(order // 2), order // 2 + 1)
    samples = _bspline(order, kk.astype(np.float64))
    freq = np.fft.rfftfreq(n_fft)
    resp = sum(v * np.cos(2 * np.pi * k * freq) for k, v in zip(kk, samples, strict=True))
    h = np.fft.irfft(1.0 / resp, n=n_fft)
    h = np.concatenate([h[-n_fft // 2 :], h[: n_fft // 2]])
    centre = n_fft // 2
    reach = int(np.max(np.nonzero(np.abs(h) > 2e-6)[0]) - centre)
    fir = h[centre - reach : centre + reach + 1]
    fir = fir / fir.sum()
    # polynomial coefficients of each tap's weight beta(t - k) on t in [0, 1)
    t = np.linspace(0.0, 1.0, 64, endpoint=False)
    poly = np.zeros((order + 1, taps.size))
    for i, k in enumerate(taps):
        coeffs = np.polyfit(t, _bspline(order, t - k), order)  # highest power first
        poly[:, i] = coeffs[::-1]
    poly[np.abs(poly) < 1e-12] = 0.0
    # derivative of the interpolant at integer positions: sum_j c[n + j] beta'(-j)
    eps = 1e-6
    js = np.arange(-(order // 2), order // 2 + 1)
    deriv = (_bspline(order, -js + eps) - _bspline(order, -js - eps)) / (2 * eps)
    deriv[np.abs(deriv) < 1e-9] = 0.0
    return fir.astype(np.float32), poly, deriv


_SPLINES = {order: _spline_tables(order) for order in (3, 5)}


def _bspline_coefficients(img: np.ndarray, order: int) -> np.ndarray:
    """B-spline interpolation coefficients along y (mirror boundary, FIR prefilter)."""
    fir = _SPLINES[order][0]
    return cv2.filter2D(img, cv2.CV_32F, fir.reshape(-1, 1), borderType=cv2.BORDER_REFLECT_101)


class _Refiner:
    """Dense window Lucas-Kanade along y; see :func:`refine_disparity`."""

    def __init__(
        self,
        left: np.ndarray,
        lvalid: np.ndarray,
        right: np.ndarray,
        rvalid: np.ndarray,
        p: MatchParams,
    ) -> None:
        self.p = p
        self.L = left
        self.lvalid_u8 = lvalid.view(np.uint8)
        self.h, self.w = left.shape
        self.hr = right.shape[0]
        order = p.spline_order
        self.order = order
        self.half = (order - 1) // 2
        self.coef = _bspline_coefficients(right, order)
        _, self.poly, deriv = _SPLINES[order]
        # y derivative of the left image's B-spline interpolant (consistent with the warp of
        # the right image, so that Gauss-Newton steps neither over- nor undershoot)
        # (prefilter then derivative in one FIR: correlations compose by convolution)
        grad_fir = np.convolve(_SPLINES[order][0].astype(np.float64), deriv)
        self.G = cv2.filter2D(
            left,
            cv2.CV_32F,
            grad_fir.astype(np.float32).reshape(-1, 1),
            borderType=cv2.BORDER_REFLECT_101,
        )
        # a warped sample at row n uses rows n-half .. n+half+1: all of them must be valid
        self.rvalid_taps = cv2.erode(
            rvalid.astype(np.uint8),
            np.ones((order + 1, 1), np.uint8),
            anchor=(0, self.half),
            borderType=cv2.BORDER_CONSTANT,
            borderValue=0,
        )
        self.noise = _robust_noise(left, lvalid)
        lv = left[lvalid] if not lvalid.all() else left.ravel()
        rvv = right[rvalid] if not rvalid.all() else right.ravel()
        sl = float(np.std(lv[:: max(1, lv.size // 200_000)])) if lv.size else 1.0
        sr = float(np.std(rvv[:: max(1, rvv.size // 200_000)])) if rvv.size else 1.0
        #: global gain of right over left (std ratio); used in the first-order window term
        self.gain0 = sr / sl if sl > 0 and sr > 0 else 1.0
        r = p.window // 2
        self.r = r
        self.margin = r + 2 if p.tile_margin is None else p.tile_margin
        if p.weighting == "box":
            self.n_eff = float(p.window * p.window)
        else:
            sig = p.window / 5.0
            self.n_eff = 4.0 * math.pi * sig * sig

    def _filt(self, a: np.ndarray) -> np.ndarray:
        k = self.p.window
        if self.p.weighting == "box":
            return cv2.blur(a, (k, k), borderType=cv2.BORDER_REFLECT_101)
        return cv2.GaussianBlur(a, (k, k), k / 5.0, borderType=cv2.BORDER_REFLECT_101)

    def tile(
        self,
        y0: int,
        y1: int,
        x0: int,
        x1: int,
        d0_full: np.ndarray,
        cvalid_full: np.ndarray | None,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """Refine the tile [y0:y1, x0:x1], computed with ``self.margin`` px of context."""
        p = self.p
        m = self.margin
        ys, ye = max(0, y0 - m), min(self.h, y1 + m)
        xs, xe = max(0, x0 - m), min(self.w, x1 + m)
        hh, ww = ye - ys, xe - xs
        f = self._filt
        f32 = np.float32
        # --- left: centred DN, y gradient and the (constant) inverse normal matrix
        L = self.L[ys:ye, xs:xe]
        L = L - f32(np.mean(L))
        G = self.G[ys:ye, xs:xe]
        mL = f(L)
        mG = f(G)
        vLL = f(L * L) - mL * mL
        cLG = f(L * G) - mL * mG
        vGG = f(G * G) - mG * mG
        det = vLL * vGG - cLG * cLG
        good_det = det > 1e-6 * (vLL * vGG + 1e-12)
        det[~good_det] = 1.0
        inv_det = f32(1.0) / det
        i11 = vGG * inv_det
        i12 = cLG * inv_det
        i12 *= f32(-1.0)
        i22 = vLL * inv_det
        # --- right: B-spline polynomial planes for the rows the tile can reach
        d0 = d0_full[ys:ye, xs:xe]
        dlo = float(d0.min()) - p.max_refine_px
        dhi = float(d0.max()) + p.max_refine_px
        order, half = self.order, self.half
        r0 = max(0, int(math.floor(ys - dhi)) - half - 1)
        r1 = min(self.hr, int(math.floor(ye - 1 - dlo)) + half + 3)
        ph = r1 - r0 - order  # plane row j <-> tap row n = r0 + half + j
        if ph < 1:
            nan = np.full((y1 - y0, x1 - x0), np.nan, np.float32)
            return nan, np.zeros_like(nan), nan.copy(), np.zeros(nan.shape, bool)
        coef = self.coef[r0:r1, xs:xe]
        cr = f32(np.mean(coef))
        planes = [
            cv2.filter2D(
                coef,
                cv2.CV_32F,
                self.poly[m].astype(np.float32).reshape(-1, 1),
                anchor=(0, 0),
                borderType=cv2.BORDER_REPLICATE,
            )[:ph]
            for m in range(order + 1)
        ]
        planes[0] -= cr
        mx = np.broadcast_to(np.arange(ww, dtype=np.float32), (hh, ww)).copy()
        # disparities are handled relative to cd (a value of the tile) for float32 precision
        cd = f32(round(float(d0[hh // 2, ww // 2])))
        yrel = np.arange(ys - r0 - half, ye - r0 - half, dtype=np.float32)[:, None] - cd
        jmax = f32(ph - 1)

        def warp(dr: np.ndarray, need_inside: bool) -> tuple[np.ndarray, np.ndarray, Any]:
            q = yrel - dr
            j = np.floor(q)
            q -= j  # fractional part t
            inside = ((j >= 0) & (j <= jmax)) if need_inside else None
            np.clip(j, 0, jmax, out=j)
            v = cv2.remap(planes[order], mx, j, cv2.INTER_NEAREST)
            for m in range(order - 1, -1, -1):
                v *= q
                v += cv2.remap(planes[m], mx, j, cv2.INTER_NEAREST)
            return v, j, inside

        # --- iterations; the last one also gives gain, ZNCC and precision of the window
        d0r = d0 - cd
        dr = d0r.copy()
        g0 = f32(self.gain0)
        g_a = G * g0  # the first-order window term uses the global gain
        lo_d = d0r - f32(p.max_refine_px)
        hi_d = d0r + f32(p.max_refine_px)
        min_a = f32(0.05 * self.gain0)
        for it in range(p.iterations):
            last = it == p.iterations - 1
            qv, jq, inside = warp(dr, last)
            corr = g_a * dr
            qv += corr  # qv ~= right(y' - d[p]) over the window of p (first order)
            mq = f(qv)
            c_lq = f(L * qv)
            c_lq -= mL * mq
            c_gq = f(G * qv)
            c_gq -= mG * mq
            a_new = i11 * c_lq
            a_new += i12 * c_gq
            gam = i12 * c_lq
            gam += i22 * c_gq
            if last:
                # regression residual of qv on (left, 1, gradient); invariant to the
                # per-window constant times the gradient that separates qv from the exact warp
                v_qq = f(qv * qv)
                v_qq -= mq * mq
                res_var = v_qq - a_new * c_lq - gam * c_gq
                np.maximum(res_var, 0.0, out=res_var)
                # ZNCC of the left window with the warp at this window's own disparity:
                # remove the first-order term g0 * dr[p] * G from qv (it depends on the
                # tile's reference cd, which made the quality jump at tile seams)
                gd = dr * g0
                cov = c_lq - gd * cLG
                var_q = v_qq - 2.0 * gd * c_gq + gd * gd * vGG
                with np.errstate(invalid="ignore", divide="ignore"):
                    zncc = cov / np.sqrt(np.maximum(vLL * var_q, 1e-20))
                    sigma = np.sqrt(res_var * np.maximum(i22, 0) / self.n_eff) / np.abs(a_new)
                a_f = a_new.copy()
                rok = cv2.remap(
                    self.rvalid_taps[r0 + half : r0 + half + ph, xs:xe], mx, jq, cv2.INTER_NEAREST
                )
            np.maximum(a_new, min_a, out=a_new)
            corr = dr * g0
            gam -= corr
            gam /= a_new
            step = np.clip(gam, -p.max_step_px, p.max_step_px, out=gam)
            dr += step
            np.clip(dr, lo_d, hi_d, out=dr)
        # --- validity (on the tile's core)
        k = p.window
        win_ok = self.lvalid_u8[ys:ye, xs:xe] & rok & inside.view(np.uint8)
        win_ok = cv2.erode(
            win_ok, np.ones((k, k), np.uint8), borderType=cv2.BORDER_CONSTANT, borderValue=1
        )
        core = np.s_[y0 - ys : y1 - ys, x0 - xs : x1 - xs]
        dr, d0r, step, zncc, sigma, a_f = (x[core] for x in (dr, d0r, step, zncc, sigma, a_f))
        valid = win_ok[core].view(bool)
        valid &= good_det[core]
        valid &= vLL[core] >= f32((p.min_texture_snr * self.noise) ** 2)
        valid &= (a_f > g0 / 4.0) & (a_f < g0 * 4.0)
        valid &= np.abs(step) <= p.converge_px
        valid &= np.abs(dr - d0r) < p.max_refine_px - 1e-3
        valid &= zncc >= p.min_zncc
        valid &= sigma <= p.max_sigma_px
        if cvalid_full is not None:
            valid &= cvalid_full[y0:y1, x0:x1]
        np.clip(zncc, 0.0, 1.0, out=zncc)
        dr += cd
        return dr, zncc, sigma, valid

    def run(
        self,
        d0: np.ndarray,
        cvalid: np.ndarray | None,
        pool: ThreadPoolExecutor | None,
        out: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
        add: float = 0.0,
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Refine ``d0``; returns (disparity + add, quality, sigma), written into ``out``."""
        h, w = self.h, self.w

        def spans(n: int, size: int) -> list[tuple[int, int]]:
            res = [(a, min(n, a + size)) for a in range(0, n, size)]
            if len(res) > 1 and res[-1][1] - res[-1][0] < size // 4:
                last = res.pop()
                res[-1] = (res[-1][0], last[1])
            return res

        tiles = [
            (a, b, c, e)
            for a, b in spans(h, self.p.tile_lines)
            for c, e in spans(w, self.p.tile_samples)
        ]
        if out is None:  # np.full: pages touched sequentially before the tile writes
            out = (
                np.full((h, w), np.nan, np.float32),
                np.full((h, w), 0.0, np.float32),
                np.full((h, w), np.nan, np.float32),
            )
        d_out, q_out, s_out = out
        r = self.r
        f32 = np.float32

        def work(t: tuple[int, int, int, int]) -> None:
            a, b, c, e = t
            d, q, sg, valid = self.tile(a, b, c, e, d0, cvalid)
            # image borders (reflected windows) are invalid
            if a < r:
                valid[: r - a] = False
            if b > h - r:
                valid[h - r - a :] = False
            if c < r:
                valid[:, : r - c] = False
            if e > w - r:
                valid[:, w - r - c :] = False
            nan_or_zero = np.where(valid, f32(0.0), f32(np.nan))
            d += f32(add)
            np.add(d, nan_or_zero, out=d_out[a:b, c:e])
            np.multiply(q, valid, out=q_out[a:b, c:e])
            np.add(sg, nan_or_zero, out=s_out[a:b, c:e])

        if pool is None:
            for t in tiles:
                work(t)
        else:
            list(pool.map(work, tiles))
        return d_out, q_out, s_out


def _presmooth(a: np.ndarray, sigma: float) -> np.ndarray:
    if sigma <= 0:
        return a
    return cv2.GaussianBlur(a, (0, 0), sigma, borderType=cv2.BORDER_REFLECT_101)


def refine_disparity(
    left: np.ndarray,
    right: np.ndarray,
    initial_px: np.ndarray,
    params: MatchParams | Mapping[str, Any] | None = None,
    **overrides: Any,
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Sub-pixel refinement of an initial disparity (``left[y, x] ~= right[y - d, x]``).

    ``left`` and ``right`` are DN images of the same width (heights may differ; rows are
    indexed from 0 in both). For each pixel the model ``right(y' - d) = alpha*left(y') + beta``
    over a ``window`` x ``window`` neighbourhood (per-window gain and offset, hence
    ZNCC-like) is linearised with the left image's y gradient and solved in closed form from
    box-filtered products; the right image is warped by an exact cubic B-spline; a
    first-order term makes each window act as if shifted by its centre pixel's disparity
    (no smoothing of the field through its neighbours). Steps are clamped to
    ``max_step_px``, the result to ``initial +- max_refine_px``.

    Returns ``(disparity_px, quality, sigma_px)``: NaN / 0 / NaN where invalid (see
    :class:`MatchParams` for the tests). ``quality`` is the ZNCC of the refined window.
    """
    p = make_params(params, **overrides)
    lf, lvalid = _filled(_as_image(left, "left"))
    rf, rvalid = _filled(_as_image(right, "right"))
    if lf.shape[1] != rf.shape[1]:
        raise ImageError(f"left and right widths differ ({lf.shape[1]} vs {rf.shape[1]})")
    init = np.asarray(initial_px, dtype=np.float32)
    if init.shape != lf.shape:
        raise ImageError(f"initial disparity shape {init.shape} != left shape {lf.shape}")
    ivalid = np.isfinite(init)
    init = _fill_holes(np.where(ivalid, init, 0).astype(np.float32), ivalid)
    with _NumThreads(p.threads):
        lf_s = _presmooth(lf, p.presmooth_sigma)
        rf_s = _presmooth(rf, p.presmooth_sigma)
        ref = _Refiner(lf_s, lvalid, rf_s, rvalid, p)
    with _NumThreads(1), ThreadPoolExecutor(p.threads) as pool:
        return ref.run(init, ivalid, pool if p.threads > 1 else None)


# --------------------------------------------------------------------------------------------
# full pipeline
# --------------------------------------------------------------------------------------------
def _sample_rows(field_: np.ndarray, yq: np.ndarray) -> np.ndarray:
    """Linear interpolation of ``field_`` at rows ``yq`` (same columns); NaN outside."""
    h, w = field_.shape
    n = np.floor(yq)
    t = (yq - n).astype(np.float32)
    n = n.astype(np.int64)
    inside = (n >= 0) & (n <= h - 2)
    n = np.clip(n, 0, h - 2)
    col = np.arange(w)[None, :]
    a = field_[n, col]
    b = field_[n + 1, col]
    out = a + t * (b - a)
    out[~inside] = np.nan
    return out


def _cross_track_update(
    left: np.ndarray,
    right: np.ndarray,
    disparity: np.ndarray,
    c0: float,
    window: int,
    iterations: int = 3,
) -> float:
    """Least-squares global cross-track offset ``c`` of ``left[y, x] ~= right[y - d, x - c]``.

    ``disparity`` is a refined along-track disparity (NaN invalid) in the left geometry, the
    images are the same width (``right`` may have more lines). Per window the warped right
    image is regressed on the left one (gain, offset) and the residual on both left
    gradients (so that along-track errors of ``disparity`` in anisotropic texture do not
    leak into the cross-track estimate); the global update is the precision-weighted mean
    of the per-window cross-track terms.
    """
    h, w = left.shape
    ok0 = np.isfinite(disparity)
    if ok0.sum() < 1000:
        return c0
    d = np.where(ok0, disparity, 0).astype(np.float32)
    mx = np.broadcast_to(np.arange(w, dtype=np.float32), (h, w))
    my = np.arange(h, dtype=np.float32)[:, None] - d
    lx = np.zeros_like(left)
    lx[:, 1:-1] = (left[:, 2:] - left[:, :-2]) * np.float32(0.5)
    ly = np.zeros_like(left)
    ly[1:-1] = (left[2:] - left[:-2]) * np.float32(0.5)

    def f(a: np.ndarray) -> np.ndarray:
        return cv2.blur(a, (window, window), borderType=cv2.BORDER_REFLECT_101)

    ml = f(left)
    vl = f(left * left) - ml * ml
    lx -= f(lx)
    ly -= f(ly)
    sxx, sxy, syy = f(lx * lx), f(lx * ly), f(ly * ly)
    det = sxx * syy - sxy * sxy
    ok = ok0 & (vl > 1e-3 * float(np.median(vl[ok0]) + 1e-12)) & (det > 1e-6 * sxx * syy + 1e-12)
    ok[:window] = ok[-window:] = False
    ok[:, : window + 4] = ok[:, -window - 4 :] = False
    det[~ok] = 1.0
    c = c0
    for _ in range(iterations):
        rw = cv2.remap(right, (mx - np.float32(c)), my, cv2.INTER_CUBIC)
        mr = f(rw)
        a = (f(left * rw) - ml * mr) / np.maximum(vl, 1e-6)
        res = rw - a * left - (mr - a * ml)
        sxr, syr = f(lx * res), f(ly * res)
        u = (syy * sxr - sxy * syr) / det / np.maximum(a, 1e-3)  # cross-track term, px
        weight = det / np.maximum(syy, 1e-12) * a * a  # its inverse variance (up to noise)
        good = ok & (a > 0.05) & np.isfinite(u) & (np.abs(u) < 2.0)
        wsum = float(np.sum(weight[good]))
        if not wsum > 0:
            break
        step = float(np.sum((weight * u)[good])) / wsum
        c += float(np.clip(step, -1.0, 1.0))
        if abs(step) < 1e-3:
            break
    return c


def _match_core(
    left: np.ndarray,
    right: np.ndarray,
    center_px: float,
    p: MatchParams,
    pool: ThreadPoolExecutor,
    out: tuple[np.ndarray, np.ndarray, np.ndarray],
    add: float,
    cross_px: float,
) -> dict[str, Any]:
    """Coarse + refined disparity for ``left[y, x] ~= right[y - d, x - cross]``.

    ``cross_px`` is the initial (fractional) cross-track offset; with ``p.cross_track`` it is
    re-estimated from a refined central crop and compensated by resampling the right image
    across track. Writes ``d + add``, quality and sigma into the ``out`` arrays; returns
    info (with ``cross_track_residual_px``, the compensated offset).
    """
    lf, lvalid = _filled(left)
    rf, rvalid = _filled(right)
    use_pool = pool if p.threads > 1 else None
    with _NumThreads(p.threads):
        d0, cvalid = _coarse_sgbm(lf, lvalid, rf, rvalid, center_px, p)
    h, w = lf.shape
    if p.cross_track and abs(cross_px) >= 0.25 * p.min_cross_track_px:
        # refine a central crop with the initial offset, then fit the cross-track offset.
        # Crop frame: left_sub[y] = left[y + y0] ~= right[y - (d - y0)], so the crop's
        # disparity is d - y0 against the full-height right columns.
        ch, cw = min(768, max(64, h // 2), h), min(768, max(64, w // 2), w)
        y0, x0 = (h - ch) // 2, (w - cw) // 2
        sub = np.s_[y0 : y0 + ch, x0 : x0 + cw]
        r_sub, rv_sub = _filled(np.ascontiguousarray(right[:, x0 : x0 + cw]))
        d_init = d0[sub] - np.float32(y0)
        for _ in range(p.cross_track_rounds):
            with _NumThreads(p.threads):
                r_shift = shift_columns(r_sub, cross_px) if abs(cross_px) > 1e-3 else r_sub
                rs_f, rs_v = _filled(r_shift)
                rs_v &= rv_sub
                probe = _Refiner(lf[sub], lvalid[sub], rs_f, rs_v, p)
            with _NumThreads(1):
                d_sub, _, _ = probe.run(d_init, cvalid[sub], use_pool)
            del probe
            with _NumThreads(p.threads):
                new_px = _cross_track_update(lf[sub], r_sub, d_sub, cross_px, p.window)
            done = abs(new_px - cross_px) < 0.01
            cross_px = new_px
            if done:
                break
    if p.cross_track and abs(cross_px) >= p.min_cross_track_px:
        with _NumThreads(p.threads):
            right = shift_columns(right, cross_px)
            rf, rvalid = _filled(right)
    else:
        cross_px = 0.0
    with _NumThreads(p.threads):
        lf_s = _presmooth(lf, p.presmooth_sigma)
        rf_s = _presmooth(rf, p.presmooth_sigma)
        ref = _Refiner(lf_s, lvalid, rf_s, rvalid, p)
    with _NumThreads(1):
        d, quality, sigma = ref.run(d0, cvalid, use_pool, out=out, add=add)
    info = {
        "coarse_valid_fraction": float(np.count_nonzero(cvalid) / cvalid.size),
        "noise_dn": ref.noise,
        "gain": ref.gain0,
        "cross_track_residual_px": float(cross_px),
    }
    if p.lr_check == "refined":
        del d0, ref
        with _NumThreads(p.threads):
            e0, evalid = _coarse_sgbm(rf, rvalid, lf, lvalid, -center_px, p)
            back_ref = _Refiner(rf_s, rvalid, lf_s, lvalid, p)
        with _NumThreads(1):
            e, _, _ = back_ref.run(e0, evalid, use_pool)
        yy = np.arange(d.shape[0], dtype=np.float32)[:, None] + np.float32(add)
        rel = np.where(np.isfinite(d), yy - d, -10.0)  # right row seen by each left pixel
        back = _sample_rows(e, rel)
        bad = ~(np.abs(d - np.float32(add) + back) <= p.lr_tolerance_px)
        d[bad] = np.nan
        quality[bad] = 0.0
        sigma[bad] = np.nan
    return info


def match_pair(
    tc1: np.ndarray,
    tc2: np.ndarray,
    params: MatchParams | Mapping[str, Any] | None = None,
    **overrides: Any,
) -> MatchResult:
    """Match a TC1 (left) / TC2 (right) pair: the workflow's entry point.

    Args:
        tc1, tc2: float DN images (NaN invalid); heights and widths may differ and the
            scenes may be offset by any number of lines.
        params: :class:`MatchParams` or a mapping of its fields; ``overrides`` are further
            fields as keywords. Unknown keys raise :class:`~kaguyadem.errors.ConfigError`.

    Returns:
        :class:`MatchResult` in TC1's full geometry (NaN outside the overlap). The
        disparity is in the original line frames: ``tc1[Y, X] ~= tc2[Y - d, X - c]`` with
        ``c = info["cross_track_px"]`` (the integer + compensated fractional sample
        offset). ``info`` also holds the offset estimate and valid fractions.
    """
    t0 = time.perf_counter()
    p = make_params(params, **overrides)
    left = _as_image(tc1, "tc1")
    right = _as_image(tc2, "tc2")
    with _NumThreads(p.threads):
        if p.estimate_offset:
            off = estimate_offset(left, right)
        else:
            off = Offset(0.0, 0.0, float("nan"))
    if not p.cross_track:
        off = Offset(off.lines, 0.0, off.score)
    if abs(off.samples) > p.max_cross_track_px:
        raise PairError(
            f"estimated cross-track offset {off.samples:.1f} px exceeds max_cross_track_px="
            f"{p.max_cross_track_px:g}"
        )
    margin = p.search_px + p.window + 4
    left_c, right_c, ov = crop_to_overlap(left, right, off, margin=margin)
    base = ov.left_line0 - ov.right_line0
    center = off.lines - base
    # np.full touches the pages sequentially (cheap) before the tiles write into them
    disparity = np.full(left.shape, np.nan, np.float32)
    quality = np.full(left.shape, 0.0, np.float32)
    sigma = np.full(left.shape, np.nan, np.float32)
    sl = np.s_[
        ov.left_line0 : ov.left_line0 + ov.lines_n, ov.left_sample0 : ov.left_sample0 + ov.samples_n
    ]
    with ThreadPoolExecutor(p.threads) as pool:
        core_info = _match_core(
            left_c,
            right_c,
            center,
            p,
            pool,
            (disparity[sl], quality[sl], sigma[sl]),
            float(base),
            ov.residual_samples if p.cross_track else 0.0,
        )
    cross = float(ov.offset_samples) + core_info.pop("cross_track_residual_px")
    info: dict[str, Any] = {
        "offset_lines": off.lines,
        "offset_samples": off.samples,
        "offset_score": off.score,
        "offset_lines_int": ov.offset_lines,
        "cross_track_px": cross,
        "valid_fraction": float(np.count_nonzero(np.isfinite(disparity)) / disparity.size),
        **core_info,
        "overlap": ov.as_dict(),
        "seconds": time.perf_counter() - t0,
        "params": dataclasses.asdict(p),
    }
    return MatchResult(disparity_px=disparity, quality=quality, sigma_px=sigma, info=info)


def match(
    left: np.ndarray,
    right: np.ndarray,
    params: MatchParams | Mapping[str, Any] | None = None,
    **overrides: Any,
) -> np.ndarray:
    """Disparity (px, float32, NaN invalid) with ``left[y, x] ~= right[y - d, x]``.

    Same pipeline and parameters as :func:`match_pair` (which also returns quality and info).
    """
    return match_pair(left, right, params, **overrides).disparity_px


def match_with_quality(
    left: np.ndarray,
    right: np.ndarray,
    params: MatchParams | Mapping[str, Any] | None = None,
    **overrides: Any,
) -> tuple[np.ndarray, np.ndarray]:
    """``(disparity_px, quality)``; quality in [0, 1] is the ZNCC of the refined window
    (0 where invalid). See :func:`match_pair`."""
    res = match_pair(left, right, params, **overrides)
    return res.disparity_px, res.quality
