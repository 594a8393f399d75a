"""Test set-up: float64 everywhere (gradient checks against central differences need it),
and, as equinox's own suite does, strict dtype promotion and an error on implicit rank
promotion, so that silent int/float mixing and accidental broadcasting fail loudly."""

import jax

jax.config.update("jax_enable_x64", True)
jax.config.update("jax_numpy_dtype_promotion", "strict")
jax.config.update("jax_numpy_rank_promotion", "raise")
