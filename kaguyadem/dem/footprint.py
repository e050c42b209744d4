"""A product's footprint as a lon/lat polygon that GIS software reads (GeoJSON, RFC 7946).

:func:`footprint_lonlat` walks the image's edges at height 0 with the placement of
:mod:`.mapproj` (the lines as great circles between the label's corners), so the outline
follows the same curves as the map-projected DEM. :func:`footprint_geometry` makes it a valid
GeoJSON geometry on the longitude/latitude plane:

- a footprint that crosses the antimeridian is cut there into a ``MultiPolygon`` (RFC 7946
  section 3.1.9), each part within [-180, 180];
- a footprint around a pole (its edge winds once round in longitude) is closed through the
  pole: the polygon runs along the edge and back along latitude +-90;
- exterior rings counter-clockwise (the right-hand rule).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from ..errors import KaguyaDemError
from .mapproj import image_to_lonlat


def footprint_lonlat(
    corners: Sequence[tuple[float, float]], shape: Sequence[int], points_per_edge: int = 16
) -> tuple[np.ndarray, np.ndarray]:
    """The image outline (lon, lat in deg; open ring, UL -> UR -> LR -> LL), ``points_per_edge``
    points per edge, at height 0."""
    h, w = (float(v) for v in shape[:2])
    if len(corners) != 4 or h <= 0 or w <= 0:
        raise KaguyaDemError("a footprint needs the label's four corners and the image shape")
    t = np.linspace(0.0, 1.0, int(points_per_edge), endpoint=False)
    rows = np.concatenate([0 * t, h * t, h + 0 * t, h * (1 - t)])
    cols = np.concatenate([w * t, w + 0 * t, w * (1 - t), 0 * t])
    return image_to_lonlat(corners, (h, w), rows, cols)


def footprint_geometry(lon_deg: np.ndarray, lat_deg: np.ndarray) -> dict[str, Any]:
    """The GeoJSON geometry (a dict: ``Polygon`` or ``MultiPolygon``) of an open ring of
    lon/lat points, cut at the antimeridian and closed through an enclosed pole."""
    from shapely import make_valid, unary_union
    from shapely.affinity import translate
    from shapely.geometry import MultiPolygon, Polygon, box, mapping
    from shapely.geometry.polygon import orient

    lon = np.asarray(lon_deg, np.float64).ravel()
    lat = np.asarray(lat_deg, np.float64).ravel()
    if lon.size < 3 or lon.shape != lat.shape or not np.all(np.isfinite(lon + lat)):
        raise KaguyaDemError("a footprint needs at least 3 finite lon/lat points")
    closed = np.degrees(np.unwrap(np.radians(np.append(lon, lon[0]))))
    winding = closed[-1] - closed[0]
    ring_lon, ring_lat = closed[:-1], lat
    if abs(winding) > 180.0:  # the edge goes once round: a pole is inside
        pole = 90.0 if np.mean(lat) > 0 else -90.0
        ring_lon = np.concatenate([closed, [closed[-1], closed[0]]])
        ring_lat = np.concatenate([lat, [lat[0], pole, pole]])
    shape = Polygon(np.column_stack([ring_lon, ring_lat]))
    if not shape.is_valid:
        shape = make_valid(shape)
    parts = []
    for k in range(-2, 3):
        piece = shape.intersection(box(-180.0 + 360 * k, -90.0, 180.0 + 360 * k, 90.0))
        if piece.is_empty:
            continue
        piece = translate(piece, xoff=-360.0 * k)
        parts += [g for g in getattr(piece, "geoms", [piece]) if g.geom_type == "Polygon"]
    # pieces of one polygon that meet again after the shift (a pole's closing meridian) merge
    merged = unary_union([p for p in parts if p.area > 0]) if parts else None
    parts = [] if merged is None else list(getattr(merged, "geoms", [merged]))
    parts = [orient(p, 1.0) for p in parts if p.geom_type == "Polygon" and p.area > 0]
    if not parts:
        raise KaguyaDemError("the footprint has no area")
    geom = parts[0] if len(parts) == 1 else MultiPolygon(parts)
    out = mapping(geom)
    return {"type": out["type"], "coordinates": _lists(out["coordinates"])}


def _lists(coords: Any) -> Any:
    """Tuples of :func:`shapely.geometry.mapping` as JSON lists, rounded to 1e-7 deg."""
    if isinstance(coords, (tuple, list)) and coords and isinstance(coords[0], (int, float)):
        return [round(float(c), 7) for c in coords]
    return [_lists(c) for c in coords]


def feature_collection(features: Sequence[tuple[Mapping[str, Any], Mapping[str, Any]]]) -> dict:
    """A GeoJSON ``FeatureCollection`` of ``(geometry, properties)`` pairs (lon/lat on the
    IAU_2015 Moon sphere; GeoJSON has no CRS member, the ``name`` says the body)."""
    return {
        "type": "FeatureCollection",
        "name": "kaguyadem footprints (IAU_2015 Moon, lon/lat deg)",
        "features": [
            {"type": "Feature", "properties": dict(props), "geometry": dict(geom)}
            for geom, props in features
        ],
    }
