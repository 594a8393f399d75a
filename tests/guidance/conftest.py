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
