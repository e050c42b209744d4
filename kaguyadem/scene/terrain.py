"""Synthetic lunar terrain: fractal relief plus an equilibrium crater population.

The height field is built on a regular grid (in :mod:`kaguyadem.scene.synth` the fine ground
grid, 2-4 samples per 10 m image pixel):

* **fractal relief** - a random field with a power-law spectrum (FFT synthesis, Hurst
  exponent ``hurst``) that flattens above a corner wavelength ``corner_m`` (the breakover
  of lunar deviograms), scaled so that the RMS height difference at a baseline (in the
  scenes the 25 m LOLA baseline) is ``relief_m``;
* **craters** - diameters drawn from the equilibrium size-frequency distribution of small
  lunar craters (Trask 1966: cumulative ``N(>D) = 10**-1.1 * D**-2`` per m^2, ``D`` in m),
  down to below the image pixel, with the fresh-crater profile of Fassett & Thomson (2014,
  eq. 4: flat floor, polynomial inner wall, rim at ``~0.037 D``) whose floor is set by the
  size-dependent fresh depth/diameter of Stopar et al. (2017), an outer flank decaying as
  ``(r/R)**-3`` and a spread of degradation states (shallower and smoothed). Craters are
  stamped in batches on local windows (vectorised gather + ``np.add.at``), so hundreds of
  thousands are cheap.

Pixel-scale roughness targets (the scene types' defaults in :mod:`kaguyadem.scene.synth` are set
to them; a test checks the synthetic slopes at the stated baseline):

* baseline: 25 m, the shortest LOLA slope baseline (neighbouring spots of the five-spot
  pattern; Smith et al. 2010, GRL 37, L18204; Rosenburg et al. 2011, JGR 116, E02001);
* median absolute slope at 25 m: maria ~3 deg (band 2-4.5), highlands ~8 deg (band
  5.5-11): the contrast of the maria and highlands in the global median-slope maps and
  histograms of Rosenburg et al. (2011), consistent with the hectometre-scale roughness
  contrast of Kreslavsky et al. (2013, Icarus 226, 52). These are typical values read from
  those maps, not a tabulated figure: the bands are wide on purpose;
* Hurst exponent below the breakover: ~0.95 in the highlands, lower (~0.8) in the maria
  (Rosenburg et al. 2011).

:func:`slopes_deg`, :func:`median_abs_slope_deg` and :func:`rms_slope_deg` measure a grid
the way LOLA profiles are reduced (differences of two points one baseline apart).

Rows are axis 0 (image lines, along track), columns axis 1 (samples).
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import numpy as np
import scipy.fft
from scipy.special import i0e

#: Shortest LOLA slope baseline (m), see the module docstring.
LOLA_BASELINE_M: float = 25.0
#: Median absolute slope (deg) at :data:`LOLA_BASELINE_M`, typical of each terrain type
#: (Rosenburg et al. 2011; see the module docstring).
LOLA_MEDIAN_SLOPE_DEG: dict[str, float] = {"mare": 3.0, "highland": 8.0}
#: Band around the typical value that the synthetic slopes must fall in (the spread of the
#: regional medians within each terrain type in those maps, approximate).
LOLA_MEDIAN_SLOPE_RANGE_DEG: dict[str, tuple[float, float]] = {
    "mare": (2.0, 4.5),
    "highland": (5.5, 11.0),
}
#: Hurst exponent at baselines below the breakover (Rosenburg et al. 2011: ~0.95 in the
#: highlands, lower, ~0.8, in the maria).
LOLA_HURST: dict[str, float] = {"mare": 0.8, "highland": 0.95}

#: Trask (1966) equilibrium: cumulative N(>D) = EQUILIBRIUM_COEFF * D**EQUILIBRIUM_SLOPE per m^2.
EQUILIBRIUM_COEFF: float = 10.0**-1.1
EQUILIBRIUM_SLOPE: float = -2.0

#: Fassett & Thomson (2014) fresh-crater shape (heights / D, radius r / R).
FT_FLOOR_HD: float = -0.181
FT_INNER_POLY: tuple[float, ...] = (-0.228809953, 0.227533882, 0.083116795, -0.039499407)
FT_RIM_HD: float = 0.036822095
FT_RIM_INNER: float = 0.98
FT_RIM_OUTER: float = 1.02

#: Stopar et al. (2017) fresh-crater depth/diameter by size class; anchors at the geometric
#: centres of their classes (10-40, 40-100, 100-200, 200-400 m) and at 400 m (>= 400 m: 0.21).
STOPAR_DIAMETER_M: tuple[float, ...] = (20.0, 63.2, 141.4, 282.8, 400.0)
STOPAR_DEPTH_DIAMETER: tuple[float, ...] = (0.11, 0.13, 0.15, 0.17, 0.21)

# Lookup-table resolution for the (blurred) radial profiles.
_RHO_MAX = 4.0
_RHO_STEP = 0.01
_RHO2_STEP = 0.001
_BLUR_STEP = 0.02
_BLUR_MAX = 0.6
_DD_LEVELS = np.round(np.arange(0.10, 0.2201, 0.01), 3)
_FLANK_TAPER = (1.7, 2.5)  # the (r/R)^-3 flank is tapered smoothly to 0 between these radii
_AA_SIGMA_PX = 0.45  # anti-aliasing blur (px) folded into every stamped profile


# --- crater statistics -----------------------------------------------------------------
def equilibrium_cumulative_density(diameter_m: np.ndarray | float) -> np.ndarray:
    """Cumulative equilibrium crater density ``N(>D)`` per m^2 (Trask), ``D`` in metres."""
    d = np.asarray(diameter_m, dtype=float)
    return EQUILIBRIUM_COEFF * d**EQUILIBRIUM_SLOPE


def sample_crater_diameters(
    rng: np.random.Generator,
    area_m2: float,
    d_min_m: float,
    d_max_m: float,
    density_factor: float = 1.0,
) -> np.ndarray:
    """Draw crater diameters (m) for an area from the equilibrium SFD truncated to a range.

    The count is Poisson with mean ``density_factor * (N(>d_min) - N(>d_max)) * area``; the
    diameters follow the truncated power law ``N(>D) ~ D**-2`` (inverse-CDF sampling).
    """
    if not 0 < d_min_m < d_max_m:
        raise ValueError(f"need 0 < d_min_m < d_max_m, got {d_min_m}, {d_max_m}")
    lo, hi = equilibrium_cumulative_density([d_min_m, d_max_m])
    count = rng.poisson(max(density_factor, 0.0) * (lo - hi) * area_m2)
    u = rng.random(count)
    inv_lo, inv_hi = d_min_m**EQUILIBRIUM_SLOPE, d_max_m**EQUILIBRIUM_SLOPE
    return (inv_lo - u * (inv_lo - inv_hi)) ** (1.0 / EQUILIBRIUM_SLOPE)


def fresh_depth_diameter(diameter_m: np.ndarray | float) -> np.ndarray:
    """Fresh-crater depth/diameter (rim crest to floor) vs size, Stopar et al. (2017).

    Interpolated linearly in ``log D`` between the class anchors: ~0.11 for 10-40 m craters
    rising to 0.21 at and above 400 m (constant outside the anchors).
    """
    d = np.asarray(diameter_m, dtype=float)
    return np.interp(np.log(d), np.log(STOPAR_DIAMETER_M), STOPAR_DEPTH_DIAMETER)


def fresh_crater_profile(rho: np.ndarray, depth_diameter: float = 0.21) -> np.ndarray:
    """Fresh-crater height / diameter at radius ``rho = r / R`` (Fassett & Thomson 2014).

    Flat floor and polynomial inner wall (F&T eq. 4), a flat rim crest of height
    ``FT_RIM_HD`` (0.0368 D) between 0.98 R and 1.02 R, and an outer flank
    ``FT_RIM_HD * (rho / 1.02)**-3`` tapered smoothly to zero between 1.7 R and 2.5 R. The floor
    sits ``depth_diameter * D`` below the rim crest (the F&T floor at -0.181 D corresponds
    to d/D = 0.218), so shallower small craters get wider flat floors.
    """
    rho = np.abs(np.asarray(rho, dtype=float))
    inner = np.polynomial.polynomial.polyval(rho, FT_INNER_POLY)
    inner = np.where(rho <= 0.2, FT_FLOOR_HD, inner)
    flank = FT_RIM_HD * (np.maximum(rho, FT_RIM_OUTER) / FT_RIM_OUTER) ** -3
    t = np.clip((rho - _FLANK_TAPER[0]) / (_FLANK_TAPER[1] - _FLANK_TAPER[0]), 0.0, 1.0)
    flank = flank * (1.0 - t * t * (3.0 - 2.0 * t))
    out = np.where(rho <= FT_RIM_INNER, inner, np.where(rho <= FT_RIM_OUTER, FT_RIM_HD, flank))
    floor = FT_RIM_HD - depth_diameter
    return np.maximum(out, floor)


@functools.lru_cache(maxsize=2)
def _profile_table() -> tuple[np.ndarray, np.ndarray]:
    """Radial profiles blurred by a 2-D Gaussian, sampled in ``rho**2``.

    Returns ``(table, blurs)`` with ``table[dd_level, blur_level, i]`` the profile (h / D) at
    ``rho**2 = i * _RHO2_STEP`` (last entry 0: no effect beyond ``_RHO_MAX``). The 2-D
    convolution of a radial function with an isotropic Gaussian of width ``s`` is
    ``g(r) = int f(r') r'/s^2 exp(-(r-r')^2 / 2s^2) i0e(r r' / s^2) dr'``.
    """
    rho_out = np.arange(0.0, _RHO_MAX + _RHO_STEP / 2, _RHO_STEP)
    step_in = 0.004
    rho_in = np.arange(step_in / 2, _RHO_MAX + 0.6, step_in)
    blurs = np.arange(0.0, _BLUR_MAX + _BLUR_STEP / 2, _BLUR_STEP)
    fresh_in = np.stack([fresh_crater_profile(rho_in, dd) for dd in _DD_LEVELS])  # (ndd, nin)
    rho2 = np.arange(0.0, _RHO_MAX**2 + _RHO2_STEP / 2, _RHO2_STEP)
    table = np.empty((len(_DD_LEVELS), len(blurs), rho2.size), dtype=np.float32)
    for i, dd in enumerate(_DD_LEVELS):
        table[i, 0, :] = fresh_crater_profile(np.sqrt(rho2), dd)
    r, rp = rho_out[:, None], rho_in[None, :]
    for k, s in enumerate(blurs[1:], start=1):
        kern = rp / s**2 * np.exp(-((r - rp) ** 2) / (2 * s * s)) * i0e(r * rp / s**2)
        kern /= kern.sum(axis=1, keepdims=True)
        blurred = fresh_in @ kern.T  # (ndd, n_out) on the rho grid
        for i in range(len(_DD_LEVELS)):
            table[i, k, :] = np.interp(np.sqrt(rho2), rho_out, blurred[i])
    table[:, :, -1] = 0.0
    return table, blurs


@dataclass
class CraterPopulation:
    """Craters on a grid: centres (px, may lie outside the grid), diameters and states.

    ``age_rank`` orders the craters oldest (0) to youngest; ``amplitude`` (0..1) scales
    depth and rim (degradation), ``blur`` is the degradation smoothing in units of R.
    """

    row_px: np.ndarray
    col_px: np.ndarray
    diameter_m: np.ndarray
    depth_diameter: np.ndarray
    amplitude: np.ndarray
    blur: np.ndarray
    age_rank: np.ndarray

    def __len__(self) -> int:
        return int(self.diameter_m.size)


def crater_population(
    rng: np.random.Generator,
    shape: tuple[int, int],
    gsd_m: float,
    d_min_px: float = 2.5,
    d_max_px: float | None = None,
    density_factor: float = 1.0,
    fresh_fraction: float = 0.1,
) -> CraterPopulation:
    """Sample an equilibrium crater population for a ``shape`` grid at ``gsd_m``.

    Diameters span ``d_min_px .. d_max_px`` (default: a third of the smaller grid side).
    Centres are uniform over the grid extended by each crater's reach, per octave of
    size, so there is no edge deficit. The degradation state ``s`` is drawn with about
    ``fresh_fraction`` of the craters nearly fresh (``s < 0.1``); older craters (larger
    ``s``) are shallower (``amplitude = 1 - 0.75 s``) and smoother (``blur = 0.35 s``).
    """
    ny, nx = shape
    if d_max_px is None:
        d_max_px = min(ny, nx) / 3.0
    d_max_px = max(float(d_max_px), d_min_px * 1.01)
    edges = np.geomspace(d_min_px, d_max_px, max(2, int(np.ceil(np.log2(d_max_px / d_min_px))) + 1))
    rows, cols, diams = [], [], []
    for lo, hi in zip(edges[:-1], edges[1:], strict=True):
        pad = 1.5 * hi
        area = (ny + 2 * pad) * (nx + 2 * pad) * gsd_m * gsd_m
        d = sample_crater_diameters(rng, area, lo * gsd_m, hi * gsd_m, density_factor)
        rows.append(rng.uniform(-pad, ny - 1 + pad, d.size))
        cols.append(rng.uniform(-pad, nx - 1 + pad, d.size))
        diams.append(d)
    diameter_m = np.concatenate(diams)
    # degradation state s = u**q (u uniform): P(s < 0.1) = 0.1**(1/q) = fresh_fraction
    q = math.log(0.1) / math.log(min(max(fresh_fraction, 1e-3), 0.999))
    state = rng.random(diameter_m.size) ** q
    age_rank = np.argsort(np.argsort(-state, kind="stable"), kind="stable")
    return CraterPopulation(
        row_px=np.concatenate(rows),
        col_px=np.concatenate(cols),
        diameter_m=diameter_m,
        depth_diameter=fresh_depth_diameter(diameter_m),
        amplitude=1.0 - 0.75 * state,
        blur=0.35 * state,
        age_rank=age_rank,
    )


def stamp_craters(
    height_m: np.ndarray,
    craters: CraterPopulation,
    gsd_m: float,
    max_batch_elements: int = 1_000_000,
) -> None:
    """Add the craters' relief to ``height_m`` (float32, modified in place).

    Craters are superposed additively, oldest first; each is evaluated on a square window of
    half-width ~2.5-3.5 R around its centre from a precomputed table of blurred profiles
    (degradation blur combined with a 0.45 px anti-aliasing blur). Craters of similar window
    size are evaluated together as one array, so the cost is a few vectorised passes over
    the total window area.
    """
    if len(craters) == 0:
        return
    table, blurs = _profile_table()
    n_dd, n_blur, n_rho2 = table.shape
    flat_table = table.reshape(-1)
    ny, nx = height_m.shape
    if ny * nx >= 2**31:
        raise ValueError("grid too large for 32-bit indices")
    flat_height = height_m.reshape(-1)

    order = np.argsort(craters.age_rank, kind="stable")  # oldest first
    radius_px = craters.diameter_m[order] / (2.0 * gsd_m)
    blur = np.sqrt(craters.blur[order] ** 2 + (_AA_SIGMA_PX / radius_px) ** 2)
    blur_idx = np.clip(np.rint(blur / _BLUR_STEP), 0, n_blur - 1).astype(np.int64)
    dd_idx = np.clip(
        np.rint((craters.depth_diameter[order] - _DD_LEVELS[0]) / 0.01), 0, n_dd - 1
    ).astype(np.int64)
    reach = np.minimum(_FLANK_TAPER[1] + 2.0 * blurs[blur_idx], _RHO_MAX)
    half = np.ceil(reach * radius_px).astype(np.int64) + 1
    # window size classes (geometric, x1.15) keep the wasted area of a batch small
    cls = np.ceil(np.log(half) / np.log(1.15) - 1e-9).astype(np.int64)
    half_cls = np.ceil(1.15**cls - 1e-9).astype(np.int64)
    amp_m = (craters.diameter_m[order] * craters.amplitude[order]).astype(np.float32)
    cy, cx = craters.row_px[order], craters.col_px[order]
    base = ((dd_idx * n_blur + blur_idx) * n_rho2).astype(np.int32)
    inv_step = 1.0 / _RHO2_STEP

    for hw in np.unique(half_cls):
        members = np.flatnonzero(half_cls == hw)
        w = 2 * int(hw) + 1
        per_batch = max(1, max_batch_elements // (w * w))
        offs = np.arange(-hw, hw + 1)
        for start in range(0, members.size, per_batch):
            m = members[start : start + per_batch]
            rr = np.floor(cy[m]).astype(np.int64)[:, None] + offs[None, :]  # (n, w)
            cc = np.floor(cx[m]).astype(np.int64)[:, None] + offs[None, :]
            scale = np.sqrt(inv_step) / radius_px[m][:, None]
            dy2 = (((rr - cy[m][:, None]) * scale) ** 2).astype(np.float32)
            dx2 = (((cc - cx[m][:, None]) * scale) ** 2).astype(np.float32)
            q = dy2[:, :, None] + dx2[:, None, :]  # rho**2 / step, (n, w, w)
            np.minimum(q, np.float32(n_rho2 - 1), out=q)
            idx = q.astype(np.int32)
            idx += base[m][:, None, None]
            val = flat_table[idx]
            val *= amp_m[m][:, None, None]
            in_r = (rr >= 0) & (rr < ny)
            in_c = (cc >= 0) & (cc < nx)
            flat_idx = (rr * nx).astype(np.int32)[:, :, None] + cc.astype(np.int32)[:, None, :]
            if in_r.all() and in_c.all():
                np.add.at(flat_height, flat_idx.reshape(-1), val.reshape(-1))
            else:
                inside = in_r[:, :, None] & in_c[:, None, :]
                np.add.at(flat_height, flat_idx[inside], val[inside])


# --- fractal relief --------------------------------------------------------------------
def fractal_surface(
    rng: np.random.Generator,
    shape: tuple[int, int],
    hurst: float = 0.85,
    corner_px: float | None = None,
) -> np.ndarray:
    """Zero-mean random surface with a power-law spectrum ``P(k) ~ k**-(2 hurst + 2)``.

    With ``corner_px`` the spectrum is ``(k**2 + k_c**2)**-(hurst + 1)`` (``k_c = 1 /
    corner_px``): self-affine (``sigma(L) ~ L**hurst``) below the corner wavelength and
    flattening above it, the breakover of lunar deviograms. FFT synthesis on a fast FFT size
    (periodic), cropped to ``shape``; float32, normalised to unit RMS difference between
    neighbouring rows.
    """
    ny, nx = shape
    fy, fx = scipy.fft.next_fast_len(ny + 8, real=True), scipy.fft.next_fast_len(nx + 8, real=True)
    noise = rng.standard_normal((fy, fx), dtype=np.float32)
    spec = scipy.fft.rfft2(noise, workers=1)
    ky = scipy.fft.fftfreq(fy).astype(np.float32)[:, None]
    kx = scipy.fft.rfftfreq(fx).astype(np.float32)[None, :]
    k2 = ky * ky + kx * kx
    if corner_px:
        k2 += np.float32(1.0 / float(corner_px) ** 2)
    k2[0, 0] = np.inf
    spec *= k2 ** np.float32(-(hurst + 1.0) / 2.0)
    surf = scipy.fft.irfft2(spec, s=(fy, fx), workers=1)[:ny, :nx].astype(np.float32)
    surf -= surf.mean()
    step = float(np.sqrt(np.mean(np.diff(surf, axis=0) ** 2)))
    return surf / np.float32(step if step > 0 else 1.0)


def rms_height_difference(height_m: np.ndarray, lag_px: int) -> float:
    """RMS height difference (m) between points ``lag_px`` apart along rows and columns."""
    lag = int(max(1, lag_px))
    parts = []
    if height_m.shape[0] > lag:
        parts.append(np.mean((height_m[lag:] - height_m[:-lag]) ** 2, dtype=np.float64))
    if height_m.shape[1] > lag:
        parts.append(np.mean((height_m[:, lag:] - height_m[:, :-lag]) ** 2, dtype=np.float64))
    return float(np.sqrt(np.mean(parts))) if parts else 0.0


def fractal_relief(
    rng: np.random.Generator,
    shape: tuple[int, int],
    gsd_m: float,
    relief_m: float,
    hurst: float = 0.85,
    baseline_m: float = 1000.0,
    corner_m: float | None = None,
) -> np.ndarray:
    """Fractal height field (m) with RMS height difference ``relief_m`` at ``baseline_m``.

    On grids shorter than four baselines the scale is set at a quarter of the grid and
    extrapolated with the fractal scaling ``sigma(L) ~ L**hurst``; ``corner_m``: the
    corner wavelength of :func:`fractal_surface` (None: pure power law).
    """
    corner_px = None if corner_m is None else float(corner_m) / gsd_m
    surf = fractal_surface(rng, shape, hurst, corner_px)
    lag = baseline_m / gsd_m
    fit_lag = int(min(round(lag), max(1, min(shape) // 4)))
    fit_lag = max(fit_lag, 1)
    target = relief_m * (fit_lag / lag) ** hurst
    measured = rms_height_difference(surf, fit_lag)
    return surf * np.float32(target / measured if measured > 0 else 0.0)


def slopes_deg(height_m: np.ndarray, spacing_m: float, baseline_m: float) -> np.ndarray:
    """Absolute point-to-point slopes (deg) at ``baseline_m`` along rows and columns.

    The lag is ``round(baseline_m / spacing_m)`` samples (at least 1), as LOLA profile
    slopes are differences of two shots a baseline apart. Returns the flattened slopes of
    both directions (float64).
    """
    lag = max(1, int(round(baseline_m / spacing_m)))
    h = np.asarray(height_m, dtype=np.float64)
    base = lag * spacing_m
    parts = [np.abs(h[lag:] - h[:-lag]).ravel(), np.abs(h[:, lag:] - h[:, :-lag]).ravel()]
    return np.degrees(np.arctan(np.concatenate(parts) / base))


def median_abs_slope_deg(height_m: np.ndarray, spacing_m: float, baseline_m: float) -> float:
    """Median absolute slope (deg) at ``baseline_m`` (:func:`slopes_deg`), as LOLA maps it."""
    return float(np.median(slopes_deg(height_m, spacing_m, baseline_m)))


def rms_slope_deg(height_m: np.ndarray, spacing_m: float, baseline_m: float) -> float:
    """RMS slope (deg): ``atan(sigma(L) / L)`` at the baseline ``L`` (:func:`slopes_deg`)."""
    lag = max(1, int(round(baseline_m / spacing_m)))
    sigma = rms_height_difference(np.asarray(height_m, dtype=np.float64), lag)
    return float(np.degrees(np.arctan(sigma / (lag * spacing_m))))


def smooth_random_field(
    rng: np.random.Generator, shape: tuple[int, int], scale_px: float
) -> np.ndarray:
    """Zero-mean, unit-std, smooth random field with correlation length ~``scale_px`` (float32).

    Generated on a coarse grid and upsampled with bicubic interpolation.
    """
    import cv2

    ny, nx = shape
    step = max(1.0, scale_px / 4.0)
    cy, cx = int(np.ceil(ny / step)) + 4, int(np.ceil(nx / step)) + 4
    coarse = rng.standard_normal((cy, cx)).astype(np.float32)
    coarse = cv2.GaussianBlur(coarse, (0, 0), sigmaX=2.0, borderType=cv2.BORDER_REFLECT)
    fine = cv2.resize(coarse, (int(cx * step), int(cy * step)), interpolation=cv2.INTER_CUBIC)
    fine = fine[:ny, :nx]
    fine -= fine.mean()
    std = float(fine.std())
    return fine / np.float32(std if std > 0 else 1.0)
