"""A finished batch of a dispersion: what a checkpoint holds and what the processes of a
multi-process run hand each other."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

__all__ = ["Batch"]


@dataclass
class Batch:
    """One finished batch: samples ``start .. stop - 1``, their inputs and outcomes (NumPy,
    one leading axis entry per sample, named by the fields of
    :class:`~edla_jax.dispersion.DispersionInputs` and :class:`~edla_jax.simulation.FlightOutcome`)."""

    start: int
    stop: int
    inputs: dict[str, np.ndarray]
    outcomes: dict[str, np.ndarray]
