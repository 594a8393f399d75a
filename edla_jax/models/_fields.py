"""Field helpers for equinox Modules: array leaves converted to float arrays at init.

``real_field()`` declares a float array leaf (scalar or array) whose constructor argument
may be any array-like (a Python float, a list, a JAX array or a tracer); it is converted
with ``jnp.asarray(x, dtype=float)`` by equinox's converter machinery, so a model is
declared by its fields alone, as a dataclass, without a hand-written ``__init__``.
"""

from __future__ import annotations

import dataclasses

import equinox as eqx
import jax.numpy as jnp


def as_float_array(x):
    """``jnp.asarray(x, dtype=float)``: float64 with x64 on, float32 otherwise."""
    return jnp.asarray(x, dtype=float)


def as_float_vector(x):
    """A 1-D float array (a scalar becomes one element)."""
    return jnp.atleast_1d(jnp.asarray(x, dtype=float))


def real_field(default=dataclasses.MISSING, *, vector: bool = False):
    """A float array leaf; ``vector=True`` makes it at least one-dimensional."""
    converter = as_float_vector if vector else as_float_array
    if default is dataclasses.MISSING:
        return eqx.field(converter=converter)
    return eqx.field(converter=converter, default=default)
