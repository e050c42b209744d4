"""Parameters and result types of the stereo matcher (:class:`MatchParams`, :func:`make_params`,
:class:`Offset`, :class:`Overlap`, :class:`MatchResult`)."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import cv2
import numpy as np

from ..errors import ConfigError


@dataclass(frozen=True)
class MatchParams:
    """Parameters of the matcher (all keyword arguments of :func:`match_pair`).

    Attributes:
        window: side (px, odd) of the square refinement window. 9 (default) is the measured
            best total error against the truth on the synthetic catalog's scenes (dark and
            bright, mare and highland: 19-38 % below 15 px; ``benchmarks/stereo.py
            --windows``): smaller windows resolve more relief and see more image noise.
        weighting: ``"box"`` (uniform window, fast) or ``"gaussian"`` (sigma = window / 5).
        affine: slope-following refinement: each window solves for the disparity and its
            two gradients (dd/dy, dd/dx; a plane), so that sloped terrain is not biased by
            the texture's distribution in the window (False: fronto-parallel windows).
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
        converge_px, converge_sigma: a pixel is valid only if its last step was below
            ``converge_px + converge_sigma * sigma_px`` (steps at the noise level are not a
            failure).
        min_zncc: minimum ZNCC of the refined window (0.2 with the 9-px window keeps unrelated
            images below 1 % valid; no dark scene of the catalog loses a pixel to it).
        min_zncc_ratio: the ZNCC must also reach this fraction of the ZNCC that the image
            noise allows (the noise-free share of the left window variance): dark windows
            with their low ZNCC are kept, chance matches of unrelated texture are not.
        max_gain_ratio: the window's gain (noise-corrected) must lie within a factor of this
            of the global gain (right over left DN standard deviation).
        min_texture_snr: minimum window DN standard deviation over the image noise (0: no
            test; dark or faint windows are kept with their larger sigma_px).
        max_sigma_px: maximum predicted 1-sigma precision of the refined disparity.
        max_signal_sigma_px: a window is rejected (``low_signal``) when its signal could not
            give this precision even with no noise but the rounding to integer DN (1/12 DN^2
            in each image): flat shadow floors, saturated runs, constant margins and fill,
            where the window's few gradients are not enough for a match. ``sigma_px`` is
            never below this floor either. Measured on real lunar images (issue 34, known
            shift, no noise): kept pixels off by up to 0.98 px without it, <= 0.014 px with it;
            no synthetic DN 200 pixel lost.
        max_sigma_ratio: a pixel whose ``sigma_px`` exceeds this many times the pair's median
            ``sigma_px`` is rejected (``imprecise_relative``; 0: no test): too little signal
            for the precision the product reaches where its signal is typical. On compressed
            real images the shadows' residual is the blocky compression noise, not white, and
            ``sigma_px`` under-predicts their error 3-10 x; 4 takes the compressed SD of the
            known-shift test on a shadowed Apollo 15 crop at scale 1 from 0.032 to 0.016 px
            (3: 0.016, 6: 0.018; docs/results-real.md), with 0.0 % of the synthetic
            DN 200 scenes' valid pixels lost.
        outlier_px, outlier_sigma: a pixel whose disparity differs from the median of its
            valid 5 x 5 neighbours by more than ``outlier_px + outlier_sigma * sigma_px`` is
            an outlier (invalid); outlier_px <= 0 disables the test.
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
            (0 = none). It shrinks the compression residual but not the error against the
            truth (``benchmarks/stereo.py --windows 9 --presmooth 0 0.5 0.7``); ``sigma_px``
            counts the noise correlation it adds within the window.
        spline_order: B-spline order (3 or 5) of the right image's interpolation (5: about
            3x less sub-pixel bias on rough texture, ~15% slower).
        tile_lines, tile_samples: size of the refinement's processing tiles (cache-sized).
            Their seams move the disparity slightly (up to 0.013 px on a full frame).
        tile_margin: overlap of the tiles (px; None: window // 2 + 2).
        threads: worker threads (OpenCV and the tile pool).
    """

    window: int = 9
    weighting: str = "box"
    affine: bool = True
    search_px: int = 32
    coarse_scale: int = 2
    sgbm_block: int = 5
    sgbm_uniqueness: int = 5
    sgbm_mode: str = "3way"
    coarse_lr_px: float = 1.0
    iterations: int = 3
    max_step_px: float = 0.5
    max_refine_px: float = 1.0
    converge_px: float = 0.01
    converge_sigma: float = 3.0
    min_zncc: float = 0.2
    min_zncc_ratio: float = 0.5
    max_gain_ratio: float = 10.0
    min_texture_snr: float = 0.0
    max_sigma_px: float = 1.0
    max_signal_sigma_px: float = 0.2
    max_sigma_ratio: float = 4.0
    outlier_px: float = 0.5
    outlier_sigma: float = 4.0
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
        if not 0 <= self.min_zncc_ratio < 1:
            raise bad(f"min_zncc_ratio must be in [0, 1), got {self.min_zncc_ratio}")
        if self.max_sigma_ratio < 0:
            raise bad(f"max_sigma_ratio must be >= 0 (0: no test), got {self.max_sigma_ratio}")
        if not self.max_gain_ratio > 1:
            raise bad(f"max_gain_ratio must be > 1, got {self.max_gain_ratio}")
        if self.converge_sigma < 0:
            raise bad(f"converge_sigma must be >= 0, got {self.converge_sigma}")
        for name in (
            "max_step_px",
            "max_refine_px",
            "converge_px",
            "max_sigma_px",
            "max_signal_sigma_px",
        ):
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
        sigma_px: float32 predicted 1-sigma precision of the disparity (px) from the image
            noise and gradients (NaN where invalid): the window residual variance (both
            images' noise) over the window's gradient energy corrected for the noise it
            carries (see :mod:`kaguyadem.stereo.refine`). It ignores the correlation of
            the residuals (compression noise) and the relief below the window.
        rejected: pixel counts of TC1 per rejection reason (``no_overlap``: no counterpart
            in TC2 at the global offset, then :data:`kaguyadem.stereo.refine.REASONS`);
            also ``info["rejected"]``.
        info: offset_lines, offset_samples, offset_score (:func:`estimate_offset`),
            offset_lines_int (the integer line offset removed), cross_track_px (the sample
            offset applied), valid_fraction, coarse_valid_fraction, noise_dn, gain, overlap
            (:class:`Overlap` as dict), seconds, params.
    """

    disparity_px: np.ndarray
    quality: np.ndarray
    sigma_px: np.ndarray
    info: dict[str, Any] = field(default_factory=dict)
    rejected: dict[str, int] = field(default_factory=dict)
