"""What the tests share: the repository's folders, and one central-difference helper.

Central differences ``(f(x + h) - f(x - h)) / 2h`` in float64 have a truncation error
O(h^2 f''') and a rounding error O(eps f / h); each test chooses ``h`` for its function's
scale and states the tolerance that follows.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
CONFIGS = ROOT / "configs"
DATA = ROOT / "tests" / "data"


def central_difference(f, x, step):
    """d f / d x at ``x`` by a central difference of ``step`` (f scalar or array valued;
    ``x`` a scalar, or an array moved along ``step`` as a direction)."""
    return (np.asarray(f(x + step)) - np.asarray(f(x - step))) / (2.0 * np.linalg.norm(np.atleast_1d(step))
                                                                    if np.ndim(step) else 2.0 * step)


def central_difference_jacobian(f, z, step):
    """The Jacobian ``d f / d z`` (outputs x inputs) of a vector function of a vector by
    central differences, ``step`` a scalar or one step per input."""
    z = np.asarray(z, dtype=float)
    steps = np.broadcast_to(np.asarray(step, dtype=float), z.shape)
    eye = np.eye(z.shape[0])
    columns = [(np.asarray(f(z + steps[k] * eye[k])) - np.asarray(f(z - steps[k] * eye[k]))) / (2.0 * steps[k])
               for k in range(z.shape[0])]
    return np.stack(columns, axis=-1)
