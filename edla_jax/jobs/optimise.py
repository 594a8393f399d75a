"""``edla-jax optimise``: the nominal optimisation of a config's free controls.

:func:`run_optimise` reads the config's optimisation tables into library objects
(:func:`~edla_jax.config.optimisation_spec`), solves the problem
(:func:`~edla_jax.optimise.run_optimisation`) with a progress bar and a checkpoint every
``optimiser.checkpoint_every`` iterations where asked for, and returns what the command
writes. The optimum is re-flown, ending on the config's termination events, by fixed RK4
steps of an eighth of the optimiser's (:func:`rk4_trajectory`; ``[optimiser] dense_check =
"rk4"``, the default) or by the adaptive solver (:func:`edla_jax.simulation.simulate`;
``"adaptive"``): ``trajectory.npz`` and ``summary.json`` are that dense re-simulation, and
``summary.json["optimisation"]["dense_check"]`` names it (``method``, ``dt_s``) and reports
how well it meets each constraint, beside the transcription's own violations.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from ..config import Config, build_problem, optimisation_spec, read_optimise_tables, resolved
from ..config import FINAL_KEYS, OptimiseSetup
from ..dynamics import GAMMA, LAT, LON, PSI, STATE_SIZE, H, V
from ..io import trajectory_arrays, trajectory_summary, wrap_deg
from ..models import great_circle_angle_rad
from ..optimise import PATH_LIMITS, History, build_optimisation, run_optimisation
from ..simulation import (STATUS_NAMES, Trajectory, flight_condition, rk4_steps, simulate, simulate_fixed_step,
                          vector_field)
from ..simulation.executable_cache import call_cached
from .common import check_iterations_override, fingerprint, load_solver_checkpoint, progress_bar, save_solver_checkpoint

__all__ = ["CHECKPOINT", "OptimiseResult", "config_fingerprint", "default_check_step_s", "planned_optimisation",
           "rk4_trajectory", "run_optimise", "solver_run_hooks"]

_simulate_jit = eqx.filter_jit(simulate)
#: The re-simulation's RK4 step is the optimiser's own step divided by this.
RK4_CHECK_REFINEMENT = 8


def default_check_step_s(t_final_s: float, steps: int) -> float:
    """The default RK4 step of the re-simulation, s: the transcription's step
    ``t_final_s / steps`` over :data:`RK4_CHECK_REFINEMENT`, rounded down to two
    significant digits (the step is static in the compiled program, so a repeated run
    whose final time moved by rounding reuses it)."""
    dt = t_final_s / steps / RK4_CHECK_REFINEMENT
    exponent = math.floor(math.log10(dt)) - 1
    digits = max(math.floor(dt / 10.0**exponent + 1e-9), 1)
    return digits / 10.0**-exponent if exponent < 0 else digits * 10.0**exponent


def rk4_trajectory(problem, dt_s: float) -> Trajectory:
    """The flight of ``problem`` by fixed RK4 steps of about ``dt_s`` seconds, as a
    :class:`~edla_jax.simulation.Trajectory` (what the adaptive
    :func:`~edla_jax.simulation.simulate` returns, without its diffrax program).

    The end (event, status, final state, heat load and peaks) is
    :func:`~edla_jax.simulation.simulate_fixed_step`'s, which ends on the same events as
    the adaptive solve; the time history on the save grid is an RK4 integration of the
    same vector field (:func:`~edla_jax.simulation.rk4_steps`) with substeps of at most
    ``dt_s``, masked after the end.

    Args:
        problem: the trajectory (an :class:`~edla_jax.simulation.EntryProblem`).
        dt_s: RK4 step, s: a number (static) or an array (traced: one program for every
            step, which the command builds while the optimiser runs, before the step is
            known).
    """
    end = simulate_fixed_step(problem, dt_s)
    settings = problem.settings
    save_dt = settings.save_dt_s
    substeps = jnp.maximum(1.0, jnp.ceil(save_dt / dt_s - 1e-9))
    h = save_dt / substeps
    substeps = substeps.astype(int)
    grid = settings.save_grid_s(problem.termination.max_time_s)
    y0 = jnp.concatenate([problem.initial_state, jnp.zeros(1)])

    def field(t, y):
        return vector_field(t, y, problem)

    def interval(y, t0):
        return rk4_steps(field, t0, y, h, substeps), y

    _, ys = jax.lax.scan(interval, y0, grid)
    valid = (grid <= end.t_final_s) & jnp.all(jnp.isfinite(ys), axis=1)
    ys = jnp.where(valid[:, None], ys, end.final_state[None, :])

    def condition_at(t, y):
        return flight_condition(t, y[:STATE_SIZE], problem.vehicle, problem.controls, problem.atmosphere,
                                problem.planet, problem.wind)[1]

    return Trajectory(
        t_s=grid, state=ys, valid=valid, condition=jax.vmap(condition_at)(grid, ys), t_final_s=end.t_final_s,
        final_state=end.final_state, final_condition=condition_at(end.t_final_s, end.final_state),
        status=end.status, num_steps=end.num_steps, heat_load_J_m2=end.heat_load_J_m2,
        peak_heat_rate_W_m2=end.peak_heat_rate_W_m2, peak_heat_rate_time_s=end.peak_heat_rate_time_s,
        peak_load_factor_g=end.peak_load_factor_g, peak_load_factor_time_s=end.peak_load_factor_time_s,
        peak_dynamic_pressure_Pa=end.peak_dynamic_pressure_Pa,
        peak_dynamic_pressure_time_s=end.peak_dynamic_pressure_time_s,
    )


_rk4_trajectory_jit = eqx.filter_jit(rk4_trajectory)


def _dense_check_rk4(problem, dt_s) -> Trajectory:
    """:func:`rk4_trajectory` through its kept program (the step an argument of it)."""
    dt = np.asarray(float(dt_s))
    return call_cached(rk4_trajectory, _rk4_trajectory_jit, problem, dt, name="dense-check")


def _after_the_solve_ahead(optimisation, dense_check: str, check_dt_s: float | None,
                           steps: int) -> tuple[Callable[[], None], Callable[[], None]]:
    """``(start, wait)``: ``start()`` compiles the programs that run after the solve (the
    evaluation of the answer and the RK4 dense check) on a thread of their own, running
    each once at the starting point; ``wait()`` waits for that thread, if started.

    They depend on the problem's structure only, so the answer's calls then take the
    programs this thread built (the executable cache keeps what a process has run).
    The command starts it as the solver's step program compiles (a first run of this
    shape): on two cores these compilations overlap that one and the iterations, and
    this thread's tracing comes after the step's, not taking turns with it at Python's
    lock. A repeated command starts it once the step is loaded: this thread then reads
    the two programs from their files while the iterations run, rather than after them.
    An error on the thread leaves the work to those calls."""
    import threading

    from ..optimise.nominal import evaluate_at

    def build():
        try:
            z0 = optimisation.initial_z()
            evaluation0, _, problem0 = evaluate_at(optimisation, z0)
            if dense_check == "rk4":
                # Any step serves (it is an argument); the start's is as good as another.
                dt = check_dt_s if check_dt_s is not None else default_check_step_s(
                    optimisation.final_time_s(z0, evaluation0), steps)
                jax.block_until_ready(_dense_check_rk4(problem0, dt))
        except Exception:  # the calls after the solve build what this could not
            pass

    thread = threading.Thread(target=build, name="edla-after-solve", daemon=True)

    def wait():
        if thread.ident is not None:  # started
            thread.join()

    return thread.start, wait


#: The optimiser's checkpoint file in an output folder.
CHECKPOINT = "checkpoint.ckpt"


@dataclass
class OptimiseResult:
    """What ``edla-jax optimise`` writes: ``trajectory.npz`` arrays, ``summary.json``,
    ``controls.npz`` arrays and ``history.csv`` (header + rows)."""

    arrays: dict[str, np.ndarray]
    summary: dict
    controls: dict[str, np.ndarray]
    history_header: list[str]
    history: list[list[float]]
    trajectory: Trajectory
    limits: dict[str, float] = field(default_factory=dict)
    message: str = ""
    problem: object = None  # the EntryProblem flown (the optimum)


def config_fingerprint(config: Config) -> str:
    """The fingerprint of an optimisation run: the resolved config."""
    return fingerprint({"config": resolved(config)})


def solver_run_hooks(optimisation, solver, ckpt: Path | None, run_fingerprint: str, source: str, resume: bool,
                     every: int, progress: bool, desc: str, max_iterations: int):
    """The state and history to continue (from ``ckpt`` with ``resume``), and the
    ``on_step`` callback (progress bar, checkpoint every ``every`` iterations) of a solver
    run; returns ``(state, history, on_step, close)`` where ``close(state, history)`` ends
    the bar and writes the last checkpoint."""
    state, history = None, None
    if resume and ckpt is not None and ckpt.exists():
        template = solver.init(optimisation)
        state, rows = load_solver_checkpoint(ckpt, template, run_fingerprint, source)
        history = History(columns=[*solver.history_columns(optimisation), "wall_time_s"], rows=rows)
    bar = progress_bar(max_iterations, desc, initial=0 if state is None else int(state.iteration)) if progress else None

    def on_step(state, report, history):
        if bar is not None:
            bar.update(1)
            bar.set_postfix(objective=f"{float(report.objective):.6g}", worst_violation=f"{float(report.worst_violation):.2e}")
        if ckpt is not None and int(state.iteration) % every == 0:
            save_solver_checkpoint(ckpt, state, history, run_fingerprint)

    def close(state, history):
        if bar is not None:
            bar.close()
        if ckpt is not None:
            save_solver_checkpoint(ckpt, state, history, run_fingerprint)

    return state, history, on_step, close


def _final_errors(final_state: np.ndarray, constraints) -> dict[str, float]:
    """Errors of the terminal conditions in the config's units (m, m/s, deg)."""
    out = {}
    slot = {"altitude_m": H, "speed_mps": V, "flight_path_deg": GAMMA, "heading_deg": PSI,
            "latitude_deg": LAT, "longitude_deg": LON}
    for key in FINAL_KEYS:
        target = getattr(constraints.final, key)
        if target is None:
            continue
        value = float(final_state[slot[key]])
        if key.endswith("_deg"):
            value = math.degrees(value)
        out[f"final_{key}_error"] = value - target
    return out


def _node_positions(schedule) -> np.ndarray:
    n = schedule.values_rad.shape[0]
    return float(schedule.start) + (float(schedule.end) - float(schedule.start)) * np.linspace(0.0, 1.0, n)


def planned_optimisation(config: Config, setup: OptimiseSetup, iterations: int | None = None):
    """The config's :class:`~edla_jax.config.OptimisationSpec`, the problem it describes
    and the iteration limit (``iterations``, from the command line, overrides
    ``optimiser.iterations``)."""
    check_iterations_override(config, iterations)
    spec = optimisation_spec(config, setup)
    optimisation = build_optimisation(build_problem(config), spec.objective, spec.constraints, spec.free,
                                      spec.transcription)
    return spec, optimisation, iterations if iterations is not None else spec.iterations


def run_optimise(
    config: Config,
    iterations: int | None = None,
    checkpoint: str | os.PathLike | None = None,
    resume: bool = False,
    progress: bool = False,
    setup: OptimiseSetup | None = None,
) -> OptimiseResult:
    """Optimise the config's free controls (``edla-jax optimise``).

    Args:
        config: a loaded config with ``[objective]`` (and ``[constraints]``,
            ``[optimiser]``) tables and at least one ``controls.*.optimise = true``.
        iterations: overrides ``optimiser.iterations``.
        checkpoint: where to write checkpoints (none if ``None``).
        resume: continue from ``checkpoint`` if it exists.
        progress: show a tqdm progress bar on stderr.
    """
    setup = read_optimise_tables(config) if setup is None else setup
    start = time.perf_counter()
    spec, optimisation, max_iterations = planned_optimisation(config, setup, iterations)
    run_fingerprint = config_fingerprint(config)
    solver = spec.options.solver()
    setup_s = time.perf_counter() - start
    ckpt = Path(checkpoint) if checkpoint is not None else None
    state, history, on_step, close = solver_run_hooks(
        optimisation, solver, ckpt, run_fingerprint, config.source, resume, spec.checkpoint_every, progress,
        "optimise", max_iterations,
    )
    ahead, wait = _after_the_solve_ahead(optimisation, setup.optimiser.dense_check, setup.optimiser.dense_check_dt_s,
                                         spec.transcription.steps)
    result = run_optimisation(optimisation, spec.options, max_iterations, state=state, history=history, on_step=on_step,
                              alongside=ahead, before_evaluation=wait)
    close(result.state, result.history)

    ev = result.evaluation
    problem_opt = result.problem
    t_sim = time.perf_counter()
    check = {"method": setup.optimiser.dense_check}
    if check["method"] == "adaptive":
        traj = jax.block_until_ready(_simulate_jit(problem_opt))
    else:
        dt_s = setup.optimiser.dense_check_dt_s
        if dt_s is None:
            dt_s = default_check_step_s(result.t_final_s, spec.transcription.steps)
        check["dt_s"] = float(dt_s)
        traj = jax.block_until_ready(_dense_check_rk4(problem_opt, dt_s))
    resim_s = time.perf_counter() - t_sim

    arrays = trajectory_arrays(traj)
    radius = float(problem_opt.planet.radius_m)
    summary = trajectory_summary(traj, STATUS_NAMES, radius_m=radius)
    cons = setup.constraints
    dense = {**check, **_final_errors(np.asarray(traj.final_state), cons)}
    dense_peaks = {
        "max_heat_rate_W_m2": float(traj.peak_heat_rate_W_m2),
        "max_load_factor_g": float(traj.peak_load_factor_g),
        "max_dynamic_pressure_Pa": float(traj.peak_dynamic_pressure_Pa),
    }
    for key in PATH_LIMITS:
        limit = getattr(cons, key)
        if limit is not None:
            dense[f"{key}_peak_over_limit"] = dense_peaks[key] / limit
    if cons.max_heat_load_J_m2 is not None:
        dense["max_heat_load_J_m2_over_limit"] = float(traj.heat_load_J_m2) / cons.max_heat_load_J_m2
    fs = np.asarray(ev.info.final_state)
    terms = []
    for t in setup.objective.term_list():
        entry = {"kind": t.kind, "weight": t.weight}
        if t.kind == "target":
            lat_t, lon_t = math.radians(t.latitude_deg), math.radians(t.longitude_deg)
            entry["miss_distance_m"] = radius * float(great_circle_angle_rad(lat_t, lon_t, fs[LAT], fs[LON]))
            entry["dense_miss_distance_m"] = radius * float(great_circle_angle_rad(
                lat_t, lon_t, float(traj.final_state[LAT]), float(traj.final_state[LON])))
        terms.append(entry)
    summary["optimisation"] = {
        "status": result.status.name,
        "message": result.message,
        "method": spec.options.method,
        "transcription": optimisation.transcription,
        "iterations": result.iterations,
        "objective": float(ev.objective),
        "objective_terms": terms,
        "final_latitude_deg": math.degrees(float(fs[LAT])),
        "final_longitude_deg": wrap_deg(math.degrees(float(fs[LON])), -180.0),
        "t_final_s": result.t_final_s,
        "worst_violation": result.worst_violation,
        "violations": result.violations,
        "constraint_tolerance": spec.options.constraint_tolerance,
        "transcription_final_errors": _final_errors(fs, cons),
        "dense_check": dense,
        "setup_s": setup_s,
        "first_iteration_s": result.first_step_s,
        "iterations_s": result.loop_s,
        "resimulation_s": resim_s,
    }
    summary["wall_time_s"] = time.perf_counter() - start
    summary["config"] = resolved(config)

    alpha, bank = problem_opt.controls.alpha, problem_opt.controls.bank
    _, t_final, _ = optimisation.unpack(result.z)
    controls = {
        "alpha_nodes_deg": np.degrees(np.asarray(alpha.nodes_rad)),
        "bank_nodes_deg": np.degrees(np.asarray(bank.nodes_rad)),
        "alpha_node_positions": _node_positions(alpha),
        "bank_node_positions": _node_positions(bank),
        "independent": np.asarray(alpha.independent),
        "interpolation": np.asarray(alpha.interpolation),
        "t_final_s": np.asarray(float(t_final)),
        "decision_vector": np.asarray(result.z),
        "t_s": arrays["t_s"],
        "alpha_deg": np.degrees(arrays["alpha_rad"]),
        "bank_deg": np.degrees(arrays["sigma_rad"]),
    }
    limits = {k: getattr(cons, k) for k in PATH_LIMITS if getattr(cons, k) is not None}
    return OptimiseResult(arrays, summary, controls, result.history.columns, result.history.rows, traj, limits,
                          result.message, problem_opt)
