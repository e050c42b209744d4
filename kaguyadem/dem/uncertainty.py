"""Height uncertainty of a DEM: a 1-sigma raster (m) calibrated against a known truth.

The disparity of a DEM pixel has three sources of error, added in variance:

    sigma_d^2 = (s * sigma_px)^2 + f^2 + (c * (q / Q_REF_DN)^alpha * (dn / DN_REF)^beta)^2

- ``sigma_px``: the matcher's predicted 1-sigma precision (``sigma.tif``; from the image
  noise and gradients), scaled by ``s`` (the matcher's own estimate is known to be too
  small: docs/notes-stereo.md);
- ``f``: a floor (px): what the matcher cannot see in one window (sub-pixel bias, the
  interpolation of the terrain);
- the compression residual predicted for the table and the local DN: ``q`` is the table's
  quantisation strength (:func:`table_step_dn`, the RMS step of its 4 x 4 lowest
  frequencies, DN), ``dn`` the local-mean DN of TC1 (:func:`kaguyadem.dem.metrics.local_mean_dn`,
  the DN bands' box); ``c`` (px), ``alpha`` and ``beta`` are fitted. The uncompressed kind
  has no such term.

and the height uncertainty is ``sigma_h = |height_m_per_px| * sigma_d`` (m).

The parameters are fitted per DEM kind (:data:`KINDS`: ``uncompressed``, ``compressed``
for the raw compressed match, ``dequant`` for the dequant-corrected one) on training pairs
whose truth is known (:func:`fit_kind`), by making the fraction of pixels with
``|h - truth| <= sigma_h`` 68.27 % and with ``<= 2 sigma_h`` 95.45 % in every (table, DN band)
group at once: a calibration, not a likelihood fit, because the errors are not Gaussian
(mismatches make heavy tails) and what a mapper reads off the raster is its coverage.
:func:`coverage_by_band` measures that coverage on other pairs.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict, dataclass
from typing import Any

import numpy as np

from ..constants import DN_BANDS
from ..errors import KaguyaDemError

#: The DEM kinds that get their own calibration.
KINDS: tuple[str, ...] = ("uncompressed", "compressed", "dequant")
#: Reference quantisation step (DN) and DN of the compression term's power laws.
Q_REF_DN = 10.0
DN_REF = 200.0
#: The Gaussian coverage of 1 and 2 sigma.
COVERAGE_1 = math.erf(1 / math.sqrt(2))
COVERAGE_2 = math.erf(2 / math.sqrt(2))
#: DN band names of :data:`kaguyadem.constants.DN_BANDS`, in order.
BAND_NAMES: tuple[str, ...] = ("<155", "155-388", "388-776", ">=776")


@dataclass(frozen=True)
class KindParams:
    """The fitted parameters of one DEM kind (see the module docstring)."""

    scale: float  # s: multiplier of the matcher's sigma_px
    floor_px: float  # f
    compression_px: float  # c (0: no compression term)
    q_exponent: float  # alpha
    dn_exponent: float  # beta

    def sigma_disparity_px(
        self, sigma_px: np.ndarray, dn: np.ndarray, table_step: float | None
    ) -> np.ndarray:
        """``sigma_d`` (px, float32; NaN where ``sigma_px`` or ``dn`` is)."""
        s = np.asarray(sigma_px, dtype=np.float64)
        var = (self.scale * s) ** 2 + self.floor_px**2
        if self.compression_px > 0:
            if table_step is None or not (np.isfinite(table_step) and table_step > 0):
                raise KaguyaDemError("a compressed DEM's uncertainty needs the table's step")
            d = np.maximum(np.asarray(dn, dtype=np.float64), 1.0)
            comp = (
                self.compression_px
                * (float(table_step) / Q_REF_DN) ** self.q_exponent
                * (d / DN_REF) ** self.dn_exponent
            )
            var = var + comp**2
        else:
            var = var + 0.0 * np.asarray(dn, dtype=np.float64)
        return np.sqrt(var).astype(np.float32)


@dataclass(frozen=True)
class UncertaintyModel:
    """The calibration of every kind, and what it was fitted on."""

    kinds: Mapping[str, KindParams]
    fitted_on: Mapping[str, Any]

    def params(self, kind: str) -> KindParams:
        """The parameters of ``kind`` (:class:`KaguyaDemError` for a kind not fitted)."""
        if kind not in self.kinds:
            raise KaguyaDemError(
                f"no uncertainty calibration for {kind!r} (fitted: {', '.join(self.kinds)})"
            )
        return self.kinds[kind]

    def to_dict(self) -> dict[str, Any]:
        """A JSON-ready dict (:meth:`from_dict` reads it back)."""
        return {
            "model": "sigma_d^2 = (s sigma_px)^2 + f^2 + (c (q/q_ref)^alpha (dn/dn_ref)^beta)^2",
            "q_ref_dn": Q_REF_DN,
            "dn_ref": DN_REF,
            "kinds": {k: asdict(v) for k, v in self.kinds.items()},
            "fitted_on": dict(self.fitted_on),
        }

    @classmethod
    def from_dict(cls, data: Mapping[str, Any]) -> UncertaintyModel:
        """The model of a :meth:`to_dict` dict."""
        try:
            kinds = {k: KindParams(**v) for k, v in data["kinds"].items()}
        except (KeyError, TypeError) as exc:
            raise KaguyaDemError(f"not an uncertainty model ({exc})") from exc
        if (
            float(data.get("q_ref_dn", Q_REF_DN)) != Q_REF_DN
            or float(data.get("dn_ref", DN_REF)) != DN_REF
        ):
            raise KaguyaDemError("uncertainty model made with other reference constants")
        return cls(kinds, data.get("fitted_on", {}))


def table_step_dn(table_q: np.ndarray) -> float:
    """The quantisation strength of an 8 x 8 table (DN): the RMS step of its 4 x 4 lowest
    frequencies, those that carry the texture a matching window sees."""
    q = np.asarray(table_q, dtype=np.float64)
    if q.shape != (8, 8) or not np.all(np.isfinite(q)) or np.any(q <= 0):
        raise KaguyaDemError(f"a quantisation table is 8 x 8 positive steps, got {q.shape}")
    return float(np.sqrt(np.mean(q[:4, :4] ** 2)))


def height_sigma_m(
    params: KindParams,
    sigma_px: np.ndarray,
    dn: np.ndarray,
    height_m_per_px: float,
    table_step: float | None = None,
    valid: np.ndarray | None = None,
) -> np.ndarray:
    """The 1-sigma height uncertainty (m, float32): ``|height_m_per_px| * sigma_d``; NaN
    outside ``valid`` (e.g. the DEM's finite cells)."""
    scale = abs(float(height_m_per_px))
    if not (np.isfinite(scale) and scale > 0):
        raise KaguyaDemError(f"height_m_per_px must be finite and non-zero: {height_m_per_px!r}")
    sigma_px = np.asarray(sigma_px)
    if np.shape(dn) != sigma_px.shape:
        raise KaguyaDemError(f"dn {np.shape(dn)} does not match sigma_px {sigma_px.shape}")
    out = scale * params.sigma_disparity_px(sigma_px, dn, table_step)
    if valid is not None:
        out = np.where(valid, out, np.nan)
    return out.astype(np.float32)


def band_index(local_dn: np.ndarray) -> np.ndarray:
    """Index into :data:`BAND_NAMES` of each pixel's local-mean DN (-1 where NaN)."""
    d = np.asarray(local_dn, dtype=np.float64)
    out = np.full(d.shape, -1, dtype=np.int64)
    ok = np.isfinite(d)
    out[ok] = np.searchsorted(np.asarray(DN_BANDS), d[ok], side="right")
    return out


@dataclass(frozen=True)
class Sample:
    """Training pixels of one (kind, table) group: what the model sees and the error."""

    error_m: np.ndarray  # h - truth
    sigma_px: np.ndarray
    local_dn: np.ndarray
    height_m_per_px: float
    table_step: float | None
    #: the uncompressed DEM's h - truth on the same pixels (compressed kinds): what the
    #: compression adds is measured against it
    baseline_error_m: np.ndarray | None = None


def _groups(samples: Sequence[Sample], min_pixels: int) -> list[tuple[int, np.ndarray]]:
    """(sample index, pixel indices) of every (sample, DN band) with enough pixels."""
    out = []
    for i, s in enumerate(samples):
        bands = band_index(s.local_dn)
        for b in range(len(BAND_NAMES)):
            idx = np.flatnonzero(bands == b)
            if idx.size >= min_pixels:
                out.append((i, idx))
    return out


def _robust_var(values: np.ndarray) -> float:
    from .metrics import nmad

    return float(nmad(values)) ** 2


def compression_excess(samples: Sequence[Sample], min_pixels: int = 200) -> list[tuple]:
    """Per (sample, DN band) with a baseline: the robust variance (px^2, NMAD^2) that the
    compression adds to the uncompressed DEM's error on the same pixels, the table's step,
    the band's median local DN and its pixel count."""
    out = []
    for s in samples:
        if s.baseline_error_m is None or s.table_step is None:
            continue
        ok = np.isfinite(s.error_m) & np.isfinite(s.baseline_error_m) & np.isfinite(s.local_dn)
        bands = band_index(np.where(ok, s.local_dn, np.nan))
        scale = abs(s.height_m_per_px)
        for b in range(len(BAND_NAMES)):
            sel = bands == b
            n = int(sel.sum())
            if n < min_pixels:
                continue
            excess = _robust_var(s.error_m[sel] / scale) - _robust_var(
                s.baseline_error_m[sel] / scale
            )
            out.append((excess, float(s.table_step), float(np.median(s.local_dn[sel])), n))
    return out


def fit_compression_term(excess: Sequence[tuple]) -> tuple[float, float, float]:
    """``(c, alpha, beta)`` of ``c^2 (q / Q_REF_DN)^(2 alpha) (dn / DN_REF)^(2 beta)`` fitted
    to :func:`compression_excess` groups by least squares in variance (a group whose excess
    is negative, the compressed DEM no worse, pulls the term down), weighted by
    ``sqrt(pixels)``. No group, or none with a positive excess: ``(0, 0, 0)``."""
    from scipy.optimize import least_squares

    if not excess or max(e[0] for e in excess) <= 0:
        return 0.0, 0.0, 0.0
    ex, q, dn, n = (np.asarray(v, np.float64) for v in zip(*excess, strict=True))
    lq, ld, w = np.log(q / Q_REF_DN), np.log(dn / DN_REF), np.sqrt(n / n.mean())
    scale = float(np.max(np.abs(ex)))

    def resid(theta: np.ndarray) -> np.ndarray:
        model = np.exp(2 * theta[0] + 2 * theta[1] * lq + 2 * theta[2] * ld)
        return w * (model - ex) / scale

    start = np.array([0.5 * math.log(max(float(np.median(ex[ex > 0])), 1e-8)), 0.5, -0.5])
    fit = least_squares(resid, start, bounds=([-20, -3, -3], [5, 3, 3]))
    return float(np.exp(fit.x[0])), float(fit.x[1]), float(fit.x[2])


def fit_kind(
    samples: Sequence[Sample],
    *,
    compressed: bool,
    min_pixels: int = 200,
    max_pixels_per_group: int = 20000,
    rng: np.random.Generator | None = None,
    softness: float = 0.05,
) -> tuple[KindParams, dict[str, Any]]:
    """Fit one kind's parameters to training samples (one per pair and table).

    The loss is the squared miss of the 1- and 2-sigma coverage from the Gaussian 68.27 % and
    95.45 %, summed over every (sample, DN band) group of at least ``min_pixels`` valid
    pixels (each group counts the same, subsampled to ``max_pixels_per_group``), the
    indicator smoothed by a logistic in ``log(|e| / sigma)`` of width ``softness``, minimised
    by Nelder-Mead over ``log s, log f``. With ``compressed`` the compression term is fitted
    first and then held (:func:`fit_compression_term` on :func:`compression_excess`: what
    the compression adds to the uncompressed DEM's error, per table and DN band), so that the
    coverage fit sets only the matcher's part. Returns the parameters and the fit's report
    (groups, loss, the training coverage, the compression groups).
    """
    from scipy.optimize import minimize

    rng = rng if rng is not None else np.random.default_rng(0)
    excess = compression_excess(samples, min_pixels) if compressed else []
    comp = fit_compression_term(excess) if compressed else (0.0, 0.0, 0.0)

    def unpack(theta: np.ndarray) -> KindParams:
        return KindParams(float(np.exp(theta[0])), float(np.exp(theta[1])), *comp)

    prepared = []
    for s in samples:
        ok = np.isfinite(s.error_m) & np.isfinite(s.sigma_px) & np.isfinite(s.local_dn)
        prepared.append(
            Sample(s.error_m[ok], s.sigma_px[ok], s.local_dn[ok], s.height_m_per_px, s.table_step)
        )
    groups = _groups(prepared, min_pixels)
    if not groups:
        raise KaguyaDemError(f"no (pair, table, DN band) with {min_pixels} valid pixels to fit")
    data = []
    for i, idx in groups:
        if idx.size > max_pixels_per_group:
            idx = rng.choice(idx, max_pixels_per_group, replace=False)
        s = prepared[i]
        log_err = np.log(np.maximum(np.abs(s.error_m[idx]) / abs(s.height_m_per_px), 1e-9))
        data.append((log_err, s.sigma_px[idx], s.local_dn[idx], s.table_step))

    def coverage(params: KindParams, soft: bool) -> np.ndarray:
        rows = []
        for log_err, sig, dn, step in data:
            log_sig = np.log(params.sigma_disparity_px(sig, dn, step).astype(np.float64))
            z = log_err - log_sig
            if soft:
                c1 = np.mean(0.5 * (1 - np.tanh(z / (2 * softness))))
                c2 = np.mean(0.5 * (1 - np.tanh((z - math.log(2)) / (2 * softness))))
            else:
                c1, c2 = np.mean(z <= 0), np.mean(z <= math.log(2))
            rows.append((c1, c2))
        return np.asarray(rows)

    def loss(theta: np.ndarray) -> float:
        cov = coverage(unpack(theta), soft=True)
        return float(np.mean((cov[:, 0] - COVERAGE_1) ** 2 + (cov[:, 1] - COVERAGE_2) ** 2))

    med_err = float(np.exp(np.median(np.concatenate([d[0] for d in data]))))
    start = [math.log(1.5), math.log(max(0.5 * med_err, 1e-3))]
    best = None
    for attempt in range(2):
        res = minimize(
            loss,
            np.asarray(start if best is None else best.x, dtype=np.float64),
            method="Nelder-Mead",
            options={"xatol": 1e-3, "fatol": 1e-7, "maxiter": 600 * (attempt + 1)},
        )
        if best is None or res.fun <= best.fun:
            best = res
    params = unpack(best.x)
    cov = coverage(params, soft=False)
    report = {
        "groups": len(groups),
        "pixels": int(sum(d[0].size for d in data)),
        "loss": float(best.fun),
        "train_within_1sigma": float(np.mean(cov[:, 0])),
        "train_within_2sigma": float(np.mean(cov[:, 1])),
        "compression_groups": len(excess),
        "compression_excess_px2": [round(float(e[0]), 6) for e in excess],
    }
    return params, report


def coverage_by_band(
    error_m: np.ndarray, sigma_m: np.ndarray, local_dn: np.ndarray
) -> list[dict[str, Any]]:
    """Per DN band (and ``all``): pixels, the fraction with ``|error| <= sigma`` and
    ``<= 2 sigma``, and the median ``sigma`` and ``|error|`` (m), over the pixels where all
    three inputs are finite."""
    e, s, d = (np.asarray(a, dtype=np.float64) for a in (error_m, sigma_m, local_dn))
    if not (e.shape == s.shape == d.shape):
        raise KaguyaDemError(f"shapes differ: error {e.shape}, sigma {s.shape}, dn {d.shape}")
    ok = np.isfinite(e) & np.isfinite(s) & np.isfinite(d)
    bands = band_index(np.where(ok, d, np.nan))
    rows = []
    for i, name in [*enumerate(BAND_NAMES), (None, "all")]:
        sel = ok if i is None else ok & (bands == i)
        n = int(sel.sum())
        ae, se = np.abs(e[sel]), s[sel]
        rows.append(
            {
                "band": name,
                "n_pixels": n,
                "within_1sigma": float(np.mean(ae <= se)) if n else math.nan,
                "within_2sigma": float(np.mean(ae <= 2 * se)) if n else math.nan,
                "median_sigma_m": float(np.median(se)) if n else math.nan,
                "median_abs_error_m": float(np.median(ae)) if n else math.nan,
            }
        )
    return rows


def dem_height_sigma_m(
    params: KindParams,
    *,
    sigma_px: np.ndarray,
    dn: np.ndarray,
    height_m_per_px: float,
    table_q: np.ndarray | None,
    valid: np.ndarray,
) -> np.ndarray:
    """:func:`height_sigma_m` of a whole DEM: ``dn`` the TC1 image (its local mean, the DN
    bands' box, is taken here), ``table_q`` the 8 x 8 table of a compressed pair (None for
    an uncompressed one), NaN outside ``valid``."""
    from .metrics import local_mean_dn

    step = table_step_dn(table_q) if table_q is not None else None
    return height_sigma_m(
        params, sigma_px, local_mean_dn(np.asarray(dn, np.float32)), height_m_per_px, step, valid
    )
