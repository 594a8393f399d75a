"""Benchmark: the batched optimisation's cost per member and SQP iteration, against one
problem solved alone, and where the time of one batched iteration goes.

The problem is that of ``configs/shuttle_corridor.toml`` (Betts' Shuttle maximum
crossrange, 30 + 30 cubic nodes and t_f free: 61 unknowns, SQP on a 200-step RK4 single
shooting), built as ``edla-jax optimise`` builds it. In one process, on whatever device
``jax.devices()`` gives (CPU here, a GPU unchanged):

1. **Per member and iteration.** For each batch size ``n`` of ``--sizes``: the wall time of
   one call of ``jit(vmap(scan_steps))`` (exactly ``--iterations`` SQP iterations of every
   member, a ``lax.scan`` of the solver's step, so no member stops early), divided by
   ``n x iterations``; beside it the unbatched ``jit(scan_steps)`` of one problem alone
   (``batch.single_member``, the nominal entry), divided by ``iterations``. Compilation is
   excluded (ahead-of-time ``lower().compile()``, timed apart), each program is called
   once to warm up, then ``--repeats`` times, the batched calls alternating with calls
   of the problem alone (both see the same load on a shared machine); the medians are
   kept. ``ratio`` = batched per
   member / alone (target <= 1x: batching then pays for itself).
2. **Where one iteration goes.** At the sizes of ``--breakdown-sizes`` (and alone), from
   the members' states after the scan above (mid-run iterates), each building block of
   the SQP step (:class:`edla_jax.optimise.solvers.SQP`) compiled and timed on its own,
   per member:

   * ``jacobian``: ``rows_and_jacobian`` (the flight and its structured forward
     sensitivities, :func:`edla_jax.optimise.transcription.fixed_step_jacobian`);
   * ``flight``: ``evaluate`` (one flight: what one line-search trial costs);
   * ``qp``: the interior-point QP (:func:`edla_jax.optimise.solvers.qp.interior_point_qp`)
     on that iterate's data;
   * ``step``: the whole SQP step (``jit(vmap(step))``, called from Python as the CLI's
     ``steps`` driver calls it);
   * ``rest``: step - jacobian - qp - trials x flight (the BFGS update, the merit, the
     second-order correction, the ``where``/``cond`` selects), where ``trials`` is the
     line search's flights in that step: alone the member's own, batched the most any
     member needed (the vmapped ``while_loop`` runs until its last member is done).

   Also the line search's padding over the scan of part 1: the mean over iterations of
   the largest halving count among the members against the mean count.
   XLA's static cost estimate (``compiled.cost_analysis()``, flops per member; loop bodies
   counted once) of each program is printed beside its time where XLA gives one.

    python experiments/bench_batch_members.py                 # sizes 1 4 8 32 100, 10 iterations
    python experiments/bench_batch_members.py --quick         # sizes 1 4 8, 3 iterations (2-3 min on 2 shared cores)
    python experiments/bench_batch_members.py --sizes 1 32 256 1000 --breakdown-sizes 100 1000 --time-limit 420

Members of a batch of ``n``: ``n`` of the config's 100 members evenly spread over its grid
(``n`` <= 100), or the 100 repeated (``n`` > 100); every batch holds the member solved
alone (so the batch of 1 is that problem vmapped). The breakdown's blocks are timed over
21 calls (12 with ``--quick``), alternating with the problem alone's. ``--time-limit`` stops before a size
that would start past it (what was measured is still printed). ``--json PATH`` writes
every number.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from edla_jax.config import batch_problem_of, load_config, parse_batch, read_optimise_tables  # noqa: E402
from edla_jax.jobs.optimise import planned_optimisation  # noqa: E402
from edla_jax.optimise.solvers import scan_steps  # noqa: E402
from edla_jax.optimise.solvers.qp import interior_point_qp  # noqa: E402


def _load() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    except OSError:
        return "load: unknown"


def _flops(compiled) -> float | None:
    """XLA's static flop estimate of a compiled program (None where it gives none)."""
    try:
        cost = compiled.cost_analysis()
        if isinstance(cost, (list, tuple)):
            cost = cost[0] if cost else {}
        value = cost.get("flops") if cost else None
        return float(value) if value is not None and value >= 0 else None
    except Exception:
        return None


class Timed:
    """A jitted function compiled ahead of time for its arguments, timed apart."""

    def __init__(self, fn, *args):
        t0 = time.perf_counter()
        self.compiled = jax.jit(fn).lower(*args).compile()
        self.compile_s = time.perf_counter() - t0
        self.flops = _flops(self.compiled)

    def time(self, *args, repeats: int) -> tuple[float, object]:
        """Median wall seconds of ``repeats`` calls after one warm-up call, and the output."""
        out = jax.block_until_ready(self.compiled(*args))
        walls = []
        for _ in range(repeats):
            t0 = time.perf_counter()
            out = jax.block_until_ready(self.compiled(*args))
            walls.append(time.perf_counter() - t0)
        return statistics.median(walls), out


def time_pair(a: Timed, a_args: tuple, b: Timed, b_args: tuple, repeats: int) -> tuple[float, float, object]:
    """Median wall seconds of ``a`` and of ``b``, their calls alternating (so both see the
    same load on a shared machine), after one warm-up call each; and ``b``'s output."""
    jax.block_until_ready(a.compiled(*a_args))
    out = jax.block_until_ready(b.compiled(*b_args))
    wa, wb = [], []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(a.compiled(*a_args))
        t1 = time.perf_counter()
        out = jax.block_until_ready(b.compiled(*b_args))
        wb.append(time.perf_counter() - t1)
        wa.append(t1 - t0)
    return statistics.median(wa), statistics.median(wb), out


def qp_data(problem, solver, state):
    """The QP of the SQP step at ``state`` (the step's own preamble: the rows split,
    the Hessian approximation of the state, the step box). ``solver``, ``state``: the
    SQP's, or a :class:`BestSoFar` wrapper's."""
    solver = getattr(solver, "solver", solver)
    state = getattr(state, "inner", state)
    me = problem.num_equalities()
    F, jac, _ = problem.rows_and_jacobian(state.z)
    c, g = F[1:1 + me], F[1 + me:]
    gf, J, G = jac[0], jac[1:1 + me], jac[1 + me:]
    z_lo, z_hi = problem.z_bounds()
    trust = solver.trust_radius
    box_lo = jnp.minimum(jnp.maximum(-trust, z_lo - state.z), 0.0)
    box_hi = jnp.maximum(jnp.minimum(trust, z_hi - state.z), 0.0)
    return state.hessian, gf, J, -c, G, -g, box_lo, box_hi


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=str(ROOT / "configs" / "shuttle_corridor.toml"))
    parser.add_argument("--sizes", type=int, nargs="+", default=[1, 4, 8, 32, 100])
    parser.add_argument("--breakdown-sizes", type=int, nargs="*", default=None,
                        help="batch sizes broken down by building block (default: the largest of --sizes)")
    parser.add_argument("--iterations", type=int, default=10, help="SQP iterations per timed call")
    parser.add_argument("--repeats", type=int, default=5, help="timed calls per program (median kept)")
    parser.add_argument("--time-limit", type=float, default=None, help="seconds: start no new size past this")
    parser.add_argument("--json", default=None, help="write every number to this file")
    parser.add_argument("--quick", action="store_true", help="sizes 1 4 8, 3 iterations, 3 repeats, breakdown at 8")
    args = parser.parse_args()
    if args.quick:
        args.sizes, args.iterations, args.repeats = [1, 4, 8], 3, 3
        args.breakdown_sizes = [8] if args.breakdown_sizes is None else args.breakdown_sizes
    if args.breakdown_sizes is None:
        args.breakdown_sizes = [max(args.sizes)]
    start = time.perf_counter()

    def out_of_time() -> bool:
        return args.time_limit is not None and time.perf_counter() - start > args.time_limit

    dev = jax.devices()[0]
    print(f"device: {dev.device_kind} ({dev.platform}), {jax.device_count()} device(s), {os.cpu_count()} CPU cores")
    print(f"before: {_load()}")
    cfg = load_config(args.config)
    spec = parse_batch(cfg)
    spec_opt, optimisation, _ = planned_optimisation(cfg, read_optimise_tables(cfg))
    batch = batch_problem_of(cfg, spec, optimisation)
    solver = spec_opt.options.solver()
    # The problem is an argument of every program (its numbers are not baked in as constants).
    dyn, static = eqx.partition(batch, eqx.is_array)
    values_all = np.asarray(spec.values, dtype=float)
    v_alone = jnp.asarray(values_all[spec.single_member])
    K = args.iterations
    n_z = int(optimisation.initial_z().shape[0])
    print(f"config: {args.config}; {spec.members} members in the file, {n_z} unknowns, "
          f"{optimisation.steps} RK4 steps; {K} SQP iterations per call, median of {args.repeats} calls after a warm-up")

    def member(d, v):
        return eqx.combine(d, static).member(v)

    def members_of(n: int) -> jnp.ndarray:
        m = values_all.shape[0]
        idx = np.round(np.linspace(0, m - 1, n)).astype(int) if n <= m else np.arange(n) % m
        if spec.single_member not in idx:  # every batch holds the problem solved alone
            idx[np.argmin(np.abs(idx - spec.single_member))] = spec.single_member
        return jnp.asarray(values_all[idx])

    def scan_one(d, v):
        return scan_steps(member(d, v), solver, K)

    def scan_many(d, vs):
        return jax.vmap(lambda v: scan_one(d, v))(vs)

    # ---- 1. per member and iteration
    results = {"device": f"{dev.device_kind} ({dev.platform})", "load_before": _load(), "iterations": K,
               "repeats": args.repeats, "sizes": {}, "breakdown": {}}
    alone = Timed(scan_one, dyn, v_alone)
    alone_s, (alone_state, alone_records) = alone.time(dyn, v_alone, repeats=args.repeats)
    alone_it = alone_s / K
    alone_ls = float(np.mean(np.asarray(alone_records)[:, 1]))
    results["alone"] = {"wall_s": alone_s, "per_iteration_s": alone_it, "compile_s": alone.compile_s,
                        "flops": alone.flops, "line_search_halvings_mean": alone_ls}
    print(f"\none problem alone (member {spec.single_member}): {1e3 * alone_it:.2f} ms per iteration, "
          f"{alone_ls:.2f} line-search halvings per iteration (compile {alone.compile_s:.1f} s)")
    header = (f"{'members':>7}  {'batch call s':>12}  {'ms / member / it':>16}  {'alone ms / it':>13}  "
              f"{'ratio':>6}  {'ls max/mean':>11}  {'flops ratio':>11}  {'compile s':>9}")
    print("\n" + header)
    final_states = {}
    for n in args.sizes:
        if out_of_time():
            print(f"(time limit: sizes from {n} on not run)")
            break
        vs = members_of(n)
        prog = Timed(scan_many, dyn, vs)
        # The problem alone is timed again beside each size, alternating with it.
        alone_n, wall, (states, records) = time_pair(alone, (dyn, v_alone), prog, (dyn, vs), args.repeats)
        alone_it = alone_n / K
        final_states[n] = (vs, states)
        per = wall / (n * K)
        # Line-search halvings per iteration: the batch runs each iteration's line search
        # until its member needing the most is done.
        halvings = np.asarray(records)[:, :, 1]  # (members, iterations)
        ls_max, ls_mean = float(np.mean(halvings.max(axis=0))), float(np.mean(halvings))
        flops_ratio = (prog.flops / n / alone.flops) if prog.flops and alone.flops else None
        row = {"wall_s": wall, "per_member_iteration_s": per, "alone_per_iteration_s": alone_it,
               "ratio": per / alone_it, "compile_s": prog.compile_s,
               "line_search_halvings_max_mean": [ls_max, ls_mean], "flops_per_member_ratio": flops_ratio}
        results["sizes"][str(n)] = row
        fr = f"{flops_ratio:.2f}" if flops_ratio is not None else "n/a"
        print(f"{n:>7}  {wall:>12.3f}  {1e3 * per:>16.2f}  {1e3 * alone_it:>13.2f}  {per / alone_it:>5.2f}x  "
              f"{ls_max:>5.2f}/{ls_mean:<5.2f}  {fr:>11}  {prog.compile_s:>9.1f}", flush=True)

    # ---- 2. where one iteration goes
    def jac_one(d, v, s):
        return member(d, v).rows_and_jacobian(s.z)[:2]

    def flight_one(d, v, s):
        return member(d, v).evaluate(s.z).rows()

    def qp_data_one(d, v, s):
        return qp_data(member(d, v), solver, s)

    def qp_one(data):
        return interior_point_qp(*data, getattr(solver, "solver", solver).qp_iterations)

    def step_one(d, v, s):
        new, report = solver.step(member(d, v), s)
        return new, report.record

    def batched(fn):
        return lambda d, vs, ss: jax.vmap(lambda v, s: fn(d, v, s))(vs, ss)

    blocks = ("jacobian", "flight", "qp", "step")
    singles = {"jacobian": jac_one, "flight": flight_one, "step": step_one}

    def trials_of(records) -> float:
        # Flights of a step's line search: 1 + halvings (+1 when the second-order
        # correction was tried: not in the record, so not counted); batched, the most
        # any member needed.
        return 1.0 + float(np.max(np.asarray(records)[..., 1]))

    def rest_of(row) -> float:
        return row["step"] - row["jacobian"] - row["qp"] - row["trials"] * row["flight"]

    def show(label, row):
        fl = ", ".join(f"{row['flops_per_member'][b]:.2e}" if row["flops_per_member"][b] else "n/a" for b in blocks)
        print(f"{label:>7}  " + "  ".join(f"{1e3 * row[b]:>9.3f}" for b in blocks)
              + f"  {row['trials']:>6.0f}  {1e3 * row['rest']:>7.3f}"
              f"  {1e3 * (row['jacobian'] + row['trials'] * row['flight']):>19.3f}  {fl}", flush=True)

    todo = [n for n in args.breakdown_sizes if n in final_states]
    missing = [n for n in args.breakdown_sizes if n not in final_states]
    if missing:
        print(f"(breakdown sizes {missing} skipped: not among the sizes measured)")
    if todo and not out_of_time():
        print(f"\nwhere one SQP iteration goes, ms per member (from the iterates after {K} iterations; each size's "
              f"blocks timed alternating with the same blocks of the problem alone):")
        print(f"{'members':>7}  " + "  ".join(f"{b:>9}" for b in blocks) + f"  {'trials':>6}  {'rest':>7}  "
              f"{'jac+trials x flight':>19}  flops/member jac, flight, qp, step")
        one_args = (dyn, v_alone, alone_state)
        one = {name: Timed(fn, *one_args) for name, fn in singles.items()}
        one_data = jax.block_until_ready(jax.jit(qp_data_one)(*one_args))
        one["qp"] = Timed(qp_one, one_data)
        one_in = {**{name: one_args for name in singles}, "qp": (one_data,)}
    # A block takes milliseconds: more calls than the scans' for a median that holds on a
    # loaded machine.
    block_repeats = max(args.repeats, 4 * args.repeats if args.quick else 21)
    for n in todo:
        if out_of_time():
            print("(time limit: the rest of the breakdown not run)")
            break
        vs, ss = final_states[n]
        many_args = (dyn, vs, ss)
        many = {name: Timed(batched(fn), *many_args) for name, fn in singles.items()}
        data = jax.block_until_ready(jax.jit(batched(qp_data_one))(*many_args))
        many["qp"] = Timed(jax.vmap(qp_one), data)
        many_in = {**{name: many_args for name in singles}, "qp": (data,)}
        row_one, row = {}, {}
        for name in blocks:
            wa, wb, out = time_pair(one[name], one_in[name], many[name], many_in[name], block_repeats)
            row_one[name], row[name] = wa, wb / n
            if name == "step":
                row["trials"] = trials_of(out[1])
                row_one["trials"] = trials_of(jax.block_until_ready(one["step"].compiled(*one_args))[1])
        row_one["flops_per_member"] = {b: one[b].flops for b in blocks}
        row["flops_per_member"] = {b: (many[b].flops / n if many[b].flops else None) for b in blocks}
        row_one["rest"], row["rest"] = rest_of(row_one), rest_of(row)
        results["breakdown"][str(n)] = {"batched": row, "alone": row_one}
        show("alone", row_one)
        show(str(n), row)
        print(f"{'':>7}  " + "  ".join(f"{row[b] / row_one[b]:>8.2f}x" for b in blocks)
              + "   (batched per member / alone)", flush=True)
    results["load_after"] = _load()
    results["wall_s"] = time.perf_counter() - start
    print(f"\nafter: {results['load_after']}; this run {results['wall_s']:.0f} s")
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
