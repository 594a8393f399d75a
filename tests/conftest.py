"""Test set-up: float64 everywhere (gradient checks against central differences need it)."""

import jax

jax.config.update("jax_enable_x64", True)
