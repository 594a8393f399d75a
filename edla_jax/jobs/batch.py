"""``edla-jax optimise CONFIG`` for a config with a ``[batch]`` table: one optimisation
problem for a batch of entry states or vehicle parameters (:mod:`edla_jax.optimise.batch`).

:func:`run_optimise_batch` solves every member and ``batch.single_member`` alone (timed
in the same run) and returns what the command writes. Timings (``summary.json["batch"]``;
every one excludes compilation, timed apart by ahead-of-time compiling the same
functions):

* ``single_wall_time_s``: the jitted, unbatched solve of member ``single_member`` alone;
* ``batch_wall_time_s``: the batched solve of every member (``driver = "one_call"``: the
  one ``jit(vmap(solve))`` call; ``"steps"``: the Python loop over the compiled step
  including its per-iteration host synchronisation, progress bar and checkpoints; after a
  ``--resume`` only this run's iterations);
* ``per_member_wall_time_s = batch_wall_time_s / members``;
* ``speedup = single_wall_time_s / per_member_wall_time_s``.

A member's answer equals that of ``edla-jax optimise`` on a config holding the member's
values wherever those do not depend on the nominal trajectory (the initial guess, the
final-time guess and the objective scales are the nominal config's for every member).
"""

from __future__ import annotations

import time
from dataclasses import dataclass
from pathlib import Path

import jax.numpy as jnp
import numpy as np

from ..config import BatchSpec, Config, ConfigError, batch_problem_of, parse_batch
from ..config import read_optimise_tables, resolved
from ..dynamics import LAT, LON
from ..io import wrap_deg
from ..optimise import HISTORY_COLUMNS, OptimiserStatus, optimise_batch
from .common import load_solver_checkpoint, progress_bar, save_solver_checkpoint
from .optimise import config_fingerprint, planned_optimisation

__all__ = ["MEMBER_COLUMNS", "BatchResult", "run_optimise_batch"]

MEMBER_COLUMNS = ("status", "iterations", "objective", "final_latitude_deg", "final_longitude_deg", "t_final_s",
                  "worst_violation", "peak_heat_rate_W_m2", "peak_load_factor_g")


@dataclass
class BatchResult:
    """What a batched ``edla-jax optimise`` writes: ``summary.json``, ``members.csv``,
    ``controls.npz``, ``history.csv``."""

    summary: dict
    members_header: list[str]
    members_rows: list[list]
    controls: dict[str, np.ndarray]
    history_header: list[str]
    history: list[list[float]]
    spec: BatchSpec
    per_member: dict[str, np.ndarray]


def run_optimise_batch(
    config: Config,
    iterations: int | None = None,
    checkpoint: str | Path | None = None,
    resume: bool = False,
    progress: bool = False,
    driver: str | None = None,
) -> BatchResult:
    """Solve the config's optimisation problem for every ``[batch]`` member, and member
    ``single_member`` alone (timed in the same run).

    Args:
        config: a loaded config with ``[batch]``, ``[objective]`` (``[constraints]``,
            ``[optimiser]``) tables.
        iterations: overrides ``optimiser.iterations`` (per member).
        checkpoint: where the ``steps`` driver writes its checkpoints (none if ``None``).
        resume: continue from ``checkpoint`` if it exists (``steps`` driver).
        progress: show a tqdm progress bar (members finished, iterations) on stderr.
        driver: overrides ``batch.driver`` (``"steps"`` or ``"one_call"``).
    """
    spec = parse_batch(config)
    setup = read_optimise_tables(config)
    driver = spec.driver if driver is None else driver
    if driver not in ("steps", "one_call"):
        raise ConfigError(config.source, "batch.driver", "\"steps\" or \"one_call\"")
    start = time.perf_counter()
    spec_opt, optimisation, max_iterations = planned_optimisation(config, setup, iterations)
    run_fingerprint = config_fingerprint(config)
    batch = batch_problem_of(config, spec, optimisation)
    solver = spec_opt.options.solver()
    values = jnp.asarray(spec.values, dtype=float)
    setup_s = time.perf_counter() - start

    ckpt = Path(checkpoint) if checkpoint is not None else None
    states, history = None, None
    if driver == "steps" and resume and ckpt is not None and ckpt.exists():
        from ..optimise import init_members

        template = init_members(batch, solver, values)
        states, history = load_solver_checkpoint(ckpt, template, run_fingerprint, config.source)
    bar = progress_bar(spec.members, "optimise batch (members finished)") if progress else None
    every = spec_opt.checkpoint_every

    def on_iteration(states, history):
        running = int(np.sum(np.asarray(states.status) == OptimiserStatus.running))
        if bar is not None:
            bar.update(int(spec.members - running) - bar.n)
            row = history[-1]
            bar.set_postfix(iteration=int(row[0]), running=int(row[1]), worst=f"{row[4]:.1e}")
        if ckpt is not None and int(history[-1][0]) % every == 0:
            save_solver_checkpoint(ckpt, states, history, run_fingerprint)

    run = optimise_batch(batch, solver, values, max_iterations, single_member=spec.single_member, driver=driver,
                         compact=spec.compact, chunk=spec.chunk, states=states, history=history,
                         on_iteration=on_iteration)
    if bar is not None:
        bar.close()
    if ckpt is not None and driver == "steps":
        save_solver_checkpoint(ckpt, run.states, run.history, run_fingerprint)
    states, single, history = run.states, run.single, run.history
    ev, ev_single = run.members, run.single_member
    single_s, batch_s, compile_s, resumed_from = (run.single_wall_time_s, run.batch_wall_time_s, run.compile_s,
                                                  run.resumed_from_iteration)

    status = [OptimiserStatus(int(s)).name for s in np.asarray(states.status)]
    its = np.asarray(states.iteration).astype(int)
    fs = ev.final_state
    per_member = {
        "status": np.asarray(status),
        "iterations": its,
        "objective": ev.objective,
        "final_latitude_deg": np.degrees(fs[:, LAT]),
        "final_longitude_deg": wrap_deg(np.degrees(fs[:, LON]), -180.0),
        "t_final_s": ev.t_final_s,
        "worst_violation": ev.worst_violation,
        "peak_heat_rate_W_m2": ev.peak_heat_rate_W_m2,
        "peak_load_factor_g": ev.peak_load_factor_g,
        "downrange_m": ev.downrange_m,
    }
    header = [*spec.keys, *MEMBER_COLUMNS]
    rows = [[*spec.values[i].tolist(), *(per_member[c][i].item() for c in MEMBER_COLUMNS)] for i in range(spec.members)]

    k = spec.single_member
    single_out = {
        "member": k,
        "values": dict(zip(spec.keys, spec.values[k].tolist())),
        "status": OptimiserStatus(int(single.status)).name,
        "iterations": int(single.iteration),
        "objective": float(ev_single.objective),
        "final_latitude_deg": float(np.degrees(ev_single.final_state[LAT])),
        "t_final_s": float(ev_single.t_final_s),
        "worst_violation": float(ev_single.worst_violation),
    }
    difference = {
        "objective": single_out["objective"] - float(per_member["objective"][k]),
        "final_latitude_deg": single_out["final_latitude_deg"] - float(per_member["final_latitude_deg"][k]),
        "t_final_s": single_out["t_final_s"] - float(per_member["t_final_s"][k]),
        "max_abs_decision_vector": float(np.max(np.abs(ev_single.z - ev.z[k]))),
        "iterations": single_out["iterations"] - int(its[k]),
    }
    counts = {s: int(sum(x == s for x in status)) for s in OptimiserStatus.names()[1:]}
    per_member_s = batch_s / spec.members
    summary = {
        "batch": {
            "members": spec.members,
            "keys": list(spec.keys),
            "mode": spec.mode,
            "driver": driver,
            "axes": {key: a.tolist() for key, a in zip(spec.keys, spec.axes)},
            "max_iterations": max_iterations,
            "constraint_tolerance": spec_opt.options.constraint_tolerance,
            "status_counts": counts,
            "single_wall_time_s": single_s,
            "batch_wall_time_s": batch_s,
            "per_member_wall_time_s": per_member_s,
            "speedup": single_s / per_member_s if per_member_s > 0 else None,
            "compact": bool(spec.compact and driver == "steps"),
            "chunk": int(spec.chunk),
            "compile_s": {
                "single": compile_s["single"],
                # The full-batch program (none with compaction: the chunks' are step_<size>).
                "batch": compile_s.get("solve" if driver == "one_call" else "step", 0.0),
                **{name: t for name, t in compile_s.items() if name.startswith("step_")},
                **({"init": compile_s["init"]} if "init" in compile_s else {}),
                "evaluate": compile_s["evaluate"],
            },
            "resumed_from_iteration": resumed_from,
            "setup_s": setup_s,
            "single_member": single_out,
            "single_minus_batch_member": difference,
        },
        "members": [
            {**dict(zip(spec.keys, spec.values[i].tolist())), **{c: per_member[c][i].item() for c in MEMBER_COLUMNS}}
            for i in range(spec.members)
        ],
        "wall_time_s": time.perf_counter() - start,
        "config": resolved(config),
    }
    # The timing keys other programs read, also at the top level of the file.
    for key in ("single_wall_time_s", "per_member_wall_time_s", "batch_wall_time_s", "speedup"):
        summary[key] = summary["batch"][key]
    # Copy the definitions into the file, for the programs (and people) that read it.
    summary["batch"]["definitions"] = {
        "single_wall_time_s": "unbatched jitted solve of batch.single_member alone, same run, compile excluded",
        "batch_wall_time_s": f"batched solve of every member ({driver} driver), compile excluded",
        "per_member_wall_time_s": "batch_wall_time_s / members",
        "speedup": "single_wall_time_s / per_member_wall_time_s",
    }
    controls = {
        "values": spec.values,
        "keys": np.asarray(spec.keys),
        "alpha_nodes_deg": np.degrees(ev.alpha_nodes_rad),
        "bank_nodes_deg": np.degrees(ev.bank_nodes_rad),
        "alpha_span_s": ev.alpha_span_s,
        "bank_span_s": ev.bank_span_s,
        "t_final_s": ev.t_final_s,
        "decision_vector": ev.z,
        "status": np.asarray(states.status).astype(int),
    }
    return BatchResult(summary, header, rows, controls, list(HISTORY_COLUMNS), history, spec, per_member)


