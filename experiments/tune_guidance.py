"""Robust tuning of the predictor-corrector's parameters on the Apollo 10 dispersion.

Minimises the smoothed 99th percentile of the miss distance of ``--train`` fixed dispersed
samples (common random numbers: samples 10^6 ... of the config's seed) over the final bank
``sigma_f``, the crossrange corridor's width at zero speed and its slope, and the hold
speed, with the peak load factor's
99.9th percentile kept below 10 g (edla_jax.optimise.tune_guidance: SQP, exact forward-mode
derivatives through the closed loop and the corrector's implicit solve); then flies the
default and the tuned law on ``--validate`` *fresh* samples (0 ... of the same seed, disjoint
from the training samples) and prints both 99th percentiles, median and worst misses.

    python experiments/tune_guidance.py [--train 48] [--validate 2000] [--iterations 8]

The corridor and the hold speed have derivatives because a reversal is flown a fixed delay
after the estimated moment the error left the corridor, and the hold holds the bank
interpolated to the moment the hold speed was crossed (docs/guidance.md).
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--train", type=int, default=48)
    parser.add_argument("--validate", type=int, default=2000)
    parser.add_argument("--iterations", type=int, default=8)
    args = parser.parse_args(argv)
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={os.cpu_count() or 1}".strip()
    sys.path.insert(0, str(ROOT))
    import numpy as np

    from edla_jax import guidance as G
    from edla_jax.config import build_problem, load_config, parse_dispersion
    from edla_jax.dispersion import monte_carlo
    from edla_jax.optimise import SolverOptions, build_guidance_tuning, tune_guidance

    config = load_config(ROOT / "configs" / "apollo10_dispersion.toml")
    problem = build_problem(config)
    _, model = parse_dispersion(config)
    target = G.Target(math.radians(-15.4121), math.radians(194.8501), 5683.0, 119.67)
    law = G.PredictorCorrector(model=G.onboard_model(problem), target=target, predictor_dt_s=8.0)
    loop = G.GuidedSimulation(law, period_s=2.0, dt_s=1.0)
    tuning = build_guidance_tuning(
        problem, model, loop, ["final_bank_rad", "corridor.width_at_zero", "corridor.width_per_mps", "hold_speed_mps"],
        samples=args.train, first_sample=1_000_000,
        bounds={"final_bank_rad": (0.0, math.radians(90.0)), "corridor.width_at_zero": (0.0, 5000.0),
                "corridor.width_per_mps": (0.5, 10.0), "hold_speed_mps": (150.0, 800.0)},
        max_load_factor_g=10.0,
    )
    t0 = time.perf_counter()
    result = tune_guidance(tuning, SolverOptions(method="sqp", trust_radius=0.5), iterations=args.iterations)
    theta = np.asarray(result.z) * np.asarray(tuning.scales)
    print(f"tuned in {time.perf_counter() - t0:.0f} s, {result.iterations} iterations ({result.status.name}): "
          + ", ".join(f"{n} = {v:.4g}" for n, v in zip(tuning.names, theta)))
    start = np.asarray(tuning.theta0)
    print("training objective (q99 miss, m): "
          f"{float(tuning.evaluate(tuning.initial_z()).info['miss_quantile_m']):.0f} -> "
          f"{float(result.evaluation.info['miss_quantile_m']):.0f}   (start: "
          + ", ".join(f"{n} = {v:.4g}" for n, v in zip(tuning.names, start)) + ")")
    for name, guided in (("default", loop), ("tuned", result.problem)):
        mc = monte_carlo(problem, model, args.validate, batch_size=min(1000, args.validate), guidance=guided)
        m = mc.columns["miss_m"][mc.ok] / 1e3
        print(f"{name:>8} on {args.validate} fresh samples: median {np.median(m):.2f} km, p99 {np.percentile(m, 99):.2f} km, "
              f"max {m.max():.2f} km, peak g p99.87 {np.percentile(mc.columns['peak_load_factor_g'][mc.ok], 99.87):.2f}, "
              f"failures {int((~mc.ok).sum())}", flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
