"""What the figures of ``edla-jax optimise`` draw, in NumPy (:class:`OptimisationFigureData`).

The figures need one thing the optimisation's result does not hold as numbers: the
constraint boundaries of ``altitude_speed_limits.png``, the heat rate, load factor and
dynamic pressure of the vehicle's own models over an (altitude, speed) mesh. They are
computed here, with JAX, by :func:`figure_data`; what it returns pickles without JAX, so
that a console run hands it to its figure helper (:mod:`edla_jax.plots.helper`), which
draws with matplotlib alone. This module imports neither JAX (but in :func:`figure_data`
and :func:`limit_mesh`) nor matplotlib.
"""

from __future__ import annotations

import functools
from typing import Any, NamedTuple

import numpy as np

__all__ = ["MESH_POINTS", "OptimisationFigureData", "figure_data", "limit_mesh"]

#: Points of the limit mesh along each of altitude and speed.
MESH_POINTS = 120


class OptimisationFigureData(NamedTuple):
    """The optimise figures' data (SI): the optimum's ``trajectory.npz`` arrays, its
    ``summary.json``, ``controls.npz`` and ``history.csv`` (header, rows), the path limits
    drawn, and the limit mesh (``h_m``, ``v_mps``: (n, n) altitudes and speeds;
    ``heat_rate_W_m2``, ``load_factor_g``, ``dynamic_pressure_Pa`` on it), None without
    path limits or a problem to evaluate."""

    arrays: dict[str, np.ndarray]
    summary: dict
    controls: dict[str, Any]
    history_header: list[str]
    history: list[list[float]]
    limits: dict[str, float]
    limit_mesh: dict[str, np.ndarray] | None


def figure_data(result) -> OptimisationFigureData:
    """The figures' data of an :class:`~edla_jax.jobs.OptimiseResult`: its arrays and
    tables, and the limit mesh at the mean flown angle of attack and zero bank (over 0.5-1.05
    of the flown speeds and 0.8-1.05 of the altitudes)."""
    mesh = None
    limits = dict(result.limits or {})
    if limits and getattr(result, "problem", None) is not None:
        import jax.numpy as jnp

        from ..simulation import constant_controls

        a = result.arrays
        v, h = np.asarray(a["v_mps"], float), np.asarray(a["h_m"], float)
        v_grid = np.linspace(max(1.0, 0.5 * float(v.min())), 1.05 * float(v.max()), MESH_POINTS)
        h_grid = np.linspace(max(0.0, 0.8 * float(h.min())), 1.05 * float(h.max()), MESH_POINTS)
        H, V = np.meshgrid(h_grid, v_grid, indexing="ij")
        controls = constant_controls(float(np.mean(a["alpha_rad"])), 0.0)
        base = jnp.asarray(np.asarray(result.trajectory.final_state[:7]))
        q, n, p = limit_mesh(result.problem, controls, base, jnp.asarray(H), jnp.asarray(V))
        mesh = {"h_m": H, "v_mps": V, "heat_rate_W_m2": np.asarray(q), "load_factor_g": np.asarray(n),
                "dynamic_pressure_Pa": np.asarray(p)}
    return OptimisationFigureData(
        arrays={k: np.asarray(v) for k, v in result.arrays.items()}, summary=result.summary,
        controls={k: np.asarray(v) for k, v in result.controls.items()}, history_header=list(result.history_header),
        history=result.history, limits=limits, limit_mesh=mesh)


def limit_mesh(problem, controls, base_state, h_m, v_mps):
    """Heat rate (W/m²), load factor (g) and dynamic pressure (Pa) of ``base_state`` moved to
    every altitude ``h_m`` and speed ``v_mps`` of a mesh: one compiled program (mesh, models
    and controls as its arguments, so a repeated command reads it back from the persistent
    cache) rather than every operation of the models dispatched on its own."""
    return _limit_mesh_program()(problem, controls, base_state, h_m, v_mps)


@functools.cache
def _limit_mesh_program():
    import equinox as eqx
    import jax

    from ..simulation import flight_condition

    @eqx.filter_jit
    def mesh(problem, controls, base_state, h_m, v_mps):
        def one(h, v):
            state = base_state.at[0].set(h).at[3].set(v)
            _, c = flight_condition(0.0, state, problem.vehicle, controls, problem.atmosphere, problem.planet)
            return c.heat_rate_W_m2, c.load_factor_g, c.dynamic_pressure_Pa

        return jax.vmap(jax.vmap(one))(h_m, v_mps)

    return mesh
