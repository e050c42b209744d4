"""Priors on quantized DCT coefficients for the ``dequant`` correction (see ``docs/dequant.md``).

A decompressed DCT image only tells, for every coefficient ``F`` of every 8x8 block, its
quantization level ``k = round(F / q)``: ``F`` lies in the bin ``[(k - 1/2) q, (k + 1/2) q)``.
The decoder puts it at the bin centre ``k q``. Because AC coefficients are peaked at zero, the
true value is on average closer to zero than the centre; a prior gives the conditional mean
``E[F | k] = q (k + sign(k) * offset)`` with ``-1/2 < offset <= 0`` (``offset`` in units of the
step ``q``, sign-relative, i.e. negative = toward zero). The zero bin stays at 0 by symmetry,
and the DC coefficient is kept at its bin centre (its distribution is not peaked at zero).

This module holds the prior object, :class:`DequantPrior`, and the plain Laplacian
``p(F) ~ exp(-lambda |F|)`` estimate from the quantized levels alone:

* :func:`laplace_lambda` is the closed-form maximum-likelihood ``lambda`` of a Laplacian seen
  only through its quantization levels (zeros and non-zeros together),
* :func:`laplace_offset` is the resulting conditional-mean offset inside a non-zero bin (the
  same for every ``|k| >= 1``: the Laplacian is memoryless),
* :func:`block_activity` / :func:`activity_class` sort blocks into activity classes by their
  number of non-zero AC levels, so that each class gets its own prior.

Two prior kinds exist. ``"laplace"``: ``lambda`` is estimated per image, per frequency and per
activity class from the image's own levels at correction time (training free; the class edges
are that image's activity quantiles unless fixed). ``"fitted"``: an offset per activity class,
frequency and level ``|k|`` measured on training images from the true (uncompressed)
coefficients (:func:`kaguyadem.dequant.rematch.fit_prior`), valid for one quantization table.
Both are JSON-serialisable (:meth:`DequantPrior.to_dict` / :meth:`DequantPrior.from_dict`).
"""

from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ConfigError, TableError

__all__ = [
    "PRIOR_FORMAT",
    "DequantPrior",
    "activity_class",
    "block_classes",
    "check_prior_table",
    "class_lambdas",
    "block_activity",
    "laplace_lambda",
    "laplace_offset",
    "laplace_prior",
    "quantile_edges",
    "read_prior",
    "write_prior",
]

#: ``format`` key of a serialised prior.
PRIOR_FORMAT: str = "kaguyadem.dequant_prior"  # a file-format name, not a module path
_VERSION = 1
_KINDS = ("laplace", "fitted")


def laplace_lambda(
    n_zero: np.ndarray, n_nonzero: np.ndarray, sum_abs_level: np.ndarray, q: np.ndarray
) -> np.ndarray:
    """Maximum-likelihood ``lambda`` (1/DN) of a Laplacian seen only through its levels.

    With ``t = exp(-lambda q / 2)``, ``P(k = 0) = 1 - t`` and
    ``P(k = +-n) = t**(2n - 1) (1 - t**2) / 2`` for ``n >= 1``. Setting the derivative of the
    log-likelihood to zero gives ``(N0 + S + 2 N1) t**2 + N0 t - S = 0`` with ``N0`` zero
    levels, ``N1`` non-zero levels and ``S = sum(2 |k| - 1)`` over the non-zero ones, whose
    positive root is taken.

    Parameters
    ----------
    n_zero, n_nonzero : array_like
        Counts of zero and non-zero levels (broadcastable).
    sum_abs_level : array_like
        Sum of ``|k|`` over the non-zero levels.
    q : array_like
        Quantization step (DN of coefficient) of each entry.

    Returns
    -------
    numpy.ndarray
        ``lambda`` in 1/(coefficient DN), float64; ``inf`` where every level is zero (the
        prior is then a spike at 0), ``0`` where none is (a flat prior, offsets 0), NaN where
        there are no samples.
    """
    n0 = np.asarray(n_zero, dtype=np.float64)
    n1 = np.asarray(n_nonzero, dtype=np.float64)
    s = 2.0 * np.asarray(sum_abs_level, dtype=np.float64) - n1
    q = np.asarray(q, dtype=np.float64)
    a = n0 + s + 2.0 * n1
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (-n0 + np.sqrt(n0 * n0 + 4.0 * s * a)) / (2.0 * a)
        lam = -2.0 * np.log(t) / q
    lam = np.where(n0 + n1 <= 0, np.nan, lam)
    lam = np.where((n0 + n1 > 0) & (n1 <= 0), np.inf, lam)
    return np.where((n1 > 0) & (n0 <= 0) & ~np.isfinite(lam), 0.0, lam)


def laplace_offset(lam: np.ndarray, q: np.ndarray) -> np.ndarray:
    """Conditional-mean offset (units of ``q``, toward zero negative) inside a non-zero bin.

    For ``p(F) ~ exp(-lambda |F|)`` on the bin ``[(k - 1/2) q, (k + 1/2) q)``, ``k >= 1``:
    ``E[F] = k q + q * (1/s - 1/(exp(s) - 1) - 1/2)`` with ``s = lambda q``; the offset lies in
    ``(-1/2, 0]``: 0 for a flat prior (``s -> 0``), ``-1/2`` for a spike (``s -> inf``).
    NaN ``lambda`` gives 0.
    """
    s = np.asarray(lam, dtype=np.float64) * np.asarray(q, dtype=np.float64)
    s = np.where(np.isfinite(s), s, np.where(np.isnan(s), 0.0, 1e9))
    small = s < 1e-4
    big = s > 50.0
    ss = np.where(small | big, 1.0, s)
    mid = 1.0 / ss - 1.0 / np.expm1(ss) - 0.5
    out = np.where(small, -s / 12.0, np.where(big, 1.0 / np.maximum(s, 1.0) - 0.5, mid))
    return np.clip(np.where(s >= 1e9, -0.5, out), -0.5, 0.0)


def block_activity(levels: np.ndarray) -> np.ndarray:
    """Number of non-zero AC levels of each block, int (..., ) from levels (..., 8, 8)."""
    lv = np.asarray(levels)
    nz = np.count_nonzero(lv.reshape(*lv.shape[:-2], 64), axis=-1)
    return (nz - (lv[..., 0, 0] != 0)).astype(np.int64)


def activity_class(activity: np.ndarray, edges: np.ndarray | list[float]) -> np.ndarray:
    """Class index (0 .. len(edges)) of each activity value: ``searchsorted(edges, a, right)``."""
    e = np.asarray(edges, dtype=np.float64)
    if e.size == 0:
        return np.zeros(np.shape(activity), dtype=np.int64)
    return np.searchsorted(e, np.asarray(activity, dtype=np.float64), side="right").astype(np.int64)


def quantile_edges(activity: np.ndarray, n_classes: int) -> np.ndarray:
    """``n_classes - 1`` increasing class edges at the activity quantiles (duplicates removed).

    An edge ``e`` puts activity ``a`` into the upper class when ``a >= e``; edges are placed
    half-way between integers so that equal activities share a class.
    """
    a = np.asarray(activity, dtype=np.float64).ravel()
    if n_classes <= 1 or a.size == 0:
        return np.zeros(0)
    qs = np.quantile(a, np.arange(1, n_classes) / n_classes)
    edges = np.unique(np.floor(qs) + 0.5)
    return edges[(edges > a.min()) & (edges <= a.max())]


@dataclass(frozen=True)
class DequantPrior:
    """A prior on quantized DCT coefficients (see the module docstring).

    Attributes
    ----------
    kind : str
        ``"laplace"`` (lambda estimated per image at correction time) or ``"fitted"``
        (offsets measured on training images).
    n_activity_classes : int
        Number of block-activity classes (1 = none).
    activity_edges : tuple of float or None
        Class edges on the number of non-zero AC levels (:func:`activity_class`);
        ``None`` for ``"laplace"``: the quantiles of each image's own activity.
    offsets : numpy.ndarray or None
        ``"fitted"`` only: float64 ``(n_activity_classes, 8, 8, max_level)``, the mean
        sign-relative offset (units of ``q``) of the true coefficient inside bin ``|k|``
        (index ``|k| - 1``, the last index holds every ``|k| >= max_level``).
    counts : numpy.ndarray or None
        ``"fitted"`` only: int64 training samples behind each offset (same shape).
    table_q : numpy.ndarray or None
        ``"fitted"`` only: the 8x8 quantization table the offsets were fitted for.
    table_name : str
        Name of that table (informative; ``""`` if fitted on an array).
    meta : dict
        Free JSON-serialisable provenance (training images, settings).
    """

    kind: str = "laplace"
    n_activity_classes: int = 1
    activity_edges: tuple[float, ...] | None = None
    offsets: np.ndarray | None = None
    counts: np.ndarray | None = None
    table_q: np.ndarray | None = None
    table_name: str = ""
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.kind not in _KINDS:
            raise ConfigError(
                f"dequant prior kind must be one of {', '.join(_KINDS)}, got {self.kind!r}"
            )
        if (
            not isinstance(self.n_activity_classes, (int, np.integer))
            or self.n_activity_classes < 1
        ):
            raise ConfigError(
                f"dequant prior n_activity_classes must be an integer >= 1, got {self.n_activity_classes!r}"
            )
        if self.activity_edges is not None:
            e = np.asarray(self.activity_edges, dtype=np.float64)
            if e.ndim != 1 or e.size != self.n_activity_classes - 1 or np.any(np.diff(e) <= 0):
                raise ConfigError(
                    "dequant prior activity_edges must be n_activity_classes - 1 increasing values"
                )
        if self.kind == "fitted":
            if self.offsets is None or self.counts is None or self.table_q is None:
                raise ConfigError("a fitted dequant prior needs offsets, counts and table_q")
            o = np.asarray(self.offsets)
            if o.ndim != 4 or o.shape[:3] != (self.n_activity_classes, 8, 8) or o.shape[3] < 1:
                raise ConfigError(
                    f"dequant prior offsets must have shape ({self.n_activity_classes}, 8, 8, L), got {o.shape}"
                )
            if np.shape(self.counts) != o.shape:
                raise ConfigError("dequant prior counts must have the shape of offsets")
            if not np.all(np.isfinite(o)) or np.any(np.abs(o) > 0.5):
                raise ConfigError("dequant prior offsets must be finite and within [-0.5, 0.5]")
            if self.activity_edges is None:
                raise ConfigError("a fitted dequant prior needs activity_edges")
            tq = np.asarray(self.table_q)
            if tq.shape != (8, 8) or not np.all(np.isfinite(tq)) or np.any(tq <= 0):
                raise ConfigError("dequant prior table_q must be 8x8 positive values")

    @property
    def max_level(self) -> int:
        """Number of ``|k|`` bins of a fitted prior (0 for ``"laplace"``)."""
        return 0 if self.offsets is None else int(np.shape(self.offsets)[3])

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable dict (lists and numbers only) that :meth:`from_dict` reads."""

        def lst(a: np.ndarray | None) -> Any:
            return None if a is None else np.asarray(a).tolist()

        return {
            "format": PRIOR_FORMAT,
            "version": _VERSION,
            "kind": self.kind,
            "n_activity_classes": int(self.n_activity_classes),
            "activity_edges": None
            if self.activity_edges is None
            else [float(e) for e in self.activity_edges],
            "table_name": self.table_name,
            "table_q": lst(self.table_q),
            "offsets": lst(self.offsets),
            "counts": lst(self.counts),
            "meta": dict(self.meta),
        }

    @classmethod
    def from_dict(cls, doc: Any, path: str | os.PathLike | None = None) -> DequantPrior:
        """Rebuild a prior from :meth:`to_dict` output; ConfigError ``<path>: <problem>``."""
        if not isinstance(doc, dict) or doc.get("format") != PRIOR_FORMAT:
            raise ConfigError(f"not a dequant prior (no format {PRIOR_FORMAT!r})", path)
        if doc.get("version") != _VERSION:
            raise ConfigError(f"unsupported dequant prior version {doc.get('version')!r}", path)
        try:
            edges = doc.get("activity_edges")
            arr = {}
            for key, dtype in (
                ("offsets", np.float64),
                ("counts", np.int64),
                ("table_q", np.float64),
            ):
                v = doc.get(key)
                arr[key] = None if v is None else np.asarray(v, dtype=dtype)
            meta = doc.get("meta") or {}
            if not isinstance(meta, dict):
                raise ValueError("meta must be a mapping")
            return cls(
                kind=doc.get("kind"),
                n_activity_classes=int(doc.get("n_activity_classes", 1)),
                activity_edges=None if edges is None else tuple(float(e) for e in edges),
                offsets=arr["offsets"],
                counts=arr["counts"],
                table_q=arr["table_q"],
                table_name=str(doc.get("table_name", "")),
                meta=meta,
            )
        except ConfigError as exc:
            raise ConfigError(exc.problem, path) from None
        except (TypeError, ValueError) as exc:
            raise ConfigError(f"malformed dequant prior ({exc})", path) from None


def block_classes(prior: DequantPrior, activity: np.ndarray, usable: np.ndarray) -> np.ndarray:
    """Activity class of every block: the prior's edges, or the quantiles of the usable blocks."""
    if prior.n_activity_classes <= 1:
        return np.zeros(activity.shape, dtype=np.int64)
    if prior.activity_edges is not None:
        edges = np.asarray(prior.activity_edges)
    else:
        edges = quantile_edges(activity[usable], prior.n_activity_classes)
    return np.minimum(activity_class(activity, edges), prior.n_activity_classes - 1)


def class_lambdas(
    levels: np.ndarray, usable: np.ndarray, classes: np.ndarray, q: np.ndarray, n_classes: int
) -> np.ndarray:
    """Laplacian ``lambda`` per activity class and frequency from an image's own levels.

    ``levels`` (nby, nbx, 8, 8), ``usable`` and ``classes`` (nby, nbx); returns float64
    ``(n_classes, 8, 8)`` (:func:`laplace_lambda`; NaN for a class without usable blocks).
    """
    out = np.full((n_classes, 8, 8), np.nan)
    absk = np.abs(levels)
    for c in range(n_classes):
        sel = usable & (classes == c)
        if sel.any():
            a = absk[sel]  # (n, 8, 8)
            n0 = np.count_nonzero(a == 0, axis=0)
            out[c] = laplace_lambda(n0, a.shape[0] - n0, a.sum(axis=0), q)
    return out


def check_prior_table(prior: DequantPrior, q: np.ndarray) -> None:
    """TableError unless a fitted ``prior`` was fitted for the 8x8 table ``q``."""
    if prior.kind == "fitted" and not np.allclose(np.asarray(prior.table_q, np.float64), q):
        raise TableError(
            f"dequant prior was fitted for table {prior.table_name or '(array)'}, not this one"
        )


def laplace_prior(n_activity_classes: int = 1) -> DequantPrior:
    """The training-free prior: per-image Laplacian lambda per frequency and activity class."""
    return DequantPrior(kind="laplace", n_activity_classes=int(n_activity_classes))


def write_prior(prior: DequantPrior, path: str | os.PathLike) -> None:
    """Write ``prior.to_dict()`` as JSON to ``path`` atomically."""
    from ..io.atomic import write_json

    write_json(path, prior.to_dict())


def read_prior(path: str | os.PathLike) -> DequantPrior:
    """Read a prior written by :func:`write_prior` (ConfigError ``<path>: <problem>``)."""
    p = Path(path)
    try:
        doc = json.loads(p.read_text(encoding="utf-8"))
    except OSError as exc:
        raise ConfigError(f"cannot read dequant prior ({exc.strerror})", p) from None
    except json.JSONDecodeError as exc:
        raise ConfigError(f"dequant prior is not valid JSON ({exc.msg})", p) from None
    return DequantPrior.from_dict(doc, p)
