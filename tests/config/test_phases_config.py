"""The ``[[phases]]`` and ``[[parachutes]]`` tables: the shipped flights to the ground
build the phases they describe, bad tables are one-line errors naming the key, and the
command flies a small flight to the ground with its descent figure and landing report."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from edla_jax.cli import main
from edla_jax.config import ConfigError, build_phased_problem, load_config, parse_config, read_toml

ROOT = Path(__file__).resolve().parents[2]


def test_shipped_flights_to_the_ground_build_their_phases():
    msl = build_phased_problem(load_config(ROOT / "configs" / "msl_to_ground.toml"))
    assert msl.phase_names == ("entry", "parachute", "heat_shield_jettison")
    assert [p.trigger.quantity for p in msl.phases] == ["mach", "time"]
    assert float(msl.phases[1].jettison_kg) == 400.0
    (dgb,) = msl.parachutes
    assert (dgb.opens, dgb.released, float(dgb.drag_area_m2)) == (1, None, 218.0)
    assert float(msl.entry.termination.altitude_m) == -4400.0
    stardust = build_phased_problem(load_config(ROOT / "configs" / "stardust_to_ground.toml"))
    drogue, main_chute = stardust.parachutes
    assert (drogue.opens, drogue.released, main_chute.opens) == (1, 2, 2)
    # A phase without its own aero flies the one before it.
    assert stardust.phases[1].vehicle.aero is stardust.phases[0].vehicle.aero


def _config(**changes):
    data = read_toml(ROOT / "configs" / "stardust_to_ground.toml")
    for key, value in changes.items():
        data[key] = value
    return data


@pytest.mark.parametrize("changes, key, expected", [
    (dict(phases=[{"name": "chute", "trigger": "density", "value": 1.0}]), "phases[0].trigger", "expected one of"),
    (dict(phases=[{"name": "chute", "trigger": "mach"}]), "phases[0].value", "missing"),
    (dict(phases=[{"name": "chute", "trigger": "mach", "value": 1.4, "delay": 2.0}]), "phases[0].delay", "delay_s"),
    (dict(phases=[{"name": "a", "trigger": "mach", "value": 1.4}, {"name": "a", "trigger": "altitude", "value": 3e3}],
          parachutes=[]), "phases[1].name", "no other phase"),
    (dict(parachutes=[{"name": "x", "drag_area_m2": 1.0, "opens": "nowhere"}]), "parachutes[0].opens", "['drogue', 'main']"),
    (dict(parachutes=[{"name": "x", "drag_area_m2": 1.0, "opens": "main", "released": "drogue"}]),
     "parachutes[0].released", "after the one it opens with"),
    (dict(parachutes=[{"name": "x", "drag_area_m2": 1.0, "opens": "main", "mach_window": [2.0, 1.0]}]),
     "parachutes[0].mach_window", "low <= high"),
    (dict(phases=[{"name": "chute", "trigger": "time", "value": 5.0, "jettison_kg": 50.0}], parachutes=[]),
     "phases", "below the entry mass"),
])
def test_bad_tables_are_one_line_errors_naming_the_key(changes, key, expected):
    with pytest.raises(ConfigError) as err:
        build_phased_problem(parse_config(_config(**changes), source="flight.toml"))
    assert err.value.key == key and expected in str(err.value) and "\n" not in str(err.value)


def test_parachutes_need_phases():
    data = _config()
    del data["phases"]
    with pytest.raises(ConfigError, match="parachutes"):
        build_phased_problem(parse_config(data, source="flight.toml"))


_SMALL = """
[planet]
preset = "earth"
[atmosphere]
model = "exponential"
rho0_kg_m3 = 1.225
scale_height_m = 7200.0
temperature_K = 250.0
[dynamics]
model = "nonrotating"
[vehicle]
mass_kg = 46.0
reference_area_m2 = 0.5189
nose_radius_m = 0.23
[vehicle.aero]
model = "constant"
drag_coefficient = 1.0
[initial]
altitude_m = 30000.0
speed_mps = 900.0
flight_path_deg = -30.0
[[phases]]
name = "chute"
trigger = "mach"
value = 1.2
jettison_kg = 1.0
[[parachutes]]
name = "chute"
drag_area_m2 = 5.0
inflation_time_s = 1.0
opens = "chute"
mach_window = [0.2, 1.0]
[simulation]
save_dt_s = 5.0
[termination]
altitude_m = 1000.0
max_time_s = 3000.0
"""


@pytest.mark.slow
def test_simulate_flies_to_the_ground_and_reports_the_landing(tmp_path, capsys):
    config = tmp_path / "small.toml"
    config.write_text(_SMALL)
    out = tmp_path / "out"
    assert main(["simulate", str(config), "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "landed in phase 'chute'" in printed and "OUTSIDE ITS WINDOW" in printed  # Mach 1.2 > 1.0
    summary = json.loads((out / "summary.json").read_text())
    landing, (chute,) = summary["landing"], summary["parachutes"]
    assert summary["status"] == "altitude_reached" and landing["phase"] == "chute"
    assert landing["mass_kg"] == 45.0 and chute["window_violated"] and chute["open_mach"] == pytest.approx(1.2)
    rho = 1.225 * math.exp(-1000.0 / 7200.0)
    g = 3.986004418e14 / (6371000.0 + 1000.0) ** 2
    terminal = math.sqrt(2.0 * 45.0 * g / (rho * (5.0 + 0.5189)))
    assert landing["speed_mps"] == pytest.approx(terminal, rel=5e-3)
    arrays = np.load(out / "trajectory.npz")
    assert set(np.unique(arrays["phase"])) == {0.0, 1.0} and np.all(np.diff(arrays["phase"]) >= 0)
    assert (out / "descent.png").stat().st_size > 0


def test_guidance_and_phases_are_refused_before_anything_runs(tmp_path):
    data = _config()
    data["guidance"] = {"law": "predictor_corrector"}
    from edla_jax.jobs import run_simulate

    with pytest.raises(ConfigError, match="guidance"):
        run_simulate(parse_config(data, source="flight.toml"))
