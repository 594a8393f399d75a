"""Batched optimisation (issue 7): one optimisation problem for a whole batch of entry
states or vehicle parameters, e.g. the Shuttle maximum-crossrange problem over a grid of
entry flight-path angles and speeds (an entry corridor / reachable-footprint map).

The config is an ordinary ``edla-jax optimise`` config plus a ``[batch]`` table::

    [batch]
    mode = "grid"                # Cartesian product, first key slowest; "zip": equal-length lists
    single_member = 0            # the member also solved alone (timing and equality check)
    driver = "steps"             # "steps": jit(vmap(step)) per iteration from Python (progress
                                 # bar, checkpoints, --resume); "one_call": jit(vmap(solve))
    compact = true               # steps driver: step only the running members (below)
    chunk = 32                   # steps driver, compact: at most this many members per compiled step
    [batch.values]
    "initial.flight_path_deg" = { start = -2.0, stop = -0.5, num = 10 }   # numpy.linspace
    "initial.speed_mps" = [7400.0, 7600.0, 7800.0]                        # or a list

Keys are config keys in the config's unit (those of ``[dispersion.vary]``, less the
control nodes and offsets, which are the optimiser's unknowns): ``initial.{altitude_m |
radius_m, longitude_deg, latitude_deg, speed_mps, flight_path_deg, heading_deg,
mass_kg}``, ``vehicle.{mass_kg, reference_area_m2, nose_radius_m}``,
``vehicle.aero.{lift_coefficient, drag_coefficient, lift_scale, drag_scale}``,
``vehicle.heating.{k, scale}``, ``atmosphere.density_scale``. They are written into the
problem by :meth:`edla_jax.dispersion.DispersionModel.apply` inside the vmapped
function, so only the member values are batched; every other leaf of the problem is
shared (one copy, not one per member).

What is per member and what is shared: the initial guess of the controls, the final-time
guess and the objective scales come from the nominal config (``build_optimisation``),
for every member. A member's answer therefore equals that of ``edla-jax optimise`` on a
config holding the member's values wherever those do not depend on the nominal
trajectory: with a ``controls.span`` (or ``optimiser.final_time_guess_s``) and an
objective without heat-load / peak terms, as in the Shuttle corridor.

Timings (``summary.json["batch"]``; every one excludes compilation, which is timed apart
by ahead-of-time lowering and compiling the same functions):

* ``single_wall_time_s``: wall time of the jitted, unbatched :func:`edla_jax.optimise.solve`
  (one ``lax.while_loop`` call) of member ``single_member`` alone, measured in the same run;
* ``batch_wall_time_s``: wall time of the batched solve of every member: the one
  ``jit(vmap(solve))`` call (``driver = "one_call"``) or the Python loop over
  ``jit(vmap(step))`` including its per-iteration host synchronisation, progress bar and
  checkpoints (``driver = "steps"``; after a ``--resume`` only this run's iterations);
* ``per_member_wall_time_s = batch_wall_time_s / members``;
* ``speedup = single_wall_time_s / per_member_wall_time_s`` (above 1: the batch solves a
  problem faster than one solve alone).

The vmapped ``while_loop`` runs until its slowest member has finished, computing every
member's step each time (finished members are carried unchanged: their iteration counts
stay their own), so its cost is members x the slowest member's iterations. The ``steps``
driver with ``compact = true`` steps only the running members, gathered into a batch of
the next power of two (at most log2(members) extra compiles, each timed into
``compile_s["step_<size>"]`` and left out of ``batch_wall_time_s``), so its cost follows
the sum of the members' iterations; the numbers are those of the full-batch step to
rounding (a different batch size is a different compiled program).
"""

from __future__ import annotations

import itertools
import math
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from pydantic import Field

from .config import Config, ConfigError, _Table, resolved, validate_model
from .dispersion import _INITIAL_KEYS, _SCALAR_KEYS, DispersionInputs, DispersionModel, nominal_problem, parse_dispersion
from .dynamics import LAT, LON
from .optimise import (
    STATUS,
    OptimiseSetup,
    SolverOptions,
    TrajectoryOptimisation,
    build_optimisation,
    finish,
    init_state,
    read_optimise_tables,
    solve,
    step,
)
from .optimise_command import CHECKPOINT, _fingerprint, load_checkpoint, save_checkpoint

# The dispersion's scalar keys less the control offsets (the controls are the unknowns).
BATCH_KEYS = tuple(k for k in _SCALAR_KEYS if not k.startswith("controls."))
# Keys that need the models wrapped (dispersion.nominal_problem) to have a leaf to write.
_WRAPPED_KEYS = {k for k in BATCH_KEYS if k.startswith(("vehicle.aero.", "vehicle.heating.", "atmosphere."))
                 } | {"vehicle.nose_radius_m"}
# Physical ranges of the values (a member outside them is a config error, not a NaN).
_POSITIVE = {"initial.speed_mps", "initial.mass_kg", "initial.radius_m", "vehicle.mass_kg",
             "vehicle.reference_area_m2", "vehicle.nose_radius_m", "vehicle.aero.lift_scale",
             "vehicle.aero.drag_scale", "vehicle.heating.k", "vehicle.heating.scale", "atmosphere.density_scale"}
_ANGLE_90 = {"initial.flight_path_deg", "initial.latitude_deg"}
MAX_MEMBERS = 100_000
MEMBER_COLUMNS = ("status", "iterations", "objective", "final_latitude_deg", "final_longitude_deg", "t_final_s",
                  "worst_violation", "peak_heat_rate_W_m2", "peak_load_factor_g")


# ------------------------------------------------------------------ the [batch] table

class BatchTable(_Table):
    """``[batch]`` (``values`` checked key by key in :func:`parse_batch`)."""

    mode: Literal["grid", "zip"] = "grid"
    values: dict[str, Any] = Field(min_length=1)
    single_member: int = Field(0, ge=0)
    driver: Literal["steps", "one_call"] = "steps"
    compact: bool = True
    # Steps driver, compact: the most members one compiled step runs at once. Measured on
    # the Shuttle corridor (2-core CPU, per member and SQP iteration): 6.6 ms alone,
    # 6.5 ms in batches of 4 or 8, 4.8 ms in batches of 32, 7.0 ms in one batch of 100
    # (the batch's working set outgrows the caches).
    chunk: int = Field(32, ge=1)


class _Linspace(_Table):
    start: float
    stop: float
    num: int = Field(gt=0, le=MAX_MEMBERS)


@dataclass(frozen=True)
class BatchSpec:
    """A validated ``[batch]``: ``values[i, j]`` is member ``i``'s value of ``keys[j]``
    (config units), in member order (grid: first key slowest)."""

    mode: str
    keys: tuple[str, ...]
    axes: tuple[np.ndarray, ...]  # each key's listed values
    values: np.ndarray  # (members, keys)
    single_member: int
    driver: str
    compact: bool = True
    chunk: int = 32

    @property
    def members(self) -> int:
        return int(self.values.shape[0])


def _axis(cfg: Config, key: str, raw: Any) -> np.ndarray:
    where = f"batch.values.{key}"
    expected = "a non-empty list of finite numbers, or { start, stop, num } (numpy.linspace)"
    if isinstance(raw, dict):
        spec = validate_model(_Linspace, raw, cfg.source, prefix=where)
        if not (math.isfinite(spec.start) and math.isfinite(spec.stop)):
            raise ConfigError(cfg.source, where, "finite start and stop")
        arr = np.linspace(spec.start, spec.stop, spec.num)
    elif isinstance(raw, list):
        if not raw or not all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in raw):
            raise ConfigError(cfg.source, where, expected)
        arr = np.asarray(raw, dtype=float)
        if not np.all(np.isfinite(arr)):
            raise ConfigError(cfg.source, where, expected)
    else:
        raise ConfigError(cfg.source, where, expected)
    if key in _POSITIVE and np.any(arr <= 0):
        raise ConfigError(cfg.source, where, f"values > 0 (got {arr.min():g})")
    if key in _ANGLE_90 and np.any(np.abs(arr) > 90):
        raise ConfigError(cfg.source, where, "values in [-90, 90] deg")
    if key == "initial.altitude_m" and np.any(arr <= 0):
        raise ConfigError(cfg.source, where, "altitudes > 0 m")
    return arr


def parse_batch(cfg: Config) -> BatchSpec:
    """Validate ``cfg.batch`` (and the optimise tables); raises :class:`ConfigError` naming
    ``batch.<key>``. Nothing is built or written."""
    source = cfg.source
    if cfg.batch is None:
        raise ConfigError(source, "batch", "a [batch] table ([batch.values] ...)")
    read_optimise_tables(cfg)
    table = validate_model(BatchTable, cfg.batch, source, prefix="batch")
    keys = tuple(table.values)
    for key in keys:
        if key not in BATCH_KEYS:
            hint = " (the control nodes are the optimiser's unknowns)" if key.startswith("controls.") else ""
            raise ConfigError(source, f"batch.values.{key}", "a batch key: one of " + ", ".join(BATCH_KEYS) + hint)
        if key.startswith("initial.") and key != "initial.mass_kg":
            name = key.split(".", 1)[1]
            if name in ("altitude_m", "radius_m") and getattr(cfg.initial, name) is None:
                other = "radius_m" if name == "altitude_m" else "altitude_m"
                raise ConfigError(source, f"batch.values.{key}", f"an input the config gives (it gives initial.{other})")
    if cfg.vehicle.aero.model != "constant":
        for key in ("vehicle.aero.lift_coefficient", "vehicle.aero.drag_coefficient"):
            if key in keys:
                raise ConfigError(source, f"batch.values.{key}", "aero model 'constant' (use vehicle.aero.lift_scale / drag_scale)")
    if "vehicle.heating.k" in keys and cfg.vehicle.heating.model != "sutton_graves":
        raise ConfigError(source, "batch.values.vehicle.heating.k", "heating model 'sutton_graves' (use vehicle.heating.scale)")
    if "vehicle.nose_radius_m" in keys and cfg.vehicle.heating.model not in ("sutton_graves", "chapman"):
        raise ConfigError(source, "batch.values.vehicle.nose_radius_m", "a heating model with a nose radius (sutton_graves, chapman)")
    axes = tuple(_axis(cfg, k, table.values[k]) for k in keys)
    if table.mode == "zip":
        n = len(axes[0])
        for k, a in zip(keys[1:], axes[1:]):
            if len(a) != n:
                raise ConfigError(source, f"batch.values.{k}",
                                  f"{n} values, as many as batch.values.{keys[0]} (mode = \"zip\"; got {len(a)})")
        values = np.stack(axes, axis=1)
    else:
        size = math.prod(len(a) for a in axes)
        if size > MAX_MEMBERS:
            raise ConfigError(source, "batch.values", f"at most {MAX_MEMBERS} members (the grid has {size})")
        values = np.asarray(list(itertools.product(*axes)), dtype=float).reshape(size, len(keys))
    if table.single_member >= values.shape[0]:
        raise ConfigError(source, "batch.single_member", f"a member index below {values.shape[0]} (the batch's size)")
    return BatchSpec(table.mode, keys, axes, values, table.single_member, table.driver, table.compact, table.chunk)


# ------------------------------------------------------------------ the batched problem

class BatchProblem(eqx.Module):
    """The shared optimisation problem and how a member's values are written into it.

    ``order`` maps the batch's key order to ``model.keys`` (sorted)."""

    prob: TrajectoryOptimisation
    model: DispersionModel
    order: tuple[int, ...] = eqx.field(static=True)

    def member(self, values: jax.Array) -> TrajectoryOptimisation:
        """The problem of one member (``values``: (keys,), the batch's key order)."""
        inputs = DispersionInputs(values=values[jnp.asarray(self.order)], log_density_nodes=jnp.zeros((0,)))
        base = self.model.apply(self.prob.base, inputs)
        return eqx.tree_at(lambda p: p.base, self.prob, base)


def build_batch(cfg: Config, spec: BatchSpec, setup: OptimiseSetup | None = None) -> tuple[BatchProblem, SolverOptions]:
    """The :class:`BatchProblem` and solver options of a config with a ``[batch]``."""
    prob, options = build_optimisation(cfg, setup)
    vary = {k: {"distribution": "normal", "std": 0.0} for k in spec.keys}
    _, model = parse_dispersion(cfg.model_copy(update={"dispersion": {"samples": 1, "vary": vary}}))
    if any(k in _WRAPPED_KEYS for k in spec.keys):
        # Scale factors of 1 and a zero density perturbation: the nominal's physics, with
        # a leaf for every such key.
        prob = eqx.tree_at(lambda p: p.base, prob, nominal_problem(cfg, model))
    order = tuple(spec.keys.index(k) for k in model.keys)
    return BatchProblem(prob, model, order), options


# ------------------------------------------------------------------ pure solves

def solve_member(batch: BatchProblem, options: SolverOptions, iterations: int, values: jax.Array):
    """One member alone: :func:`edla_jax.optimise.solve` of ``batch.member(values)``."""
    return solve(batch.member(values), options, iterations)


def solve_members(batch: BatchProblem, options: SolverOptions, iterations: int, values: jax.Array):
    """Every member (``values``: (members, keys)): ``vmap`` of :func:`solve_member` over
    the values only (the problem's other leaves are shared). Returns the batched final
    state."""
    return jax.vmap(lambda v: solve_member(batch, options, iterations, v))(values)


def init_members(batch: BatchProblem, options: SolverOptions, values: jax.Array):
    """Batched initial solver state."""
    return jax.vmap(lambda v: init_state(batch.member(v), options))(values)


def step_members(batch: BatchProblem, options: SolverOptions, values: jax.Array, states, max_iterations: jax.Array):
    """One iteration of every member still running below ``max_iterations`` (traced, so
    a resume with more iterations does not recompile); the others are carried unchanged,
    as the batched ``while_loop`` of :func:`solve_members` does."""

    def one(v, s):
        new = step(batch.member(v), options, s)
        go = (s.status == 0) & (s.iteration < max_iterations)
        return jax.tree.map(lambda a, b: jnp.where(go, a, b), new, s)

    return jax.vmap(one)(values, states)


def step_subset(batch: BatchProblem, options: SolverOptions, values: jax.Array, states, max_iterations: jax.Array,
                pad: jax.Array):
    """:func:`step_members` of the members ``pad`` (indices, repeats allowed) only, written
    back into the full batched ``states``. A repeated index computes the same step twice
    and writes the same numbers twice (the pad to a bucket size)."""
    sub = jax.tree.map(lambda x: x[pad], states)
    new = step_members(batch, options, values[pad], sub, max_iterations)
    return jax.tree.map(lambda full, x: full.at[pad].set(x), states, new)


def bucket_size(running: int, members: int) -> int:
    """The compacted batch size for ``running`` members: the next power of two, at most
    ``members`` (one compile per size: at most log2(members) of them)."""
    size = 1
    while size < running:
        size *= 2
    return min(size, members)


def evaluate_members(batch: BatchProblem, values: jax.Array, z: jax.Array) -> dict[str, jax.Array]:
    """Objective, worst scaled violation, final state and path peaks of each member's
    decision vector ``z`` (members, n)."""

    def one(v, zz):
        p = batch.member(v)
        f, c, g, info = p.evaluate(zz)
        viol = p.violations(c, g)
        worst = jnp.max(viol) if viol.shape[0] else jnp.zeros(())
        problem, t_final, _ = p.unpack(zz)
        return {
            "objective": f, "worst_violation": worst, "final_state": info["final_state"],
            "t_final_s": info["t_final_s"], "peak_heat_rate_W_m2": info["peak_heat_rate_W_m2"],
            "peak_load_factor_g": info["peak_load_factor_g"], "downrange_m": info["downrange_m"],
            "alpha_nodes_rad": problem.controls.alpha.nodes_rad, "bank_nodes_rad": problem.controls.bank.nodes_rad,
            "alpha_span_s": jnp.stack([problem.controls.alpha.start, problem.controls.alpha.end]),
            "bank_span_s": jnp.stack([problem.controls.bank.start, problem.controls.bank.end]),
            "z": zz,
        }

    return jax.vmap(one)(values, z)


class _Compiled:
    """AOT-compiled jitted functions of the batch (the problem passed as an argument, so
    its numbers are not baked into the program as constants), with their compile times."""

    def __init__(self, batch: BatchProblem, options: SolverOptions, iterations: int):
        self.dyn, self.static = eqx.partition(batch, eqx.is_array)
        self.options, self.iterations = options, iterations
        self.compile_s: dict[str, float] = {}
        self._fns: dict[str, Any] = {}

    def _batch(self, dyn) -> BatchProblem:
        return eqx.combine(dyn, self.static)

    def get(self, name: str, *args):
        """The compiled function ``name`` (``step_<size>``: :func:`step_subset` of that many
        members), compiled for ``args`` on first use."""
        if name not in self._fns:
            o, n = self.options, self.iterations
            if name.startswith("step_"):
                fn = lambda d, v, s, m, p: step_subset(self._batch(d), o, v, s, m, p)  # noqa: E731
            else:
                fn = {
                    "single": lambda d, v: solve_member(self._batch(d), o, n, v),
                    "solve": lambda d, v: solve_members(self._batch(d), o, n, v),
                    "init": lambda d, v: init_members(self._batch(d), o, v),
                    "step": lambda d, v, s, m: step_members(self._batch(d), o, v, s, m),
                    "evaluate": lambda d, v, z: evaluate_members(self._batch(d), v, z),
                }[name]
            t0 = time.perf_counter()
            self._fns[name] = jax.jit(fn).lower(self.dyn, *args).compile()
            self.compile_s[name] = time.perf_counter() - t0
        return self._fns[name]

    def __call__(self, name: str, *args):
        return self.get(name, *args)(self.dyn, *args)


# ------------------------------------------------------------------ the driver

@dataclass
class BatchResult:
    """What a batched ``edla-jax optimise`` writes (see :func:`command_optimise_batch`)."""

    summary: dict
    members_header: list[str]
    members_rows: list[list]
    controls: dict[str, np.ndarray]
    history_header: list[str]
    history: list[list[float]]
    spec: BatchSpec
    per_member: dict[str, np.ndarray]


HISTORY_COLUMNS = ["iteration", "running", "converged", "non_finite", "max_worst_violation_running", "batch_size",
                   "wall_time_s"]


def _history_row(states, wall: float, size: int) -> list[float]:
    status = np.asarray(states.status)
    running = status == 0
    worst = np.asarray(states.record)[:, 5]
    return [float(np.max(np.asarray(states.iteration))), float(running.sum()), float((status == 1).sum()),
            float((status == 3).sum()), float(np.max(worst[running])) if running.any() else 0.0, float(size), wall]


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
    if iterations is not None and iterations <= 0:
        raise ConfigError(config.source, "optimiser.iterations", "an integer > 0 (from --iterations)")
    driver = spec.driver if driver is None else driver
    if driver not in ("steps", "one_call"):
        raise ConfigError(config.source, "batch.driver", "\"steps\" or \"one_call\"")
    max_iterations = iterations if iterations is not None else setup.optimiser.iterations
    fingerprint = _fingerprint(config)
    start = time.perf_counter()
    batch, options = build_batch(config, spec, setup)
    values = jnp.asarray(spec.values, dtype=float)
    fns = _Compiled(batch, options, max_iterations)
    setup_s = time.perf_counter() - start

    # One member alone (unbatched solve), timed after its compile.
    v_single = values[spec.single_member]
    fns.get("single", v_single)
    t0 = time.perf_counter()
    single = jax.block_until_ready(fns("single", v_single))
    single_s = time.perf_counter() - t0

    history: list[list[float]] = []
    resumed_from = 0
    if driver == "one_call":
        fns.get("solve", values)
        t0 = time.perf_counter()
        states = jax.block_until_ready(fns("solve", values))
        batch_s = time.perf_counter() - t0
        history.append(_history_row(states, batch_s, spec.members))
    else:
        states = fns("init", values)
        ckpt = Path(checkpoint) if checkpoint is not None else None
        if resume and ckpt is not None and ckpt.exists():
            states, history = load_checkpoint(ckpt, states, fingerprint, config.source)
            resumed_from = int(np.max(np.asarray(states.iteration)))
            # Members stopped by the iteration limit may go on now.
            status = jnp.where(states.status == 2, 0, states.status).astype(states.status.dtype)
            states = eqx.tree_at(lambda s: s.status, states, status)
        limit = jnp.asarray(max_iterations, dtype=states.iteration.dtype)
        if not spec.compact:
            fns.get("step", values, states, limit)
        wall0 = history[-1][-1] if history else 0.0
        bar = None
        if progress:
            from tqdm import tqdm

            bar = tqdm(total=spec.members, desc="optimise batch (members finished)", file=sys.stderr, leave=False)

        def running(s):
            return (np.asarray(s.status) == 0) & (np.asarray(s.iteration) < max_iterations)

        every = setup.optimiser.checkpoint_every
        run = running(states)
        if bar is not None:
            bar.update(int(spec.members - run.sum()))
        t0 = time.perf_counter()
        compile_in_loop = 0.0
        while run.any():
            idx = np.flatnonzero(run)
            if not spec.compact:
                size = spec.members
                states = fns("step", values, states, limit)
            else:
                # Compaction: step only the running members, in chunks of at most
                # `batch.chunk` (each padded to a power of two by repeating one of its
                # members), so that the cost follows the running count, not the slowest
                # member, and each program runs at the batch size XLA:CPU runs fastest.
                size = 0
                for lo in range(0, len(idx), spec.chunk):
                    part = idx[lo:lo + spec.chunk]
                    bucket = bucket_size(len(part), min(spec.chunk, spec.members))
                    size += bucket
                    pad = jnp.asarray(np.concatenate([part, np.full(bucket - len(part), part[0])]))
                    name = f"step_{bucket}"
                    if name not in fns.compile_s:
                        fns.get(name, values, states, limit, pad)
                        compile_in_loop += fns.compile_s[name]
                    states = fns(name, values, states, limit, pad)
            run = running(states)  # the host sync of this iteration
            now = time.perf_counter()
            row = _history_row(states, wall0 + now - t0 - compile_in_loop, size)
            history.append(row)
            if bar is not None:
                bar.update(int(spec.members - run.sum()) - bar.n)
                bar.set_postfix(iteration=int(row[0]), running=int(row[1]), worst=f"{row[4]:.1e}")
            if ckpt is not None and int(row[0]) % every == 0:
                save_checkpoint(ckpt, states, history, fingerprint)
        batch_s = time.perf_counter() - t0 - compile_in_loop
        if bar is not None:
            bar.close()
        states = finish(states, max_iterations)
        if ckpt is not None:
            save_checkpoint(ckpt, states, history, fingerprint)

    # Each member's best iterate (its initial guess if none was finite).
    z0 = jax.vmap(lambda v: batch.member(v).initial_z())(values)
    finite = jnp.isfinite(states.best_objective)[:, None]
    best_z = jnp.where(finite, states.best_z, z0)
    # One evaluation of every member and (last row) of the single solve's answer.
    both = jax.tree.map(np.asarray, fns("evaluate", jnp.concatenate([values, v_single[None]]),
                                        jnp.concatenate([best_z, single.best_z[None]])))
    ev = jax.tree.map(lambda x: x[:-1], both)
    ev_single = jax.tree.map(lambda x: x[-1:], both)

    status = [STATUS[int(s)] for s in np.asarray(states.status)]
    its = np.asarray(states.iteration).astype(int)
    fs = ev["final_state"]
    per_member = {
        "status": np.asarray(status),
        "iterations": its,
        "objective": ev["objective"],
        "final_latitude_deg": np.degrees(fs[:, LAT]),
        "final_longitude_deg": np.degrees(fs[:, LON]),
        "t_final_s": ev["t_final_s"],
        "worst_violation": ev["worst_violation"],
        "peak_heat_rate_W_m2": ev["peak_heat_rate_W_m2"],
        "peak_load_factor_g": ev["peak_load_factor_g"],
        "downrange_m": ev["downrange_m"],
    }
    header = [*spec.keys, *MEMBER_COLUMNS]
    rows = [[*spec.values[i].tolist(), *(per_member[c][i].item() for c in MEMBER_COLUMNS)] for i in range(spec.members)]

    k = spec.single_member
    single_out = {
        "member": k,
        "values": dict(zip(spec.keys, spec.values[k].tolist())),
        "status": STATUS[int(single.status)],
        "iterations": int(single.iteration),
        "objective": float(ev_single["objective"][0]),
        "final_latitude_deg": float(np.degrees(ev_single["final_state"][0, LAT])),
        "t_final_s": float(ev_single["t_final_s"][0]),
        "worst_violation": float(ev_single["worst_violation"][0]),
    }
    difference = {
        "objective": single_out["objective"] - float(per_member["objective"][k]),
        "final_latitude_deg": single_out["final_latitude_deg"] - float(per_member["final_latitude_deg"][k]),
        "t_final_s": single_out["t_final_s"] - float(per_member["t_final_s"][k]),
        "max_abs_decision_vector": float(np.max(np.abs(ev_single["z"][0] - ev["z"][k]))),
        "iterations": single_out["iterations"] - int(its[k]),
    }
    counts = {s: int(sum(x == s for x in status)) for s in STATUS[1:]}
    per_member_s = batch_s / spec.members
    summary = {
        "batch": {
            "members": spec.members,
            "keys": list(spec.keys),
            "mode": spec.mode,
            "driver": driver,
            "axes": {key: a.tolist() for key, a in zip(spec.keys, spec.axes)},
            "max_iterations": max_iterations,
            "constraint_tolerance": options.constraint_tolerance,
            "status_counts": counts,
            "single_wall_time_s": single_s,
            "batch_wall_time_s": batch_s,
            "per_member_wall_time_s": per_member_s,
            "speedup": single_s / per_member_s if per_member_s > 0 else None,
            "compact": bool(spec.compact and driver == "steps"),
            "chunk": int(spec.chunk),
            "compile_s": {
                "single": fns.compile_s["single"],
                # The full-batch program (none with compaction: the chunks' are step_<size>).
                "batch": fns.compile_s.get("solve" if driver == "one_call" else "step", 0.0),
                **{name: t for name, t in fns.compile_s.items() if name.startswith("step_")},
                **({"init": fns.compile_s["init"]} if "init" in fns.compile_s else {}),
                "evaluate": fns.compile_s["evaluate"],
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
    # The timing keys other programs read, also at the top level of the file (issue 7's
    # output contract: "summary.json holds single_wall_time_s ... and per_member_wall_time_s").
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
        "alpha_nodes_deg": np.degrees(ev["alpha_nodes_rad"]),
        "bank_nodes_deg": np.degrees(ev["bank_nodes_rad"]),
        "alpha_span_s": ev["alpha_span_s"],
        "bank_span_s": ev["bank_span_s"],
        "t_final_s": ev["t_final_s"],
        "decision_vector": ev["z"],
        "status": np.asarray(states.status).astype(int),
    }
    return BatchResult(summary, header, rows, controls, list(HISTORY_COLUMNS), history, spec, per_member)


def command_optimise_batch(args, config: Config) -> int:
    """CLI handler of ``edla-jax optimise`` for a config with ``[batch]``: writes
    ``summary.json``, ``members.csv``, ``controls.npz``, ``history.csv`` and the figures
    (``corridor_map.png``, ``member_controls.png``, ``convergence.png``) into ``--out``."""
    parse_batch(config)  # bad tables: ConfigError before anything runs or is written
    from .io import ResultWriter

    out = Path(args.out)
    result = run_optimise_batch(
        config, iterations=args.iterations, checkpoint=out / CHECKPOINT, resume=args.resume, progress=True
    )
    with ResultWriter(out) as w:
        w.write_json("summary.json", result.summary)
        w.write_csv("members.csv", result.members_header, result.members_rows)
        w.write_npz("controls.npz", result.controls)
        w.write_csv("history.csv", result.history_header, result.history)
        if not args.no_plots:
            plot_batch(result, w.path)
    b = result.summary["batch"]
    c = b["status_counts"]
    lat = result.per_member["final_latitude_deg"]
    print(
        f"{args.config}: {b['members']} members: {c['converged']} converged, {c['max_iterations']} at max_iterations, "
        f"{c['non_finite']} non-finite; final latitude {np.min(lat):.4f}..{np.max(lat):.4f} deg; "
        f"per member {b['per_member_wall_time_s']:.3g} s vs {b['single_wall_time_s']:.3g} s alone "
        f"({b['speedup']:.2f}x)"
    )
    print(f"results in {out.resolve()}")
    return 0 if c["non_finite"] == 0 else 1


# ------------------------------------------------------------------ figures

_LATITUDE_KINDS = ("max_final_latitude", "min_final_latitude")


def _mapped_quantity(result: BatchResult) -> tuple[np.ndarray, str]:
    """What the map shows: the final latitude (crossrange) for latitude objectives, the
    downrange for downrange ones, else the objective."""
    kinds = [t.get("kind") for t in (result.summary["config"].get("objective") or {}).get("terms") or []]
    kinds.append((result.summary["config"].get("objective") or {}).get("kind"))
    pm = result.per_member
    if any(k in _LATITUDE_KINDS for k in kinds):
        return pm["final_latitude_deg"], "final latitude (deg)"
    if any(k in ("max_downrange", "target_downrange") for k in kinds):
        return pm["downrange_m"] / 1e3, "downrange (km)"
    return pm["objective"], "objective"


def plot_batch_map(result: BatchResult, path) -> None:
    """``corridor_map.png``: the mapped quantity (see :func:`_mapped_quantity`) and the
    final time over the varied keys; members that did not converge are marked x."""
    from .plots import _new_figure, _save

    spec, pm = result.spec, result.per_member
    q, label = _mapped_quantity(result)
    bad = pm["status"] != "converged"
    fig = _new_figure(11.0, 4.8)
    panels = ((q, label), (pm["t_final_s"], "final time (s)"))
    for k, (data, name) in enumerate(panels):
        ax = fig.add_subplot(1, 2, k + 1)
        if len(spec.keys) == 1:
            x = spec.values[:, 0]
            order = np.argsort(x)
            ax.plot(x[order], data[order], "o-", ms=4)
            ax.plot(x[bad], data[bad], "x", color="red", ms=8, label="not converged")
            ax.set_xlabel(spec.keys[0])
            ax.set_ylabel(name)
            ax.grid(True, alpha=0.3)
        elif spec.mode == "grid" and len(spec.keys) == 2:
            nx, ny = len(spec.axes[0]), len(spec.axes[1])
            grid = np.where(bad, np.nan, data).reshape(nx, ny)  # first key slowest: rows
            if nx >= 2 and ny >= 2:
                m = ax.pcolormesh(spec.axes[1], spec.axes[0], grid, shading="nearest", cmap="viridis")
                finite = np.isfinite(grid)
                if finite.sum() >= 4 and np.nanmax(grid) > np.nanmin(grid):
                    cs = ax.contour(spec.axes[1], spec.axes[0], grid, levels=8, colors="white", linewidths=0.6)
                    ax.clabel(cs, fontsize=7, fmt="%.4g")
            else:
                m = ax.scatter(spec.values[:, 1], spec.values[:, 0], c=data, cmap="viridis")
            fig.colorbar(m, ax=ax, label=name)
            if bad.any():
                ax.plot(spec.values[bad, 1], spec.values[bad, 0], "x", color="red", ms=8, label="not converged")
            k1 = spec.single_member
            ax.plot(spec.values[k1, 1], spec.values[k1, 0], "*", color="white", mec="black", ms=11,
                    label="single_member (solved alone too)")
            ax.legend(loc="best", fontsize=8)
            ax.set_xlabel(spec.keys[1])
            ax.set_ylabel(spec.keys[0])
        else:  # zip or more keys: the first two keys, coloured
            x, y = spec.values[:, -1], spec.values[:, 0]
            m = ax.scatter(x, y, c=data, cmap="viridis", s=30)
            fig.colorbar(m, ax=ax, label=name)
            ax.plot(x[bad], y[bad], "x", color="red", ms=8, label="not converged")
            ax.set_xlabel(spec.keys[-1])
            ax.set_ylabel(spec.keys[0])
        if bad.any():
            ax.legend(loc="best", fontsize=8)
        ax.set_title(name)
    counts = result.summary["batch"]["status_counts"]
    fig.suptitle(f"{spec.members} members: {counts['converged']} converged")
    _save(fig, path)


def plot_member_controls(result: BatchResult, path) -> None:
    """``member_controls.png``: every member's optimal alpha and bank nodes against time,
    coloured by the first varied key (grey dashed: not converged)."""
    import matplotlib as mpl

    from .plots import _new_figure, _save

    c, spec = result.controls, result.spec
    colour_by = spec.values[:, 0]
    lo, hi = float(colour_by.min()), float(colour_by.max())
    norm = mpl.colors.Normalize(lo, hi if hi > lo else lo + 1.0)
    cmap = mpl.colormaps["viridis"]
    fig = _new_figure(9.0, 6.5)
    for k, (name, key) in enumerate((("angle of attack", "alpha"), ("bank angle", "bank"))):
        ax = fig.add_subplot(2, 1, k + 1)
        nodes, span = c[f"{key}_nodes_deg"], c[f"{key}_span_s"]
        for i in range(spec.members):
            t = np.linspace(span[i, 0], span[i, 1], nodes.shape[1])
            if result.per_member["status"][i] == "converged":
                ax.plot(t, nodes[i], "-", lw=0.8, color=cmap(norm(colour_by[i])), alpha=0.8)
            else:  # in the background: a failed member's nodes are not an answer
                ax.plot(t, nodes[i], "--", lw=0.6, color="grey", alpha=0.35)
        ax.set_ylabel(f"{key} (deg)")
        ax.set_title(name, fontsize=9)
        ax.grid(True, alpha=0.3)
    ax.set_xlabel("time (s) (node positions; independent variable as in the config)")
    fig.colorbar(mpl.cm.ScalarMappable(norm=norm, cmap=cmap), ax=fig.axes, label=spec.keys[0])
    fig.suptitle(f"optimal control nodes of {spec.members} members")
    _save(fig, path)


def plot_batch_convergence(result: BatchResult, path) -> None:
    """``convergence.png``: iterations per member by status, worst scaled violation per
    member, and (``steps`` driver) the members still running per iteration."""
    from .plots import _new_figure, _save

    pm = result.per_member
    fig = _new_figure(11.0, 4.0)
    ax = fig.add_subplot(1, 3, 1)
    members = np.arange(len(pm["iterations"]))
    for s, colour in (("converged", "tab:green"), ("max_iterations", "tab:orange"), ("non_finite", "tab:red")):
        sel = pm["status"] == s
        if sel.any():
            ax.bar(members[sel], pm["iterations"][sel], color=colour, label=f"{s} ({int(sel.sum())})")
    ax.set_xlabel("member")
    ax.set_ylabel("iterations")
    ax.legend(fontsize=8)
    ax = fig.add_subplot(1, 3, 2)
    ax.semilogy(members, np.maximum(pm["worst_violation"], 1e-16), "o", ms=3)
    ax.axhline(result.summary["batch"]["constraint_tolerance"], ls="--", color="grey", label="tolerance")
    ax.set_xlabel("member")
    ax.set_ylabel("worst scaled violation")
    ax = fig.add_subplot(1, 3, 3)
    h = np.asarray(result.history, dtype=float)
    if h.shape[0] > 1:
        ax.plot(h[:, 0], h[:, 1], label="running")
        ax.plot(h[:, 0], h[:, 2], label="converged")
        ax.set_xlabel("iteration")
        ax.set_ylabel("members")
        ax.legend(fontsize=8)
    else:
        ax.text(0.5, 0.5, "one-call solve: no per-iteration history", ha="center", va="center", transform=ax.transAxes)
        ax.set_axis_off()
    for a in fig.axes:
        a.grid(True, alpha=0.3)
    _save(fig, path)


def plot_batch(result: BatchResult, path_of) -> None:
    """Every batch figure; ``path_of(name)`` gives where to write each (ResultWriter.path)."""
    plot_batch_map(result, path_of("corridor_map.png"))
    plot_member_controls(result, path_of("member_controls.png"))
    plot_batch_convergence(result, path_of("convergence.png"))
