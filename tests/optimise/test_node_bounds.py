"""The optimiser's unbounded coordinate of a bounded control node."""

import jax.numpy as jnp
import numpy as np

from edla_jax.models.constants import DEG
from edla_jax.optimise.nominal import _squash, _unsquash


def test_squash_maps_every_real_inside_the_bounds_and_round_trips():
    lower, upper = jnp.asarray(-1.0 * DEG), jnp.asarray(90.0 * DEG)
    w = jnp.linspace(-40.0, 40.0, 1001)
    x = _squash(w, lower, upper)
    assert float(x.min()) >= float(lower) and float(x.max()) <= float(upper)
    inside = jnp.linspace(0.0, 80.0 * DEG, 9)
    np.testing.assert_allclose(_squash(_unsquash(inside, lower, upper), lower, upper), inside, atol=1e-12)
