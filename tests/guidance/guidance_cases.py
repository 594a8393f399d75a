"""The perturbed starts the guidance tests fly (shared by their fixtures and tests)."""

from __future__ import annotations

import math

import equinox as eqx

from edla_jax.models import ScaledAero

#: (flight-path offset deg, density factor, lift factor): one perturbation at a time.
PERTURBATIONS = ((0.0, 1.0, 1.0), (0.3, 1.0, 1.0), (-0.3, 1.0, 1.0), (0.0, 1.2, 1.0), (0.0, 0.8, 1.0), (0.0, 1.0, 0.9))

#: The navigated altitude error of the extra, last member of the batch (the nominal), m.
NAVIGATION_ALTITUDE_ERROR_M = 2000.0


def perturbed(problem, gamma_deg: float, density: float, lift: float):
    """The problem with its entry flight-path angle, density and lift (L/D) changed."""
    p = eqx.tree_at(lambda q: q.initial_state, problem, problem.initial_state.at[4].add(math.radians(gamma_deg)))
    p = eqx.tree_at(lambda q: q.atmosphere.density_scale, p, p.atmosphere.density_scale * density)
    return eqx.tree_at(lambda q: q.vehicle.aero, p, ScaledAero(p.vehicle.aero, lift, 1.0))
