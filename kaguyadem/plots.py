"""Small matplotlib figures shared by several stages (all saved atomically as PNG)."""

from __future__ import annotations

import os

import numpy as np

from . import atomic


def _stretch(image: np.ndarray, lo: float = 1.0, hi: float = 99.0) -> tuple[float, float]:
    finite = image[np.isfinite(image)]
    if finite.size == 0:
        return 0.0, 1.0
    a, b = np.percentile(finite, [lo, hi])
    return float(a), float(b if b > a else a + 1.0)


def disparity_preview(
    path: str | os.PathLike,
    dn: np.ndarray,
    disparity_px: np.ndarray,
    quality: np.ndarray | None = None,
    *,
    title: str = "",
) -> None:
    """TC1 | disparity (px) | quality, side by side, with colour bars."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    panels = [("TC1 (DN)", dn, "gray"), ("disparity (px)", disparity_px, "viridis")]
    if quality is not None:
        panels.append(("quality", quality, "magma"))
    fig, axes = plt.subplots(1, len(panels), figsize=(4.6 * len(panels), 4.4), layout="constrained")
    for ax, (name, img, cmap) in zip(np.atleast_1d(axes), panels, strict=True):
        vmin, vmax = _stretch(img)
        im = ax.imshow(img, cmap=cmap, vmin=vmin, vmax=vmax, interpolation="nearest")
        valid = float(np.isfinite(img).mean() * 100)
        ax.set_title(f"{name}\n{valid:.0f}% valid", fontsize=9)
        ax.set_xlabel("sample (x)")
        ax.set_ylabel("line (y)")
        fig.colorbar(im, ax=ax, fraction=0.046, pad=0.04)
    fig.suptitle(title, fontsize=10)
    atomic.save_figure(path, fig)
