"""A dispersion's samples in their files, and any one of them flown again.

:func:`sample_table` lays out the ``samples`` of a :class:`~edla_jax.jobs.DispersionResult`
for ``samples.npz``, ``samples.csv`` and the optional ``samples.parquet`` /
``samples.nc``: one row per sample, the scalar columns of the tidy table apart from the
per-sample profiles (perturbation nodes, envelope altitudes), whose axes (node altitudes,
speed levels) are not rows and go to the summary and the netCDF coordinates. The dispersed
inputs and the landing point stay float64; the other outcomes and the profiles are
float32 (rounding below 6e-8 relative, far inside what the models know).

Sample ``k``'s random numbers are ``jax.random.fold_in(jax.random.key(seed), k)`` only,
so the stored ``sample_index`` is all that is needed to fly it again:
:func:`sample_problem` rebuilds its dispersed problem from the config, and
:func:`refly_sample` flies it alone and returns its row.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from ..config import MAX_RK4_STEPS, Config, build_problem, guidance_of, parse_dispersion, parse_guidance
from ..dispersion import (
    choose_rk4_step,
    envelope_levels_mps,
    guided_outcome,
    nominal_problem,
    outcome_columns,
    sample_outcome,
    success_statuses,
)
from ..io import SampleTable
from ..simulation import EntryProblem, TrajectoryStatus

__all__ = ["EXACT_OUTCOMES", "PROFILE_AXES", "refly_sample", "sample_axes", "sample_problem", "sample_table"]

#: The per-sample profiles of a dispersion's samples (a row per sample, a column per node
#: or level): the name of their second dimension and of the array along it.
PROFILE_AXES = {
    "atmosphere.log_density_nodes": ("density_node", "atmosphere.log_density_altitudes_m"),
    "wind.east_nodes_mps": ("wind_node", "wind.node_altitudes_m"),
    "wind.north_nodes_mps": ("wind_node", "wind.node_altitudes_m"),
    "envelope_altitude_m": ("envelope_level", "envelope_speed_mps"),
}
#: The outcome columns kept in float64 besides the dispersed inputs: the landing point
#: (a float32 longitude of a few radians is rounded to about a metre and a half).
EXACT_OUTCOMES = ("final_lon_rad", "final_lat_rad", "landing_lon_deg", "landing_lat_deg")
_AXIS_NAMES = frozenset(axis for _, axis in PROFILE_AXES.values())


def sample_axes(samples: Mapping[str, Any]) -> dict[str, list[float]]:
    """The axes of the profiles in ``samples`` (node altitudes, m; speed levels, m/s),
    for ``summary.json`` ``sample_axes``."""
    return {name: np.asarray(samples[name], dtype=float).tolist() for name in sorted(_AXIS_NAMES) if name in samples}


def _compact(name: str, values: np.ndarray, exact: frozenset[str]) -> np.ndarray:
    if values.dtype == bool:
        return values
    if np.issubdtype(values.dtype, np.integer):
        # Sample indices (at most 1e9), status codes and step counts.
        return values.astype(np.int32)
    return values.astype(np.float64 if name in exact else np.float32)


def sample_table(samples: Mapping[str, Any], summary: Mapping[str, Any]) -> SampleTable:
    """The file layout of a dispersion's ``samples`` (with its ``summary``: the inputs'
    names, the seed, the status codes): see the module docstring."""
    exact = frozenset(summary.get("inputs", {})) | frozenset(EXACT_OUTCOMES)
    columns: dict[str, np.ndarray] = {}
    profiles: dict[str, tuple[str, np.ndarray]] = {}
    axes: dict[str, tuple[str, np.ndarray]] = {}
    for name, values in samples.items():
        values = np.asarray(values)
        if name in _AXIS_NAMES:
            continue
        if name in PROFILE_AXES:
            dim, axis = PROFILE_AXES[name]
            profiles[name] = (dim, values.astype(np.float32))
            axes[dim] = (axis, np.asarray(samples[axis], dtype=float))
        else:
            columns[name] = _compact(name, values, exact)
    config = summary.get("config", {})
    disp = config.get("dispersion", {})
    codes = summary.get("status_codes") or {s.name: int(s) for s in TrajectoryStatus}
    attrs = {
        "title": "edla-jax dispersion samples",
        "Conventions": "CF-1.8",
        "seed": int(disp.get("seed", 0)),
        "integrator": str(summary.get("integrator", disp.get("integrator", ""))),
        "sample_index": "sample k's random numbers are jax.random.fold_in(jax.random.key(seed), k); "
                        "edla_jax.jobs.refly_sample(config, k) flies it again",
    }
    ordered = sorted(codes.items(), key=lambda item: item[1])
    variable_attrs = {"status": {"flag_values": np.asarray([c for _, c in ordered], dtype=np.int32),
                                 "flag_meanings": " ".join(n for n, _ in ordered)}}
    return SampleTable(columns, profiles, axes, attrs, variable_attrs)


def sample_problem(config: Config, index: int, *, parsed: tuple | None = None) -> EntryProblem:
    """Sample ``index``'s dispersed problem, rebuilt from the config alone (its inputs
    drawn again from the dispersion's seed and the index): what the Monte Carlo flew.

    Args:
        parsed: ``parse_dispersion(config)`` if the caller has it already.
    """
    _, model = parse_dispersion(config) if parsed is None else parsed
    problem = nominal_problem(build_problem(config), model)
    return model.apply(problem, model.sample(jnp.asarray(index)))


@eqx.filter_jit
def _fly(model, problem, levels_m, index, integrator, rk4_dt_s, guidance):
    if guidance is not None:
        return guided_outcome(model, problem, guidance, levels_m, index)
    inputs = model.sample(index)
    return inputs, sample_outcome(model.apply(problem, inputs), integrator, rk4_dt_s, levels_m)


def refly_sample(config: Config, index: int, *, parsed: tuple | None = None) -> dict[str, np.ndarray]:
    """Fly sample ``index`` of the config's dispersion again, alone, with the run's
    integrator (and guidance), and return its row of ``samples``: the same names, each
    a one-entry array (the profiles (1, k)).

    The inputs are the run's own (drawn from the seed and the index), so the landing point
    agrees with the stored one up to the rounding of a differently compiled program (the
    batch is vectorised), well under a millimetre.

    Args:
        parsed: ``parse_dispersion(config)`` if the caller has it already.
    """
    spec, model = parse_dispersion(config) if parsed is None else parsed
    nominal = build_problem(config)
    problem = nominal_problem(nominal, model)
    guidance = guidance_of(config, nominal, parse_guidance(config)) if config.guidance is not None else None
    levels = jnp.asarray(envelope_levels_mps(nominal, spec.envelope_levels), dtype=float)
    integrator, rk4_dt_s = spec.integrator, spec.rk4_dt_s
    if guidance is None and integrator == "auto":
        # The run's own choice: it depends on the config only.
        choice = choose_rk4_step(nominal, model, landing_tolerance_m=spec.auto_landing_tolerance_m,
                                 peak_tolerance=spec.auto_peak_tolerance, max_steps=MAX_RK4_STEPS)
        integrator = choice.integrator
        rk4_dt_s = choice.rk4_dt_s if choice.rk4_dt_s is not None else spec.rk4_dt_s
    inputs, outcome = _fly(model, problem, levels, jnp.asarray(index), integrator, rk4_dt_s, guidance)
    outcomes = {name: np.asarray(getattr(outcome, name))[None] for name in outcome.__dataclass_fields__
                if getattr(outcome, name) is not None}
    values = np.asarray(inputs.values, dtype=float)[None]
    if model.out_of_range(values)[0]:
        outcomes["status"] = np.asarray([TrajectoryStatus.invalid_input], dtype=np.int32)
    codes = success_statuses(nominal.termination, None if spec.success is None else tuple(spec.success))
    cols, ok = outcome_columns(outcomes, np.asarray(problem.initial_state), float(problem.planet.radius_m), codes)
    row: dict[str, np.ndarray] = {"sample_index": np.asarray([index], dtype=np.int64)}
    row.update({key: values[:, j] for j, key in enumerate(model.keys)})
    if model.density is not None:
        row["atmosphere.log_density_nodes"] = np.asarray(inputs.log_density_nodes)[None]
    if model.wind is not None:
        nodes = np.asarray(inputs.wind_nodes_mps)[None]
        row["wind.east_nodes_mps"], row["wind.north_nodes_mps"] = nodes[:, 0, :], nodes[:, 1, :]
    row.update(cols)
    row["status"] = np.asarray(outcomes["status"], dtype=np.int32)
    row["success"] = ok
    row["num_steps"] = np.asarray(outcomes["num_steps"])
    row["landing_lon_deg"] = (np.degrees(cols["final_lon_rad"]) + 180.0) % 360.0 - 180.0
    row["landing_lat_deg"] = np.degrees(cols["final_lat_rad"])
    row["envelope_altitude_m"] = outcomes["envelope_altitude_m"]
    return row
