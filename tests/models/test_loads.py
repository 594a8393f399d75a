"""Loads: dynamic pressure, load factor, Mach number."""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

from edla_jax.models.constants import G0_STANDARD_MPS2  # noqa: E402
from edla_jax.models.loads import dynamic_pressure_Pa, load_factor_g, mach_number  # noqa: E402


def test_load_factor_345():
    # sqrt(3^2 + 4^2) = 5 N on 2 kg: 5 / (2 g0) g.
    np.testing.assert_allclose(load_factor_g(3.0, 4.0, 2.0), 5.0 / (2.0 * 9.80665), rtol=1e-15)
    assert G0_STANDARD_MPS2 == 9.80665


def test_load_factor_zero_force_has_finite_gradient():
    assert float(load_factor_g(0.0, 0.0, 100.0)) == 0.0
    g = jax.grad(load_factor_g, argnums=(0, 1, 2))(0.0, 0.0, 100.0)
    assert all(np.isfinite(float(x)) for x in g)
    # Away from 0: d n / d L = L / (|F| m g0).
    dl = jax.grad(load_factor_g)(3.0, 4.0, 2.0)
    np.testing.assert_allclose(dl, 3.0 / (5.0 * 2.0 * 9.80665), rtol=1e-14)


def test_dynamic_pressure_and_mach():
    np.testing.assert_allclose(dynamic_pressure_Pa(1.225, 100.0), 6125.0, rtol=1e-15)
    np.testing.assert_allclose(mach_number(680.58, 340.29), 2.0, rtol=1e-15)
    # Broadcasting of different ranks is deliberate here (the suite raises on it).
    with jax.numpy_rank_promotion("allow"):
        q = dynamic_pressure_Pa(jnp.array([0.0, 1.0]), jnp.array([[1.0], [2.0]]))
    np.testing.assert_allclose(q, [[0.0, 0.5], [0.0, 2.0]])
