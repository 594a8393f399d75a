"""The flight entry points compile themselves on concrete inputs and inline under a trace."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from edla_jax.simulation.jit_entry import jit_when_concrete


def _counted():
    traces = []

    @jit_when_concrete
    def scaled(x, factor):
        traces.append(factor)
        return x * factor

    return scaled, traces


def test_a_concrete_call_is_compiled_once_per_structure():
    scaled, traces = _counted()
    np.testing.assert_array_equal(scaled(jnp.ones(3), 2.0), 2.0 * np.ones(3))
    np.testing.assert_array_equal(scaled(jnp.arange(3.0), 2.0), [0.0, 2.0, 4.0])
    assert len(traces) == 1  # same shapes, same static value: the kept program
    scaled(jnp.ones(4), 2.0)  # another shape
    scaled(jnp.ones(3), 3.0)  # another static value (non-arrays are static, as in eqx.filter_jit)
    assert len(traces) == 3


@pytest.mark.parametrize("transform", ["jit", "vmap", "grad"])
def test_under_a_transformation_the_function_is_traced_inline(transform):
    scaled, traces = _counted()
    x = jnp.arange(3.0)
    if transform == "jit":
        jaxpr = jax.make_jaxpr(lambda x: scaled(x, 2.0))(x)
        # One multiplication in the caller's program, no inner compiled call.
        assert [e.primitive.name for e in jaxpr.eqns] == ["mul"]
    elif transform == "vmap":
        np.testing.assert_array_equal(jax.vmap(lambda v: scaled(v, 2.0))(x), 2.0 * np.asarray(x))
    else:
        assert float(jax.grad(lambda v: scaled(v, 2.0).sum())(x)[0]) == 2.0
    assert len(traces) == 1


def test_the_wrapper_keeps_the_name_and_documentation():
    from edla_jax.simulation import simulate_ascent

    assert simulate_ascent.__name__ == "simulate_ascent"
    assert "staged ascent" in simulate_ascent.__doc__
