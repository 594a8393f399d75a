"""Each law lands a perturbed Apollo 10 entry (flight-path angle +-0.3 deg, density
+-20 %, L/D -10 %, one at a time) near the published target, where the open-loop schedule
of the config misses by far more."""

from __future__ import annotations

import jax
import numpy as np
import pytest

from edla_jax import guidance as G

from guidance_cases import NAVIGATION_ALTITUDE_ERROR_M, PERTURBATIONS


def test_the_open_loop_schedule_misses_every_perturbed_start_by_more_than_50_km(apollo_target, perturbed_batch,
                                                                                fly_open_loop):
    problems, _ = perturbed_batch
    flights = fly_open_loop(problems)
    miss = jax.vmap(lambda s: G.miss_components_m(s, apollo_target.latitude_rad, apollo_target.longitude_rad,
                                                  6371000.0)[0])(flights.final_state)
    assert np.all(np.asarray(miss)[1:len(PERTURBATIONS)] > 50_000.0), miss


def test_the_predictor_corrector_lands_every_perturbed_start_within_2_km(predictor_corrector_flights):
    flights = predictor_corrector_flights
    n = len(PERTURBATIONS)
    assert np.all(flights.status[:n] == 1)  # the drogue's speed, as the config's flight ends
    assert np.all(flights.miss_m[:n] < 2000.0), flights.miss_m
    assert np.all(flights.reversals[:n] >= 1)
    # The estimates see the perturbations: density +20 % / -20 % (cases 3, 4), L/D -10 % (5).
    assert flights.density_ratio[3] > 1.1 and flights.density_ratio[4] < 0.9
    assert 0.85 < flights.lift_drag_ratio[5] < 0.95


def test_a_navigation_error_is_what_the_guidance_sees(predictor_corrector_flights):
    flights = predictor_corrector_flights
    # The last member is the nominal flown on a navigated altitude 2 km too high. The
    # onboard density there is lower by exp(-2 km / H), so the sensed drag reads as a
    # density ratio of exp(2 km / H): 1.27-1.36 for the scale heights H = 6.5-8.5 km of
    # the lower atmosphere where the flight ends (the fading memory lags by a few cycles).
    assert flights.status[-1] == 1
    assert abs(flights.density_ratio[0] - 1.0) < 0.02
    assert 1.2 < flights.density_ratio[-1] < 1.45, (NAVIGATION_ALTITUDE_ERROR_M, flights.density_ratio)
    assert flights.miss_m[-1] != flights.miss_m[0]


@pytest.mark.slow
def test_reference_tracking_lands_every_perturbed_start_within_2_km(tracking_law, perturbed_batch, fly_batch):
    """The cheap law tracks a predictor-corrector nominal with linear sensitivities on a
    200-node reference table; the table's interpolation is a bias of the landing (60
    nodes: the nominal 1.7 km off, the perturbed starts up to 2.2 km), 200 nodes land
    them within 1.2 km."""
    problems, errors = perturbed_batch
    flights = jax.device_get(fly_batch(problems, tracking_law, errors))
    n = len(PERTURBATIONS)
    assert np.all(flights.status[:n] == 1)
    assert np.all(flights.miss_m[:n] < 2000.0), flights.miss_m


@pytest.mark.slow  # a guided batch of its own; the predictor-corrector's perturbed starts run by default
def test_the_predictive_lateral_logic_lands_every_perturbed_start_within_2_km(apollo, apollo_target, perturbed_batch,
                                                                              fly_batch):
    """The predictor-corrector with the predictive lateral logic (the predicted lateral
    miss with both bank signs, Smith 2016) instead of the cross-track corridor: the same
    bound, with the reversals the corridor of the predicted miss asks for."""
    problems, errors = perturbed_batch
    law = G.PredictorCorrector(model=G.onboard_model(apollo), target=apollo_target,
                               corridor=G.PredictedCrossrangeCorridor())
    flights = jax.device_get(fly_batch(problems, law, errors))
    n = len(PERTURBATIONS)
    assert np.all(flights.status[:n] == 1)
    assert np.all(flights.miss_m[:n] < 2000.0), flights.miss_m
    assert np.all(np.abs(flights.miss_crossrange_m[:n]) < 2000.0), flights.miss_crossrange_m
    # A first reversal at least (the end drifts to the side of the entry's bank sign);
    # no chattering: far fewer reversals than guidance cycles.
    assert np.all(flights.reversals[:n] >= 1) and np.all(flights.reversals[:n] <= 12), flights.reversals
