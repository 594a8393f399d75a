"""The tabulated atmosphere: exact on an exponential, close to USSA 1976 tabulated every
2 km (an independent model), C1, monotone, differentiable in the table."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from edla_jax.models import USSA1976, Exponential, TabulatedAtmosphere, scale_height_m


def tabulated(model, altitudes_m, R=287.05, gamma=1.4):
    air = model(jnp.asarray(altitudes_m))
    return TabulatedAtmosphere(altitudes_m, air.density_kg_m3, air.temperature_K, R, gamma)


def test_an_exponential_atmosphere_is_reproduced_exactly_inside_and_beyond_the_table():
    # ln(rho) linear in h: PCHIP of linear data is that line, and the continuation beyond
    # the ends has its slope, so the table is the model to round-off everywhere.
    model = Exponential(rho0_kg_m3=1.2, scale_height_m=7200.0, temperature_K=250.0)
    table = tabulated(model, np.linspace(0.0, 80e3, 9))
    h = jnp.linspace(-5e3, 150e3, 301)
    np.testing.assert_allclose(table(h).density_kg_m3, model(h).density_kg_m3, rtol=1e-12)
    np.testing.assert_allclose(scale_height_m(table, h), 7200.0, rtol=1e-9)


#: The geometric altitudes of USSA 1976's layer bases (11, 20, 32, 47, 51, 71 km
#: geopotential): where its lapse rate, and so the slope of ln(rho), changes.
USSA_KINKS_M = [6356766.0 * H / (6356766.0 - H) for H in (11e3, 20e3, 32e3, 47e3, 51e3, 71e3)]


def test_ussa1976_tabulated_every_2_km_is_within_a_fraction_of_a_percent_between_breakpoints():
    # Breakpoints 2 km apart (0.2-0.3 scale heights) and at the layer bases, as a real
    # profile's table would have them. Where the profile is smooth the density is within
    # 0.01 % of the standard's closed form between breakpoints (measured 4e-5) and the
    # temperature within 0.05 K. Next to a lapse-rate kink a C1 interpolant rounds the
    # kink: 0.3 % and 1 K there (measured 0.22 % and 0.83 K, at the tropopause). Without
    # the layer bases among the breakpoints, the 10-12 km interval is 1.1 % off.
    nodes = np.unique(np.concatenate([np.arange(0.0, 86e3 + 1.0, 2e3), USSA_KINKS_M]))
    table, truth = tabulated(USSA1976(), nodes), USSA1976()
    h = 0.5 * (nodes[1:] + nodes[:-1])  # the middles of the intervals
    rho_error = np.abs(np.asarray(table(jnp.asarray(h)).density_kg_m3 / truth(jnp.asarray(h)).density_kg_m3) - 1.0)
    t_error = np.abs(np.asarray(table(jnp.asarray(h)).temperature_K - truth(jnp.asarray(h)).temperature_K))
    near_kink = np.array([np.min(np.abs(np.asarray(USSA_KINKS_M) - x)) < 3e3 for x in h])
    assert near_kink.sum() < near_kink.size / 2  # most intervals are smooth ones
    assert rho_error[~near_kink].max() < 1e-4 and t_error[~near_kink].max() < 0.05, (rho_error, t_error)
    assert rho_error.max() < 3e-3 and t_error.max() < 1.0, (rho_error.max(), t_error.max())


def test_the_density_is_c1_and_monotone_with_no_inversion_between_breakpoints():
    nodes = np.array([0.0, 3e3, 10e3, 11e3, 25e3, 60e3])
    table = tabulated(USSA1976(), nodes)
    h = jnp.linspace(-2e3, 70e3, 2001)
    assert np.all(np.diff(np.asarray(table(h).density_kg_m3)) < 0.0)
    slope = jax.grad(lambda x: table.log_density_kg_m3(x))
    for node in nodes:  # the table's ends included: the continuation has the end slope
        left, right = float(slope(node - 1e-6)), float(slope(node + 1e-6))
        assert abs(left - right) <= 1e-6 * abs(left), (node, left, right)


def test_derivatives_with_respect_to_the_table_match_central_differences():
    nodes = np.array([0.0, 10e3, 20e3, 35e3, 50e3])
    base = tabulated(USSA1976(), nodes)
    rho0 = np.asarray(base.density_kg_m3)

    def rho_at(density, h):
        return TabulatedAtmosphere(nodes, density, base.temperature_K, 287.05, 1.4)(h).density_kg_m3

    for h in (4e3, 27e3, 60e3):  # inside, and beyond the top (the end slope's derivative)
        exact = np.asarray(jax.grad(rho_at)(jnp.asarray(rho0), h))
        step = 1e-6 * rho0
        fd = np.array([(rho_at(rho0 + step[k] * np.eye(5)[k], h) - rho_at(rho0 - step[k] * np.eye(5)[k], h)) / (2 * step[k])
                       for k in range(5)])
        np.testing.assert_allclose(exact, fd, rtol=1e-6, atol=1e-12 * abs(float(rho_at(rho0, h))) / rho0.min())


@pytest.mark.parametrize("field,values,match", [
    ("altitude_m", [0.0, 0.0, 1.0], "increasing"),
    ("density_kg_m3", [1.0, -1.0, 0.5], "> 0"),
    ("temperature_K", [200.0, math.nan, 190.0], "> 0"),
])
def test_a_bad_table_is_refused_naming_the_field(field, values, match):
    good = dict(altitude_m=[0.0, 1e3, 2e3], density_kg_m3=[1.0, 0.9, 0.8], temperature_K=[200.0, 199.0, 198.0],
                gas_constant_J_kgK=287.0, heat_capacity_ratio=1.4)
    good[field] = values
    with pytest.raises(ValueError, match=f"{field}.*{match}"):
        TabulatedAtmosphere(**good)
