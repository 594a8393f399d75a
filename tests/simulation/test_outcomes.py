"""The outcome family and the status enumeration: every integrator reports the same
fields (final state, peaks with their times, heat load, status), the peak times are where
the physics puts them, and the status names, messages and opt-in ``throw`` work."""

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from edla_jax.simulation import (
    STATUS_NAMES,
    AbstractOutcome,
    FlightOutcome,
    Trajectory,
    TrajectoryStatus,
    simulate,
    simulate_fixed_step,
)
from edla_jax.theory.entry_theory import numeric as nm

DEG = math.pi / 180.0
V_ENTRY = 7500.0


# One program for the module's adaptive flights without ``throw``: the ballistic flight and
# the traced non-finite one of the throw test have the same structure, so they share it.
_jitted_simulate = jax.jit(simulate)


@pytest.fixture(scope="module")
def ballistic():
    """Allen–Eggers' exact limit (flat planet, no gravity, no lift, exponential air):
    peak deceleration at v_E e^(-1/2), peak stagnation heating (q ~ sqrt(rho) v^3) at
    v_E e^(-1/6), whatever the flight-path angle."""
    problem = nm.ballistic_problem(V_ENTRY, -30.0 * DEG, 100.0, altitude_entry_m=200e3, dynamics="flat", gravity=False,
                                   final_speed_mps=500.0, save_dt_s=0.5, max_time_s=600.0)
    return problem, _jitted_simulate(problem)


def _speed_at(traj: Trajectory, t: float) -> float:
    ok = np.asarray(traj.valid)
    return float(np.interp(t, np.asarray(traj.t_s)[ok], np.asarray(traj.state)[ok, 3]))


def test_every_integrator_returns_the_same_outcome_fields():
    fields = {"t_final_s", "final_state", "status", "num_steps", "heat_load_J_m2", "peak_heat_rate_W_m2",
              "peak_heat_rate_time_s", "peak_load_factor_g", "peak_load_factor_time_s", "peak_dynamic_pressure_Pa",
              "peak_dynamic_pressure_time_s"}
    for cls in (Trajectory, FlightOutcome):
        assert issubclass(cls, AbstractOutcome)
        assert fields <= set(cls.__dataclass_fields__), cls
    from edla_jax.optimise import TranscribedFlight

    assert issubclass(TranscribedFlight, AbstractOutcome) and fields <= set(TranscribedFlight.__dataclass_fields__)


def test_peak_times_are_where_allen_eggers_puts_them(ballistic):
    _, traj = ballistic
    assert traj.status == TrajectoryStatus.speed_reached
    # The speed at the reported times, interpolated on the 0.5 s grid (whose error at
    # these peaks, where dv/dt is largest, is below 1e-4 of v): 1e-3, the bar of the
    # closed-form checks.
    v_load = _speed_at(traj, float(traj.peak_load_factor_time_s))
    v_heat = _speed_at(traj, float(traj.peak_heat_rate_time_s))
    assert v_load / (V_ENTRY * math.exp(-0.5)) == pytest.approx(1.0, abs=1e-3)
    assert v_heat / (V_ENTRY * math.exp(-1.0 / 6.0)) == pytest.approx(1.0, abs=1e-3)
    # The dynamic pressure peaks with the drag deceleration (D = q S C_D, constant m).
    assert float(traj.peak_dynamic_pressure_time_s) == pytest.approx(float(traj.peak_load_factor_time_s), abs=1e-6)


def test_fixed_step_peak_times_agree_with_the_adaptive_ones(ballistic):
    problem, traj = ballistic
    fixed = eqx.filter_jit(lambda p: simulate_fixed_step(p, 0.25))(problem)
    assert isinstance(fixed, FlightOutcome)
    # The parabola vertex through three step points locates a peak to O(dt^2) of its
    # curvature's time scale (~10 s here): well within 0.05 s at dt = 0.25 s.
    for name in ("peak_heat_rate_time_s", "peak_load_factor_time_s", "peak_dynamic_pressure_time_s"):
        assert float(getattr(fixed, name)) == pytest.approx(float(getattr(traj, name)), abs=0.05), name


def test_status_names_messages_and_codes():
    assert STATUS_NAMES == TrajectoryStatus.names()
    assert all(s.message for s in TrajectoryStatus)
    assert TrajectoryStatus.name_of(np.int32(3)) == "skip_out"
    assert TrajectoryStatus.name_of(17) == "unknown_17"
    assert set(TrajectoryStatus.failures()) == {TrajectoryStatus.non_finite, TrajectoryStatus.solver_failure,
                                               TrajectoryStatus.invalid_input}


def test_throw_raises_on_a_failed_flight_and_only_then(ballistic):
    problem, _ = ballistic
    thrown = jax.jit(lambda p: simulate(p, throw=True).t_final_s)
    assert np.isfinite(float(thrown(problem)))
    broken = eqx.tree_at(lambda p: p.initial_state, problem, problem.initial_state.at[6].set(jnp.nan))
    # A concrete NaN mass is refused before tracing; a traced one is a status, or raises.
    with pytest.raises(ValueError, match="not finite"):
        simulate(broken)
    assert _jitted_simulate(broken).status == TrajectoryStatus.non_finite
    with pytest.raises(Exception, match="non_finite"):
        jax.block_until_ready(thrown(broken))
