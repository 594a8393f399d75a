"""Shared, compiled-once fixtures of the guidance tests: the Apollo 10 entry of the
shipped dispersion config, its published target, and the perturbed starts the guidance
must absorb (:mod:`guidance_cases`)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import pytest
from guidance_cases import NAVIGATION_ALTITUDE_ERROR_M, PERTURBATIONS, perturbed
from helpers import CONFIGS

from edla_jax import guidance as G
from edla_jax.config import build_problem, load_config
from edla_jax.simulation import simulate_fixed_step


@pytest.fixture(scope="session")
def apollo():
    return build_problem(load_config(CONFIGS / "apollo10_dispersion.toml"))


@pytest.fixture(scope="session")
def apollo_target():
    # Apollo 10's published target (15.4121 S, 194.8501 E) at the drogue deploy of the config.
    return G.Target(math.radians(-15.4121), math.radians(194.8501), 5683.0, 119.67)


@pytest.fixture(scope="session")
def perturbed_batch(apollo):
    """The perturbed problems, then the nominal once more (flown with a navigation error),
    and the navigation errors (zero but for the last)."""
    problems = [perturbed(apollo, *c) for c in PERTURBATIONS] + [perturbed(apollo, *PERTURBATIONS[0])]
    errors = jnp.zeros((len(problems), 7)).at[-1, 0].set(NAVIGATION_ALTITUDE_ERROR_M)
    return jax.tree.map(lambda *xs: jnp.stack(xs), *problems), errors


@pytest.fixture(scope="session")
def fly_batch():
    """``(problems, law, navigation errors) -> GuidedFlight`` vmapped over the problems and
    errors, compiled once per law type."""
    return jax.jit(jax.vmap(lambda q, law, e: G.simulate_guided(q, law, navigation_error=e), in_axes=(0, None, 0)))


@pytest.fixture(scope="session")
def tracking_law(apollo, apollo_target):
    """The reference-tracking law of the nominal Apollo 10 entry (built once: a guided
    reference flight and the sensitivities at its 200 nodes)."""
    return G.reference_tracking(apollo, apollo_target)


@pytest.fixture(scope="session")
def predictor_corrector_flights(apollo, apollo_target, perturbed_batch, fly_batch):
    """The perturbed batch flown by the predictor-corrector with its defaults (no path limits)."""
    problems, errors = perturbed_batch
    law = G.PredictorCorrector(model=G.onboard_model(apollo), target=apollo_target)
    return jax.device_get(fly_batch(problems, law, errors))


@pytest.fixture(scope="session")
def fly_open_loop():
    """``problems -> Trajectory``: the problems' own bank schedules flown open loop (RK4,
    1 s), vmapped and compiled once."""
    return jax.jit(jax.vmap(lambda q: simulate_fixed_step(q, 1.0)))
