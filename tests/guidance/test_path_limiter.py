"""The predictor-corrector's path-constraint limiter keeps the load factor and the heat
rate of the perturbed Apollo 10 starts below limits that the unconstrained guidance
exceeds, and the flights still land near the target.

No guidance can do better than flying full lift up from entry: the six starts then peak
at 4.4-7.1 g and 1.35-1.63 MW/m^2, against 7.2-9.4 g and 1.56-1.76 MW/m^2 for the
unconstrained guidance (above the limits of 8 g and 1.65 MW/m^2 in four cases of six).
Where the lift-up flight leaves at least 2 % of room below a limit, the guided peak must
be below the limit. Where it leaves less (the steepest start's heat rate: 1.63 against
1.65 MW/m^2), the guidance cannot hold the limit while it rolls from its entry bank to
lift up, and its peak must be within 2 % of the lift-up peak instead.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from edla_jax import guidance as G

from guidance_cases import PERTURBATIONS

LOAD_LIMIT_G = 8.0
HEAT_LIMIT_W_M2 = 1.65e6
N = len(PERTURBATIONS)


ROOM = 0.98  # the lift-up peak must be this far below a limit for the limit to be asserted


@pytest.fixture(scope="module")
def lift_up_flights(perturbed_batch, fly_open_loop):
    problems, _ = perturbed_batch
    lift_up = eqx.tree_at(lambda q: q.controls.bank.values_rad, problems, jnp.zeros_like(problems.controls.bank.values_rad))
    return jax.device_get(fly_open_loop(lift_up))


@pytest.fixture(scope="module")
def limited_flights(apollo, apollo_target, perturbed_batch, fly_batch):
    problems, errors = perturbed_batch
    base = G.PredictorCorrector(model=G.onboard_model(apollo), target=apollo_target)
    flights = {}
    for name, limits in (("load", (LOAD_LIMIT_G, jnp.inf)), ("heat", (jnp.inf, HEAT_LIMIT_W_M2))):
        law = eqx.tree_at(lambda law: (law.max_load_factor_g, law.max_heat_rate_W_m2), base,
                          tuple(jnp.asarray(x, dtype=float) for x in limits))
        flights[name] = jax.device_get(fly_batch(problems, law, errors))
    return flights


def test_the_unconstrained_guidance_exceeds_both_limits(predictor_corrector_flights):
    # What makes the limiter's test bite: most starts exceed the limits without it.
    assert np.sum(predictor_corrector_flights.peak_load_factor_g[:N] > LOAD_LIMIT_G) >= 3
    assert np.sum(predictor_corrector_flights.peak_heat_rate_W_m2[:N] > HEAT_LIMIT_W_M2) >= 3


@pytest.mark.parametrize("name, field, limit", [("load", "peak_load_factor_g", LOAD_LIMIT_G),
                                                ("heat", "peak_heat_rate_W_m2", HEAT_LIMIT_W_M2)])
def test_the_limiter_keeps_every_perturbed_start_below_the_limit_and_near_the_target(limited_flights, lift_up_flights,
                                                                                     name, field, limit):
    flights = limited_flights[name]
    assert np.all(flights.status[:N] == 1)
    peaks, best = getattr(flights, field)[:N], getattr(lift_up_flights, field)[:N]
    attainable = best <= ROOM * limit
    assert attainable.sum() >= N - 1, best  # the test is about holding limits, not about the lift-up bound
    assert np.all(peaks[attainable] <= limit), (name, peaks, best)
    assert np.all(peaks[~attainable] <= best[~attainable] / ROOM), (name, peaks, best)
    # Flying lift up through the pull-out costs range, which the corrector recovers
    # afterwards: the downrange miss is within the 2 km. The crossrange miss is
    # the lateral corridor's, not the limiter's: the last reversals fall where the
    # corridor is 2-2.5 km wide (500 m + 4 m per m/s at 400-500 m/s), and it drifts on
    # after the sign is held below 300 m/s; measured up to 2.6 km with the heat limit.
    assert np.all(np.abs(flights.miss_downrange_m[:N]) < 2000.0), (name, flights.miss_downrange_m)
    assert np.all(flights.miss_m[:N] < 3000.0), (name, flights.miss_m)
