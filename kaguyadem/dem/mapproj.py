"""Map projection of a DEM in TC1 image geometry, as the Ames Stereo Pipeline's ``point2dem``.

A DEM of the workflow is first made in TC1 image geometry (one cell per TC1 pixel). This
module puts it on a regular grid of a projected lunar CRS:

* **Placement.** A push-broom line is where the detector's fan of rays meets the Moon: on a
  polar orbit a great circle across the track, not a parallel. The label's four corner
  coordinates (UL, UR, LL, LR at the pixel corners ``(0, 0)``, ``(0, W)``, ``(H, 0)``,
  ``(H, W)``) are joined by great circles: the image edges ``UL-LL`` and ``UR-LR`` are cut
  at the fraction ``row / H`` and the line between the two points at ``col / W``
  (:func:`image_to_lonlat`, spherical interpolation; its inverse :func:`lonlat_to_image`).
  That is the ground at height 0; a point ``h`` metres up is seen by TC1 along its ray, so
  it lies ``-dir * h * tan e1 / m_per_line`` lines from where the pixel's ray meets the
  sphere (``dir`` the label's moving direction, ``e1`` TC1's emission angle:
  :func:`terrain_rows`).
* **CRS** (:func:`projection_crs`). On the IAU_2015 Moon sphere (R = 1737.4 km): polar
  stereographic (``IAU_2015:30130`` north, ``IAU_2015:30135`` south) poleward of 60 deg,
  else an equirectangular projection whose true-scale parallel and central meridian are
  the scene's (rounded to 1 deg), so that a posting in metres is metres on the ground.
* **Gridding** (:func:`map_project`). Each cell centre goes back to TC1 image coordinates
  (the inverse placement, then the height shift by fixed-point iteration on the image DEM,
  which converges where TC1 sees the terrain: slopes below ``90 - e1`` deg) and the image
  bands are interpolated there bilinearly over their valid pixels. A cell is valid where the
  nearest TC1 pixel is: the grid has no holes beyond the valid mask's. This is the
  triangulation of ``point2dem`` done backwards: the cells of the map are linear
  interpolants of the image's pixels.

Coordinates: image ``(row, col)`` in pixel-corner units (the centre of pixel ``(i, j)`` is
``(i + 0.5, j + 0.5)``), longitudes east in degrees, map ``x`` east and ``y`` north in m.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..errors import KaguyaDemError

#: Latitude (deg) poleward of which :func:`projection_crs` chooses polar stereographic.
POLAR_LATITUDE_DEG = 60.0
#: The geographic CRS of the IAU_2015 Moon sphere (R = 1737.4 km, planetocentric, east).
MOON_GEOGRAPHIC = "IAU_2015:30100"


# --------------------------------------------------------------------------- the sphere
def _unit(lat_deg: np.ndarray, lon_deg: np.ndarray) -> np.ndarray:
    lat, lon = np.radians(lat_deg), np.radians(lon_deg)
    return np.stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)], -1)


def _latlon(v: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    n = np.linalg.norm(v, axis=-1)
    lat = np.degrees(np.arcsin(np.clip(v[..., 2] / n, -1.0, 1.0)))
    lon = np.degrees(np.arctan2(v[..., 1], v[..., 0]))
    return lat, lon


def _slerp(a: np.ndarray, b: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Point at fraction ``t`` (any real: extrapolates) of the great circle from ``a`` to ``b``."""
    cos_w = np.clip(np.sum(a * b, axis=-1), -1.0, 1.0)
    w = np.arccos(cos_w)
    s = np.sin(w)
    if np.any(s < 1e-12):
        raise KaguyaDemError("degenerate footprint: two corners coincide")
    t = np.asarray(t, dtype=np.float64)[..., None]
    w, s = w[..., None], s[..., None]
    return (np.sin((1.0 - t) * w) * a + np.sin(t * w) * b) / s


def _corner_vectors(corners: Sequence[tuple[float, float]]) -> np.ndarray:
    pts = np.asarray(corners, dtype=np.float64)
    if pts.shape != (4, 2) or not np.all(np.isfinite(pts)):
        raise KaguyaDemError(f"need four finite (lat, lon) corners, got {np.asarray(corners)!r}")
    return _unit(pts[:, 0], pts[:, 1])


def _image_vectors(
    corners_v: np.ndarray, shape: Sequence[int], rows: np.ndarray, cols: np.ndarray
) -> np.ndarray:
    h, w = float(shape[0]), float(shape[1])
    ul, ur, ll, lr = corners_v
    u = np.asarray(rows, dtype=np.float64) / h
    left = _slerp(np.broadcast_to(ul, u.shape + (3,)), np.broadcast_to(ll, u.shape + (3,)), u)
    right = _slerp(np.broadcast_to(ur, u.shape + (3,)), np.broadcast_to(lr, u.shape + (3,)), u)
    return _slerp(left, right, np.asarray(cols, dtype=np.float64) / w)


def image_to_lonlat(
    corners: Sequence[tuple[float, float]],
    shape: Sequence[int],
    rows: np.ndarray,
    cols: np.ndarray,
) -> tuple[np.ndarray, np.ndarray]:
    """Longitude and latitude (deg) of image points ``(rows, cols)`` at height 0.

    ``corners``: the label's ``(lat, lon)`` of UL, UR, LL, LR; ``shape``: ``(H, W)``; rows
    and columns in pixel-corner units (any shape, broadcast together). Longitudes in
    ``[-180, 180)``.
    """
    rows, cols = np.broadcast_arrays(np.asarray(rows, float), np.asarray(cols, float))
    lat, lon = _latlon(_image_vectors(_corner_vectors(corners), shape, rows, cols))
    return lon, lat


def lonlat_to_image(
    corners: Sequence[tuple[float, float]],
    shape: Sequence[int],
    lon_deg: np.ndarray,
    lat_deg: np.ndarray,
    *,
    iterations: int = 8,
) -> tuple[np.ndarray, np.ndarray]:
    """Inverse of :func:`image_to_lonlat`: image ``(rows, cols)`` of ground points at height 0.

    Gauss-Newton on the sphere (finite-difference Jacobian), started at the image centre;
    converges to ~1e-9 px in a few steps for any point within a scene's size of the image.
    """
    cv = _corner_vectors(corners)
    target = _unit(np.asarray(lat_deg, float), np.asarray(lon_deg, float))
    r = np.full(target.shape[:-1], float(shape[0]) / 2.0)
    c = np.full(target.shape[:-1], float(shape[1]) / 2.0)
    step = 0.5
    for _ in range(iterations):
        p = _image_vectors(cv, shape, r, c)
        jr = (_image_vectors(cv, shape, r + step, c) - p) / step
        jc = (_image_vectors(cv, shape, r, c + step) - p) / step
        e = target - p
        a11, a12, a22 = (jr * jr).sum(-1), (jr * jc).sum(-1), (jc * jc).sum(-1)
        b1, b2 = (jr * e).sum(-1), (jc * e).sum(-1)
        det = a11 * a22 - a12 * a12
        r = r + (a22 * b1 - a12 * b2) / det
        c = c + (a11 * b2 - a12 * b1) / det
    return r, c


def terrain_rows(
    rows: np.ndarray,
    height_m: np.ndarray,
    *,
    m_per_line: float,
    emission_deg: float,
    direction: int,
) -> np.ndarray:
    """Ground rows (height-0 frame) of terrain ``height_m`` seen at image ``rows`` by TC1.

    ``rows - direction * height_m * tan(emission_deg) / m_per_line``: a point above the
    sphere meets the forward view's ray (``direction`` +1: TC1 looks forward) before the
    ray reaches the sphere, i.e. behind along the track, and the aft view's after.
    """
    k = math.tan(math.radians(emission_deg)) / float(m_per_line)
    return np.asarray(rows, float) - int(direction) * k * np.asarray(height_m, float)


# --------------------------------------------------------------------------- the CRS
def projection_crs(lat_deg: float, lon_deg: float, projection: str = "auto") -> Any:
    """The projected CRS (a ``pyproj.CRS``) of a DEM centred at ``(lat_deg, lon_deg)``.

    ``"auto"``: ``IAU_2015:30135`` (south polar stereographic) or ``IAU_2015:30130`` (north)
    poleward of :data:`POLAR_LATITUDE_DEG`, else equirectangular on the IAU_2015 sphere with
    its true-scale parallel and central meridian at the scene's (rounded to 1 deg). Anything
    else is given to ``pyproj.CRS`` (an authority code, WKT or PROJ string); it must be a
    projected CRS in metres on the Moon.
    """
    from pyproj import CRS
    from pyproj.crs import ProjectedCRS
    from pyproj.crs.coordinate_operation import EquidistantCylindricalConversion
    from pyproj.exceptions import CRSError

    if projection == "auto":
        if abs(lat_deg) >= POLAR_LATITUDE_DEG:
            return CRS.from_user_input("IAU_2015:30135" if lat_deg < 0 else "IAU_2015:30130")
        lon0 = float((round(lon_deg) + 180.0) % 360.0 - 180.0)
        lat0 = float(round(lat_deg))
        conversion = EquidistantCylindricalConversion(
            latitude_first_parallel=lat0, longitude_natural_origin=lon0
        )
        return ProjectedCRS(
            conversion=conversion,
            geodetic_crs=CRS.from_user_input(MOON_GEOGRAPHIC),
            name=f"Moon (2015) - Sphere / Equirectangular, lat_ts = {lat0:g}, clon = {lon0:g}",
        )
    try:
        crs = CRS.from_user_input(projection)
    except CRSError as exc:
        raise KaguyaDemError(f"dem.projection {projection!r} is not a CRS ({exc})") from exc
    if not crs.is_projected or crs.axis_info[0].unit_name not in ("metre", "meter"):
        raise KaguyaDemError(f"dem.projection {projection!r} is not a projected CRS in metres")
    body = (crs.ellipsoid.name if crs.ellipsoid else "") + " " + crs.name
    if "moon" not in body.lower():
        raise KaguyaDemError(f"dem.projection {projection!r} is not a lunar CRS")
    return crs


def _transformer(crs: Any) -> Any:
    from pyproj import CRS, Transformer

    return Transformer.from_crs(CRS.from_user_input(MOON_GEOGRAPHIC), crs, always_xy=True)


def lonlat_to_map(crs: Any, lon_deg: np.ndarray, lat_deg: np.ndarray) -> tuple[np.ndarray, ...]:
    """Map ``(x, y)`` (m) in ``crs`` of IAU_2015 sphere longitudes and latitudes (deg)."""
    x, y = _transformer(crs).transform(np.asarray(lon_deg, float), np.asarray(lat_deg, float))
    return np.asarray(x), np.asarray(y)


def map_to_lonlat(crs: Any, x_m: np.ndarray, y_m: np.ndarray) -> tuple[np.ndarray, ...]:
    """Inverse of :func:`lonlat_to_map`."""
    from pyproj.enums import TransformDirection

    lon, lat = _transformer(crs).transform(
        np.asarray(x_m, float), np.asarray(y_m, float), direction=TransformDirection.INVERSE
    )
    return np.asarray(lon), np.asarray(lat)


# --------------------------------------------------------------------------- gridding
@dataclass(frozen=True)
class MapGrid:
    """A north-up grid: ``bands`` (n, rows, cols) float32, its affine, CRS and posting."""

    bands: np.ndarray
    transform: Any
    crs: Any
    posting_m: float

    @property
    def rasterio_crs(self) -> Any:
        """The CRS for rasterio (from its WKT)."""
        from rasterio.crs import CRS

        return CRS.from_wkt(self.crs.to_wkt())


def _fill_nearest(a: np.ndarray) -> np.ndarray:
    from scipy import ndimage

    bad = ~np.isfinite(a)
    if not bad.any():
        return a
    idx = ndimage.distance_transform_edt(bad, return_distances=False, return_indices=True)
    return a[tuple(idx)]


def _bilinear_valid(a: np.ndarray, yi: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """``a`` at fractional pixel indices, averaging only its finite neighbours."""
    h, w = a.shape
    y0 = np.clip(np.floor(yi).astype(np.int64), 0, h - 2 if h > 1 else 0)
    x0 = np.clip(np.floor(xi).astype(np.int64), 0, w - 2 if w > 1 else 0)
    fy, fx = np.clip(yi - y0, 0.0, 1.0), np.clip(xi - x0, 0.0, 1.0)
    y1, x1 = np.minimum(y0 + 1, h - 1), np.minimum(x0 + 1, w - 1)
    num = np.zeros(yi.shape)
    den = np.zeros(yi.shape)
    for yy, xx, wt in (
        (y0, x0, (1 - fy) * (1 - fx)),
        (y0, x1, (1 - fy) * fx),
        (y1, x0, fy * (1 - fx)),
        (y1, x1, fy * fx),
    ):
        v = a[yy, xx].astype(np.float64)
        ok = np.isfinite(v)
        num += np.where(ok, v, 0.0) * wt
        den += np.where(ok, wt, 0.0)
    with np.errstate(invalid="ignore", divide="ignore"):
        return num / den


def pixel_centres_on_map(
    height_m: np.ndarray,
    corners: Sequence[tuple[float, float]],
    geometry: Any,
    crs: Any,
) -> tuple[np.ndarray, np.ndarray]:
    """Map ``(x, y)`` (m) of the terrain seen at every TC1 pixel centre (NaN where
    ``height_m`` is). ``geometry``: the label's
    :class:`~kaguyadem.dem.geometry.StereoGeometry`."""
    h, w = height_m.shape
    rows = np.arange(h, dtype=np.float64)[:, None] + 0.5
    cols = np.arange(w, dtype=np.float64)[None, :] + 0.5
    g_rows = terrain_rows(
        rows,
        height_m,
        m_per_line=geometry.m_per_line,
        emission_deg=geometry.emission_deg["TC1"],
        direction=geometry.moving_direction,
    )
    lon, lat = image_to_lonlat(corners, (h, w), g_rows, np.broadcast_to(cols, (h, w)))
    x, y = lonlat_to_map(crs, lon, lat)
    bad = ~np.isfinite(height_m)
    return np.where(bad, np.nan, x), np.where(bad, np.nan, y)


#: A map grid may hold at most this many times the cells of the image's own footprint (its
#: lines x samples in metres at the posting) plus :data:`GRID_SLACK_CELLS`: corners that
#: disagree with the image size (a broken label) would otherwise allocate without bound.
MAX_GRID_FACTOR: float = 8.0
GRID_SLACK_CELLS: int = 1_000_000


def check_grid_size(
    nx: int, ny: int, shape: Sequence[int], geometry: Any, posting_m: float
) -> None:
    """Refuse a map grid far larger than the image's own footprint (KaguyaDemError)."""
    own = float(shape[0]) * float(shape[1]) * geometry.m_per_line * geometry.m_per_sample
    limit = MAX_GRID_FACTOR * own / float(posting_m) ** 2 + GRID_SLACK_CELLS
    if float(nx) * float(ny) > limit:
        raise KaguyaDemError(
            f"the label's corners span a {nx} x {ny} map grid at {posting_m:g} m, over "
            f"{MAX_GRID_FACTOR:g}x the {shape[0]} x {shape[1]} image's own footprint: corners "
            "inconsistent with LINES x LINE_SAMPLES"
        )


def check_map_extent(
    corners: Sequence[tuple[float, float]],
    shape: Sequence[int],
    geometry: Any,
    crs: Any,
    posting_m: float = 10.0,
) -> None:
    """:func:`check_grid_size` from the image's outline at height 0 (64 points an edge), before
    any DEM exists: ``apply`` calls it before it writes anything."""
    h, w = float(shape[0]), float(shape[1])
    t = np.linspace(0.0, 1.0, 64)
    rows = np.concatenate([t * h, t * h, np.zeros(64), np.full(64, h)])
    cols = np.concatenate([np.zeros(64), np.full(64, w), t * w, t * w])
    lon, lat = image_to_lonlat(corners, shape, rows, cols)
    x, y = lonlat_to_map(crs, lon, lat)
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise KaguyaDemError("the label's corners do not map to the projection")
    p = float(posting_m)
    nx = math.ceil((np.max(x) - np.min(x)) / p) + 1
    ny = math.ceil((np.max(y) - np.min(y)) / p) + 1
    check_grid_size(nx, ny, shape, geometry, p)


def map_project(
    height_m: np.ndarray,
    corners: Sequence[tuple[float, float]],
    geometry: Any,
    *,
    crs: Any,
    posting_m: float = 10.0,
    extra_bands: Sequence[np.ndarray] = (),
    iterations: int = 8,
) -> MapGrid:
    """A TC1-geometry DEM (and co-registered ``extra_bands``, e.g. its uncertainty) on a
    north-up grid of ``crs`` at ``posting_m``.

    The grid covers the valid cells' extent, its edges on multiples of the posting. Band 0
    is the height (m); the others follow. NaN outside the valid mask.
    """
    from affine import Affine

    height_m = np.asarray(height_m, dtype=np.float64)
    if height_m.ndim != 2 or not np.isfinite(height_m).any():
        raise KaguyaDemError("map_project needs a 2-D DEM with valid cells")
    posting = float(posting_m)
    if not (np.isfinite(posting) and posting > 0):
        raise KaguyaDemError(f"posting_m must be positive, got {posting_m!r}")
    h, w = height_m.shape
    bands = [height_m] + [np.asarray(b, dtype=np.float64) for b in extra_bands]
    if any(b.shape != (h, w) for b in bands):
        raise KaguyaDemError("extra bands must have the DEM's shape")
    x, y = pixel_centres_on_map(height_m, corners, geometry, crs)
    x0 = math.floor(np.nanmin(x) / posting) * posting
    x1 = math.ceil(np.nanmax(x) / posting) * posting
    y0 = math.floor(np.nanmin(y) / posting) * posting
    y1 = math.ceil(np.nanmax(y) / posting) * posting
    nx, ny = max(1, round((x1 - x0) / posting)), max(1, round((y1 - y0) / posting))
    check_grid_size(nx, ny, (h, w), geometry, posting)
    transform = Affine(posting, 0.0, x0, 0.0, -posting, y1)
    cx = x0 + (np.arange(nx) + 0.5) * posting
    cy = y1 - (np.arange(ny) + 0.5) * posting
    lon, lat = map_to_lonlat(crs, *np.meshgrid(cx, cy))
    r0, c = lonlat_to_image(corners, (h, w), lon, lat)
    # the pixel whose ray meets the terrain at the cell: r = r0 + dir k h(r, c)
    filled = _fill_nearest(height_m)
    k = math.tan(math.radians(geometry.emission_deg["TC1"])) / geometry.m_per_line
    direction = int(geometry.moving_direction)
    r = r0.copy()
    for _ in range(iterations):
        r = r0 + direction * k * _bilinear_valid(filled, r - 0.5, c - 0.5)
    yi, xi = r - 0.5, c - 0.5
    inside = (yi > -0.5) & (yi < h - 0.5) & (xi > -0.5) & (xi < w - 0.5)
    ni = np.clip(np.rint(yi).astype(np.int64), 0, h - 1)
    nj = np.clip(np.rint(xi).astype(np.int64), 0, w - 1)
    valid = inside & np.isfinite(height_m[ni, nj])
    out = np.full((len(bands), ny, nx), np.nan, dtype=np.float32)
    for i, band in enumerate(bands):
        vals = _bilinear_valid(band, yi, xi)
        out[i] = np.where(valid, vals, np.nan).astype(np.float32)
    return MapGrid(bands=out, transform=transform, crs=crs, posting_m=posting)
