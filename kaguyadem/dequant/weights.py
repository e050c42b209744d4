"""The per-table weights of the dequant predictors, and the calibrated disparity they give.

The ``dequant_gain`` rule fits, per table, how much of each predictor plane to subtract:
``p = d_c - d_dq`` (Monte Carlo or conditional-mean rematch), ``p_m = d_c - d_dq_mean``,
their smoothings, and the cross-view ``p_x = d_c - d_dq_cross`` (:func:`predictor_planes`,
:data:`WEIGHT_KEYS`). :class:`DequantWeights` holds one table's weights and the dequant
settings they were fitted with (:func:`read_weights` reads the rule's JSON);
:func:`calibrated_dq` applies them: ``d_c - w . P``. The tile stage, the scene inference and
``apply`` all calibrate through it (``docs/dequant.md``).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import KaguyaDemError
from ..io.geotiff import read_geotiff


def _raster(path: str | Path) -> np.ndarray:
    """Band 1 of a GeoTIFF as float32 (NaN nodata)."""
    return read_geotiff(path)[0]


#: Gaussian sigma (px) of the smoothed copies of the predictors in the weights' blend.
SMOOTH_PX: float = 1.5
#: JSON keys of the blend's weights, in the order of :func:`predictor_planes`.
WEIGHT_KEYS: tuple[str, ...] = (
    "gain",
    "gain_mean",
    "gain_smooth",
    "gain_mean_smooth",
    "gain_cross",
    "gain_cross_smooth",
)


def predictor_planes(
    disp_c: np.ndarray,
    disp_dq: np.ndarray,
    disp_dq_mean: np.ndarray | None,
    smooth_px: float = SMOOTH_PX,
    disp_dq_cross: np.ndarray | None = None,
) -> list[np.ndarray]:
    """The dequant predictors a table's weights blend, as :data:`WEIGHT_KEYS` orders them.

    ``p = d_c - d_dq`` (Monte Carlo), ``p_m = d_c - d_dq_mean`` (conditional mean; ``p``
    again when ``disp_dq_mean`` is None), their NaN-aware Gaussian smoothings (``smooth_px``:
    they average the Monte Carlo and matcher noise of the predictors, not the residual), then
    ``p_x = d_c - d_dq_cross`` (cross-view, :mod:`kaguyadem.dequant.cross`; ``p_m`` again when
    None) and its smoothing.
    """
    from ..smoothing import nan_gaussian

    dc = np.asarray(disp_c, np.float32)
    p = dc - np.asarray(disp_dq, np.float32)
    p_m = p if disp_dq_mean is None else dc - np.asarray(disp_dq_mean, np.float32)
    p_x = p_m if disp_dq_cross is None else dc - np.asarray(disp_dq_cross, np.float32)
    p_m, p_x = np.asarray(p_m, np.float32), np.asarray(p_x, np.float32)

    def smooth(x: np.ndarray) -> np.ndarray:
        return np.where(np.isfinite(x), nan_gaussian(x, smooth_px), np.nan)

    s_p = smooth(p)
    s_m = s_p if p_m is p else smooth(p_m)
    return [p, p_m, s_p, s_m, p_x, s_m if p_x is p_m else smooth(p_x)]


@dataclass(frozen=True)
class DequantWeights:
    """A table's weights of the ``dequant`` predictors (:func:`dequant_gain_stage`).

    The corrected disparity is ``d_c - w . P`` with ``P`` the planes of
    :func:`predictor_planes` (``weights`` in :data:`WEIGHT_KEYS` order, ``smooth_px`` their
    smoothing); ``settings`` are the ``dequant`` options (``n_samples``, ``noise``, ``seed``)
    that produced ``d_dq`` when the weights were fitted (empty: the conditional mean);
    ``stereo`` the matcher settings of the fitted disparities (None: not recorded);
    ``modulation`` how the weights vary with the compressed TC1's local contrast and
    brightness (the ``modulation`` mapping of :func:`dequant_gain_stage`'s JSON; None: they
    do not, as in JSONs written before it).
    """

    weights: tuple[float, ...] = (1.0, 0.0, 0.0, 0.0, 0.0, 0.0)
    smooth_px: float = SMOOTH_PX
    settings: Mapping[str, Any] = field(default_factory=dict)
    stereo: Mapping[str, Any] | None = None
    modulation: Mapping[str, Any] | None = None

    def __post_init__(self) -> None:
        if len(self.weights) != len(WEIGHT_KEYS):
            raise ValueError(f"DequantWeights needs {len(WEIGHT_KEYS)} weights ({WEIGHT_KEYS})")
        if self.modulation is not None:
            from .covariates import COVARIATES

            m = self.modulation
            k = len(COVARIATES)
            if list(m.get("covariates", ())) != list(COVARIATES):
                raise ValueError(f"modulation covariates must be {list(COVARIATES)}")
            if not all(len(m.get(key, ())) == k for key in ("center", "lo", "hi", "weights")):
                raise ValueError(f"modulation needs {k} center, lo, hi and weights rows")
            if any(len(row) != len(WEIGHT_KEYS) for row in m["weights"]):
                raise ValueError(f"each modulation weights row needs {len(WEIGHT_KEYS)} values")

    @property
    def mc(self) -> float:
        """Weight of the raw Monte Carlo predictor ``d_c - d_dq`` (the "gain")."""
        return self.weights[0]

    def _any(self, *index: int) -> bool:
        rows = [self.weights] + [list(r) for r in (self.modulation or {}).get("weights", [])]
        return any(float(row[i]) != 0.0 for row in rows for i in index)

    @property
    def modulated(self) -> bool:
        """Whether a weight varies with the TC1 covariates (the TC1 image is then needed)."""
        rows = (self.modulation or {}).get("weights", [])
        return any(float(v) != 0.0 for row in rows for v in row)

    @property
    def blends_mean(self) -> bool:
        """Whether a conditional-mean term has a non-zero weight (``d_dq_mean`` needed)."""
        return self._any(1, 3)

    @property
    def blends_cross(self) -> bool:
        """Whether a cross-view term has a non-zero weight (``d_dq_cross`` needed)."""
        return self._any(4, 5)


def read_weights(path: str | None) -> DequantWeights:
    """The weights a :func:`dequant_gain_stage` JSON holds (``(1, 0, ...)`` without one;
    keys an older JSON lacks, such as the cross-view weights, are 0).

    A missing, unreadable or malformed file raises :class:`~kaguyadem.errors.KaguyaDemError`
    naming it.
    """
    if not path:
        return DequantWeights()
    try:
        d = json.loads(Path(path).read_text())
        if not isinstance(d, dict):
            raise ValueError("not a JSON object")
        stereo = d.get("stereo")
        if stereo is not None and not isinstance(stereo, dict):
            raise ValueError("'stereo' is not a mapping")
        modulation = d.get("modulation")
        if modulation is not None and not isinstance(modulation, dict):
            raise ValueError("'modulation' is not a mapping")
        return DequantWeights(
            tuple(float(d.get(k, 0.0)) for k in WEIGHT_KEYS),
            float(d.get("smooth_px", SMOOTH_PX)),
            dict(d.get("dequant") or {}),
            stereo,
            modulation,
        )
    except FileNotFoundError:
        raise KaguyaDemError("dequant weights not found", path) from None
    except (OSError, TypeError, ValueError) as exc:
        raise KaguyaDemError(f"unreadable dequant weights ({exc})", path) from None


def calibrated_dq(
    disp_c: np.ndarray,
    disp_dq: np.ndarray,
    weights: DequantWeights | float,
    disp_dq_mean: np.ndarray | None = None,
    disp_dq_cross: np.ndarray | None = None,
    tc1_dn: np.ndarray | None = None,
) -> np.ndarray:
    """The calibrated dequantized disparity ``d_c - w . P`` (:func:`predictor_planes`).

    ``weights`` is a :class:`DequantWeights`, or a plain gain ``g`` (``d_c - g (d_c -
    d_dq)``); weights that blend the conditional-mean predictor need ``disp_dq_mean``, those
    that blend the cross-view one ``disp_dq_cross``, modulated weights the compressed TC1
    image ``tc1_dn`` (TC1 geometry, the disparity's shape): each weight is then
    ``w_k + sum_j u_jk z_j`` with ``z`` the standardised covariates
    (:mod:`kaguyadem.dequant.covariates`). NaN wherever ``d_c`` or ``d_dq`` (or a blended
    ``d_dq_mean`` / ``d_dq_cross``) is NaN.
    """
    w = (
        weights
        if isinstance(weights, DequantWeights)
        else DequantWeights((float(weights),) + (0.0,) * (len(WEIGHT_KEYS) - 1))
    )
    if w.blends_mean and disp_dq_mean is None:
        raise ValueError("calibrated_dq: these weights blend d_dq_mean; it was not given")
    if w.blends_cross and disp_dq_cross is None:
        raise ValueError("calibrated_dq: these weights blend d_dq_cross; it was not given")
    if w.modulated and tc1_dn is None:
        raise ValueError("calibrated_dq: these weights vary with TC1; tc1_dn was not given")
    dc = np.asarray(disp_c, np.float32)
    if not w.modulated and all(x == 0.0 for x in w.weights[1:]):
        return (dc - w.mc * (dc - np.asarray(disp_dq, np.float32))).astype(np.float32)
    planes = predictor_planes(dc, disp_dq, disp_dq_mean, w.smooth_px, disp_dq_cross)
    per_pixel: list[Any] = [np.float32(wk) for wk in w.weights]
    if w.modulated:
        from .covariates import SIGMA_PX, covariate_planes, standardise

        dn1 = np.asarray(tc1_dn)
        if dn1.shape != dc.shape:
            raise ValueError(f"calibrated_dq: TC1 {dn1.shape} is not the disparity's {dc.shape}")
        m = w.modulation or {}
        zs = standardise(
            covariate_planes(dn1, float(m.get("sigma_px", SIGMA_PX))), m["center"], m["lo"], m["hi"]
        )
        for row, z in zip(m["weights"], zs, strict=True):
            for k, u in enumerate(row):
                if u:
                    per_pixel[k] = per_pixel[k] + np.float32(u) * z
    pred = sum(wk * pk for wk, pk in zip(per_pixel, planes, strict=True) if np.any(wk))
    return (dc - pred).astype(np.float32)


def predictor_planes_of_files(
    disp_c: np.ndarray, dequant_dir: str | Path, smooth_px: float = SMOOTH_PX
) -> list[np.ndarray]:
    """:func:`predictor_planes` of the ``dequant`` rule's outputs in ``dequant_dir``.

    Reads ``disparity.tif``, ``disparity_mean.tif`` and, when present, ``disparity_cross.tif``
    (absent in runs without the cross view: ``p_x`` is then ``p_m``).
    """
    folder = Path(dequant_dir)
    cross = folder / "disparity_cross.tif"
    return predictor_planes(
        disp_c,
        _raster(str(folder / "disparity.tif")),
        _raster(str(folder / "disparity_mean.tif")),
        smooth_px,
        _raster(str(cross)) if cross.is_file() else None,
    )


def calibrated_dq_of_files(
    disp_c: np.ndarray,
    disp_dq: np.ndarray,
    weights: str,
    disp_dq_mean: str | None = None,
    disp_dq_cross: str | None = None,
    tc1_dn: np.ndarray | None = None,
) -> np.ndarray:
    """:func:`calibrated_dq` with the weights JSON, ``disparity_mean.tif`` and
    ``disparity_cross.tif`` as paths (``tc1_dn``: the compressed TC1 image, for modulated
    weights)."""
    mean = _raster(disp_dq_mean) if disp_dq_mean else None
    cross = _raster(disp_dq_cross) if disp_dq_cross else None
    return calibrated_dq(disp_c, disp_dq, read_weights(weights), mean, cross, tc1_dn)
