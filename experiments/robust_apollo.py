"""Nominal-optimal vs robust-optimal Apollo 10 bank schedules.

Runs ``edla-jax optimise configs/apollo_robust.toml`` (the nominal optimisation, the
robust one on common random numbers, the validation of both schedules on fresh
samples), then prints the two schedules' statistics side by side and writes the
figures (the distributions of the miss distance and of the loads for each schedule)::

    python experiments/robust_apollo.py                 # the shipped config (~5-10 min on 2 cores)
    python experiments/robust_apollo.py --quick         # the test config: 24 samples, 8 iterations
    python experiments/robust_apollo.py --out out/robust_apollo --validation-samples 50000

It also measures what a robust iteration costs: one forward evaluation of the N
optimisation samples against one evaluation of the rows' Jacobian (forward mode, one
tangent per node), in the same process.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _fmt(x, unit=1.0, digits=4):
    return "-" if x is None else f"{x * unit:.{digits}g}"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", default=str(ROOT / "configs" / "apollo_robust.toml"))
    ap.add_argument("--quick", action="store_true", help="use tests/data/apollo_robust_small.toml")
    ap.add_argument("--out", default="out/robust_apollo")
    ap.add_argument("--validation-samples", type=int, default=None)
    ap.add_argument("--no-cost", action="store_true", help="skip the forward vs Jacobian timing")
    args = ap.parse_args(argv)
    if args.quick:
        args.config = str(ROOT / "tests" / "data" / "apollo_robust_small.toml")

    import equinox as eqx
    import jax

    from edla_jax.config import build_robust_problem, load_config, read_robust_spec
    from edla_jax.io import ResultWriter
    from edla_jax.jobs import run_robust
    from edla_jax.plots import plot_robust

    cfg = load_config(args.config)
    t0 = time.perf_counter()
    result = run_robust(cfg, out_dir=Path(args.out), progress=True, validation_samples=args.validation_samples)
    wall = time.perf_counter() - t0
    s = result.summary

    if not args.no_cost:
        # One forward evaluation of the rows against one evaluation of their Jacobian, at
        # the starting point, in this process (best of 3 after compiling each).
        prob = build_robust_problem(cfg, read_robust_spec(cfg))
        z = prob.initial_z()
        fwd = eqx.filter_jit(prob.evaluate)
        jac = eqx.filter_jit(prob.rows_and_jacobian)

        def best_of(fn, k=3):
            jax.block_until_ready(fn(z))
            times = []
            for _ in range(k):
                t = time.perf_counter()
                jax.block_until_ready(fn(z))
                times.append(time.perf_counter() - t)
            return min(times)

        tf, tj = best_of(fwd), best_of(jac)
        s["cost"] = {"samples": prob.num_samples, "nodes": int(z.shape[0]), "forward_s": tf, "jacobian_s": tj,
                     "ratio": tj / tf}

    with ResultWriter(args.out) as w:
        w.write_json("summary.json", s)
        w.write_npz("controls.npz", result.controls)
        w.write_csv("history.csv", result.history_header, result.history)
        w.write_npz("validation_samples.npz", result.validation, compressed=True)
        plot_robust(result, w.path)
    v, ins = s["validation"], s["optimisation_samples"]
    print(f"config {args.config}: {s['robust']['samples']} optimisation samples (seed {s['robust']['seed']}), "
          f"{v['samples']} fresh validation samples (seed {v['seed']}); robust SQP {s['optimisation']['status']} "
          f"after {s['optimisation']['iterations']} iterations; whole run {wall:.1f} s "
          f"(nominal stage {s['timing_s']['nominal_stage']:.1f} s, robust {s['timing_s']['robust_stage']:.1f} s, "
          f"validation {s['timing_s']['validation']:.1f} s)")
    rows = [("statistic", "nominal (opt. samples)", "robust (opt. samples)", "nominal (fresh)", "robust (fresh)")]
    for name, entry in v["robust"]["statistics"].items():
        unit = 1e-3 if entry["outcome"] == "miss_distance_m" else (1e-6 if entry["outcome"] == "peak_heat_rate_W_m2" else 1.0)
        label = name + {1e-3: " [km]", 1e-6: " [MW/m^2]"}.get(unit, "")
        if entry["statistic"] == "exceedance":
            unit, label = 1.0, name + " [probability]"
        rows.append((label, _fmt(ins["nominal"]["statistics"][name]["value"], unit),
                     _fmt(ins["robust"]["statistics"][name]["value"], unit),
                     _fmt(v["nominal"]["statistics"][name]["value"], unit), _fmt(entry["value"], unit)))
        if "empirical" in entry:
            rows.append(("  empirical", "", "", _fmt(v["nominal"]["statistics"][name]["empirical"], unit),
                         _fmt(entry["empirical"], unit)))
    for key, unit, label in (("miss_distance_m", 1e-3, "miss median [km]"), ("peak_load_factor_g", 1.0, "peak g median")):
        rows.append((label, "", "", _fmt(v["nominal"][f"{key}_percentiles"]["percentiles"]["50"], unit),
                     _fmt(v["robust"][f"{key}_percentiles"]["percentiles"]["50"], unit)))
    widths = [max(len(r[i]) for r in rows) for i in range(5)]
    for r in rows:
        print("  ".join(c.ljust(wd) for c, wd in zip(r, widths)))
    print(f"validation objective robust / nominal = {v['objective_ratio_robust_to_nominal']:.3f} "
          f"({'robust better' if v['robust_better'] else 'robust NOT better'})")
    if "cost" in s:
        c = s["cost"]
        print(f"cost on {c['samples']} samples, {c['nodes']} nodes: forward {c['forward_s'] * 1e3:.1f} ms, "
              f"Jacobian {c['jacobian_s'] * 1e3:.1f} ms = {c['ratio']:.1f} forward evaluations "
              f"({c['ratio'] / (c['nodes'] + 1):.1f} per column incl. the primal)")
    print(f"results in {Path(args.out).resolve()}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
