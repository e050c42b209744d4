"""Small figures shared by several stages (all saved atomically, PNG or JPEG by suffix).

:func:`disparity_preview` is drawn with OpenCV rather than matplotlib: the workflow makes one
per disparity map (pairs x 33 variants), and matplotlib's layout and rendering cost ~1 s a
figure, more than matching a demo-sized pair. Previews are thumbnails (panels of
:data:`PREVIEW_PANEL_PX` px); the HTML report shows :func:`disparity_sheet` instead, one
image per pair with every variant's difference to the uncompressed disparity, so that the
report stays small (165 full-size previews made 94 MB of a 146 MB report).

OpenCV is imported on first use, so ``import kaguyadem.io.preview`` costs nothing.
"""

from __future__ import annotations

import math
import os
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ImageError, KaguyaDemError
from . import atomic

#: Width (px) of each panel of :func:`disparity_preview`.
PREVIEW_PANEL_PX: int = 200

#: JPEG quality of the figures written with a ``.jpg``/``.jpeg`` suffix.
JPEG_QUALITY: int = 85

_FONT_SCALE = 0.4


def _cv2() -> Any:
    import cv2

    return cv2


def _stretch(image: np.ndarray, lo: float = 1.0, hi: float = 99.0) -> tuple[float, float]:
    finite = image[np.isfinite(image)]
    if finite.size == 0:
        return 0.0, 1.0
    a, b = np.percentile(finite, [lo, hi])
    return float(a), float(b if b > a else a + 1.0)


def _diverging_lut() -> np.ndarray:
    """A 256-entry blue-white-red BGR lookup table (negative blue, zero white, positive red)."""
    t = np.linspace(-1.0, 1.0, 256)
    blue = np.array([180.0, 90.0, 30.0])  # BGR of a dark blue
    red = np.array([40.0, 40.0, 200.0])  # BGR of a dark red
    white = np.array([255.0, 255.0, 255.0])
    lut = np.where(
        (t < 0)[:, None],
        white + (-t)[:, None] * (blue - white),
        white + t[:, None] * (red - white),
    )
    return np.rint(lut).astype(np.uint8).reshape(256, 1, 3)


def _colour(values: np.ndarray, vmin: float, vmax: float, cmap: str) -> np.ndarray:
    """float image -> BGR uint8 with a colour map; NaN -> white (grey for ``diverging``)."""
    cv2 = _cv2()
    scaled = np.clip((np.nan_to_num(values, nan=vmin) - vmin) / (vmax - vmin), 0, 1)
    grey = (scaled * 255).astype(np.uint8)
    if cmap == "gray":
        bgr = cv2.cvtColor(grey, cv2.COLOR_GRAY2BGR)
    elif cmap == "diverging":
        bgr = cv2.applyColorMap(grey, _diverging_lut())
    else:
        code = {"viridis": cv2.COLORMAP_VIRIDIS, "magma": cv2.COLORMAP_MAGMA}[cmap]
        bgr = cv2.applyColorMap(grey, code)
    bgr[~np.isfinite(values)] = 160 if cmap == "diverging" else 255
    return bgr


def _text(image: np.ndarray, text: str, xy: tuple[int, int], scale: float = _FONT_SCALE) -> None:
    cv2 = _cv2()
    cv2.putText(image, text, xy, cv2.FONT_HERSHEY_SIMPLEX, scale, (0, 0, 0), 1, cv2.LINE_AA)


def _text_width(text: str, scale: float = _FONT_SCALE) -> int:
    cv2 = _cv2()
    (width, _), _ = cv2.getTextSize(text, cv2.FONT_HERSHEY_SIMPLEX, scale, 1)
    return int(width)


def _resized(bgr: np.ndarray, width: int) -> np.ndarray:
    """``bgr`` scaled to ``width`` px wide (area averaging when shrinking)."""
    cv2 = _cv2()
    height = max(1, int(round(bgr.shape[0] * width / bgr.shape[1])))
    shrink = width < bgr.shape[1]
    return cv2.resize(
        bgr, (width, height), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_NEAREST
    )


def _colour_bar(vmin: float, vmax: float, cmap: str, unit: str, width: int) -> np.ndarray:
    bar = _colour(np.tile(np.linspace(vmin, vmax, width), (10, 1)), vmin, vmax, cmap)
    foot = np.full((18, width, 3), 255, np.uint8)
    _text(foot, f"{vmin:.3g}", (2, 13))
    right = f"{vmax:.3g} {unit}".strip()
    _text(foot, right, (width - _text_width(right) - 2, 13))
    return np.vstack([bar, foot])


def _panel(
    title: str,
    values: np.ndarray,
    cmap: str,
    unit: str,
    width: int,
    limits: tuple[float, float] | None = None,
) -> np.ndarray:
    """A titled (one line per ``\\n``), resized colour image with its colour bar."""
    vmin, vmax = limits if limits is not None else _stretch(values)
    img = _resized(_colour(values, vmin, vmax, cmap), width)
    lines = title.split("\n")
    head = np.full((8 + 14 * len(lines), width, 3), 255, np.uint8)
    for i, line in enumerate(lines):
        _text(head, line, (3, 15 + 14 * i))
    return np.vstack([head, img, _colour_bar(vmin, vmax, cmap, unit, width)])


def _encode(path: str | os.PathLike, bgr: np.ndarray) -> None:
    """Write ``bgr`` as PNG, or as JPEG (:data:`JPEG_QUALITY`) for a .jpg/.jpeg path."""
    cv2 = _cv2()
    suffix = Path(path).suffix.lower()
    if suffix in (".jpg", ".jpeg"):
        ok, data = cv2.imencode(".jpg", bgr, [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY])
    elif suffix == ".png":
        ok, data = cv2.imencode(".png", bgr, [cv2.IMWRITE_PNG_COMPRESSION, 6])
    else:
        raise KaguyaDemError(f"figure must be .png, .jpg or .jpeg, not {suffix!r}", path)
    if not ok:  # pragma: no cover - OpenCV always encodes uint8 BGR
        raise RuntimeError("image encoding failed")
    atomic.write_bytes(path, data.tobytes())


def _row(panels: Sequence[np.ndarray], gap: int = 6) -> np.ndarray:
    height = max(p.shape[0] for p in panels)
    row: list[np.ndarray] = []
    for p in panels:
        pad = np.full((height - p.shape[0], p.shape[1], 3), 255, np.uint8)
        row += [np.vstack([p, pad]), np.full((height, gap, 3), 255, np.uint8)]
    return np.hstack(row[:-1])


def _with_title(body: np.ndarray, title: str) -> np.ndarray:
    header = np.full((24, body.shape[1], 3), 255, np.uint8)
    _text(header, title, (4, 17), 0.5)
    return np.vstack([header, body])


def disparity_preview(
    path: str | os.PathLike,
    dn: np.ndarray,
    disparity_px: np.ndarray,
    quality: np.ndarray | None = None,
    *,
    title: str = "",
    width: int = PREVIEW_PANEL_PX,
) -> None:
    """Thumbnail: TC1 | disparity (px) | quality side by side, each with its 1-99 % scale.

    Each panel is ``width`` px wide (area-averaged when the image is larger). The format
    follows the suffix of ``path``: ``.png`` (lossless) or ``.jpg`` (quality
    :data:`JPEG_QUALITY`, ~3x smaller for noisy maps).
    """
    valid = 100.0 * float(np.isfinite(disparity_px).mean())
    panels = [
        _panel("TC1", dn, "gray", "DN", width),
        _panel(f"disparity ({valid:.0f}% valid)", disparity_px, "viridis", "px", width),
    ]
    if quality is not None:
        panels.append(_panel("quality", quality, "magma", "", width))
    _encode(path, _with_title(_row(panels), title))


#: At most this many |difference| values per variant set the sheet's colour scale.
_SCALE_SAMPLES = 200_000


def _shrink(values: np.ndarray, width: int) -> np.ndarray:
    """A float map area-averaged to ``width`` px wide (NaN where a cell touches NaN)."""
    if values.shape[1] <= width:
        return values
    height = max(1, int(round(values.shape[0] * width / values.shape[1])))
    return _cv2().resize(values, (width, height), interpolation=_cv2().INTER_AREA)


def disparity_sheet(
    path: str | os.PathLike,
    disparities_px: Mapping[str, np.ndarray] | Iterable[tuple[str, np.ndarray]],
    *,
    reference: str = "uncompressed",
    title: str = "",
    tile_px: int = 128,
    columns: int = 8,
) -> dict[str, float]:
    """One image of a pair's disparity maps: the reference, then each variant minus it.

    ``disparities_px`` maps variant names to disparity maps (px) of one grid, the
    ``reference`` first; an iterable of ``(name, map)`` pairs is read one map at a time, so
    full-size scenes need memory for two maps only. The first tile is the reference
    (viridis, 1-99 % stretch); every other tile is that variant's difference to it
    (blue-white-red, one symmetric scale for all: +- the 99th percentile of |difference|
    pooled over the variants; grey where either map is NaN), titled with its name and RMS
    difference (px) on a second line. Tiles are ``tile_px`` wide, ``columns`` to a row.
    Format by suffix as in :func:`disparity_preview`. Returns the RMS difference (px) of
    each variant.
    """
    items = iter(disparities_px.items() if isinstance(disparities_px, Mapping) else disparities_px)
    first = next(items, None)
    if first is None or first[0] != reference:
        raise KaguyaDemError(f"disparity sheet needs the {reference!r} map first", path)
    ref = np.asarray(first[1], dtype=np.float32)
    small: dict[str, np.ndarray] = {}
    rms: dict[str, float] = {}
    samples: list[np.ndarray] = []
    for name, disp in items:
        d = np.asarray(disp, dtype=np.float32)
        if d.shape != ref.shape:
            raise ImageError(f"{name}: disparity {d.shape} differs from {reference} {ref.shape}")
        diff = d - ref
        finite = np.abs(diff[np.isfinite(diff)])
        rms[name] = (
            float(np.sqrt(np.mean(finite.astype(np.float64) ** 2))) if finite.size else math.nan
        )
        samples.append(finite[:: max(1, finite.size // _SCALE_SAMPLES)])
        small[name] = _shrink(diff, tile_px)
    pooled = np.concatenate(samples) if samples else np.zeros(0)
    lim = float(np.percentile(pooled, 99)) if pooled.size else 1.0
    lim = lim if lim > 0 else 1.0
    tiles = [_panel(f"{reference}\ndisparity", ref, "viridis", "px", tile_px)]
    tiles += [
        _panel(f"{name}\nRMS {rms[name]:.3f} px", d, "diverging", "px", tile_px, (-lim, lim))
        for name, d in small.items()
    ]
    rows = [_row(tiles[i : i + columns]) for i in range(0, len(tiles), columns)]
    width = max(r.shape[1] for r in rows)
    gap = np.full((6, width, 3), 255, np.uint8)
    body: list[np.ndarray] = []
    for r in rows:
        body += [np.hstack([r, np.full((r.shape[0], width - r.shape[1], 3), 255, np.uint8)]), gap]
    _encode(path, _with_title(np.vstack(body[:-1]), title))
    return rms
