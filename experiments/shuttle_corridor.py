"""Shuttle entry corridor: the batched maximum-crossrange map, and the benchmark of the
batched solve against one solve alone.

Runs configs/shuttle_corridor.toml (Betts' Shuttle maximum-crossrange case (a) over a
10 x 10 grid of entry flight-path angles and speeds) through
:func:`edla_jax.jobs.run_optimise_batch`, which in one process

  * solves member ``batch.single_member`` alone (the unbatched jitted ``solve``) and times it
    after its compile;
  * solves every member batched (``--driver one_call``: one ``jit(vmap(solve_optimisation))`` call;
    ``steps``: ``jit(vmap(step))`` per iteration from Python, as the CLI does) and times it
    after its compile;

then prints the table (single wall time, per-member wall time, their ratio, compile
times, convergence) and writes the result files and the map (``corridor_map.png``) to
``--out``.

    python experiments/shuttle_corridor.py                      # 100 members, one call
    python experiments/shuttle_corridor.py --members 9          # a 3 x 3 sub-grid: a quick look
    python experiments/shuttle_corridor.py --driver steps       # the CLI's driver

The persistent compilation cache is off (compile times are cold compiles).
"""

from __future__ import annotations

import argparse
import math
import sys
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from edla_jax.config import load_config, parse_config, read_toml  # noqa: E402
from edla_jax.io import ResultWriter  # noqa: E402
from edla_jax.config import parse_batch  # noqa: E402
from edla_jax.jobs import run_optimise_batch  # noqa: E402
from edla_jax.plots import plot_batch  # noqa: E402


def _subsample(path: Path, members: int):
    """The config with its batch cut to about ``members`` members, evenly spread, always
    keeping ``batch.single_member`` (grid: a sub-grid of about ``members ** (1/keys)``
    values per key; zip: every k-th member)."""
    full = parse_batch(load_config(path))
    data = read_toml(path)
    if full.mode == "grid":
        shape = tuple(len(a) for a in full.axes)
        keep = np.unravel_index(full.single_member, shape)
        per_key = max(1, round(members ** (1.0 / len(shape))))
        position = []
        for key, axis, k in zip(full.keys, full.axes, keep):
            pick = np.round(np.linspace(0, len(axis) - 1, min(per_key, len(axis)))).astype(int)
            pick = np.unique(np.append(pick, k))
            data["batch"]["values"][key] = axis[pick].tolist()
            position.append(int(np.flatnonzero(pick == k)[0]))
        sub_shape = tuple(len(v) for v in data["batch"]["values"].values())
        data["batch"]["single_member"] = int(np.ravel_multi_index(position, sub_shape))
    else:
        pick = np.unique(np.append(np.round(np.linspace(0, full.members - 1, members)).astype(int), full.single_member))
        for j, key in enumerate(full.keys):
            data["batch"]["values"][key] = full.values[pick, j].tolist()
        data["batch"]["single_member"] = int(np.flatnonzero(pick == full.single_member)[0])
    return parse_config(data, source=str(path))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=str(ROOT / "configs" / "shuttle_corridor.toml"))
    parser.add_argument("--out", default="out/shuttle_corridor")
    parser.add_argument("--members", type=int, default=None, help="solve a sub-grid of about this many members")
    parser.add_argument("--driver", choices=("one_call", "steps"), default="one_call")
    parser.add_argument("--iterations", type=int, default=None, help="override optimiser.iterations")
    args = parser.parse_args(argv)

    path = Path(args.config)
    cfg = _subsample(path, args.members) if args.members else load_config(path)
    result = run_optimise_batch(cfg, iterations=args.iterations, driver=args.driver, progress=args.driver == "steps")
    b = result.summary["batch"]
    pm = result.per_member
    with ResultWriter(args.out) as w:
        w.write_json("summary.json", result.summary)
        w.write_csv("members.csv", result.members_header, result.members_rows)
        w.write_npz("controls.npz", result.controls)
        w.write_csv("history.csv", result.history_header, result.history)
        plot_batch(result, w.path)

    c = b["compile_s"]
    counts = b["status_counts"]
    its = pm["iterations"]
    conv = pm["status"] == "converged"
    lat = pm["final_latitude_deg"][conv]
    d = b["single_minus_batch_member"]
    rows = [
        ("members", f"{b['members']} ({' x '.join(str(len(a)) for a in b['axes'].values())} {b['mode']}, driver {b['driver']})"),
        ("converged / max_iterations / non_finite",
         f"{counts['converged']} / {counts['max_iterations']} / {counts['non_finite']}"),
        ("iterations per member (min / median / max)", f"{its.min()} / {int(np.median(its))} / {its.max()}"),
        ("single solve alone, wall (s)", f"{b['single_wall_time_s']:.3f}  (member {b['single_member']['member']}, "
                                         f"{b['single_member']['iterations']} iterations)"),
        ("batched solve, wall (s)", f"{b['batch_wall_time_s']:.3f}"),
        ("batched, per member (s)", f"{b['per_member_wall_time_s']:.4f}"),
        ("ratio single / per member", f"{b['speedup']:.2f}x"),
        ("compile: single / batch / evaluate (s)", f"{c['single']:.2f} / {c['batch']:.2f} / {c['evaluate']:.2f}"),
        ("single minus its batch copy: objective, lat (deg), |dz|",
         f"{d['objective']:.1e}, {d['final_latitude_deg']:.1e}, {d['max_abs_decision_vector']:.1e}"),
        ("final latitude of converged members (deg)",
         f"{lat.min():.4f} .. {lat.max():.4f}" if lat.size else "none converged"),
    ]
    width = max(len(r[0]) for r in rows)
    print(f"Shuttle corridor benchmark ({path.name}; {jax.devices()[0].platform}, "
          f"{jax.device_count()} device(s))")
    for name, value in rows:
        print(f"  {name:<{width}}  {value}")
    print(f"results and corridor_map.png in {Path(args.out).resolve()}")
    return 0 if counts["non_finite"] == 0 and math.isfinite(b["speedup"] or math.nan) else 1


if __name__ == "__main__":
    sys.exit(main())
