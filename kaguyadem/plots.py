"""Small figures shared by several stages (all saved atomically as PNG).

:func:`disparity_preview` is drawn with OpenCV rather than matplotlib: the workflow makes one
per disparity map (pairs x 33 variants), and matplotlib's layout and rendering cost ~1 s a
figure, more than matching a demo-sized pair.
"""

from __future__ import annotations

import os

import cv2
import numpy as np

from . import atomic

_COLORMAPS = {"gray": None, "viridis": cv2.COLORMAP_VIRIDIS, "magma": cv2.COLORMAP_MAGMA}


def _stretch(image: np.ndarray, lo: float = 1.0, hi: float = 99.0) -> tuple[float, float]:
    finite = image[np.isfinite(image)]
    if finite.size == 0:
        return 0.0, 1.0
    a, b = np.percentile(finite, [lo, hi])
    return float(a), float(b if b > a else a + 1.0)


def _colour(values: np.ndarray, vmin: float, vmax: float, cmap: str) -> np.ndarray:
    """float image -> BGR uint8 with a colour map; NaN -> white."""
    scaled = np.clip((np.nan_to_num(values, nan=vmin) - vmin) / (vmax - vmin), 0, 1)
    grey = (scaled * 255).astype(np.uint8)
    code = _COLORMAPS[cmap]
    bgr = cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR) if code is None else cv2.applyColorMap(grey, code)
    bgr[~np.isfinite(values)] = 255
    return bgr


def _panel(title: str, values: np.ndarray, cmap: str, unit: str, width: int) -> np.ndarray:
    vmin, vmax = _stretch(values)
    scale = width / values.shape[1]
    height = max(1, int(round(values.shape[0] * scale)))
    img = cv2.resize(
        _colour(values, vmin, vmax, cmap), (width, height), interpolation=cv2.INTER_NEAREST
    )
    head = np.full((34, width, 3), 255, np.uint8)
    valid = 100.0 * float(np.isfinite(values).mean())
    cv2.putText(
        head,
        f"{title} ({valid:.0f}% valid)",
        (4, 22),
        cv2.FONT_HERSHEY_SIMPLEX,
        0.5,
        (0, 0, 0),
        1,
        cv2.LINE_AA,
    )
    bar = _colour(np.tile(np.linspace(vmin, vmax, width), (12, 1)), vmin, vmax, cmap)
    foot = np.full((22, width, 3), 255, np.uint8)
    cv2.putText(
        foot, f"{vmin:.4g}", (2, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA
    )
    right = f"{vmax:.4g} {unit}".strip()
    (tw, _), _ = cv2.getTextSize(right, cv2.FONT_HERSHEY_SIMPLEX, 0.45, 1)
    cv2.putText(
        foot, right, (width - tw - 2, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA
    )
    return np.vstack([head, img, bar, foot])


def disparity_preview(
    path: str | os.PathLike,
    dn: np.ndarray,
    disparity_px: np.ndarray,
    quality: np.ndarray | None = None,
    *,
    title: str = "",
    width: int = 360,
) -> None:
    """TC1 | disparity (px) | quality side by side, each with its colour scale (1-99 %)."""
    panels = [
        _panel("TC1", dn, "gray", "DN", width),
        _panel("disparity", disparity_px, "viridis", "px", width),
    ]
    if quality is not None:
        panels.append(_panel("quality", quality, "magma", "", width))
    height = max(p.shape[0] for p in panels)
    gap = np.full((height, 8, 3), 255, np.uint8)
    row = []
    for p in panels:
        pad = np.full((height - p.shape[0], width, 3), 255, np.uint8)
        row += [np.vstack([p, pad]), gap]
    body = np.hstack(row[:-1])
    header = np.full((30, body.shape[1], 3), 255, np.uint8)
    cv2.putText(header, title, (6, 21), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 1, cv2.LINE_AA)
    ok, png = cv2.imencode(".png", np.vstack([header, body]))
    if not ok:  # pragma: no cover - OpenCV always encodes uint8 BGR
        raise RuntimeError("PNG encoding failed")
    atomic.write_bytes(path, png.tobytes())
