"""The ``edla-jax`` command line.

Exit status: 0 on success, 2 on bad input (one line on stderr naming the file, the key
and what was expected; no result files are left behind), 1 on an unexpected failure.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .config import ConfigError, load_config

_STATUS_TEXT = {
    "altitude_reached": "reached the final altitude",
    "speed_reached": "reached the final speed",
    "max_time": "ran to the maximum time without reaching a terminal condition",
    "skip_out": "skipped out of the atmosphere",
    "non_finite": "stopped on a non-finite state",
    "solver_failure": "stopped: the integrator's step budget (simulation.max_steps) ran out",
}


def _limits(config) -> dict:
    table = config.constraints or {}
    keys = ("max_heat_rate_W_m2", "max_load_factor_g", "max_dynamic_pressure_Pa")
    return {k: float(table[k]) for k in keys if isinstance(table.get(k), (int, float))}


def _cmd_simulate(args) -> int:
    config = load_config(args.config)
    # Imported here so that `--help` and config errors do not pay for JAX's start-up.
    from .commands import run_simulate
    from .io import ResultWriter
    from .plots import plot_trajectory

    result = run_simulate(config)
    with ResultWriter(args.out) as out:
        out.write_npz("trajectory.npz", result.arrays)
        out.write_json("summary.json", result.summary)
        if not args.no_plots:
            plot_trajectory(result.arrays, out.path, limits=_limits(config))
    s = result.summary
    print(
        f"{args.config}: {_STATUS_TEXT.get(s['status'], s['status'])} at t = {s['t_final_s']:.2f} s; "
        f"peak load {s['peak_load_factor_g']:.3f} g, peak heat rate {s['peak_heat_rate_W_m2'] / 1e3:.1f} kW/m^2, "
        f"heat load {s['heat_load_J_m2'] / 1e6:.2f} MJ/m^2, peak dynamic pressure {s['peak_dynamic_pressure_Pa'] / 1e3:.2f} kPa"
    )
    print(f"results in {Path(args.out).resolve()}")
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="edla-jax", description="Entry, descent, landing and ascent trajectories in JAX."
    )
    sub = parser.add_subparsers(dest="command", required=True)
    sim = sub.add_parser("simulate", help="simulate one trajectory with the config's controls")
    sim.add_argument("config", help="TOML config file")
    sim.add_argument("--out", default="out/simulate", help="output folder (default: out/simulate)")
    sim.add_argument("--no-plots", action="store_true", help="write no PNG figures")
    sim.set_defaults(func=_cmd_simulate)
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except ConfigError as err:
        print(f"edla-jax: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("edla-jax: interrupted; no partial results were kept", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
