"""Map-style axes for ground tracks and landing footprints: local East/North km about an
origin, equal aspect, and a graticule of meridians and parallels drawn as thin lines (no
coastlines: nothing outside the project is read).

The projection is the azimuthal equidistant one about the origin on a sphere of the
planet's radius: distances and bearings from the origin are exact, and within a few
hundred km of it the East/North axes are those of the local tangent plane to better
than 0.1 % (the scale error along a circle of radius rho is (rho/R)^2 / 6).
"""

from __future__ import annotations

import numpy as np

from .style import MARKERS, label

__all__ = ["east_north_km", "draw_graticule", "map_axes", "wrap_lon_deg", "mark_point"]

#: Graticule steps (deg) to choose from: the smallest giving at most about six lines.
_STEPS_DEG = (0.01, 0.02, 0.05, 0.1, 0.2, 0.5, 1.0, 2.0, 5.0, 10.0, 15.0, 30.0, 45.0)
GRATICULE_STYLE = dict(color="0.6", linewidth=0.6, linestyle="-", zorder=0)


def wrap_lon_deg(lon_deg):
    """Longitude wrapped to [-180, 180) deg."""
    return (np.asarray(lon_deg, dtype=float) + 180.0) % 360.0 - 180.0


def east_north_km(lon_rad, lat_rad, lon0_rad: float, lat0_rad: float, radius_m: float) -> tuple[np.ndarray, np.ndarray]:
    """East and North (km) of points ``(lon_rad, lat_rad)`` about the origin ``(lon0_rad,
    lat0_rad)``, azimuthal equidistant on a sphere of ``radius_m``: the great-circle
    distance from the origin along the bearing from it."""
    lon, lat = np.asarray(lon_rad, dtype=float), np.asarray(lat_rad, dtype=float)
    dlon = lon - float(lon0_rad)
    s0, c0 = np.sin(lat0_rad), np.cos(lat0_rad)
    e = np.cos(lat) * np.sin(dlon)                                  # along the local East
    n = c0 * np.sin(lat) - s0 * np.cos(lat) * np.cos(dlon)          # along the local North
    u = s0 * np.sin(lat) + c0 * np.cos(lat) * np.cos(dlon)          # along the local up
    horizontal = np.hypot(e, n)
    angle = np.arctan2(horizontal, u)
    # angle/sin(angle) -> 1 at the origin: the ratio taken where it is defined.
    k = np.where(horizontal > 1e-15, angle / np.where(horizontal > 1e-15, horizontal, 1.0), 1.0)
    scale = radius_m * 1e-3 * k
    return scale * e, scale * n


def _step_deg(extent_deg: float) -> float:
    for step in _STEPS_DEG:
        if extent_deg / step <= 6.0:
            return step
    return _STEPS_DEG[-1]


def _fmt(value: float, step: float, hemispheres: str) -> str:
    decimals = max(0, int(np.ceil(-np.log10(step) - 1e-9)))
    text = f"{abs(value):.{decimals}f}°"
    if abs(value) < 0.5 * step or abs(abs(value) - 180.0) < 0.5 * step:
        return text  # the equator, the prime meridian and the antimeridian have no side
    return text + (hemispheres[0] if value > 0 else hemispheres[1])


def draw_graticule(ax, lon0_rad: float, lat0_rad: float, radius_m: float, lon_rad, lat_rad) -> float:
    """Meridians and parallels over the region of ``(lon_rad, lat_rad)`` (the points the
    axes show), thin grey lines with their values at the axes' edges, longitude wrapped to
    [-180, 180). The lines carry ``gid="graticule"``. Returns the step, deg."""
    lon = np.degrees(np.unwrap(np.asarray(lon_rad, dtype=float).ravel()))
    lat = np.degrees(np.asarray(lat_rad, dtype=float).ravel())
    keep = np.isfinite(lon) & np.isfinite(lat)
    lon, lat = lon[keep], lat[keep]
    if lon.size == 0:
        return float("nan")
    pad = 0.15 * max(float(np.ptp(lon)), float(np.ptp(lat)), 0.05)
    lon_lo, lon_hi = lon.min() - pad, lon.max() + pad
    lat_lo, lat_hi = max(lat.min() - pad, -89.9), min(lat.max() + pad, 89.9)
    step = _step_deg(max(lon_hi - lon_lo, lat_hi - lat_lo))
    fine_lat = np.linspace(lat_lo, lat_hi, 120)
    fine_lon = np.linspace(lon_lo, lon_hi, 240)
    lines = []
    for value in np.arange(np.ceil(lon_lo / step) * step, lon_hi, step):
        x, y = east_north_km(np.radians(np.full_like(fine_lat, value)), np.radians(fine_lat), lon0_rad, lat0_rad, radius_m)
        lines.append(("lon", float(value), x, y))
    for value in np.arange(np.ceil(lat_lo / step) * step, lat_hi, step):
        x, y = east_north_km(np.radians(fine_lon), np.radians(np.full_like(fine_lon, value)), lon0_rad, lat0_rad, radius_m)
        lines.append(("lat", float(value), x, y))
    for kind, value, x, y in lines:
        ax.plot(x, y, gid="graticule", **GRATICULE_STYLE)
        if kind == "lon":
            text = _fmt(float(wrap_lon_deg(value)), step, "EW")
            # At the line's southern end, where it leaves the region.
            ax.annotate(text, (x[0], y[0]), fontsize=7, color="0.4", ha="center", va="bottom",
                        annotation_clip=True, gid="graticule_label")
        else:
            ax.annotate(_fmt(value, step, "NS"), (x[0], y[0]), fontsize=7, color="0.4", ha="left", va="center",
                        annotation_clip=True, gid="graticule_label")
    return step


def map_axes(ax, origin_text: str) -> None:
    """Equal aspect, East/North labels naming the origin, no Cartesian grid (the
    graticule is the grid)."""
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(label(f"east of {origin_text}", "km"))
    ax.set_ylabel(label(f"north of {origin_text}", "km"))


def mark_point(ax, kind: str, x_km: float, y_km: float, lon_deg: float, lat_deg: float, what: str | None = None) -> None:
    """A marked point (:data:`~edla_jax.plots.style.MARKERS`\\ ``[kind]``) labelled with
    its longitude (wrapped to [-180, 180)) and latitude."""
    name = what or kind
    ax.plot([x_km], [y_km], label=f"{name} (lon {float(wrap_lon_deg(lon_deg)):.2f}°, lat {lat_deg:.2f}°)",
            zorder=5, **MARKERS[kind])
