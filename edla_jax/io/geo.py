"""Ground tracks in the formats map tools open: a tidy CSV table, GeoJSON and KML.

From the ``trajectory.npz`` arrays (SI, radians) of one flight:

* :func:`trajectory_table` — the columns of a tidy CSV (one row per point, the unit in
  every column name, angles in degrees: longitude wrapped to [-180, 180), heading to
  [0, 360));
* :func:`track_geojson` — an RFC 7946 FeatureCollection: the track as a ``LineString``
  (a ``MultiLineString`` where it crosses the antimeridian, split there as RFC 7946
  section 3.1.9 asks) with ``[longitude, latitude, altitude_m]`` positions, and ``Point``
  features for the start, the end and a target;
* :func:`track_kml` — the same as a KML 2.2 document (``LineString`` with absolute
  altitudes, a ``Placemark`` per point).

And from a dispersion's landing points: :func:`footprint_geojson` and
:func:`footprint_kml` — the successful landings (a ``MultiPoint``), the footprint ellipse
(a ``Polygon``, its ring counter-clockwise as RFC 7946 section 3.1.6 asks) and its centre.

RFC 7946 positions are WGS 84 longitude and latitude: over an oblate Earth the geodetic
latitude and altitude are written (``geodetic_lat_rad`` and ``geodetic_h_m`` of the
arrays); over a spherical model the latitude is the sphere's, and on another planet the
coordinates are that planet's (the ``planet`` property says which).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any
from html import escape as _html_escape

import numpy as np

from .results import _OPTIONAL_COLUMNS, TABLE_COLUMNS, _convert, wrap_deg

__all__ = ["TABLE_COLUMNS", "footprint_geojson", "footprint_kml", "track_geojson", "track_kml", "trajectory_table"]

def _xml_text(text: str) -> str:
    """``&``, ``<`` and ``>`` escaped for XML character data (what
    ``xml.sax.saxutils.escape`` does; that module's import pulls in ``urllib`` and ``ssl``)."""
    return _html_escape(text, quote=False)


def trajectory_table(arrays: Mapping[str, Any]) -> tuple[list[str], np.ndarray]:
    """(header, rows (n, k)) of the tidy trajectory table."""
    columns = [c for c in TABLE_COLUMNS] + [c for c in _OPTIONAL_COLUMNS if c[1] in arrays]
    header = [name for name, _, _ in columns]
    data = np.column_stack([_convert(np.asarray(arrays[key], dtype=float), how) for _, key, how in columns])
    return header, data


def _positions(arrays: Mapping[str, Any]) -> np.ndarray:
    """(n, 3) [longitude (deg, wrapped), latitude (deg), altitude (m)]: geodetic where given."""
    lat = arrays["geodetic_lat_rad"] if "geodetic_lat_rad" in arrays else arrays["lat_rad"]
    alt = arrays["geodetic_h_m"] if "geodetic_h_m" in arrays else arrays["h_m"]
    lon = wrap_deg(np.degrees(np.asarray(arrays["lon_rad"], dtype=float)), -180.0)
    return np.column_stack([lon, np.degrees(np.asarray(lat, dtype=float)), np.asarray(alt, dtype=float)])


def _split_at_antimeridian(points: np.ndarray) -> list[np.ndarray]:
    """The track cut where consecutive longitudes jump by more than 180 deg, with a point
    interpolated on the antimeridian at each side of the cut (so neither piece has a gap)."""
    pieces, current = [], [points[0]]
    for a, b in zip(points[:-1], points[1:]):
        jump = b[0] - a[0]
        if abs(jump) > 180.0:
            edge = 180.0 if jump < 0 else -180.0  # eastward across +180 deg wraps to -180
            b_lon = b[0] + (360.0 if jump < 0 else -360.0)
            f = (edge - a[0]) / (b_lon - a[0])
            lat, alt = a[1] + f * (b[1] - a[1]), a[2] + f * (b[2] - a[2])
            current.append(np.array([edge, lat, alt]))
            pieces.append(np.array(current))
            current = [np.array([-edge, lat, alt])]
        current.append(b)
    pieces.append(np.array(current))
    return [p for p in pieces if len(p) >= 2]


def _point(name: str, position: Sequence[float], **properties) -> dict:
    return {"type": "Feature", "geometry": {"type": "Point", "coordinates": [float(x) for x in position]},
            "properties": {"name": name, **properties}}


def track_geojson(arrays: Mapping[str, Any], properties: Mapping[str, Any] | None = None,
                  target: tuple[float, float] | None = None) -> dict:
    """The RFC 7946 FeatureCollection of a flight's track (see the module docstring).

    Args:
        arrays: the ``trajectory.npz`` arrays (SI).
        properties: JSON-ready properties of the track feature (e.g. the config, the
            planet, the status).
        target: ``(latitude_deg, longitude_deg)`` marked as a Point.
    """
    points = _positions(arrays)
    pieces = _split_at_antimeridian(points)
    rounded = [[[round(float(x), 9) for x in p[:2]] + [round(float(p[2]), 3)] for p in piece] for piece in pieces]
    geometry = ({"type": "LineString", "coordinates": rounded[0]} if len(rounded) == 1
                else {"type": "MultiLineString", "coordinates": rounded})
    features = [
        {"type": "Feature", "geometry": geometry, "properties": {"name": "track", **dict(properties or {})}},
        _point("start", points[0], time_s=float(np.asarray(arrays["t_s"])[0])),
        _point("end", points[-1], time_s=float(np.asarray(arrays["t_s"])[-1])),
    ]
    if target is not None:
        lat, lon = target
        features.append(_point("target", [wrap_deg(np.asarray(lon, dtype=float), -180.0), lat]))
    return {"type": "FeatureCollection", "features": features}


def track_kml(arrays: Mapping[str, Any], name: str = "edla_jax flight",
              target: tuple[float, float] | None = None) -> str:
    """The KML 2.2 document of a flight's track: a LineString at absolute altitudes and
    Placemarks for the start, the end and a target."""
    points = _positions(arrays)

    def coordinates(rows: np.ndarray) -> str:
        return " ".join(f"{p[0]:.9f},{p[1]:.9f},{p[2]:.3f}" for p in rows)

    lines = "".join(
        f"<LineString><altitudeMode>absolute</altitudeMode><coordinates>{coordinates(piece)}</coordinates></LineString>"
        for piece in _split_at_antimeridian(points)
    )
    marks = [("start", points[0]), ("end", points[-1])]
    if target is not None:
        marks.append(("target", np.array([wrap_deg(np.asarray(target[1], dtype=float), -180.0), target[0], 0.0])))
    placemarks = "".join(
        f"<Placemark><name>{label}</name><Point><coordinates>{p[0]:.9f},{p[1]:.9f},{p[2]:.3f}</coordinates>"
        f"</Point></Placemark>" for label, p in marks
    )
    return ('<?xml version="1.0" encoding="UTF-8"?>\n'
            '<kml xmlns="http://www.opengis.net/kml/2.2"><Document>'
            f"<name>{_xml_text(name)}</name>"
            f"<Placemark><name>track</name><MultiGeometry>{lines}</MultiGeometry></Placemark>"
            f"{placemarks}</Document></kml>\n")


def _ring_deg(outline_lonlat_deg: np.ndarray, centre_lon_deg: float) -> np.ndarray:
    """A closed ring of (longitude, latitude) degrees, longitudes continuous about the
    centre's (so a ring across the antimeridian keeps its shape, with longitudes beyond
    +-180 on one side), counter-clockwise."""
    ring = np.array(outline_lonlat_deg, dtype=float)
    ring[:, 0] = centre_lon_deg + wrap_deg(ring[:, 0] - centre_lon_deg, -180.0)
    x, y = ring[:, 0], ring[:, 1]
    if np.sum(x[:-1] * y[1:] - x[1:] * y[:-1]) < 0.0:  # twice the signed area: clockwise
        ring = ring[::-1]
    ring[-1] = ring[0]
    return ring


def footprint_geojson(landing_lon_deg: np.ndarray, landing_lat_deg: np.ndarray,
                      outline_lonlat_deg: np.ndarray | None = None, centre_lonlat_deg: Sequence[float] | None = None,
                      properties: Mapping[str, Any] | None = None, target: tuple[float, float] | None = None) -> dict:
    """The RFC 7946 FeatureCollection of a dispersion's footprint.

    Args:
        landing_lon_deg, landing_lat_deg: (n,) the successful samples' landing points, deg.
        outline_lonlat_deg: (m, 2) the footprint ellipse's outline (longitude, latitude),
            deg, closed; None to leave it out.
        centre_lonlat_deg: the ellipse's centre (longitude, latitude), deg.
        properties: JSON-ready properties of the ellipse (its semi-axes, sigma count,
            the fraction of samples inside).
        target: ``(latitude_deg, longitude_deg)`` marked as a Point.
    """
    lon = wrap_deg(np.asarray(landing_lon_deg, dtype=float), -180.0)
    lat = np.asarray(landing_lat_deg, dtype=float)
    # 1e-7 deg is 1 cm; rounded in NumPy, one operation for every point of a dispersion.
    points = np.round(np.column_stack([lon, lat]), 7).tolist()
    features = [{"type": "Feature", "geometry": {"type": "MultiPoint", "coordinates": points},
                 "properties": {"name": "landings", "count": len(points)}}]
    if outline_lonlat_deg is not None and centre_lonlat_deg is not None:
        ring = _ring_deg(outline_lonlat_deg, float(centre_lonlat_deg[0]))
        features.append({"type": "Feature",
                         "geometry": {"type": "Polygon", "coordinates": [[[round(float(x), 7), round(float(y), 7)]
                                                                         for x, y in ring]]},
                         "properties": {"name": "footprint ellipse", **dict(properties or {})}})
        features.append(_point("footprint centre", [wrap_deg(float(centre_lonlat_deg[0]), -180.0),
                                                    float(centre_lonlat_deg[1])]))
    if target is not None:
        features.append(_point("target", [wrap_deg(np.asarray(target[1], dtype=float), -180.0), target[0]]))
    return {"type": "FeatureCollection", "features": features}


def footprint_kml(landing_lon_deg: np.ndarray, landing_lat_deg: np.ndarray,
                  outline_lonlat_deg: np.ndarray | None = None, centre_lonlat_deg: Sequence[float] | None = None,
                  name: str = "edla_jax footprint", target: tuple[float, float] | None = None) -> str:
    """The KML 2.2 document of a dispersion's footprint: the landings as one Placemark of
    Points, the ellipse as a Polygon, its centre and a target as Placemarks."""
    lon = wrap_deg(np.asarray(landing_lon_deg, dtype=float), -180.0)
    lat = np.asarray(landing_lat_deg, dtype=float)
    # One formatting call for every landing: a dispersion has 10^5 of them.
    landings = ("<Point><coordinates>%.7f,%.7f</coordinates></Point>" * lon.size) % tuple(
        np.column_stack([lon, lat]).ravel().tolist())
    parts = [f"<Placemark><name>landings</name><MultiGeometry>{landings}</MultiGeometry></Placemark>"]
    marks = []
    if outline_lonlat_deg is not None and centre_lonlat_deg is not None:
        ring = _ring_deg(outline_lonlat_deg, float(centre_lonlat_deg[0]))
        coords = " ".join(f"{x:.7f},{y:.7f}" for x, y in ring)
        parts.append("<Placemark><name>footprint ellipse</name><Polygon><outerBoundaryIs><LinearRing>"
                     f"<coordinates>{coords}</coordinates></LinearRing></outerBoundaryIs></Polygon></Placemark>")
        marks.append(("footprint centre", wrap_deg(float(centre_lonlat_deg[0]), -180.0), float(centre_lonlat_deg[1])))
    if target is not None:
        marks.append(("target", wrap_deg(float(target[1]), -180.0), float(target[0])))
    parts += [f"<Placemark><name>{label}</name><Point><coordinates>{x:.7f},{y:.7f}</coordinates></Point></Placemark>"
              for label, x, y in marks]
    return ('<?xml version="1.0" encoding="UTF-8"?>\n'
            '<kml xmlns="http://www.opengis.net/kml/2.2"><Document>'
            f"<name>{_xml_text(name)}</name>{''.join(parts)}</Document></kml>\n")
