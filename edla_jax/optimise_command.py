"""``edla-jax optimise CONFIG --out DIR``: the optimiser's Python driver and result files.

:func:`run_optimise` is the pure Python entry point (a loaded config in, what the command
writes out); :func:`command_optimise` is the CLI handler. The driver calls the jitted
:func:`edla_jax.optimise.step` once per iteration (one compiled program, whatever the
multipliers), shows a progress bar with the objective and the worst violation, writes a
checkpoint every ``optimiser.checkpoint_every`` iterations and resumes from it.

The optimum is re-flown by the adaptive solver (:func:`edla_jax.simulate.simulate`,
ending on the config's termination events): ``trajectory.npz`` and ``summary.json`` are
that dense re-simulation, and ``summary.json["optimisation"]["dense_check"]`` reports how
well it meets each constraint, beside the transcription's own violations.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .config import Config, ConfigError, load_config, resolved
from .dynamics import GAMMA, LAT, LON, PSI, H, V
from .io import to_jsonable, trajectory_arrays, trajectory_summary
from .optimise import (
    FINAL_KEYS,
    PATH_LIMITS,
    STATUS,
    build_optimisation,
    finish,
    history_columns,
    init_state,
    miss_distance_m,
    read_optimise_tables,
    step,
)
from .simulate import STATUS_NAMES, Trajectory, simulate

_step_jit = eqx.filter_jit(step)
_simulate_jit = eqx.filter_jit(simulate)
CHECKPOINT = "checkpoint.npz"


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


def _fingerprint(config: Config) -> str:
    data = {"config": resolved(config)}
    return hashlib.sha256(json.dumps(to_jsonable(data), sort_keys=True, default=str).encode()).hexdigest()[:16]


def save_checkpoint(path: Path, state, history: list[list[float]], fingerprint: str) -> None:
    """Write the solver state (every leaf) and the history so far, atomically."""
    leaves = jax.tree.leaves(state)
    arrays = {f"leaf_{i}": np.asarray(x) for i, x in enumerate(leaves)}
    arrays["history"] = np.asarray(history, dtype=float).reshape(len(history), -1) if history else np.zeros((0, 0))
    arrays["fingerprint"] = np.asarray(fingerprint)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp.npz")
    np.savez(tmp, **arrays)
    os.replace(tmp, path)


def load_checkpoint(path: Path, template, fingerprint: str, source: str):
    """(state, history) from a checkpoint; the template gives the pytree structure."""
    try:
        data = np.load(path)
    except (OSError, ValueError) as err:
        raise ConfigError(path, None, f"a readable optimise checkpoint ({err})") from None
    if str(data["fingerprint"]) != fingerprint:
        raise ConfigError(source, None, f"the config the checkpoint {path} was written for (it differs; run without --resume)")
    leaves, treedef = jax.tree.flatten(template)
    new = []
    for i, ref in enumerate(leaves):
        x = data[f"leaf_{i}"]
        if x.shape != np.shape(ref):
            raise ConfigError(path, None, "a checkpoint of the same problem size (run without --resume)")
        new.append(jnp.asarray(x, dtype=jnp.asarray(ref).dtype))
    history = [list(r) for r in data["history"]]
    return jax.tree.unflatten(treedef, new), history


def drive_steps(prob, options, state, max_iterations: int, ckpt: Path | None, fingerprint: str, source: str,
                resume: bool, every: int, progress: bool, desc: str):
    """Run the jitted :func:`edla_jax.optimise.step` from Python until ``state`` finishes
    or reaches ``max_iterations``: a tqdm bar (``desc``) with the objective and the worst
    violation, a history row per iteration (the state's record and the cumulative wall
    time), a checkpoint every ``every`` iterations and at the end, and with ``resume``
    the continuation of the checkpoint ``ckpt`` (a state stopped by the iteration limit
    goes on when more are allowed). Shared by the nominal and the robust optimisations.
    Returns ``(state, history, first_step_s, loop_s)``."""
    history: list[list[float]] = []
    if resume and ckpt is not None and ckpt.exists():
        state, history = load_checkpoint(ckpt, state, fingerprint, source)
        if STATUS[int(state.status)] == "max_iterations":  # more iterations may be allowed now
            state = eqx.tree_at(lambda s: s.status, state, jnp.zeros_like(state.status))
    wall0 = history[-1][-1] if history else 0.0
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=max_iterations, initial=int(state.iteration), desc=desc, file=sys.stderr, leave=False)
    first_step_s = None
    loop_start = time.perf_counter()
    while int(state.status) == 0 and int(state.iteration) < max_iterations:
        t_step = time.perf_counter()
        state = _step_jit(prob, options, state)
        record = np.asarray(state.record)
        now = time.perf_counter()
        if first_step_s is None:
            first_step_s = now - t_step
        history.append([*record.tolist(), wall0 + now - loop_start])
        if bar is not None:
            bar.update(1)
            bar.set_postfix(objective=f"{record[2]:.6g}", worst_violation=f"{record[5]:.2e}")
        if ckpt is not None and int(state.iteration) % every == 0:
            save_checkpoint(ckpt, state, history, fingerprint)
    if bar is not None:
        bar.close()
    state = finish(state, max_iterations)
    loop_s = time.perf_counter() - loop_start
    if ckpt is not None:
        save_checkpoint(ckpt, state, history, fingerprint)
    return state, history, first_step_s, loop_s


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


def run_optimise(
    config: Config,
    iterations: int | None = None,
    checkpoint: str | os.PathLike | None = None,
    resume: bool = False,
    progress: bool = False,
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
    setup = read_optimise_tables(config)
    if iterations is not None and iterations <= 0:
        raise ConfigError(config.source, "optimiser.iterations", "an integer > 0 (from --iterations)")
    max_iterations = iterations if iterations is not None else setup.optimiser.iterations
    fingerprint = _fingerprint(config)
    start = time.perf_counter()
    prob, options = build_optimisation(config, setup)
    state = init_state(prob, options)
    header = [*history_columns(prob, options.method), "wall_time_s"]
    setup_s = time.perf_counter() - start
    ckpt = Path(checkpoint) if checkpoint is not None else None
    state, history, first_step_s, loop_s = drive_steps(
        prob, options, state, max_iterations, ckpt, fingerprint, config.source, resume,
        setup.optimiser.checkpoint_every, progress, "optimise",
    )

    status = STATUS[int(state.status)]
    never_finite = not np.isfinite(float(state.best_objective))
    best_z = prob.initial_z() if never_finite else state.best_z
    message = ""
    if status == "non_finite":
        message = (
            f"optimisation stopped at iteration {int(state.iteration)}: a non-finite objective, constraint or "
            f"gradient (a failed flight); returning the best iterate so far"
            + (" (none was finite: the initial guess)" if never_finite else "")
        )
    elif status == "max_iterations":
        message = f"optimisation stopped after {max_iterations} iterations without meeting the convergence tests"

    f, c, g, info = eqx.filter_jit(prob.evaluate)(best_z)
    violations = np.asarray(prob.violations(c, g))
    problem_opt, t_final, _ = prob.unpack(best_z)
    t_sim = time.perf_counter()
    traj = jax.block_until_ready(_simulate_jit(problem_opt))
    resim_s = time.perf_counter() - t_sim

    arrays = trajectory_arrays(traj)
    radius = float(problem_opt.planet.radius_m)
    summary = trajectory_summary(traj, STATUS_NAMES, radius_m=radius)
    cons = setup.constraints
    dense = _final_errors(np.asarray(traj.final_state), cons)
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
    fs = np.asarray(info["final_state"])
    terms = []
    for t in setup.objective.term_list():
        entry = {"kind": t.kind, "weight": t.weight}
        if t.kind == "target":
            lat_t, lon_t = math.radians(t.latitude_deg), math.radians(t.longitude_deg)
            entry["miss_distance_m"] = float(miss_distance_m(radius, fs[LAT], fs[LON], lat_t, lon_t))
            entry["dense_miss_distance_m"] = float(miss_distance_m(
                radius, float(traj.final_state[LAT]), float(traj.final_state[LON]), lat_t, lon_t))
        terms.append(entry)
    summary["optimisation"] = {
        "status": status,
        "message": message,
        "method": options.method,
        "transcription": prob.transcription,
        "iterations": int(state.iteration),
        "objective": float(f),
        "objective_terms": terms,
        "final_latitude_deg": math.degrees(float(fs[LAT])),
        "final_longitude_deg": math.degrees(float(fs[LON])),
        "t_final_s": float(info["t_final_s"]),
        "worst_violation": float(violations.max()) if violations.size else 0.0,
        "violations": {n: float(v) for n, v in zip(prob.constraint_names(), violations)},
        "constraint_tolerance": options.constraint_tolerance,
        "transcription_final_errors": _final_errors(fs, cons),
        "dense_check": dense,
        "setup_s": setup_s,
        "first_iteration_s": first_step_s,
        "iterations_s": loop_s,
        "resimulation_s": resim_s,
    }
    summary["wall_time_s"] = time.perf_counter() - start
    summary["config"] = resolved(config)

    alpha, bank = problem_opt.controls.alpha, problem_opt.controls.bank

    def node_positions(s):
        n = s.values_rad.shape[0]
        return np.asarray(s.start + (s.end - s.start) * jnp.linspace(0.0, 1.0, n))

    controls = {
        "alpha_nodes_deg": np.degrees(np.asarray(alpha.nodes_rad)),
        "bank_nodes_deg": np.degrees(np.asarray(bank.nodes_rad)),
        "alpha_node_positions": node_positions(alpha),
        "bank_node_positions": node_positions(bank),
        "independent": np.asarray(alpha.independent),
        "interpolation": np.asarray(alpha.interpolation),
        "t_final_s": np.asarray(float(t_final)),
        "decision_vector": np.asarray(best_z),
        "t_s": arrays["t_s"],
        "alpha_deg": np.degrees(arrays["alpha_rad"]),
        "bank_deg": np.degrees(arrays["sigma_rad"]),
    }
    limits = {k: getattr(cons, k) for k in PATH_LIMITS if getattr(cons, k) is not None}
    return OptimiseResult(arrays, summary, controls, header, history, traj, limits, message, problem_opt)


def command_optimise(args) -> int:
    """CLI handler of ``edla-jax optimise``."""
    config = load_config(args.config)
    if config.batch is not None and config.robust is not None:
        raise ConfigError(config.source, "batch", "either a [batch] or a [robust] table, not both")
    if config.batch is not None:  # one problem for a batch of entry states / vehicles (issue 7)
        from .optimise_batch import command_optimise_batch

        return command_optimise_batch(args, config)
    if config.robust is not None:  # statistics over dispersed samples (issue 7)
        from .robust_command import command_optimise_robust

        return command_optimise_robust(args, config)
    read_optimise_tables(config)  # bad tables: ConfigError before anything runs or is written
    from .io import ResultWriter
    from .optimise_plots import plot_optimisation

    out = Path(args.out)
    result = run_optimise(
        config, iterations=args.iterations, checkpoint=out / CHECKPOINT, resume=args.resume, progress=True
    )
    with ResultWriter(out) as w:
        w.write_npz("trajectory.npz", result.arrays)
        w.write_json("summary.json", result.summary)
        w.write_npz("controls.npz", result.controls)
        w.write_csv("history.csv", result.history_header, result.history)
        if not args.no_plots:
            plot_optimisation(result, w.path)
    o = result.summary["optimisation"]
    if result.message:
        print(f"{args.config}: {result.message}", file=sys.stderr)
    print(
        f"{args.config}: {o['status']} after {o['iterations']} iterations; objective {o['objective']:.8g}, "
        f"final latitude {o['final_latitude_deg']:.4f} deg, t_f {o['t_final_s']:.2f} s, "
        f"worst scaled violation {o['worst_violation']:.2e}"
    )
    print(f"results in {out.resolve()}")
    return 0 if o["status"] in ("converged", "max_iterations") else 1
