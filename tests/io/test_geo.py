"""Ground tracks for map tools and the tidy trajectory table: RFC 7946 GeoJSON structure,
the antimeridian split, KML that parses with its placemarks, and the CSV's units and
angle conventions."""

from __future__ import annotations

import csv
import io
import math
import xml.etree.ElementTree as ET

import numpy as np
import pytest

from edla_jax.dispersion import downrange_crossrange_m, ellipse_outline_m, footprint_ellipse, lonlat_of_downrange_crossrange
from edla_jax.io import TRAJECTORY_ARRAY_NAMES, footprint_geojson, footprint_kml, track_geojson, track_kml, trajectory_table


def _arrays(lon_deg, lat_deg, n=None):
    lon_deg, lat_deg = np.asarray(lon_deg, dtype=float), np.asarray(lat_deg, dtype=float)
    n = lon_deg.size
    arrays = {name: np.linspace(1.0, 2.0, n) for name in TRAJECTORY_ARRAY_NAMES}
    arrays.update(t_s=np.arange(n, dtype=float), lon_rad=np.radians(lon_deg), lat_rad=np.radians(lat_deg),
                  h_m=np.linspace(120e3, 0.0, n), psi_rad=np.radians(np.linspace(350.0, 370.0, n)))
    return arrays


def test_geojson_is_an_rfc7946_feature_collection():
    arrays = _arrays(np.linspace(170.0, 178.0, 9), np.linspace(-20.0, -15.0, 9))
    doc = track_geojson(arrays, {"status": "altitude_reached"}, target=(-15.4121, 194.8501))
    assert doc["type"] == "FeatureCollection"
    track, start, end, target = doc["features"]
    for feature in doc["features"]:
        assert feature["type"] == "Feature" and set(feature) == {"type", "geometry", "properties"}
    assert track["geometry"]["type"] == "LineString" and track["properties"]["status"] == "altitude_reached"
    coordinates = np.asarray(track["geometry"]["coordinates"])
    assert coordinates.shape == (9, 3)  # [longitude, latitude, altitude]: RFC 7946 section 3.1.1
    np.testing.assert_allclose(coordinates[:, 0], np.linspace(170.0, 178.0, 9))
    assert (start["geometry"]["type"], end["properties"]["name"]) == ("Point", "end")
    # The target's longitude is wrapped into [-180, 180).
    assert target["geometry"]["coordinates"] == pytest.approx([194.8501 - 360.0, -15.4121])


def test_a_track_across_the_antimeridian_is_split_there():
    lon = np.array([176.0, 178.0, 180.5, 183.0])  # the state's longitude is unwrapped
    doc = track_geojson(_arrays(lon, [0.0, 1.0, 2.0, 3.0]))
    geometry = doc["features"][0]["geometry"]
    assert geometry["type"] == "MultiLineString"
    west, east = (np.asarray(p) for p in geometry["coordinates"])
    assert west[-1][0] == 180.0 and east[0][0] == -180.0
    assert west[-1][1] == pytest.approx(east[0][1]) and 1.0 < west[-1][1] < 2.0  # the crossing, interpolated
    assert np.all(np.abs(np.concatenate([west, east])[:, 0]) <= 180.0)


def test_kml_parses_with_the_track_and_placemarks():
    text = track_kml(_arrays(np.linspace(0.0, 5.0, 6), np.linspace(0.0, 1.0, 6)), name="a <flight> & \"its\" 'name'", target=(1.0, 5.5))
    root = ET.fromstring(text.encode())
    ns = {"k": "http://www.opengis.net/kml/2.2"}
    names = [e.text for e in root.iterfind(".//k:Placemark/k:name", ns)]
    assert names == ["track", "start", "end", "target"]
    assert root.find(".//k:Document/k:name", ns).text == "a <flight> & \"its\" 'name'"
    line = root.find(".//k:LineString/k:coordinates", ns).text.split()
    assert len(line) == 6 and line[0].split(",")[:2] == ["0.000000000", "0.000000000"]


def test_trajectory_table_has_units_and_wrapped_angles():
    arrays = _arrays([190.0, 200.0, 210.0], [10.0, 11.0, 12.0])
    header, rows = trajectory_table(arrays)
    assert header[:4] == ["t_s", "altitude_m", "longitude_deg", "latitude_deg"]
    assert all("_" in h or h == "mach" for h in header)  # a unit in every name
    table = dict(zip(header, rows.T))
    np.testing.assert_allclose(table["longitude_deg"], [-170.0, -160.0, -150.0])
    assert np.all((table["heading_deg"] >= 0.0) & (table["heading_deg"] < 360.0))
    buffer = io.StringIO()
    csv.writer(buffer).writerows([header, *rows.tolist()])
    back = list(csv.DictReader(io.StringIO(buffer.getvalue())))
    assert len(back) == 3 and math.isclose(float(back[1]["latitude_deg"]), 11.0)


R_EARTH_M = 6_378_137.0


def test_ground_point_of_a_downrange_and_crossrange_inverts_the_measurement():
    """Heading East on the equator, downrange is longitude and crossrange (to the right:
    South) minus latitude, times the radius; elsewhere the inverse and the forward
    measurement agree to rounding (1e-6 m on 2,000 km)."""
    lon, lat = lonlat_of_downrange_crossrange(0.3, 0.0, math.pi / 2, [100e3, 1000e3], [0.0, 0.0], R_EARTH_M)
    np.testing.assert_allclose(lon, 0.3 + np.array([100e3, 1000e3]) / R_EARTH_M, rtol=0, atol=1e-15)
    lon, lat = lonlat_of_downrange_crossrange(0.3, 0.0, math.pi / 2, 0.0, 50e3, R_EARTH_M)
    assert float(lat) == pytest.approx(-50e3 / R_EARTH_M, rel=1e-12) and float(lon) == pytest.approx(0.3, abs=1e-15)
    rng = np.random.default_rng(3)
    down, cross = rng.uniform(-2e6, 2e6, 50), rng.uniform(-5e5, 5e5, 50)
    lon, lat = lonlat_of_downrange_crossrange(2.96, -0.35, 1.22, down, cross, R_EARTH_M)
    d, c = downrange_crossrange_m(2.96, -0.35, 1.22, lon, lat, R_EARTH_M)
    np.testing.assert_allclose(d, down, atol=1e-6)
    np.testing.assert_allclose(c, cross, atol=1e-6)


def test_footprint_geojson_and_kml_hold_the_landings_and_a_closed_counter_clockwise_ellipse():
    rng = np.random.default_rng(5)
    down, cross = rng.normal(1.8e6, 40e3, 500), rng.normal(0.0, 4e3, 500)
    ellipse = footprint_ellipse(down, cross, 3.0)
    d, c = ellipse_outline_m(ellipse)
    # The outline is the ellipse: every point at Mahalanobis distance 3 from the centre.
    rel = np.stack([d - ellipse["centre_downrange_m"], c - ellipse["centre_crossrange_m"]])
    m2 = np.einsum("in,ij,jn->n", rel, np.linalg.inv(np.asarray(ellipse["covariance_m2"])), rel)
    np.testing.assert_allclose(m2, 9.0, rtol=1e-9)
    entry = (math.radians(175.0), math.radians(-20.0), math.radians(70.0))  # lands across the antimeridian
    lon, lat = (np.degrees(x) for x in lonlat_of_downrange_crossrange(*entry, down, cross, R_EARTH_M))
    ring_lon, ring_lat = (np.degrees(x) for x in lonlat_of_downrange_crossrange(*entry, d, c, R_EARTH_M))
    centre = np.degrees(lonlat_of_downrange_crossrange(*entry, ellipse["centre_downrange_m"],
                                                       ellipse["centre_crossrange_m"], R_EARTH_M))
    doc = footprint_geojson(lon, lat, np.column_stack([ring_lon, ring_lat]), centre, {"n_sigma": 3.0},
                            target=(-15.0, 195.0))
    landings, polygon, mid, target = doc["features"]
    points = np.asarray(landings["geometry"]["coordinates"])
    assert points.shape == (500, 2) and np.all((points[:, 0] >= -180.0) & (points[:, 0] < 180.0))
    ring = np.asarray(polygon["geometry"]["coordinates"][0])
    assert np.array_equal(ring[0], ring[-1])
    x, y = ring[:, 0], ring[:, 1]
    assert np.sum(x[:-1] * y[1:] - x[1:] * y[:-1]) > 0.0  # counter-clockwise: RFC 7946 section 3.1.6
    # Continuous about the centre (no 360-degree jump inside the ring).
    assert np.max(np.abs(np.diff(x))) < 1.0
    assert mid["geometry"]["coordinates"][0] == pytest.approx((centre[0] + 180.0) % 360.0 - 180.0)
    assert target["geometry"]["coordinates"] == pytest.approx([195.0 - 360.0, -15.0])
    root = ET.fromstring(footprint_kml(lon, lat, np.column_stack([ring_lon, ring_lat]), centre, target=(-15.0, 195.0)))
    ns = {"k": "http://www.opengis.net/kml/2.2"}
    names = [e.text for e in root.iterfind(".//k:Placemark/k:name", ns)]
    assert names == ["landings", "footprint ellipse", "footprint centre", "target"]
    assert len(root.findall(".//k:Placemark/k:MultiGeometry/k:Point", ns)) == 500
