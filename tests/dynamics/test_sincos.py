"""`sin_cos` (the vectorised sine and cosine of the equations of motion) against the C
library's float64 sin and cos (NumPy's), and its derivatives.

The tolerance is 1.2e-16 absolute, about one unit in the last place of 1: the values are
within [-1, 1], and fdlibm's reduction and polynomials are accurate to below one unit of
the result; near a zero of sin or cos the result is small and the absolute bound is the
meaningful one (the argument's own rounding, up to 2e-16 rad at pi, is larger still).
"""

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

from edla_jax.dynamics.sincos import sin_cos  # noqa: E402

ABSOLUTE = 1.2e-16


@pytest.mark.parametrize("half_width", [np.pi / 4, 4 * np.pi, 1e3, 1.5e6])
def test_sin_cos_matches_the_c_library(half_width):
    rng = np.random.default_rng(7)
    x = np.concatenate([np.linspace(-half_width, half_width, 200_001), rng.uniform(-half_width, half_width, 200_000)])
    s, c = jax.jit(sin_cos)(x)
    assert np.max(np.abs(np.asarray(s) - np.sin(x))) <= ABSOLUTE
    assert np.max(np.abs(np.asarray(c) - np.cos(x))) <= ABSOLUTE


def test_sin_cos_at_the_quadrant_boundaries_and_special_values():
    k = np.arange(-64, 65)
    for x in (k * np.pi / 2, k * np.pi / 2 + 1e-9, np.nextafter(k * np.pi / 4, np.inf)):
        s, c = sin_cos(x)
        assert np.max(np.abs(np.asarray(s) - np.sin(x))) <= ABSOLUTE
        assert np.max(np.abs(np.asarray(c) - np.cos(x))) <= ABSOLUTE
    tiny = np.asarray([0.0, -0.0, 1e-300, -1e-20, 1e-8])
    s, c = sin_cos(tiny)
    np.testing.assert_array_equal(np.asarray(s), np.sin(tiny))  # sin x = x exactly there
    np.testing.assert_array_equal(np.asarray(c), np.ones(5))
    s, c = sin_cos(jnp.asarray([np.inf, -np.inf, np.nan]))
    assert np.all(np.isnan(np.asarray(s))) and np.all(np.isnan(np.asarray(c)))


def test_sin_cos_derivatives_are_cos_and_minus_sin():
    x = np.linspace(-7.0, 7.0, 57)
    ds = jax.vmap(jax.grad(lambda a: sin_cos(a)[0]))(x)
    dc = jax.vmap(jax.grad(lambda a: sin_cos(a)[1]))(x)
    np.testing.assert_allclose(np.asarray(ds), np.cos(x), rtol=0, atol=ABSOLUTE)
    np.testing.assert_allclose(np.asarray(dc), -np.sin(x), rtol=0, atol=ABSOLUTE)
    # Against central differences of the function itself, h = 1e-4: a truncation error
    # of at most h^2/6 = 1.7e-9, and rounding (of the values, 1.2e-16, and of x +- h,
    # 7 eps at |x| = 7) divided by 2h, 1e-11.
    h = 1e-4
    fd = (np.asarray(sin_cos(x + h)[0]) - np.asarray(sin_cos(x - h)[0])) / (2 * h)
    np.testing.assert_allclose(np.asarray(ds), fd, rtol=0, atol=h**2 / 6 + 1e-11)
    second = jax.grad(jax.grad(lambda a: sin_cos(a)[0]))(0.3)
    np.testing.assert_allclose(float(second), -np.sin(0.3), rtol=0, atol=ABSOLUTE)
