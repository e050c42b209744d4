"""Figures of DEMs: hillshade panels and error maps (matplotlib, saved atomically)."""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from ..errors import KaguyaDemError
from ..io import atomic
from .shade import hillshade, hillshades

#: The longest side (px) a hillshade panel is drawn from: a panel is ~440 px wide on the
#: page (4 in at 110 dpi), so a full TC frame (4656 lines) is decimated by 5 before drawing.
FIGURE_PX: int = 1024

# --------------------------------------------------------------------------- plots


def _grid(n: int, rows: int) -> tuple[Any, Any]:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(rows, n, figsize=(4.0 * n, 3.8 * rows), squeeze=False)
    return fig, axes


def plot_hillshades(
    path: str | os.PathLike,
    dems: dict[str, np.ndarray],
    spacing_m: float | tuple[float, float],
    *,
    titles: dict[str, str] | None = None,
    suptitle: str | None = None,
    azimuth_deg: float = 315.0,
    altitude_deg: float = 45.0,
    shades: dict[str, np.ndarray] | None = None,
    max_px: int | None = FIGURE_PX,
) -> None:
    """Side-by-side hillshades (e.g. compressed | corrected | reference) as a PNG.

    All panels share one grey stretch (2nd-98th percentile of all hillshades together), so
    brighter or noisier panels are comparable. ``titles`` maps a key of ``dems`` to its
    panel title (default: the key). ``shades``: :func:`kaguyadem.dem.shade.hillshades` of
    ``dems`` at this light, already made (not made again). Each hillshade is drawn (and
    stretched) from every ``n``-th line and sample, ``n`` the smallest that brings its longer
    side within ``max_px`` (None: every pixel): the page shows no more, and drawing a full
    frame's pixels took seconds.
    """
    if not dems:
        raise KaguyaDemError("plot_hillshades needs at least one DEM", path)
    made = shades if shades is not None else hillshades(dems, spacing_m, azimuth_deg, altitude_deg)
    shades = {k: _decimated(made[k], max_px) for k in dems}
    pooled = np.concatenate([s[np.isfinite(s)].ravel() for s in shades.values()])
    lo, hi = np.percentile(pooled, [2, 98]) if pooled.size else (0.0, 1.0)
    hi = hi if hi > lo else lo + 1e-3
    fig, axes = _grid(len(shades), 1)
    for ax, (key, shade) in zip(axes[0], shades.items(), strict=True):
        ax.imshow(shade, cmap="gray", vmin=lo, vmax=hi, interpolation="nearest")
        ax.set_title((titles or {}).get(key, key))
        ax.set_xticks([])
        ax.set_yticks([])
    if suptitle:
        fig.suptitle(suptitle)
    atomic.save_figure(path, fig)


def _decimated(image: np.ndarray, max_px: int | None) -> np.ndarray:
    """Every ``n``-th line and sample of ``image``, ``n`` the smallest that brings its longer
    side within ``max_px`` (the image itself for None or when it already fits)."""
    if max_px is None or max(image.shape) <= max_px:
        return image
    n = -(-max(image.shape) // int(max_px))
    return image[::n, ::n]


def _symmetric_limit(maps: Sequence[np.ndarray], pct: float = 99.0) -> float:
    pooled = np.concatenate([np.abs(m[np.isfinite(m)]).ravel() for m in maps])
    limit = float(np.percentile(pooled, pct)) if pooled.size else 1.0
    return limit if limit > 0 else 1.0


def plot_error_maps(
    path: str | os.PathLike,
    errors: dict[str, np.ndarray],
    *,
    slope_errors: dict[str, np.ndarray] | None = None,
    titles: dict[str, str] | None = None,
    suptitle: str | None = None,
    limit_m: float | None = None,
    limit_deg: float | None = None,
    slope_baseline_m: float | None = None,
) -> None:
    """Height-error maps (top row) and optional slope-error maps (bottom row) as a PNG.

    Each row shares one symmetric diverging colour scale (``+-limit``, default the 99th
    percentile of |error| of the row's first map, the uncorrected DEM) with a colourbar. ``slope_baseline_m`` only labels
    the slope row. See :func:`error_maps`.
    """
    if not errors:
        raise KaguyaDemError("plot_error_maps needs at least one error map", path)
    rows = [("height error (m)", errors, limit_m)]
    if slope_errors:
        label = "slope error (deg)"
        if slope_baseline_m is not None:
            label = f"slope error at {slope_baseline_m:g} m (deg)"
        rows.append((label, slope_errors, limit_deg))
    ncol = max(len(m) for _, m, _ in rows)
    fig, axes = _grid(ncol, len(rows))
    for r, (label, maps, limit) in enumerate(rows):
        # scale to the first map (the uncorrected DEM): corrections that help look paler,
        # ones that hurt saturate
        lim = limit if limit is not None else _symmetric_limit([next(iter(maps.values()))])
        image = None
        for c in range(ncol):
            ax = axes[r][c]
            ax.set_xticks([])
            ax.set_yticks([])
            if c >= len(maps):
                ax.set_axis_off()
                continue
            key = list(maps)[c]
            image = ax.imshow(
                maps[key], cmap="RdBu_r", vmin=-lim, vmax=lim, interpolation="nearest"
            )
            ax.set_title(f"{(titles or {}).get(key, key)}\n{label}", fontsize=9)
        fig.colorbar(image, ax=list(axes[r]), label=label, shrink=0.85)
    if suptitle:
        fig.suptitle(suptitle)
    atomic.save_figure(path, fig)


def plot_map_hillshade(
    path: str | os.PathLike,
    height_m: np.ndarray,
    transform: Any,
    *,
    footprint_xy: tuple[np.ndarray, np.ndarray] | None = None,
    crs_name: str = "",
    title: str | None = None,
) -> None:
    """The hillshade of a map-projected (north-up) DEM in map metres, with a footprint
    outline (``footprint_xy``: map x, y of a ring, m) drawn over it; drawn from every
    ``n``-th pixel as :func:`plot_hillshades` is (within :data:`FIGURE_PX`)."""
    full = hillshade(height_m, float(transform.a))
    ny, nx = full.shape
    extent = (
        transform.c,
        transform.c + nx * transform.a,
        transform.f + ny * transform.e,
        transform.f,
    )
    shade = _decimated(full, FIGURE_PX)
    ok = shade[np.isfinite(shade)]
    lo, hi = np.percentile(ok, [2, 98]) if ok.size else (0.0, 1.0)
    fig, axes = _grid(1, 1)
    ax = axes[0][0]
    ax.imshow(
        shade, cmap="gray", vmin=lo, vmax=max(hi, lo + 1e-3), extent=extent, interpolation="nearest"
    )
    if footprint_xy is not None:
        x, y = (np.append(v, v[0]) for v in footprint_xy)
        ax.plot(x, y, color="tab:orange", lw=1.2, label="footprint (label corners)")
        ax.legend(loc="lower right", fontsize=7)
    ax.set_xlabel(f"x (m) {crs_name}".strip(), fontsize=8)
    ax.set_ylabel("y (m)")
    ax.ticklabel_format(style="plain", useOffset=False)
    ax.tick_params(labelsize=7)
    if title:
        ax.set_title(title, fontsize=9)
    atomic.save_figure(path, fig)
