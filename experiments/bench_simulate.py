"""Benchmark: compile time, time per trajectory and solver steps of `simulate`.

Runs the Apollo 10 config (configs/apollo10.toml): one trajectory (jit, first call =
compile + run; later calls = run), then a vmapped batch over dispersed entry
flight-path angles, and prints the time per trajectory of each, with the batched path as
a ratio against the single-trajectory baseline measured in the same run.

    python experiments/bench_simulate.py [--config configs/apollo10.toml] [--batch 256] [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import time
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp

import edla_jax as ej

ROOT = Path(__file__).resolve().parents[1]


def _timed(fn, *args):
    start = time.perf_counter()
    out = fn(*args)
    jax.block_until_ready(out)
    return time.perf_counter() - start, out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=str(ROOT / "configs" / "apollo10.toml"))
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()

    problem = ej.build_problem(ej.load_config(args.config))
    single = eqx.filter_jit(ej.simulate)
    compile_s, traj = _timed(single, problem)
    runs = [_timed(single, problem)[0] for _ in range(args.repeats)]
    per_single = statistics.median(runs)

    gamma0 = problem.initial_state[4] + jnp.radians(0.05) * jax.random.normal(jax.random.key(0), (args.batch,))

    def one(gamma):
        p = eqx.tree_at(lambda p: p.initial_state, problem, problem.initial_state.at[4].set(gamma))
        t = ej.simulate(p)
        return t.t_final_s, t.status, t.peak_load_factor_g, t.num_steps

    batched = jax.jit(jax.vmap(one))
    batch_compile_s, out = _timed(batched, gamma0)
    batch_runs = [_timed(batched, gamma0)[0] for _ in range(args.repeats)]
    per_batched = statistics.median(batch_runs) / args.batch

    print(f"device: {jax.devices()[0].device_kind} ({jax.default_backend()}), float64: {jax.config.jax_enable_x64}")
    print(f"config: {args.config}")
    print(f"status: {ej.STATUS_NAMES[int(traj.status)]}, t_final = {float(traj.t_final_s):.2f} s, "
          f"solver steps = {int(traj.num_steps)}")
    print(f"single: compile + first run {compile_s:.2f} s; run {per_single * 1e3:.2f} ms/trajectory "
          f"(median of {args.repeats})")
    print(f"vmapped batch of {args.batch}: compile + first run {batch_compile_s:.2f} s; "
          f"run {per_batched * 1e3:.3f} ms/trajectory; steps min/median/max = "
          f"{int(out[3].min())}/{int(jnp.median(out[3]))}/{int(out[3].max())}")
    print(f"ratio single / batched time per trajectory: {per_single / per_batched:.2f}x")


if __name__ == "__main__":
    main()
