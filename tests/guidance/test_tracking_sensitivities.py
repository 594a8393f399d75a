"""The reference-tracking law's sensitivities F1-F3, taken by forward-mode differentiation
of the onboard prediction, against central differences of the same prediction flown from
perturbed states.

F2 = dR/dD and F3 = dR/d(dh/dt) are not derivatives along a state coordinate: they map a
change of the observed (drag, altitude rate) at fixed energy to a change of the range
flown. They are checked as that map: for a change of altitude (at fixed energy, so the
speed follows) and, separately, of flight-path angle, the central-difference change of
the predicted range must equal ``F2 dD + F3 d(dh/dt)`` with the central-difference
changes of the drag and altitude rate. F1 = dR/d(L/D)_v is checked against a central
difference in the vertical-L/D offset of the rest of the flight.
"""

from __future__ import annotations

import importlib
import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from edla_jax import guidance as G
from edla_jax.dynamics import GAMMA, LAT, LON, H, V
from edla_jax.guidance.reference_tracking import VerticalLiftProfile, _node_sensitivities
from edla_jax.models import great_circle_angle_rad
from edla_jax.simulation import specific_energy_J_kg

# The predictor's step: the derivatives and the differences must be those of the same
# discrete prediction. Half a second rather than the law's 2 s, for the kinks (below).
DT_S, MAX_STEPS = 0.5, 4000

#: (altitude m, speed m/s, flight-path angle deg): early, mid and late states of a
#: lifting Apollo entry, inside the energies the reference tabulates.
NODES = ((62_000.0, 9_500.0, -1.0), (55_000.0, 6_500.0, -0.5), (40_000.0, 3_000.0, -1.5))

# The discrete prediction is piecewise smooth: the vertical-L/D table is linear between
# its energy nodes, the terminal crossing is interpolated within the last step, and the
# RK4 steps pass over these kinks at points that move with the input. At these nodes the
# range moves by kilometres per 1e-5 of vertical L/D, across many kinks. Central
# differences at steps that span many kinks give the slope of the trend; forward mode
# gives the slope between kinks, which differs from it by an amount of order the step:
# at node 0 with the law's 2 s step, 0.65 % on one reference flight and 1.1 % on another
# (the kinks are where the reference's table has its nodes), 0.15 % at 0.5 s. The bound is
# 1 %: a wrong map from (h, gamma) to (D, dh/dt), a missing term or a sign error is an
# error of order one.
STEP_H_M, STEP_GAMMA_RAD, STEP_OFFSET = 10.0, 1e-4, 1e-4
RELATIVE = 1e-2


@pytest.fixture(scope="module")
def sensitivity_case(apollo, apollo_target, tracking_law):
    model = tracking_law.model
    planet = model.planet
    base = jnp.asarray(apollo.initial_state)
    states = [base.at[H].set(h).at[V].set(v).at[GAMMA].set(math.radians(g)) for h, v, g in NODES]
    lift_drag = float(jnp.divide(*model.lift_drag_mps2(states[1])))
    energies, vertical = tracking_law.energy_J_kg, tracking_law.vertical_lift_drag

    def at(state, dh, dgamma):
        e = specific_energy_J_kg(state, planet)
        h = state[H] + dh
        v = jnp.sqrt(2.0 * (e + planet.mu_m3_s2 / (planet.radius_m + h)))
        return state.at[H].set(h).at[V].set(v).at[GAMMA].add(dgamma)

    def flown(state, offset):
        profile = VerticalLiftProfile(model.alpha, energies, vertical, offset, lift_drag, jnp.asarray(1.0))
        final, _ = G.predict_final_state(model, 0.0, state, profile, apollo_target, DT_S, MAX_STEPS)
        return planet.radius_m * great_circle_angle_rad(state[LAT], state[LON], final[LAT], final[LON])

    def observed(state):
        return jnp.stack([model.lift_drag_mps2(state)[1], state[V] * jnp.sin(state[GAMMA])])

    @jax.jit
    def case(state):
        exact = _node_sensitivities(model, apollo_target, energies, vertical, lift_drag, state, DT_S, MAX_STEPS)
        diffs = []
        for dh, dg in ((STEP_H_M, 0.0), (0.0, STEP_GAMMA_RAD)):
            plus, minus = at(state, dh, dg), at(state, -dh, -dg)
            diffs.append((flown(plus, 0.0) - flown(minus, 0.0), observed(plus) - observed(minus)))
        d_offset = (flown(state, STEP_OFFSET) - flown(state, -STEP_OFFSET)) / (2 * STEP_OFFSET)
        return exact, diffs, d_offset, flown(state, 0.0)

    return [jax.device_get(case(s)) for s in states]


@pytest.mark.parametrize("node", range(len(NODES)))
@pytest.mark.slow  # finite-difference flights of the tracking law's gains, a program of their own
def test_F2_F3_map_the_observed_drag_and_altitude_rate_to_the_range_as_differences_do(sensitivity_case, node):
    (f2, f3, _f1, _d, _h_dot), diffs, _, range_m = sensitivity_case[node]
    assert range_m > 100e3  # a real prediction, hundreds of km of flight
    for d_range, (d_drag, d_h_dot) in diffs:
        linear = f2 * d_drag + f3 * d_h_dot
        assert abs(d_range) > 1.0, "the perturbation must move the range measurably"
        assert linear == pytest.approx(d_range, rel=RELATIVE), (node, d_range, linear)


@pytest.mark.parametrize("node", range(len(NODES)))
@pytest.mark.slow  # finite-difference flights of the tracking law's gains, a program of their own
def test_F1_is_the_range_per_vertical_lift_drag_offset(sensitivity_case, node):
    (_f2, _f3, f1, _d, _h_dot), _, d_offset, _ = sensitivity_case[node]
    assert f1 > 0  # more vertical lift, more range
    assert f1 == pytest.approx(d_offset, rel=RELATIVE)


def test_the_law_s_tables_are_finite_and_signed_as_the_physics_says(tracking_law):
    law = tracking_law
    for table in (law.range_per_drag_s2, law.range_per_altitude_rate_s, law.range_per_vertical_lift_drag_m):
        assert np.all(np.isfinite(np.asarray(table)))
    # More drag at the same energy: less range; more lift (vertical L/D): more range.
    assert np.median(np.asarray(law.range_per_drag_s2)) < 0
    assert np.all(np.asarray(law.range_per_vertical_lift_drag_m)[:-1] > 0)


def test_building_the_law_again_reuses_the_compiled_programs(apollo, apollo_target, tracking_law, monkeypatch):
    # The fixture's build compiled the reference flight, its tabulation and the node
    # sensitivities (the predictor's Jacobians at 200 nodes). Building the law again, with
    # another gain, runs those programs: it traces none of them again, and it gives the
    # same tables.
    module = importlib.import_module("edla_jax.guidance.reference_tracking")  # the package's name is the function

    traced = []
    sensitivities = module._node_sensitivities
    monkeypatch.setattr(module, "_node_sensitivities", lambda *args: traced.append(1) or sensitivities(*args))
    again = G.reference_tracking(apollo, apollo_target, gain=3.0)
    assert traced == []
    assert float(again.gain) == 3.0
    for name in ("energy_J_kg", "range_m", "range_per_drag_s2", "range_per_altitude_rate_s",
                 "range_per_vertical_lift_drag_m", "vertical_lift_drag"):
        np.testing.assert_array_equal(getattr(again, name), getattr(tracking_law, name), err_msg=name)
