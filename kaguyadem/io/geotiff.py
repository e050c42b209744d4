"""GeoTIFF I/O: Cloud-Optimized GeoTIFFs (GDAL's COG driver) in a lunar CRS.

Every raster of the workflow (disparity, quality, residual and height maps, hillshades) is
written by :func:`write_geotiff`: a COG written once by GDAL's COG driver on
:func:`cog_threads` threads (256 px tiles, deflate at :data:`DEFLATE_LEVEL`, IFDs before the
data, overviews before the full-resolution image), float32 with NaN as nodata (hillshades:
Byte with nodata 0), the band unit as GDAL's unit type (``m`` for heights, ``px`` for disparity),
georeferenced in longitude/latitude degrees on the IAU Moon sphere with longitudes in the
-180..180 convention. :func:`read_geotiff` gives back float32 with NaN for nodata.
:mod:`kaguyadem.dem` re-exports these names.
"""

from __future__ import annotations

import math
import os
import warnings
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from ..errors import ImageError, KaguyaDemError
from . import atomic

_MOON_2000_WKT = (
    'GEOGCS["Moon 2000",DATUM["D_Moon_2000",SPHEROID["Moon_2000_IAU_IAG",1737400.0,0.0]],'
    'PRIMEM["Reference_Meridian",0.0],UNIT["Degree",0.0174532925199433]]'
)


def lunar_crs() -> Any:
    """A rasterio CRS for the IAU Moon sphere (R = 1737.4 km), geographic lon/lat degrees.

    ``IAU_2015:30100`` when the installed PROJ knows it (PROJ >= 8.2; PROJ 9.7.1 in the
    project venv does), else the WKT GEOGCS "Moon 2000", else ``+proj=longlat +R=1737400``.
    """
    from rasterio.crs import CRS
    from rasterio.errors import CRSError

    for make in (
        lambda: CRS.from_user_input("IAU_2015:30100"),
        lambda: CRS.from_wkt(_MOON_2000_WKT),
        lambda: CRS.from_proj4("+proj=longlat +R=1737400 +no_defs"),
    ):
        try:
            return make()
        except CRSError:
            continue
    raise KaguyaDemError("the installed PROJ cannot build a lunar CRS")


def wrap_longitude_deg(lon_deg: np.ndarray | float) -> np.ndarray:
    """Longitudes (deg, any range, e.g. PDS's 0..360 east) wrapped into ``[-180, 180)``."""
    return (np.asarray(lon_deg, dtype=np.float64) + 180.0) % 360.0 - 180.0


def _unwrap_lon(lon: np.ndarray) -> np.ndarray:
    """Corner longitudes continuous around the first one, which is put in ``[-180, 180)``.

    A scene across the 180 meridian keeps continuous coordinates (e.g. 179.9 .. 180.1).
    """
    first = wrap_longitude_deg(lon[0])
    return first + (lon - lon[0] + 180.0) % 360.0 - 180.0


def _corner_pixels(shape: Sequence[int]) -> np.ndarray:
    h, w = int(shape[0]), int(shape[1])
    return np.array([[0.0, 0.0], [0.0, w], [h, 0.0], [h, w]])  # (row, col): UL, UR, LL, LR


def geotransform_from_corners(
    corners: Sequence[tuple[float, float]], shape: Sequence[int]
) -> tuple[Any, float]:
    """Least-squares affine (pixel -> lon, lat) from a label's four corner coordinates.

    ``corners`` are ``(lat, lon)`` in degrees in the order UL, UR, LL, LR, at the pixel
    corners ``(0,0)``, ``(0,W)``, ``(H,0)``, ``(H,W)`` (``(row, col)``) of an image of
    ``shape = (H, W)``. Map x = longitude, y = latitude. Longitudes are written in the
    -180..180 convention: the UL longitude is wrapped into ``[-180, 180)`` and the others are
    unwrapped relative to it, so that scenes across the 0/360 (or 180) meridian stay
    continuous. Returns the ``affine.Affine`` and the largest corner misfit in degrees (0 for
    a parallelogram).
    """
    from affine import Affine

    pts = np.asarray(corners, dtype=np.float64)
    if pts.shape != (4, 2) or not np.all(np.isfinite(pts)):
        raise KaguyaDemError(f"need four finite (lat, lon) corners, got {np.asarray(corners)!r}")
    lat, lon = pts[:, 0], _unwrap_lon(pts[:, 1])
    rc = _corner_pixels(shape)
    design = np.column_stack([rc[:, 1], rc[:, 0], np.ones(4)])  # col, row, 1
    (a, b, c), *_ = np.linalg.lstsq(design, lon, rcond=None)
    (d, e, f), *_ = np.linalg.lstsq(design, lat, rcond=None)
    fit = design @ np.column_stack([[a, b, c], [d, e, f]])
    residual = float(np.max(np.hypot(fit[:, 0] - lon, fit[:, 1] - lat)))
    return Affine(a, b, c, d, e, f), residual


def gcps_from_corners(corners: Sequence[tuple[float, float]], shape: Sequence[int]) -> list[Any]:
    """Four rasterio ground control points (UL, UR, LL, LR) for :func:`write_geotiff`.

    Same conventions as :func:`geotransform_from_corners` (longitudes -180..180); use them
    where the corner misfit of an affine is too large (e.g. near the poles).
    """
    from rasterio.control import GroundControlPoint

    pts = np.asarray(corners, dtype=np.float64)
    if pts.shape != (4, 2):
        raise KaguyaDemError(f"need four (lat, lon) corners, got {np.asarray(corners)!r}")
    lon = _unwrap_lon(pts[:, 1])
    ids = ("UL", "UR", "LL", "LR")
    return [
        GroundControlPoint(row=r, col=c, x=float(x), y=float(y), id=i)
        for (r, c), x, y, i in zip(_corner_pixels(shape), lon, pts[:, 0], ids, strict=True)
    ]


#: Tile size (px) of every GeoTIFF written by :func:`write_geotiff`.
COG_BLOCK_PX: int = 256


#: Deflate level of every GeoTIFF written by :func:`write_geotiff`.
DEFLATE_LEVEL: int = 1


def cog_threads() -> int:
    """Threads GDAL's COG driver compresses a GeoTIFF's tiles on: the CPUs this process may
    run on (its affinity, e.g. a Slurm job's cores; 1 where the platform does not say)."""
    affinity = getattr(os, "sched_getaffinity", None)
    return max(1, len(affinity(0))) if affinity is not None else 1


def _band_unit(units: str | None, tags: dict[str, Any] | None) -> str | None:
    """``units``, else the value of a ``units``/``unit`` tag (any case), else None."""
    if units is not None:
        return units or None
    for key, value in (tags or {}).items():
        if str(key).lower() in ("units", "unit") and str(value):
            return str(value)
    return None


def _write_cog(
    path: str | os.PathLike,
    data: np.ndarray,
    *,
    nodata: float,
    transform: Any | None,
    gcps: Sequence[Any] | None,
    crs: Any | None,
    overviews: bool,
    tags: dict[str, Any] | None,
    units: str | None,
    descriptions: Sequence[str] | None,
) -> None:
    """Write ``data`` (``(bands, H, W)``, float32 or uint8) as a COG, atomically."""
    import rasterio
    from rasterio.errors import NotGeoreferencedWarning, RasterioError

    if transform is not None and gcps is not None:
        raise KaguyaDemError("give either transform or gcps, not both", path)
    if descriptions is not None and len(descriptions) != data.shape[0]:
        raise KaguyaDemError(
            f"{len(descriptions)} band descriptions for {data.shape[0]} bands", path
        )
    if crs is None and (transform is not None or gcps is not None):
        crs = lunar_crs()
    bands, h, w = data.shape
    profile: dict[str, Any] = {
        "driver": "COG",
        "width": w,
        "height": h,
        "count": bands,
        "dtype": data.dtype.name,
        "nodata": nodata,
        "blocksize": COG_BLOCK_PX,
        "compress": "deflate",
        # level 1, not 6: on a full frame's float32 DEM a third faster for a file 1 % larger
        "level": DEFLATE_LEVEL,
        # 3: floating-point predictor; 2: horizontal differencing for integers
        "predictor": 3 if data.dtype.kind == "f" else 2,
        "overviews": "AUTO" if overviews else "NONE",
        "overview_resampling": "average",
        "BIGTIFF": "IF_SAFER",
        # the COG driver compresses tiles (and builds overviews) on this many threads
        "num_threads": str(cog_threads()),
    }
    if transform is not None:
        profile["transform"] = transform
    if gcps is not None:
        profile["gcps"] = list(gcps)
    if crs is not None:
        profile["crs"] = crs
    unit = _band_unit(units, tags)
    with atomic.atomic_path(path, suffix=".tif") as tmp:
        try:
            with rasterio.Env(GDAL_PAM_ENABLED="NO"), warnings.catch_warnings():
                warnings.simplefilter("ignore", NotGeoreferencedWarning)  # pixel-only rasters
                # COG is a copy-only driver: rasterio fills a temporary dataset and GDAL
                # copies it into the final layout (IFDs first, overviews before the image)
                with rasterio.open(tmp, "w", **profile) as dst:
                    dst.write(data)
                    for band in range(1, bands + 1):
                        if unit:
                            dst.set_band_unit(band, unit)
                        if descriptions is not None:
                            dst.set_band_description(band, str(descriptions[band - 1]))
                    if tags:
                        dst.update_tags(**{str(k): str(v) for k, v in tags.items()})
        except RasterioError as exc:
            raise KaguyaDemError(f"cannot write GeoTIFF ({exc})", path) from exc


def _as_bands(array: np.ndarray, dtype: Any, what: str) -> np.ndarray:
    data = np.asarray(array, dtype=dtype)
    if data.ndim == 2:
        data = data[None]
    if data.ndim != 3 or data.shape[1] == 0 or data.shape[2] == 0:
        raise ImageError(f"{what} needs a 2-D or (bands, H, W) array, got {data.shape}")
    return data


def write_geotiff(
    path: str | os.PathLike,
    array: np.ndarray,
    *,
    transform: Any | None = None,
    gcps: Sequence[Any] | None = None,
    crs: Any | None = None,
    nodata: float = math.nan,
    overviews: bool = True,
    tags: dict[str, Any] | None = None,
    units: str | None = None,
    descriptions: Sequence[str] | None = None,
    dtype: str = "float32",
) -> None:
    """Write a Cloud-Optimized GeoTIFF atomically (GDAL's COG driver), float32 by default.

    Layout: 256 px tiles, deflate (:data:`DEFLATE_LEVEL`) with the floating-point predictor,
    compressed on :func:`cog_threads` threads, every IFD before the pixel data and the
    overviews' data before the full-resolution image (a valid COG).
    ``array`` is 2-D (one band) or ``(bands, H, W)``. ``nodata`` defaults to NaN (NaN pixels
    stay NaN); a finite value replaces NaN with it. Georeferencing is an affine
    ``transform`` or ``gcps`` (not both); ``crs`` defaults to :func:`lunar_crs` when either
    is given. With ``overviews`` the COG driver's average-resampled overviews (halving until
    the overview fits one tile; none for images of <= 256 px) are built. ``units`` is every
    band's unit (GDAL's unit type, e.g. ``"m"`` for heights, ``"px"`` for disparity);
    without it a ``units``/``UNIT`` item of ``tags`` is used. ``tags`` become GDAL metadata
    items (values stringified); ``descriptions`` name the bands. ``dtype="uint8"`` writes
    Byte images (e.g. hillshades, :func:`kaguyadem.dem.shade.write_hillshade_geotiff`): the array
    must already be integers in 0..255 and ``nodata`` one of them. Raises
    :class:`KaguyaDemError` naming the file or folder on failure.
    """
    nodata = float(nodata)
    if dtype == "float32":
        data = _as_bands(array, np.float32, "write_geotiff")
        if not np.isnan(nodata):
            data = np.where(np.isnan(data), np.float32(nodata), data)
    elif dtype == "uint8":
        raw = _as_bands(array, np.float64, "write_geotiff")
        if not (np.all((raw >= 0) & (raw <= 255) & (raw == np.rint(raw))) and 0 <= nodata <= 255):
            raise ImageError("uint8 GeoTIFF needs integer values and nodata in 0..255")
        data = raw.astype(np.uint8)
    else:
        raise KaguyaDemError(f"write_geotiff: dtype must be float32 or uint8, not {dtype!r}", path)
    _write_cog(
        path,
        data,
        nodata=nodata,
        transform=transform,
        gcps=gcps,
        crs=crs,
        overviews=overviews,
        tags=tags,
        units=units,
        descriptions=descriptions,
    )


def read_geotiff(path: str | os.PathLike) -> tuple[np.ndarray, dict[str, Any]]:
    """Read a GeoTIFF: float32 array (2-D for one band) with NaN for nodata, and its profile.

    The profile is rasterio's (``crs``, ``transform``, ``nodata``, ...) plus ``gcps`` and
    ``gcps_crs``, ``overviews`` (factors of band 1), ``tags``, ``units`` (one per band,
    None where unset) and ``layout`` (``"COG"`` for a Cloud-Optimized GeoTIFF, else None).
    """
    import rasterio
    from rasterio.errors import NotGeoreferencedWarning, RasterioError

    path = Path(path)
    if not path.is_file():
        raise ImageError("GeoTIFF not found", path)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", NotGeoreferencedWarning)
            src = rasterio.open(path)
        with src:
            data = src.read().astype(np.float32)
            profile = dict(src.profile)
            gcps, gcps_crs = src.gcps
            profile["gcps"], profile["gcps_crs"] = list(gcps or []), gcps_crs
            profile["overviews"] = src.overviews(1)
            profile["tags"] = src.tags()
            profile["units"] = tuple(u or None for u in src.units)
            profile["layout"] = src.tags(ns="IMAGE_STRUCTURE").get("LAYOUT")
            nodata = src.nodata
    except RasterioError as exc:
        raise ImageError(f"cannot read GeoTIFF ({exc})", path) from exc
    if nodata is not None and not np.isnan(nodata):
        data[data == np.float32(nodata)] = np.nan
    return (data[0] if data.shape[0] == 1 else data), profile
