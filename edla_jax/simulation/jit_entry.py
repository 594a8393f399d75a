"""Entry points that compile themselves when called on concrete inputs.

A flight function called outside any JAX transformation would otherwise run eagerly: the
diffrax solve is compiled on its own, and everything around it (the save-grid
post-processing, the peak refinement, the event root find) dispatches one primitive at a
time, each its own small XLA program. That is slower than the whole flight compiled as
one program on the first call, and every repeated call pays it again, where a jitted
function answers from its cache.

:func:`jit_when_concrete` gives the plain call what ``eqx.filter_jit`` at the call site
gives: one program per input structure (arrays by shape and dtype, everything else by
value, as :func:`equinox.filter_jit` treats them), kept for the next call. Under a
transformation (``jit``, ``vmap``, ``grad``, ``eval_shape``: any leaf is a tracer) the
function is traced inline, as it always was, so the caller's program holds it whole.
"""

from __future__ import annotations

import functools
from typing import Callable, TypeVar

import equinox as eqx
import jax

from ..models import is_traced

F = TypeVar("F", bound=Callable)


def jit_when_concrete(function: F) -> F:
    """``function`` compiled (:func:`equinox.filter_jit`) when no argument holds a tracer,
    and called as it is otherwise.

    Checks that must see concrete values (a ``ValueError`` on a bad initial state) belong
    before the call of the wrapped function: inside it, under the compilation, every array
    is a tracer.
    """
    compiled = eqx.filter_jit(function)

    @functools.wraps(function)
    def call(*args, **kwargs):
        if is_traced((args, kwargs)):
            return function(*args, **kwargs)
        return compiled(*args, **kwargs)

    return call  # type: ignore[return-value]


@functools.cache
def jitted(function: F) -> F:
    """``jax.jit(function)``, made once per function: for a small function of concrete
    values called outside any flight (a config's start state, a summary's distance),
    which run eagerly would compile each of its operations as a program of its own."""
    return jax.jit(function)
