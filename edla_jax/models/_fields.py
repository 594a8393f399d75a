"""Field helpers for equinox Modules: array leaves converted to float arrays at init, and
the one check of a number given as a Python argument.

``real_field()`` declares a float array leaf (scalar or array) whose constructor argument
may be any array-like (a Python float, a list, a JAX array or a tracer); it is converted
with ``jnp.asarray(x, dtype=float)`` by equinox's converter machinery, so a model is
declared by its fields alone, as a dataclass, without a hand-written ``__init__``.
"""

from __future__ import annotations

import dataclasses
import math

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np


def is_traced(tree) -> bool:
    """Whether any leaf of ``tree`` is a tracer (under ``jit``, ``vmap``, ``grad``, ...)."""
    return any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree_util.tree_leaves(tree))


def as_float_array(x):
    """``jnp.asarray(x, dtype=float)``: float64 with x64 on, float32 otherwise. A concrete
    value is converted by NumPy and placed as it is: on JAX arrays the conversion would
    compile a small program of its own for each new shape and dtype, and a config's
    models are built from hundreds of such values."""
    if not (isinstance(x, jax.Array) or is_traced(x)):
        return jnp.asarray(np.asarray(x, dtype=float), dtype=float)
    return jnp.asarray(x, dtype=float)


def as_float_vector(x):
    """A 1-D float array (a scalar becomes one element); concrete values as in
    :func:`as_float_array`."""
    if not (isinstance(x, jax.Array) or is_traced(x)):
        return jnp.asarray(np.atleast_1d(np.asarray(x, dtype=float)), dtype=float)
    return jnp.atleast_1d(jnp.asarray(x, dtype=float))


def real_field(default=dataclasses.MISSING, *, vector: bool = False):
    """A float array leaf; ``vector=True`` makes it at least one-dimensional."""
    converter = as_float_vector if vector else as_float_array
    if default is dataclasses.MISSING:
        return eqx.field(converter=converter)
    return eqx.field(converter=converter, default=default)


def check_number(name: str, value, *, positive: bool = False, non_negative: bool = False,
                 optional: bool = True) -> None:
    """Raise a ``ValueError`` (``TypeError`` for a non-number) naming ``name`` unless
    ``value`` is a finite real number (``None`` allowed when ``optional``), ``> 0`` when
    ``positive``, ``>= 0`` when ``non_negative``. For specs built from Python values."""
    if value is None:
        if optional:
            return
        raise ValueError(f"{name}: expected a number, got None")
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError(f"{name}: expected a number, got {type(value).__name__}")
    if not math.isfinite(value):
        raise ValueError(f"{name}: expected a finite number, got {value}")
    if positive and not value > 0:
        raise ValueError(f"{name}: expected a number > 0, got {value}")
    if non_negative and value < 0:
        raise ValueError(f"{name}: expected a number >= 0, got {value}")
