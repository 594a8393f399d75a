"""Guided flights for ``edla-jax simulate`` and ``edla-jax dispersion``: the config's
``[guidance]`` closed loop (:func:`edla_jax.config.guidance_of`) flown once, or per sample.

:func:`run_guided_flight` flies the nominal in closed loop with its per-cycle history
and returns what ``simulate`` writes: the ``trajectory.npz`` arrays (one entry per
guidance cycle, then the exact end of the flight), ``summary.json`` (the usual fields and
a ``guidance`` block: the miss from the target, its components, the reversals, the bank
flown) and the history (``guidance_history.csv``). For a dispersion,
:func:`guided_dispersion_summary` gives the ``guidance`` block of its ``summary.json`` (miss
statistics, reversals, the probability of exceeding the load limit), and
:func:`sample_histories` re-flies a few samples with their histories.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax import Array

from ..config import Config, GuidanceConfig, build_problem, guidance_of, parse_guidance, resolved, resolved_guidance
from ..dispersion import MonteCarloResult, describe, exceedance, guided_outcome
from ..guidance import GuidedFlight, GuidedSimulation
from ..io import TRAJECTORY_ARRAY_NAMES, outcome_summary, wrap_deg
from ..simulation import STATUS_NAMES, ControlSchedules, EntryProblem, Schedule, flight_condition
from ..simulation.executable_cache import call_cached

__all__ = [
    "HISTORY_SAMPLES",
    "MISS_PERCENTILES",
    "GuidedRun",
    "guided_arrays",
    "guided_dispersion_summary",
    "guided_fields",
    "guided_limits",
    "history_columns",
    "history_sample_indices",
    "run_guided_flight",
    "sample_histories",
]

#: The percentiles of the miss distance a guided dispersion reports.
MISS_PERCENTILES = (50.0, 90.0, 95.0, 99.0)
#: Samples a guided dispersion re-flies with their per-cycle histories.
HISTORY_SAMPLES = 5
_SAME_TIME_S = 1e-9


@eqx.filter_jit
def _conditions(problem: EntryProblem, t_s: Array, states: Array, sigma_rad: Array):
    def one(t, y, sigma):
        controls = ControlSchedules(problem.controls.alpha, Schedule(sigma))
        _, c = flight_condition(t, y, problem.vehicle, controls, problem.atmosphere, problem.planet)
        return c

    return jax.vmap(one)(t_s, states, sigma_rad)


def history_columns(flight: GuidedFlight) -> dict[str, np.ndarray]:
    """The per-cycle history of a flight flown with ``history=True``, the cycles it flew
    (those that started before its end), one array per :class:`~edla_jax.guidance.GuidanceHistory`
    field (SI)."""
    if flight.history is None:
        raise ValueError("the flight has no history: fly it with history=True")
    hist = {name: np.asarray(getattr(flight.history, name), dtype=float) for name in flight.history.__dataclass_fields__}
    t = hist["t_s"]
    keep = np.isfinite(t) & (t < float(np.asarray(flight.t_final_s)) - _SAME_TIME_S)
    return {name: values[keep] for name, values in hist.items()}


def guided_arrays(flight: GuidedFlight, problem: EntryProblem, history: Mapping[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The ``trajectory.npz`` arrays of a guided flight (SI): the true state at the start
    of each guidance cycle, then the exact end of the flight (``flight.final_state``).

    The loads, Mach number and angle of attack are those of :func:`~edla_jax.simulation.flight_condition`
    at each point; ``sigma_rad`` is the bank flown at the cycle (at the end: the last
    cycle's, held); the mass and the heat load are the flight's own.
    """
    t = np.asarray(history["t_s"], dtype=float)
    t_final = float(np.asarray(flight.t_final_s))
    final = np.asarray(flight.final_state, dtype=float)
    states = np.column_stack([history["altitude_m"], history["longitude_rad"], history["latitude_rad"],
                              history["speed_mps"], history["flight_path_rad"], history["heading_rad"],
                              history["mass_kg"]])
    states = np.vstack([states, final[None, :7]])
    times = np.append(t, t_final)
    bank = np.asarray(history["bank_rad"], dtype=float)
    sigma = np.append(bank, bank[-1])  # the first cycle starts at t = 0: never empty
    c = _conditions(problem, jnp.asarray(times), jnp.asarray(states), jnp.asarray(sigma))
    heat_rate = np.asarray(c.heat_rate_W_m2, dtype=float)
    heat_load = np.append(history["heat_load_J_m2"], final[7])
    arrays = {
        "t_s": times, "h_m": states[:, 0], "lon_rad": states[:, 1], "lat_rad": states[:, 2], "v_mps": states[:, 3],
        "gamma_rad": states[:, 4], "psi_rad": states[:, 5], "m_kg": states[:, 6],
        "alpha_rad": np.asarray(c.alpha_rad, dtype=float), "sigma_rad": sigma, "heat_rate_W_m2": heat_rate,
        "heat_load_J_m2": heat_load, "dynamic_pressure_Pa": np.asarray(c.dynamic_pressure_Pa, dtype=float),
        "load_factor_g": np.asarray(c.load_factor_g, dtype=float), "mach": np.asarray(c.mach, dtype=float),
    }
    return {name: np.asarray(arrays[name], dtype=float) for name in TRAJECTORY_ARRAY_NAMES}


def guided_fields(flight: GuidedFlight) -> dict:
    """The guided outcome of one flight as plain numbers (m, degrees, counts)."""
    def num(name):
        return float(np.asarray(getattr(flight, name)))

    return {
        "miss_m": num("miss_m"),
        "miss_downrange_m": num("miss_downrange_m"),
        "miss_crossrange_m": num("miss_crossrange_m"),
        "reversals": int(round(num("reversals"))),
        "mean_abs_bank_deg": math.degrees(num("mean_abs_bank_rad")),
        "max_abs_bank_deg": math.degrees(num("max_abs_bank_rad")),
        "final_command_deg": math.degrees(num("final_command_rad")),
        "density_ratio": num("density_ratio"),
        "lift_drag_ratio": num("lift_drag_ratio"),
        "peak_load_factor_time_s": num("peak_load_factor_time_s"),
        "peak_heat_rate_time_s": num("peak_heat_rate_time_s"),
        "peak_dynamic_pressure_time_s": num("peak_dynamic_pressure_time_s"),
    }


def _flight_block(config: Config, spec: GuidanceConfig) -> dict:
    table = resolved_guidance(config, spec)
    target = dict(table["target"])
    if target.get("longitude_deg") is not None:  # as the config may give it; a summary's is wrapped
        target["longitude_deg"] = wrap_deg(float(target["longitude_deg"]), -180.0)
    return {"law": spec.law, "target": target, "period_s": spec.period_s, "dt_s": spec.dt_s}


def _fly_with_history(gs: GuidedSimulation, problem: EntryProblem) -> GuidedFlight:
    return gs(problem, history=True)


_fly_with_history_jit = eqx.filter_jit(_fly_with_history)


@dataclass(frozen=True)
class GuidedRun:
    """A guided nominal flight: the ``trajectory.npz`` arrays, the ``summary.json`` dict,
    the :class:`~edla_jax.guidance.GuidedFlight` and its per-cycle history
    (:func:`history_columns`)."""

    arrays: dict[str, np.ndarray]
    summary: dict
    flight: GuidedFlight
    history: dict[str, np.ndarray]


def run_guided_flight(config: Config, spec: GuidanceConfig | None = None) -> GuidedRun:
    """What ``edla-jax simulate`` writes for a config with ``[guidance]``: the nominal
    flown in closed loop with its history."""
    spec = parse_guidance(config) if spec is None else spec
    problem = build_problem(config)
    gs = guidance_of(config, problem, spec)
    start = time.perf_counter()
    # Kept where the command line keeps executables: tracing the closed loop (the law, its
    # predictor and the predictor's derivative) costs several times its run.
    flight = jax.block_until_ready(call_cached(_fly_with_history, _fly_with_history_jit, gs, problem,
                                               name="guided-flight"))
    wall = time.perf_counter() - start
    history = history_columns(flight)
    arrays = guided_arrays(flight, problem, history)
    summary = outcome_summary(arrays, flight, STATUS_NAMES, radius_m=float(problem.planet.radius_m))
    summary["num_points"] = int(arrays["t_s"].shape[0])
    summary["guidance"] = {**_flight_block(config, spec), **guided_fields(flight), "cycles": int(history["t_s"].size)}
    summary["wall_time_s"] = wall
    summary["config"] = resolved(config)
    summary["config"]["guidance"] = resolved_guidance(config, spec)
    return GuidedRun(arrays=arrays, summary=summary, flight=flight, history=history)


def guided_limits(spec: GuidanceConfig, limits: Mapping[str, float]) -> dict[str, float]:
    """``limits`` (``[constraints]`` and ``[dispersion.limits]``) with the guidance's path
    limits where those give none."""
    out = dict(limits)
    if spec.max_load_factor_g is not None:
        out.setdefault("max_load_factor_g", spec.max_load_factor_g)
    if spec.max_heat_rate_W_m2 is not None:
        out.setdefault("max_heat_rate_W_m2", spec.max_heat_rate_W_m2)
    return out


def _navigation_sigma_named(sigma) -> dict[str, float]:
    """The 1-sigma navigation errors on the state (SI, radians) under the summary's names
    and units (the resolved config keeps the state-ordered list)."""
    h, lon, lat, v, gamma, psi, m = (float(x) for x in sigma)
    return {"altitude_m": h, "longitude_deg": math.degrees(lon), "latitude_deg": math.degrees(lat), "speed_mps": v,
            "flight_path_deg": math.degrees(gamma), "heading_deg": math.degrees(psi), "mass_kg": m}


def guided_dispersion_summary(config: Config, spec: GuidanceConfig, mc: MonteCarloResult) -> dict:
    """The ``guidance`` block of a guided dispersion's ``summary.json``: the miss
    distance's statistics (mean, max, the :data:`MISS_PERCENTILES`), its components, the
    reversals, and the probability of a peak load factor above the limit (the
    ``[constraints]``/``[dispersion.limits]`` limit, else the guidance's), over the
    successful samples."""
    ok, cols = mc.ok, mc.columns
    miss = describe(cols["miss_m"][ok], MISS_PERCENTILES)
    block = {
        **_flight_block(config, spec),
        "miss_m": miss,
        "miss_downrange_m": describe(cols["miss_downrange_m"][ok], MISS_PERCENTILES),
        "miss_crossrange_m": describe(cols["miss_crossrange_m"][ok], MISS_PERCENTILES),
        "reversals": describe(cols["reversals"][ok], MISS_PERCENTILES),
        "mean_abs_bank_deg": describe(np.degrees(cols["mean_abs_bank_rad"][ok]), MISS_PERCENTILES),
        "navigation_sigma": _navigation_sigma_named(resolved_guidance(config, spec)["navigation_sigma"]),
    }
    limit = mc.limits.get("max_load_factor_g")
    if limit is not None:
        block["load_factor_exceedance"] = exceedance(cols["peak_load_factor_g"][ok], limit, mc.confidence)
    return block


def history_sample_indices(mc: MonteCarloResult, count: int = HISTORY_SAMPLES) -> list[int]:
    """Up to ``count`` successful samples spread over the miss distribution: the
    smallest, the median, the 90th and 99th percentile, and the largest miss."""
    ok = np.flatnonzero(mc.ok)
    if ok.size == 0 or count < 1:
        return []
    order = ok[np.argsort(mc.columns["miss_m"][ok], kind="stable")]
    where = np.unique(np.round(np.array([0.0, 0.5, 0.9, 0.99, 1.0])[: max(count, 1)] * (order.size - 1)).astype(int))
    chosen = [int(order[k]) for k in where]
    for k in order:  # fewer distinct quantiles than asked (a small run): fill from the rest
        if len(chosen) >= min(count, order.size):
            break
        if int(k) not in chosen:
            chosen.append(int(k))
    return chosen[:count]


@eqx.filter_jit
def _history_of(model, problem, gs: GuidedSimulation, levels, index):
    # One sample at a time: one small program, compiled once for every index (a vmap of
    # the closed loop compiles several times slower than it flies a handful of samples).
    return guided_outcome(model, problem, gs, levels, index, history=True)[1]


def sample_histories(mc: MonteCarloResult, gs: GuidedSimulation, indices: Sequence[int]) -> dict[str, np.ndarray]:
    """Samples ``indices`` of a guided dispersion flown again with their per-cycle
    histories: ``sample_index`` (K,), ``miss_m`` and ``t_final_s`` (K,) and every history
    field (K, C), NaN after each flight's end. Each is the dispersion's own sample (its
    inputs and navigation error), flown alone rather than batched: the two programs round
    differently, and the loop amplifies that to centimetres at the end."""
    idx = np.asarray(list(indices), dtype=np.int64)
    if idx.size == 0:
        return {}
    levels = jnp.asarray(mc.envelope_speeds_mps, dtype=float)
    flights = [_history_of(mc.model, mc.problem, gs, levels, jnp.asarray(i)) for i in idx]
    out = {"sample_index": idx, "miss_m": np.asarray([f.miss_m for f in flights], dtype=float),
           "t_final_s": np.asarray([f.t_final_s for f in flights], dtype=float)}
    for name in flights[0].history.__dataclass_fields__:
        out[name] = np.stack([np.asarray(getattr(f.history, name), dtype=float) for f in flights])
    return out
