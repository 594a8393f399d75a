"""What the ascent and staging figures need beyond a command's summary and arrays, in
NumPy: the planet's radius and the staging theory's curves.

Computed here (with the models and the theory, which import JAX, in :func:`radius_m` and
:func:`staging_curves` alone), so that a console run hands plain numbers to its figure
helper (:mod:`edla_jax.plots.helper`), which draws with matplotlib alone. This module
imports neither JAX nor matplotlib when it is imported.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import numpy as np

__all__ = ["STAGING_CURVE_POINTS", "radius_m", "staging_curves"]

#: Points of the staging figure's curves along the velocity increment.
STAGING_CURVE_POINTS = 60


def radius_m(summary: Mapping[str, Any]) -> float:
    """The radius (m) of the planet of an ascent's summary (its config's preset)."""
    from ..models import planet_preset

    return float(planet_preset(summary["config"]["planet"]["preset"]).radius_m)


def staging_curves(summary: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """The staging summary's theory curves against the velocity increment (notes, ch. 3):
    ``delta_v_mps`` from 0.2 of the stages' largest Δv (or half the required one) to
    twice the required one (beyond it w_tot,1 grows by orders of magnitude and would
    flatten the region of the design), the Lagrange optimum's lift-off-to-payload ratio
    ``lagrange_total_to_payload`` and whether it is ``lagrange_feasible`` (every mu_i >=
    1), and the bounded optimum's ``bounded_total_to_payload`` (a stage may be dropped)."""
    from ..theory import bounded_lagrange_staging, lagrange_staging

    isp, beta = summary["isp_s"], summary["structural_ratio"]
    dv_max, dv_req = summary["max_delta_v_mps"], summary["required_delta_v_mps"]
    lo = min(0.2 * dv_max, 0.5 * dv_req)
    dvs = np.linspace(lo, max(min(0.97 * dv_max, 2.0 * dv_req), 1.5 * lo), STAGING_CURVE_POINTS)
    solutions = [lagrange_staging(float(dv), isp, beta) for dv in dvs]
    return {
        "delta_v_mps": dvs,
        "lagrange_total_to_payload": np.asarray([float(s.total_to_payload) for s in solutions]),
        "lagrange_feasible": np.asarray([bool(s.feasible) for s in solutions]),
        "bounded_total_to_payload": np.asarray(
            [float(bounded_lagrange_staging(float(dv), isp, beta).total_to_payload) for dv in dvs]),
    }
