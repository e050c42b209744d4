"""Figure of a table's ``dequant`` blend: how much each predictor weighs, by terrain.

Rule ``dequant_gain`` fits six weights per table (the predictor planes of
:func:`kaguyadem.dequant.weights.predictor_planes`, in the order ``p``, ``p_m``, ``p``
smoothed, ``p_m`` smoothed, ``p_x``, ``p_x`` smoothed), each varying linearly with the
compressed TC1's log local contrast and log local DN (:mod:`kaguyadem.dequant.covariates`).
:func:`plot_blend_weights` draws, per predictor family, the sum of its raw and smoothed
weights (what a smooth residual sees) against each covariate over the range the weights were
fitted on, the other covariate held at its training median.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..io import atomic
from .covariates import standardise

__all__ = ["FAMILIES", "family_weights", "plot_blend_weights"]

#: Predictor family -> the indices of its raw and smoothed plane among the six weights.
FAMILIES: dict[str, tuple[int, int]] = {
    "Monte Carlo (p)": (0, 2),
    "conditional mean (p_m)": (1, 3),
    "cross view (p_x)": (4, 5),
}
_LABELS = {
    "log_contrast": "local contrast s / m of TC1",
    "log_dn": "local mean DN of TC1",
}


def family_weights(
    weights: Sequence[float], modulation: Mapping[str, Any] | None, covariate: int, z: np.ndarray
) -> dict[str, np.ndarray]:
    """Each family's summed weight at the covariate values ``z`` (raw, as
    :func:`kaguyadem.dequant.covariates.covariate_planes` gives them) of covariate number
    ``covariate``, the others at their centre; constant without ``modulation``."""
    z = np.asarray(z, np.float64)
    w = np.asarray(weights, np.float64)
    dz, u = np.zeros_like(z), np.zeros_like(w)
    if modulation:
        j, m = covariate, modulation
        dz = standardise([z], [m["center"][j]], [m["lo"][j]], [m["hi"][j]])[0]
        u = np.asarray(m["weights"][j], np.float64)
    return {name: w[list(idx)].sum() + u[list(idx)].sum() * dz for name, idx in FAMILIES.items()}


def plot_blend_weights(
    path: str | os.PathLike,
    weights: Sequence[float],
    modulation: Mapping[str, Any] | None,
    title: str,
) -> None:
    """Write the PNG: one panel per covariate (one panel of constant weights without
    ``modulation``), a line per predictor family, the covariate's training median dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    names = list(modulation["covariates"]) if modulation else ["log_contrast"]
    fig, axes = plt.subplots(1, len(names), figsize=(5.0 * len(names), 3.6), squeeze=False)
    for j, (name, ax) in enumerate(zip(names, axes[0], strict=True)):
        if modulation:
            lo, hi, c = (float(modulation[k][j]) for k in ("lo", "hi", "center"))
        else:
            lo, hi, c = -1.0, 1.0, 0.0
        z = np.linspace(lo, hi, 50)
        # the covariates are logarithms: draw them in their own units on a log axis
        x = np.exp(z) if modulation else z
        for fam, value in family_weights(weights, modulation, j, z).items():
            ax.plot(x, value, label=fam)
        if modulation:
            from matplotlib import ticker

            ax.set_xscale("log")
            ax.xaxis.set_major_locator(ticker.LogLocator(subs=(1.0, 2.0, 5.0)))
            ax.xaxis.set_major_formatter(ticker.FormatStrFormatter("%g"))
            ax.xaxis.set_minor_formatter(ticker.NullFormatter())
            ax.axvline(float(np.exp(c)), color="0.5", linestyle="--", lw=0.8)
        else:
            ax.set_xticks([])
        ax.axhline(0.0, color="0.8", linewidth=0.8)
        ax.set_xlabel(_LABELS.get(name, name) if modulation else "(weights do not vary)")
        ax.set_ylabel("weight (raw + smoothed plane)")
        ax.legend(fontsize=8)
    fig.suptitle(title, fontsize=10)
    atomic.save_figure(path, fig)
