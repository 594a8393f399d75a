"""Benchmark: guided Monte Carlo of Apollo 10 — throughput, accuracy, and the open loop beside it.

One run, the same dispersed Apollo 10 entries (configs/apollo10_dispersion.toml: rotating
Earth, USSA 1976 with the altitude-correlated density perturbation, entry-state and
aerodynamic dispersions) flown three ways, all samples the same (common random numbers):

1. the open-loop bank schedule of the config (fixed-step RK4, 4 s: the dispersion's own
   fast path) — the baseline of the throughput ratios;
2. the FNPEG-style predictor-corrector in the loop (``--samples``, default 10^4; guidance
   period 2 s (``--period``), predictor step 16 s (``--predictor-dt``) within a budget of
   50 steps (``--predictor-steps``: an 800 s horizon, 1.6 times the flight), one Newton
   step per cycle warm-started);
3. Apollo-style reference tracking in the loop (``--tracking-samples``, default 10^5);
4. with ``--predictive-samples N`` (default 0: not flown), the predictor-corrector with
   the predictive lateral logic (``PredictedCrossrangeCorridor``, its defaults) on the
   first N of the same samples, beside the corridor logic's misses on those samples.

Each guided law flies to the published target (15.4121 S, 194.8501 E) and ends at the
drogue condition of the config. Prints per law: samples per second (after compilation),
the wall time with compilation, the ratio to the open loop's samples per second, and on
the same samples the median, 99th percentile and worst miss, the 99.87th percentile of
the peak load factor against the 10 g limit, P(peak g > 10 g), and the reversals.

    python experiments/bench_guidance.py [--samples 10000] [--tracking-samples 100000] [--period 2]
        [--predictor-dt 16] [--predictor-steps 50] [--batch-size 2000] [--predictive-samples 0] [--quick]

Runs on every CPU core (one forced host device per core) or on whatever accelerator JAX sees.
"""

from __future__ import annotations

import argparse
import os
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _host_devices() -> None:
    flags = os.environ.get("XLA_FLAGS", "")
    if "xla_force_host_platform_device_count" not in flags:
        os.environ["XLA_FLAGS"] = f"{flags} --xla_force_host_platform_device_count={os.cpu_count() or 1}".strip()


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--samples", type=int, default=10_000, help="predictor-corrector samples")
    parser.add_argument("--tracking-samples", type=int, default=100_000, help="reference-tracking samples")
    parser.add_argument("--batch-size", type=int, default=2_000)
    parser.add_argument("--period", type=float, default=2.0, help="guidance period of both laws, s")
    parser.add_argument("--predictor-dt", type=float, default=16.0, help="predictor-corrector's predictor step, s")
    parser.add_argument("--predictor-steps", type=int, default=50,
                        help="predictor-corrector's step budget (a vmapped batch runs as long as its longest prediction)")
    parser.add_argument("--predictive-samples", type=int, default=0,
                        help="predictor-corrector samples with the predictive lateral logic (0: not flown)")
    parser.add_argument("--quick", action="store_true", help="256 and 1024 samples: a smoke run")
    args = parser.parse_args(argv)
    if args.quick:
        args.samples, args.tracking_samples, args.batch_size = 256, 1024, 256
    _host_devices()
    sys.path.insert(0, str(ROOT))
    import math

    import equinox as eqx
    import jax
    import numpy as np

    from edla_jax import guidance as G
    from edla_jax.config import build_problem, load_config, parse_dispersion
    from edla_jax.dispersion import monte_carlo

    config = load_config(ROOT / "configs" / "apollo10_dispersion.toml")
    problem = build_problem(config)
    _, model = parse_dispersion(config)
    target = G.Target(math.radians(-15.4121), math.radians(194.8501), 5683.0, 119.67)
    limit_g = 10.0
    print(f"device: {jax.devices()[0].device_kind} x {len(jax.devices())} ({jax.devices()[0].platform})")

    def run(n, **kw):
        t0 = time.perf_counter()
        mc = monte_carlo(problem, model, n, batch_size=min(args.batch_size, n), **kw)
        wall = time.perf_counter() - t0
        steady = (n - min(args.batch_size, n)) / max(wall - mc.record.first_batch_s, 1e-9) if n > args.batch_size else n / wall
        return mc, wall, steady

    from edla_jax.models import great_circle_angle_rad

    def miss_of(mc):
        if "miss_m" in mc.columns:
            return mc.columns["miss_m"]
        return np.asarray(problem.planet.radius_m * great_circle_angle_rad(
            mc.columns["final_lat_rad"], mc.columns["final_lon_rad"], target.latitude_rad, target.longitude_rad))

    def row(name, mc, wall, rate, base_rate):
        ok = mc.ok
        m = miss_of(mc)[ok] / 1e3
        g = mc.columns["peak_load_factor_g"][ok]
        rev = mc.columns["reversals"][ok] if "reversals" in mc.columns else np.zeros_like(m)
        print(f"{name:<22} {mc.num_samples:>7} {rate:>9.1f} {rate / base_rate:>7.3f} {wall:>8.1f} "
              f"{np.median(m):>8.2f} {np.percentile(m, 99):>8.2f} {m.max():>8.2f} {np.percentile(g, 99.87):>8.2f} "
              f"{np.mean(g > limit_g):>9.5f} {np.mean(rev):>5.1f} {int((~ok).sum()):>5}", flush=True)
        return m

    print(f"{'flight':<22} {'samples':>7} {'samples/s':>9} {'ratio':>7} {'wall s':>8} {'med km':>8} {'p99 km':>8} "
          f"{'max km':>8} {'g 99.87':>8} {'P(g>10)':>9} {'rev':>5} {'fail':>5}")
    n_open = max(args.samples, args.tracking_samples)
    open_mc, open_wall, open_rate = run(n_open, integrator="rk4", rk4_dt_s=4.0)
    row("open loop (rk4 4 s)", open_mc, open_wall, open_rate, open_rate)

    pc = G.PredictorCorrector(model=G.onboard_model(problem), target=target, predictor_dt_s=args.predictor_dt,
                            max_predictor_steps=args.predictor_steps)
    pc_mc, pc_wall, pc_rate = run(args.samples, guidance=G.GuidedSimulation(pc, period_s=args.period, dt_s=1.0))
    row("predictor-corrector", pc_mc, pc_wall, pc_rate, open_rate)

    if args.predictive_samples:
        pll = eqx.tree_at(lambda law: law.corridor, pc, G.PredictedCrossrangeCorridor())
        pll_mc, pll_wall, pll_rate = run(args.predictive_samples,
                                         guidance=G.GuidedSimulation(pll, period_s=args.period, dt_s=1.0))
        m_pll = row("PC, predictive lateral", pll_mc, pll_wall, pll_rate, open_rate)
        k = min(args.predictive_samples, args.samples)
        m_cor = miss_of(pc_mc)[:k][pc_mc.ok[:k]] / 1e3
        print(f"on the first {k} samples: corridor logic median {np.median(m_cor):.2f} km, p99 "
              f"{np.percentile(m_cor, 99):.2f} km, max {m_cor.max():.2f} km, reversals "
              f"{np.mean(pc_mc.columns['reversals'][:k]):.1f}; predictive: median {np.median(m_pll[:k]):.2f} km, p99 "
              f"{np.percentile(m_pll[:k], 99):.2f} km, max {m_pll[:k].max():.2f} km, reversals "
              f"{np.mean(pll_mc.columns['reversals'][:k]):.1f}; cost {pc_rate / pll_rate:.2f}x per sample")

    t0 = time.perf_counter()
    tracking = G.reference_tracking(problem, target)
    print(f"(reference tracking built in {time.perf_counter() - t0:.1f} s)")
    rt_mc, rt_wall, rt_rate = run(args.tracking_samples, guidance=G.GuidedSimulation(tracking, period_s=args.period, dt_s=1.0))
    row("reference tracking", rt_mc, rt_wall, rt_rate, open_rate)

    # The open loop on exactly the predictor-corrector's samples (the first n of the same seed).
    n = args.samples
    m_open = miss_of(open_mc)[:n][open_mc.ok[:n]] / 1e3
    print(f"open loop, first {n} samples: median {np.median(m_open):.1f} km, p99 {np.percentile(m_open, 99):.1f} km, "
          f"max {m_open.max():.1f} km, P(g>10) {np.mean(open_mc.columns['peak_load_factor_g'][:n][open_mc.ok[:n]] > limit_g):.5f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
