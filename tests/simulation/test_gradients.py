"""Gradients through the simulation against central finite differences (float64).

The outputs are quantities taken at the terminating event (final time, final state) and
path peaks. An event-ended trajectory's final state depends on the parameters both
directly and through the event time; the derivative of the *terminal altitude* of a run
that ends on an altitude event must therefore be exactly zero, and the derivative of
the final time must match finite differences. Freezing the state at the first step past
the event gets both wrong (by hundreds of m/s per radian in the final speed).

Tolerances: the solves use rtol = atol = 1e-13. The adaptive solver's step sequence
changes with the parameters, which puts noise of ~rtol/delta into finite differences
(measured: at rtol 1e-12 and delta 1 m, d t_final/d h0 is off by 3e-6; at 1e-13, by
3e-7), while the gradient itself is the same at 1e-10, 1e-12 and 1e-13 to 1e-10. The check is rel 1e-5 where the function is
smooth, as the issue asks.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from edla_jax.models.aero import ConstantAero
from edla_jax.models.atmosphere import Exponential
from edla_jax.simulation.controls import ControlSchedules, Schedule
from edla_jax.models.heating import SuttonGraves
from edla_jax.models.planet import EARTH
from edla_jax.simulation import (
    TrajectoryStatus,
    EntryProblem,
    SolverSettings,
    Termination,
    simulate,
)
from edla_jax.models.vehicle import Vehicle

OUTPUT_NAMES = (
    "t_final_s", "h_m", "lon_rad", "lat_rad", "v_mps", "gamma_rad", "psi_rad",
    "peak_load_factor_g", "peak_heat_rate_W_m2", "peak_dynamic_pressure_Pa", "heat_load_J_m2",
)


def capsule(end: str) -> EntryProblem:
    """A lifting capsule (Apollo-like) entering at 7.8 km/s, -4 deg, on a rotating Earth with a
    three-node bank schedule; ends on an altitude event or a speed event. Its load
    factor has one dominant peak (4.7 g; the second, after the loft, is 2.7 g), so the
    peak is a smooth function of the parameters."""
    termination = (
        Termination(altitude_m=30_000.0, speed_mps=0.0, skip_altitude_m=130_000.0, max_time_s=800.0)
        if end == "altitude"
        else Termination(altitude_m=0.0, speed_mps=2_000.0, skip_altitude_m=130_000.0, max_time_s=800.0)
    )
    return EntryProblem(
        planet=EARTH,
        atmosphere=Exponential(rho0_kg_m3=1.225, scale_height_m=7200.0),
        vehicle=Vehicle(
            mass_kg=5500.0,
            reference_area_m2=12.0,
            aero=ConstantAero(lift_coefficient=0.4, drag_coefficient=1.25),
            heating=SuttonGraves(k=1.7415e-4, nose_radius_m=4.7),
        ),
        controls=ControlSchedules(
            alpha=Schedule(0.0),
            bank=Schedule(jnp.radians(jnp.array([40.0, 60.0, 20.0])), start=0.0, end=400.0),
        ),
        initial_state=jnp.array([120_000.0, 0.3, 0.2, 7800.0, jnp.radians(-4.0), jnp.radians(70.0), 5500.0]),
        termination=termination,
        settings=SolverSettings(dynamics="rotating", rtol=1e-13, atol=1e-13, save_dt_s=1.0),
    )


# The parameters differentiated: initial state, vehicle, control nodes, a density
# constant. Each is (the pytree leaf, the index into it or None).
PARAMETERS = {
    "gamma0": (lambda p: p.initial_state, 4),
    "v0": (lambda p: p.initial_state, 3),
    "h0": (lambda p: p.initial_state, 0),
    "psi0": (lambda p: p.initial_state, 5),
    "mass": (lambda p: p.vehicle.mass_kg, None),
    "drag_coefficient": (lambda p: p.vehicle.aero.drag_coefficient, None),
    "lift_coefficient": (lambda p: p.vehicle.aero.lift_coefficient, None),
    "bank_node_0": (lambda p: p.controls.bank.values_rad, 0),
    "bank_node_1": (lambda p: p.controls.bank.values_rad, 1),
    "rho0": (lambda p: p.atmosphere.rho0_kg_m3, None),
    "h_end": (lambda p: p.termination.altitude_m, None),
}


def _value(problem, name):
    leaf, index = PARAMETERS[name]
    return leaf(problem) if index is None else leaf(problem)[index]


def _set(problem, theta):
    """Add the perturbation vector ``theta`` to the parameters of PARAMETERS."""
    for k, (leaf, index) in enumerate(PARAMETERS.values()):
        new = leaf(problem) + theta[k] if index is None else leaf(problem).at[index].add(theta[k])
        problem = eqx.tree_at(leaf, problem, new)
    return problem


def _outputs_and_status(theta, problem):
    traj = simulate(_set(problem, theta))
    f = traj.final_state
    outputs = jnp.stack(
        [traj.t_final_s, f[0], f[1], f[2], f[3], f[4], f[5], traj.peak_load_factor_g,
         traj.peak_heat_rate_W_m2, traj.peak_dynamic_pressure_Pa, traj.heat_load_J_m2]
    )
    return outputs, traj.status


# The speed-ended case differentiates the same event machinery through another event
# function; its reverse-mode program alone takes a minute to trace and compile on two
# cores, so it runs under -m slow.
@pytest.fixture(scope="module", params=["altitude", pytest.param("speed", marks=pytest.mark.slow)])
def case(request):
    problem = capsule(request.param)
    theta0 = jnp.zeros(len(PARAMETERS))
    # One compiled program, the forward flight and its reverse pass (the cotangent an
    # argument), gives the status, the values, the Jacobian row by row and the
    # differences: a second program for the forward flight alone would cost a trace and
    # compile of its own, where running the reverse pass beside each difference's flight
    # costs milliseconds. Row by row is cheaper to trace and compile than jacrev's pass
    # vmapped over the cotangents.
    def flight_and_row(theta, prob, cotangent):
        values, pullback, status = jax.vjp(lambda t: _outputs_and_status(t, prob), theta, has_aux=True)
        return values, status, pullback(cotangent)[0]

    program = jax.jit(flight_and_row)
    eye_out = np.eye(len(OUTPUT_NAMES))
    no_cotangent = jnp.zeros(len(OUTPUT_NAMES))
    values, status, _ = program(theta0, problem, no_cotangent)
    status = int(status)
    # Steps: 1e-5 rad for angles, 1e-5 of the value for the others. Smaller steps let
    # the adaptive solver's noise (~rtol / step) dominate; larger ones the O(step^2)
    # truncation: measured on d t_final / d gamma0, steps of 1e-5 to 1e-6 agree with the
    # (tolerance-independent) gradient to 5e-7 at rtol 1e-13.
    angles = {"gamma0", "psi0", "bank_node_0", "bank_node_1"}
    sizes = {name: abs(float(_value(problem, name))) for name in PARAMETERS}
    steps = np.array([1e-5 if name in angles else 1e-5 * (sizes[name] or 1e3) for name in PARAMETERS])
    jac = np.stack([program(theta0, problem, jnp.asarray(eye_out[i]))[2] for i in range(len(OUTPUT_NAMES))])
    eye = np.eye(len(PARAMETERS))
    plus = np.stack([program(jnp.asarray(steps[k] * eye[k]), problem, no_cotangent)[0] for k in range(len(steps))])
    minus = np.stack([program(jnp.asarray(-steps[k] * eye[k]), problem, no_cotangent)[0] for k in range(len(steps))])
    fd = ((plus - minus) / (2.0 * steps[:, None])).T  # (outputs, parameters)
    return request.param, status, np.asarray(jac), np.asarray(fd), np.asarray(values)


def test_cases_end_on_their_event(case):
    end, status, *_ = case
    assert status == (TrajectoryStatus.altitude_reached if end == "altitude" else TrajectoryStatus.speed_reached)


def test_gradients_match_central_differences(case):
    end, _, jac, fd, values = case
    for i, name in enumerate(OUTPUT_NAMES):
        for j, param in enumerate(PARAMETERS):
            g, d = jac[i, j], fd[i, j]
            # The terminal value of the event variable is fixed by the event: its true
            # derivative is zero, checked absolutely below.
            if (end, name) in (("altitude", "h_m"), ("speed", "v_mps")):
                continue
            # Scale for derivatives that are (nearly) zero: the output's size divided by
            # the parameter's, times 1e-7.
            floor = 1e-7 * (abs(values[i]) + 1e-3) / max(abs(float(_value(capsule(end), param))), 1e-3)
            assert abs(g - d) <= 1e-5 * abs(d) + floor, f"d {name} / d {param}: grad {g:.9e}, FD {d:.9e}"


def test_event_variable_has_zero_gradient(case):
    """The final altitude of an altitude-ended run (the final speed of a speed-ended run)
    is the threshold itself: no parameter changes it."""
    end, _, jac, _, values = case
    i = OUTPUT_NAMES.index("h_m" if end == "altitude" else "v_mps")
    assert values[i] == pytest.approx(30_000.0 if end == "altitude" else 2_000.0, rel=1e-9)
    # ... except the threshold itself: d h_final / d h_end = 1.
    j_end = list(PARAMETERS).index("h_end")
    others = np.delete(jac[i], j_end)
    scale = np.delete(np.abs(jac).max(axis=0), j_end)
    assert np.all(np.abs(others) < 1e-6 * scale + 1e-9), jac[i]
    assert jac[i, j_end] == pytest.approx(1.0 if end == "altitude" else 0.0, abs=1e-9)


def test_event_time_gradient_is_not_the_frozen_state_gradient(case):
    """Guard against freezing the state at the step past the event: the event-time
    sensitivity is large (seconds per degree of entry angle) and must be captured."""
    end, _, jac, fd, _ = case
    j = list(PARAMETERS).index("gamma0")
    i = OUTPUT_NAMES.index("t_final_s")
    assert abs(fd[i, j]) > 100.0  # s/rad: the entry angle moves the end by minutes
    assert jac[i, j] == pytest.approx(fd[i, j], rel=1e-5)


def test_gradient_with_respect_to_the_threshold(case):
    """d t_final / d h_end = 1 / (dh/dt) at the event: the implicit-function result.
    (A speed-ended run does not depend on the altitude threshold at all.)"""
    end, _, jac, _, values = case
    g = jac[OUTPUT_NAMES.index("t_final_s"), list(PARAMETERS).index("h_end")]
    if end == "speed":
        assert g == 0.0
        return
    v, gamma = values[OUTPUT_NAMES.index("v_mps")], values[OUTPUT_NAMES.index("gamma_rad")]
    h_dot = v * np.sin(gamma)
    assert float(g) == pytest.approx(1.0 / float(h_dot), rel=1e-8)
