"""The API's unit convention and its boundary checks: schedules in radians (degrees by
:meth:`Schedule.from_degrees`, likely-degree input refused), the initial state checked
(shape, finiteness, positive speed and mass) before anything is traced, tracers left
unchecked; and an ascent config's aerodynamics under the entry configs' name."""

from __future__ import annotations

import copy
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from edla_jax.config import ConfigError, parse_ascent_config, read_toml
from edla_jax.guidance import simulate_guided
from edla_jax.models import ConstantAero, Exponential, Planet, SuttonGraves, Vehicle
from edla_jax.simulation import (
    ControlSchedules,
    EntryProblem,
    PhasedProblem,
    Schedule,
    Termination,
    check_initial_state,
    constant_controls,
    simulate,
    simulate_fixed_step,
    simulate_phases,
)
from helpers import CONFIGS

GOOD_STATE = [120e3, 0.0, 0.0, 7500.0, math.radians(-5.0), math.radians(90.0), 1000.0]
LAYOUT = r"\[h_m, lon_rad, lat_rad, v_mps, gamma_rad, psi_rad, m_kg\]"


def _problem(state=GOOD_STATE) -> EntryProblem:
    return EntryProblem(
        planet=Planet(radius_m=6.371e6, mu_m3_s2=3.986004418e14, omega_rad_s=0.0),
        atmosphere=Exponential(rho0_kg_m3=1.225, scale_height_m=7200.0),
        vehicle=Vehicle(1000.0, 1.0, ConstantAero(0.0, 1.0), SuttonGraves(1.7415e-4, 1.0)),
        controls=constant_controls(),
        initial_state=jnp.asarray(state, dtype=float),
        termination=Termination(altitude_m=20e3, max_time_s=400.0),
    )


# --- schedules -----------------------------------------------------------------------


def test_from_degrees_is_the_radian_schedule():
    by_degrees = Schedule.from_degrees([55.0, 65.0, -70.0], 0.0, 300.0, -80.0, 80.0, interpolation="cubic")
    by_radians = Schedule(np.radians([55.0, 65.0, -70.0]), 0.0, 300.0, math.radians(-80.0), math.radians(80.0),
                          interpolation="cubic")
    for name in ("values_rad", "lower_rad", "upper_rad"):
        np.testing.assert_allclose(getattr(by_degrees, name), getattr(by_radians, name), rtol=1e-15)
    t = jnp.linspace(-10.0, 310.0, 17)
    np.testing.assert_allclose(jax.vmap(by_degrees)(t), jax.vmap(by_radians)(t), rtol=1e-15)
    assert by_degrees.interpolation == "cubic"


@pytest.mark.parametrize("kwargs, name", [
    ({"values_rad": [55.0, 65.0]}, "values_rad"),
    ({"values_rad": [0.5], "lower_rad": -180.0, "upper_rad": 180.0}, "lower_rad"),
    ({"values_rad": [0.5], "upper_rad": 90.0}, "upper_rad"),
])
def test_a_schedule_in_degrees_is_refused_with_the_way_out(kwargs, name):
    with pytest.raises(ValueError, match=rf"Schedule: {name} must be in radians.*from_degrees"):
        Schedule(**kwargs)


def test_a_full_turn_and_infinite_bounds_are_radians():
    s = Schedule([2.0 * math.pi, -2.0 * math.pi, 0.0])  # the threshold itself is accepted
    assert float(s.upper_rad) == math.inf


def test_traced_schedule_values_are_not_checked():
    # Under vmap and jit the nodes are tracers: no check, so a batch traces as before.
    out = jax.vmap(lambda v: Schedule(v)(0.0))(jnp.array([[100.0], [0.5]]))
    np.testing.assert_allclose(out, [100.0, 0.5])
    assert float(jax.jit(lambda v: Schedule(v)(0.0))(jnp.array([100.0]))) == 100.0


# --- the initial state ---------------------------------------------------------------


BAD_STATES = {
    "six elements": (GOOD_STATE[:6], r"expected shape \(7,\), " + LAYOUT + r", got shape \(6,\)"),
    "a batch": ([GOOD_STATE, GOOD_STATE], r"expected shape \(7,\)"),
    "nan speed": (GOOD_STATE[:3] + [math.nan] + GOOD_STATE[4:], r"v_mps not finite"),
    "infinite altitude": ([math.inf] + GOOD_STATE[1:], r"h_m not finite"),
    "zero speed": (GOOD_STATE[:3] + [0.0] + GOOD_STATE[4:], r"v_mps \(index 3 of " + LAYOUT + r"\) must be > 0"),
    "negative mass": (GOOD_STATE[:6] + [-1.0], r"m_kg .* must be > 0, got -1"),
}


@pytest.mark.parametrize("case", BAD_STATES)
def test_the_integrators_refuse_a_bad_state_before_tracing(case):
    state, message = BAD_STATES[case]
    # tree_at bypasses the constructor's check: the integrators check again.
    problem = eqx.tree_at(lambda p: p.initial_state, _problem(), jnp.asarray(state, dtype=float))
    for name, fly in (
        ("simulate", lambda: simulate(problem)),
        ("simulate_fixed_step", lambda: simulate_fixed_step(problem, 1.0)),
        ("simulate_guided", lambda: simulate_guided(problem, None)),
        ("simulate_phases", lambda: simulate_phases(PhasedProblem(problem, ()))),
    ):
        where = f"{name}: problem.entry.initial_state" if name == "simulate_phases" else f"{name}: problem.initial_state"
        with pytest.raises(ValueError, match=rf"^{where}: .*{message}"):
            fly()


@pytest.mark.parametrize("case", [c for c in BAD_STATES if c != "a batch"])
def test_the_problem_refuses_a_bad_state(case):
    state, message = BAD_STATES[case]
    with pytest.raises(ValueError, match=rf"^EntryProblem: initial_state: .*{message}"):
        _problem(state)


def test_a_traced_state_is_not_checked():
    bad = jnp.asarray(GOOD_STATE[:6] + [-1.0])
    # Values are not checked under jit or vmap (the shape of the one state still is).
    assert jax.jit(lambda s: (check_initial_state(s), s[6])[1])(bad) == -1.0
    masses = jax.vmap(lambda s: _problem(s).initial_state[6])(jnp.stack([bad, jnp.asarray(GOOD_STATE)]))
    np.testing.assert_array_equal(masses, [-1.0, 1000.0])
    # A problem built with a leading batch axis is accepted (it is vmapped afterwards).
    assert _problem([GOOD_STATE, GOOD_STATE]).initial_state.shape == (2, 7)
    with pytest.raises(ValueError, match=r"expected shape \(7,\)"):
        jax.jit(check_initial_state)(jnp.zeros(6))


# --- the ascent config's aerodynamics ------------------------------------------------


def test_an_ascent_config_reads_vehicle_aero_and_the_old_aero_with_a_notice(capsys):
    raw = read_toml(CONFIGS / "saturn_v.toml")
    canonical = parse_ascent_config(copy.deepcopy(raw), source="saturn_v.toml")
    assert capsys.readouterr().err == ""
    old = {k: v for k, v in raw.items() if k != "vehicle"}
    old["aero"] = raw["vehicle"]["aero"]
    deprecated = parse_ascent_config(old, source="old.toml")
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("old.toml: key 'aero': deprecated") and "[vehicle.aero]" in err
    assert deprecated.aero == canonical.aero == canonical.vehicle.aero
    both = copy.deepcopy(raw)
    both["aero"] = raw["vehicle"]["aero"]
    with pytest.raises(ConfigError, match=r"^both\.toml: key 'aero': .*not both"):
        parse_ascent_config(both, source="both.toml")
    wrong = copy.deepcopy(raw)
    wrong["vehicle"]["mass_kg"] = 1.0
    with pytest.raises(ConfigError, match=r"vehicle\.mass_kg"):
        parse_ascent_config(wrong, source="wrong.toml")


def test_config_angles_beyond_a_full_turn_are_config_errors():
    from edla_jax.config import parse_config

    raw = read_toml(CONFIGS / "apollo10.toml")
    raw["controls"]["bank_deg"]["values"] = [400.0]
    with pytest.raises(ConfigError, match=r"controls\.bank_deg\.values.*\[-360, 360\]"):
        parse_config(raw, source="apollo10.toml")
