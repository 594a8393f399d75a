"""The statistics of an altitude-correlated profile perturbation (a Monte Carlo input):
the log-density of :class:`edla_jax.models.PerturbedAtmosphere`, and each wind component
of :class:`edla_jax.models.PerturbedWind`.

:class:`edla_jax.models.PerturbedAtmosphere` multiplies a model's density by
``exp(delta(h))``, ``delta`` interpolated between node values on an altitude grid. Here
the node values are a zero-mean Gaussian vector with the squared-exponential covariance
``sigma^2 exp(-(h_i - h_j)^2 / (2 L^2))`` of correlation length ``L``: a sample is
``sqrt_covariance @ z`` with ``z ~ N(0, I)``.
"""

from __future__ import annotations

import equinox as eqx
import numpy as np
from jaxtyping import Array, Float

from ..models import real_field

__all__ = ["DensityProfileModel"]


class DensityProfileModel(eqx.Module):
    """The statistics of ``delta(h)``: node grid and the square root of its covariance.

    ``nodes = sqrt_covariance @ z`` with ``z ~ N(0, I)`` gives a sample of the node
    values with covariance ``sigma^2 exp(-(h_i - h_j)^2 / (2 L^2))``.

    Attributes:
        sqrt_covariance: (n, n) matrix A with A A^T = covariance (from a symmetric
            eigen-decomposition: the squared-exponential covariance is numerically
            rank-deficient, which a Cholesky factorisation would refuse).
        start_m, spacing_m: the node grid, m.
    """

    sqrt_covariance: Float[Array, "n n"] = real_field()
    start_m: Float[Array, ""] = real_field()
    spacing_m: Float[Array, ""] = real_field()

    @classmethod
    def build(
        cls,
        sigma: float,
        correlation_length_m: float,
        top_m: float,
        bottom_m: float = 0.0,
        nodes_per_length: int = 3,
    ) -> DensityProfileModel:
        """Node grid from ``bottom_m`` to ``top_m`` with ``nodes_per_length`` nodes per
        correlation length (3 resolves the kernel: the spline's error at mid-node is well
        below the variance it carries), and the covariance's square root."""
        spacing = correlation_length_m / nodes_per_length
        n = cls.node_count(correlation_length_m, top_m, bottom_m, nodes_per_length)
        h = bottom_m + spacing * np.arange(n)
        d = h[:, None] - h[None, :]
        cov = sigma**2 * np.exp(-0.5 * (d / correlation_length_m) ** 2)
        w, v = np.linalg.eigh(cov)
        root = v * np.sqrt(np.clip(w, 0.0, None))[None, :]
        return cls(sqrt_covariance=root, start_m=bottom_m, spacing_m=spacing)

    @staticmethod
    def node_count(correlation_length_m: float, top_m: float, bottom_m: float = 0.0, nodes_per_length: int = 3) -> int:
        """The nodes of the grid :meth:`build` makes (before building it)."""
        spacing = correlation_length_m / nodes_per_length
        return max(int(np.ceil((top_m - bottom_m) / spacing)) + 1, 2)

    @property
    def num_nodes(self) -> int:
        return int(self.sqrt_covariance.shape[0])

    def nodes(self, z: Array) -> Array:
        """Node values of ``delta`` from standard normal ``z`` (n,)."""
        return self.sqrt_covariance @ z
