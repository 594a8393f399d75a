"""The one great-circle function: limits, an independent formula, its gradient at zero."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from edla_jax.models import great_circle_angle_rad


def test_great_circle_limits():
    # (latitude, longitude) of each point, rad.
    assert float(great_circle_angle_rad(0.2, 0.3, 0.2, 0.3)) == 0.0
    assert float(great_circle_angle_rad(0.0, 0.0, 0.0, math.pi)) == pytest.approx(math.pi)
    assert float(great_circle_angle_rad(-math.pi / 2, 0.0, math.pi / 2, 1.0)) == pytest.approx(math.pi)
    assert float(great_circle_angle_rad(0.0, 0.0, 1e-9, 0.0)) == pytest.approx(1e-9, rel=1e-9)


def test_matches_the_angle_between_unit_vectors():
    # An independent formula: arccos of the dot product of the two position vectors
    # (which loses digits near zero separation, so the points are kept apart).
    rng = np.random.default_rng(0)
    lat1, lat2 = rng.uniform(-1.5, 1.5, 50), rng.uniform(-1.5, 1.5, 50)
    lon1, lon2 = rng.uniform(-4.0, 4.0, 50), rng.uniform(-4.0, 4.0, 50)

    def unit(lat, lon):
        return np.stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)], axis=-1)

    want = np.arccos(np.clip(np.sum(unit(lat1, lon1) * unit(lat2, lon2), axis=-1), -1.0, 1.0))
    got = np.asarray(great_circle_angle_rad(lat1, lon1, lat2, lon2))
    np.testing.assert_allclose(got, want, rtol=1e-10, atol=1e-12)


def test_gradient_is_finite_at_zero_separation_and_exact_elsewhere():
    g = jax.grad(lambda x: great_circle_angle_rad(0.3, 0.2, x, 0.2))
    assert float(g(jnp.asarray(0.3))) == 0.0
    # Along a meridian the angle is |dlat|: its derivative is the sign.
    assert float(g(jnp.asarray(0.5))) == pytest.approx(1.0, rel=1e-12)
    assert float(g(jnp.asarray(0.1))) == pytest.approx(-1.0, rel=1e-12)
