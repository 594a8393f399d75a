"""Ascent optimisation from an untuned start: convergence, cost and the resulting budget.

Tunes the pitch program (and optionally the kick) of a shipped ascent config so the last
stage cuts off at the config's [target] altitude with gamma = 0 and circular speed, keeping
the most mass (edla_jax.ascent_optimise), starting from a constant thrust angle instead of
the config's tuned values, and reports each outer iteration's terminal residuals, the wall
time (compilation included, then a second, compiled run) and the delta-v budget.

    python experiments/ascent_optimisation.py                  # Saturn V-like, LM
    python experiments/ascent_optimisation.py --quick          # fewer iterations
    python experiments/ascent_optimisation.py --config configs/two_stage_200km.toml --start-deg 10
    python experiments/ascent_optimisation.py --method lbfgs   # optax L-BFGS inner solves

Timings on a shared machine are inflated by contention; compare methods within one run.
"""

from __future__ import annotations

import argparse
import math
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from edla_jax.simulation.ascent import ASCENT_STATUS_NAMES, delta_v_budget, simulate_ascent
from edla_jax.config import (
    build_ascent_problem,
    build_ascent_target,
    load_ascent_config,
)
from edla_jax.optimise import optimise_ascent

ROOT = Path(__file__).resolve().parents[1]


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=str(ROOT / "configs" / "saturn_v.toml"))
    parser.add_argument("--method", default="levenberg_marquardt", choices=["levenberg_marquardt", "lbfgs", "adam"])
    parser.add_argument("--start-deg", type=float, default=15.0, help="initial thrust angle of every pitch node")
    parser.add_argument("--free", default="pitch", help="comma-separated: kick,pitch,coast")
    parser.add_argument("--outer", type=int, default=4)
    parser.add_argument("--inner", type=int, default=15)
    parser.add_argument("--quick", action="store_true", help="2 outer x 5 inner iterations")
    args = parser.parse_args()
    if args.quick:
        args.outer, args.inner = 2, 5

    cfg = load_ascent_config(args.config)
    problem = build_ascent_problem(cfg)
    target = build_ascent_target(cfg)
    start = jnp.full_like(problem.guidance.pitch.values_rad, math.radians(args.start_deg))
    problem = eqx.tree_at(lambda p: p.guidance.pitch.values_rad, problem, start)
    free = tuple(args.free.split(","))

    timings = []
    for attempt in range(2):
        t0 = time.perf_counter()
        result = optimise_ascent(problem, target, free=free, method=args.method,
                                 outer_iterations=args.outer, inner_iterations=args.inner)
        jax.block_until_ready(result.residuals)
        timings.append(time.perf_counter() - t0)
    print(f"config {args.config}, method {args.method}, free {free}, {args.outer} x {args.inner} iterations")
    print(f"wall time: first run (with compilation) {timings[0]:.1f} s, second run {timings[1]:.1f} s")
    print("multiplier update: |residuals| (altitude / 10 km, gamma / 1 deg, speed deficit / 100 m/s)")
    for k, r in enumerate(np.asarray(result.residuals)):
        print(f"  {k}: {r[0]:.3e} {r[1]:.3e} {r[2]:.3e}")
    tuned = result.problem
    traj = eqx.filter_jit(simulate_ascent)(tuned)
    b = delta_v_budget(tuned, traj)
    y = np.asarray(traj.final_state)
    print(f"status {ASCENT_STATUS_NAMES[int(traj.status)]}: h {y[0] / 1e3:.2f} km, gamma {math.degrees(y[4]):.3f} deg, "
          f"mass {y[6]:.0f} kg at t {float(traj.t_final_s):.1f} s")
    print(f"kick {math.degrees(float(tuned.guidance.kick_rad)):.4f} deg, pitch nodes "
          f"{np.round(np.degrees(np.asarray(tuned.guidance.pitch.values_rad)), 4).tolist()} deg")
    for name in ("characteristic_mps", "gravity_loss_mps", "drag_loss_mps", "steering_loss_mps", "rotation_mps",
                 "gained_mps", "closure_error_mps"):
        print(f"  {name}: {float(getattr(b, name)):.3f}")


if __name__ == "__main__":
    main()
