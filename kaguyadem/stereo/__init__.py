"""Sub-pixel stereo matching of Terrain Camera pairs along the line (y) direction.

Conventions: image axis 0 is the line (y, along-track) axis, where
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
   ``right(y - d(y, x)) = alpha * left(y) + beta``) and, by default (``affine``), a
   slope-following window: ``d`` is a plane over the window (the disparity and its two
   gradients are solved for, as in affine-adaptive or slanted-plane refinement), so that
   the error does not grow with |grad d|. Box-filtered closed-form normal equations (the
   4 x 4 window system reduced by its Schur complement), exact B-spline warping of the
   right image (quintic by default; no 1/32-px quantization as in ``cv2.remap``) with the
   matching B-spline derivative of the left image, a first-order term that makes every
   window behave as if warped by its centre pixel's disparity, step clamping
   (``max_step_px``) and a +-``max_refine_px`` cap around the coarse value. It runs in
   cache-sized tiles on ``threads`` threads.
6. Precision and validity: ``sigma_px`` is the precision predicted from the image noise
   and gradients (a signal-dependent noise model of the left image, the window residual
   for both images' noise, and the gradient energy corrected for the noise it carries:
   errors in variables), not fitted to errors. Pixels are rejected for being wrong, not
   for being dark; each rejected pixel counts under the first reason that applies
   (:data:`kaguyadem.stereo.refine.REASONS`, ``MatchResult.rejected``): missing data,
   singular window system, too little signal for ``max_signal_sigma_px`` even with no
   noise but the DN rounding (flat shadow floors, saturation, margins, fill), the coarse
   left-right check, the refinement cap, gain, convergence (``converge_px +
   converge_sigma * sigma``), ZNCC, ``max_sigma_px``, the optional refined left-right check
   (``lr_check="refined"``), ``sigma`` over ``max_sigma_ratio`` x the pair's median (too
   little signal for the product's precision: shadows of real compressed images) and
   outliers against the 5 x 5 median or isolated specks
   (:func:`kaguyadem.stereo.validity.outlier_mask`). No step divides by zero or overflows
   (the tests run it under ``np.errstate(all="raise")``).

The returned disparity is relative to the original (uncropped) frames: for a valid pixel,
``left[Y, X] ~= right[Y - disparity_px[Y, X], X - info["cross_track_px"]]``.

Resolution: a window matcher measures the disparity averaged over its window; relief
below the window is a resolution limit, not a matching error. On the rendered scenes of
:mod:`kaguyadem.scene.synth` it is 0.10-0.16 px RMS against the point truth with the default 9-px
window (0.13-0.26 px with 15 px, at 0.55-0.8x the image noise; ``benchmarks/stereo.py
--windows`` prints the trade-off). It is not a low-pass of the truth that a filter could undo:
sharpening the disparity (``d + k (d - box(d))``, k 0.5-1) changed it by -7 to +5 % on
noise-free 512^2 scenes, and iterating with the right image warped by the dense field (no
first-order centre term, so that the iterations deconvolve the window) diverged (flat mare
0.086 -> 0.11 / 0.18 / 0.38 px after 3 / 6 / 12 iterations).

Modules: :mod:`.params` (parameters, result types), :mod:`.offset` (global offset, overlap
crop), :mod:`.coarse` (SGBM), :mod:`.splines`, :mod:`.window` and :mod:`.refine` (sub-pixel
refinement, precision), :mod:`.validity` (outlier test), :mod:`.crosstrack` (cross-track offset),
:mod:`.pipeline` (:func:`match_pair`), :mod:`.provenance` (the matcher settings a fitted correction
records, checked by ``apply``), :mod:`.common` (shared image helpers and the noise model),
:mod:`.transfer` (an image moved between the TC1 and TC2 geometries by a disparity).

Layer 2. May import: the foundation modules (:mod:`kaguyadem.errors`); numpy, scipy, OpenCV.
"""

from __future__ import annotations

from .crosstrack import shift_columns
from .offset import crop_to_overlap, estimate_offset
from .params import MatchParams, MatchResult, Offset, Overlap, make_params
from .pipeline import match, match_pair, match_with_quality, match_with_sigma
from .provenance import matcher_settings, settings_differences, settings_for
from .refine import refine_disparity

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
    "match_with_sigma",
    "matcher_settings",
    "refine_disparity",
    "settings_differences",
    "settings_for",
    "shift_columns",
]
