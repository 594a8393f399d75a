"""An oblate planet in a config: the presets and keys, the geodetic start, the outputs in
geodetic coordinates, and the commands that refuse an ellipsoid."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from edla_jax.cli import main
from edla_jax.config import ConfigError, build_initial_state, build_planet, parse_config, parse_dispersion, read_toml
from edla_jax.models.ellipsoid import geodetic_from_geocentric

ROOT = Path(__file__).resolve().parents[2]


def _stardust(**planet):
    data = read_toml(ROOT / "configs" / "stardust.toml")
    data["planet"] = planet
    return data


def test_presets_and_keys_build_the_oblate_planet():
    wgs84 = build_planet(parse_config(_stardust(preset="earth_wgs84")))
    assert wgs84.oblate and float(wgs84.radius_m) == 6378137.0
    assert wgs84.flattening == pytest.approx(1 / 298.257223563) and float(wgs84.j2) == pytest.approx(1.0826e-3, rel=1e-4)
    custom = build_planet(parse_config(_stardust(preset="earth", j2=1e-3, flattening=0.0)))
    assert not custom.oblate and float(custom.j2) == 1e-3


def test_the_start_is_geodetic():
    """latitude_deg and altitude_m are geodetic, the flight-path angle and heading in the
    ellipsoid's local frame: the state (geocentric) converts back to them."""
    data = _stardust(preset="earth_wgs84")
    data["initial"] = dict(data["initial"], frame="relative", latitude_deg=40.0, heading_deg=30.0)
    cfg = parse_config(data)
    planet = build_planet(cfg)
    state = np.asarray(build_initial_state(cfg))
    lat, h = geodetic_from_geocentric(float(planet.radius_m) + state[0], state[2], float(planet.radius_m), planet.flattening)
    assert float(h) == pytest.approx(cfg.initial.altitude_m, abs=1e-6)
    assert float(lat) == pytest.approx(math.radians(cfg.initial.latitude_deg), abs=1e-12)
    # The velocity's component along the ellipsoid's normal is v sin(gamma_geodetic).
    lat_c, gamma, psi = state[2], state[4], state[5]
    tilt = float(lat) - lat_c
    up_d = math.sin(tilt) * math.cos(gamma) * math.cos(psi) + math.cos(tilt) * math.sin(gamma)
    assert up_d == pytest.approx(math.sin(math.radians(cfg.initial.flight_path_deg)), abs=1e-12)


def test_a_geocentric_start_is_the_state_itself():
    data = _stardust(preset="earth_wgs84")
    data["initial"] = dict(data["initial"], frame="relative", latitude_deg=40.0, coordinates="geocentric")
    state = np.asarray(build_initial_state(parse_config(data)))
    assert state[0] == data["initial"]["altitude_m"] and state[2] == pytest.approx(math.radians(40.0), abs=1e-15)
    assert state[4] == pytest.approx(math.radians(data["initial"]["flight_path_deg"]), abs=1e-15)


@pytest.mark.parametrize("planet, key", [
    (dict(preset="earth", j2=0.5), "planet.j2"),
    (dict(preset="earth", flattening=-0.1), "planet.flattening"),
    (dict(preset="jupiter"), "planet.preset"),
])
def test_bad_planet_keys(planet, key):
    with pytest.raises(ConfigError) as err:
        parse_config(_stardust(**planet))
    assert err.value.key == key


def test_commands_that_fly_a_sphere_refuse_an_ellipsoid():
    data = read_toml(ROOT / "configs" / "msl_dispersion.toml")
    data["planet"] = {"preset": "mars_iau"}
    with pytest.raises(ConfigError) as err:
        parse_dispersion(parse_config(data, source="msl.toml"))
    assert err.value.key == "planet.flattening"
    # A start given as a radius is ambiguous over an ellipsoid: the altitude is asked for.
    data["initial"] = dict(data["initial"], radius_m=3.5e6)
    data["initial"].pop("altitude_m")
    with pytest.raises(ConfigError, match="geodetic"):
        parse_config(data, source="msl.toml")


@pytest.mark.slow
def test_a_flight_to_the_ground_over_the_ellipsoid_lands_at_geodetic_zero(tmp_path):
    config = tmp_path / "polar.toml"
    config.write_text("""
[planet]
preset = "earth_wgs84"
[atmosphere]
model = "exponential"
rho0_kg_m3 = 1.225
scale_height_m = 7200.0
temperature_K = 250.0
[vehicle]
mass_kg = 46.0
reference_area_m2 = 0.5189
nose_radius_m = 0.23
[vehicle.aero]
model = "constant"
drag_coefficient = 1.0
[initial]
altitude_m = 30000.0
latitude_deg = 75.0
speed_mps = 900.0
flight_path_deg = -30.0
heading_deg = 10.0
[[phases]]
name = "chute"
trigger = "mach"
value = 1.2
[[parachutes]]
name = "chute"
drag_area_m2 = 5.0
opens = "chute"
[simulation]
save_dt_s = 5.0
[termination]
altitude_m = 1000.0
max_time_s = 3000.0
""")
    out = tmp_path / "out"
    assert main(["simulate", str(config), "--out", str(out), "--no-plots"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    landing = summary["landing"]
    assert summary["status"] == "altitude_reached"
    assert landing["altitude_m"] == pytest.approx(1000.0, abs=1e-6)  # geodetic
    # At 75 deg the geocentric latitude is 0.09 deg below the geodetic one.
    assert 0.08 < landing["latitude_deg"] - landing["geocentric_latitude_deg"] < 0.10
    arrays = np.load(out / "trajectory.npz")
    assert arrays["geodetic_h_m"][0] == pytest.approx(30000.0, abs=1e-6)
    assert arrays["geodetic_h_m"][-1] == pytest.approx(1000.0, abs=1e-6)
    # The state's altitude is above the equatorial-radius sphere: ~20 km lower at 75 deg.
    assert arrays["h_m"][-1] < -18e3
