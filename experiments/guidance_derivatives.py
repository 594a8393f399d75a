"""Which guidance parameters have derivatives: the exact Jacobian of guided misses.

Flies perturbed Apollo 10 entries (configs/apollo10_dispersion.toml; flight-path angle
+-0.3 deg, density +-20 %, L/D -10 %, one at a time, and the nominal) with the
predictor-corrector to the published target, and prints ``jax.jacfwd`` of each flight's
miss with respect to the law's continuous parameters: the final bank, the estimates'
filter gain, the crossrange corridor's width at zero speed and its slope, and the hold
speed, and beside it the central differences of the same misses. The corridor widths
and the hold speed act through decisions taken once per guidance cycle; a reversal is
flown from the interpolated moment the error left the corridor plus one period, the hold
from the bank interpolated to the moment the speed crossed the hold speed, so the miss
moves continuously with them and has their derivatives (docs/guidance.md, "Robust
tuning"), except where a reversal appears or disappears.

    python experiments/guidance_derivatives.py [--predictor-dt 8]
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

#: (flight-path offset deg, density factor, lift factor)
STARTS = ((0.0, 1.0, 1.0), (0.3, 1.0, 1.0), (-0.3, 1.0, 1.0), (0.0, 1.2, 1.0), (0.0, 0.8, 1.0), (0.0, 1.0, 0.9))
PARAMETERS = ("final_bank_rad", "filter_gain", "corridor.width_at_zero", "corridor.width_per_mps", "hold_speed_mps")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--predictor-dt", type=float, default=8.0)
    args = parser.parse_args(argv)
    sys.path.insert(0, str(ROOT))
    import equinox as eqx
    import jax
    import jax.numpy as jnp
    import numpy as np

    from edla_jax import guidance as G
    from edla_jax.config import build_problem, load_config
    from edla_jax.models import ScaledAero

    problem = build_problem(load_config(ROOT / "configs" / "apollo10_dispersion.toml"))
    target = G.Target(math.radians(-15.4121), math.radians(194.8501), 5683.0, 119.67)

    def perturbed(gamma_deg, density, lift):
        p = eqx.tree_at(lambda q: q.initial_state, problem, problem.initial_state.at[4].add(math.radians(gamma_deg)))
        p = eqx.tree_at(lambda q: q.atmosphere.density_scale, p, p.atmosphere.density_scale * density)
        return eqx.tree_at(lambda q: q.vehicle.aero, p, ScaledAero(p.vehicle.aero, lift, 1.0))

    batch = jax.tree.map(lambda *xs: jnp.stack(xs), *[perturbed(*s) for s in STARTS])
    law = G.PredictorCorrector(model=G.onboard_model(problem), target=target, predictor_dt_s=args.predictor_dt)

    def get(module, name):
        for part in name.split("."):
            module = getattr(module, part)
        return module

    def misses(theta):
        flown = eqx.tree_at(lambda l: tuple(get(l, n) for n in PARAMETERS), law, tuple(theta))
        return jax.vmap(lambda q: G.simulate_guided(q, flown).miss_m)(batch)

    theta = jnp.stack([jnp.asarray(get(law, n), dtype=float) for n in PARAMETERS])
    miss, jac = jax.jit(lambda t: (misses(t), jax.jacfwd(misses)(t)))(theta)
    print(f"{'start (dgamma, rho, L/D)':<26} {'miss m':>8} " + " ".join(f"{n:>23}" for n in PARAMETERS))
    for start, m, row in zip(STARTS, np.asarray(miss), np.asarray(jac)):
        print(f"{str(start):<26} {m:>8.1f} " + " ".join(f"{x:>23.6g}" for x in row))
    print("units: m per unit of each parameter (rad, -, m, m/(m/s), m/s)")
    # Central differences of the same misses, one parameter at a time.
    steps = np.asarray([1e-5, 1e-4, 1.0, 1e-3, 0.1])
    run = jax.jit(misses)
    print("central differences (step: " + ", ".join(f"{n} {h:g}" for n, h in zip(PARAMETERS, steps)) + ")")
    fd = np.stack([(np.asarray(run(theta.at[k].add(h))) - np.asarray(run(theta.at[k].add(-h)))) / (2 * h)
                   for k, h in enumerate(steps)], axis=1)
    for start, row in zip(STARTS, fd):
        print(f"{str(start):<26} {'':>8} " + " ".join(f"{x:>23.6g}" for x in row))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
