"""Wind dispersions: the sampled profiles have the stated statistics, the fixed-step batch
integrator flies a wind as the adaptive solver does, and a Monte Carlo of a descent in a
dispersed wind spreads its landing points by the wind's spread times the descent time."""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from edla_jax.dispersion import Dispersion, WindPerturbation, build_dispersion_model, monte_carlo, nominal_problem
from edla_jax.models import ConstantAero, Exponential, NoHeating, Vehicle, WindProfile, planet_preset
from edla_jax.simulation import EntryProblem, SolverSettings, Termination, constant_controls, simulate, simulate_fixed_step

EARTH = planet_preset("earth")
AIR = Exponential(rho0_kg_m3=1.225, scale_height_m=7200.0, temperature_K=250.0)
SIGMA_MPS, LENGTH_M = 4.0, 3000.0


def _descent(east=8.0) -> EntryProblem:
    """A drag body (ballistic coefficient 6 kg/m^2: a canopy) falling 10 km in a wind,
    started moving with the air (so no flight passes through vertical)."""
    v_air, gamma_air = 25.0, math.radians(-80.0)
    ground = np.array([v_air * math.cos(gamma_air) + east, 0.0, v_air * math.sin(gamma_air)])
    v = float(np.linalg.norm(ground))
    state = jnp.array([10_000.0, 0.0, 0.5, v, math.asin(ground[2] / v), math.radians(90.0), 60.0])
    return EntryProblem(
        planet=EARTH, atmosphere=AIR, vehicle=Vehicle(60.0, 10.0, ConstantAero(0.0, 1.0), NoHeating()),
        controls=constant_controls(), initial_state=state, termination=Termination(altitude_m=0.0, max_time_s=3000.0),
        settings=SolverSettings(dynamics="rotating", rtol=1e-9, atol=1e-9, save_dt_s=10.0),
        wind=WindProfile([0.0], [east], [0.0]),
    )


def test_sampled_wind_profiles_have_the_stated_statistics():
    model = build_dispersion_model(_descent(), Dispersion(wind=WindPerturbation(SIGMA_MPS, LENGTH_M, top_m=12_000.0)))
    nodes = np.asarray(model.sample_batch(jnp.arange(4000)).wind_nodes_mps)  # (4000, 2, n)
    assert nodes.shape[1:] == (2, model.wind.num_nodes)
    # Standard deviation sigma at every node, East and North independent, correlation
    # exp(-d^2 / (2 L^2)) at a node spacing d = L/3 (0.946). 4000 samples: the sampling
    # error of a standard deviation is sigma/sqrt(2N) = 1.1 %, of a correlation ~0.005.
    np.testing.assert_allclose(nodes.std(axis=0), SIGMA_MPS, rtol=0.05)
    east, north = nodes[:, 0, :], nodes[:, 1, :]
    assert abs(np.corrcoef(east[:, 3], north[:, 3])[0, 1]) < 0.06
    assert np.corrcoef(east[:, 3], east[:, 4])[0, 1] == pytest.approx(math.exp(-1.0 / 18.0), abs=0.02)
    # The zero perturbation is the nominal wind exactly.
    wrapped = nominal_problem(_descent(), model)
    np.testing.assert_array_equal(np.asarray(wrapped.wind(np.array([0.0, 5e3]))[0]), [8.0, 8.0])


def test_fixed_step_carries_the_body_with_the_wind():
    """The fixed-step batch integrator in a wind: the landing point moves downwind by
    about 8 m/s times the descent time, as the adaptive solver's does (the comparison of
    the two: the slow test below)."""
    fixed = eqx.filter_jit(lambda p: simulate_fixed_step(p, 0.5))(_descent())
    drift = float(fixed.final_state[1]) * EARTH.radius_m * math.cos(0.5)
    assert drift == pytest.approx(8.0 * float(fixed.t_final_s), rel=0.02)


@pytest.mark.slow  # the adaptive solver compiled beside the fixed-step integrator; test_fixed_step_carries_the_body_with_the_wind flies the fixed step in the wind
def test_fixed_step_flies_a_wind_as_the_adaptive_solver_does():
    """RK4 at 0.5 s against Tsit5 at 1e-9: the landing points agree to 1 m (the RK4
    truncation error over a 600 s descent of time scale v_t/g ~ 2 s is ~1e-3 m)."""
    problem = _descent()
    adaptive = eqx.filter_jit(simulate)(problem)
    fixed = eqx.filter_jit(lambda p: simulate_fixed_step(p, 0.5))(problem)
    d_lon = (float(fixed.final_state[1]) - float(adaptive.final_state[1])) * EARTH.radius_m * math.cos(0.5)
    assert abs(d_lon) < 1.0 and float(fixed.t_final_s) == pytest.approx(float(adaptive.t_final_s), abs=0.05)
    # The wind moved the landing point: about 8 m/s times the descent time.
    drift = float(adaptive.final_state[1]) * EARTH.radius_m * math.cos(0.5)
    assert drift == pytest.approx(8.0 * float(adaptive.t_final_s), rel=0.02)


@pytest.mark.slow
def test_a_dispersed_wind_spreads_the_landing_points():
    """Each landing moves by the time-average of the wind perturbation met on the way
    down; with a 3 km correlation over a 10 km fall that average keeps a large part of the
    4 m/s spread: the landing spread lies between 1 and 4 m/s times the descent time."""
    result = monte_carlo(_descent(), Dispersion(wind=WindPerturbation(SIGMA_MPS, LENGTH_M, top_m=12_000.0)), 256,
                         integrator="rk4", rk4_dt_s=0.5, batch_size=256)
    lon = np.asarray(result.columns["final_lon_rad"])
    east_m = (lon - lon.mean()) * EARTH.radius_m * math.cos(0.5)
    t = np.asarray(result.columns["t_final_s"]).mean()
    assert np.all(result.ok)
    assert 1.0 * t < east_m.std() < SIGMA_MPS * t
    lat = np.asarray(result.columns["final_lat_rad"])
    assert (lat - lat.mean()).std() * EARTH.radius_m > 1.0 * t  # the North component is dispersed too
