"""Benchmark: the wall time of `simulate`'s four figures for a long trajectory.

Draws `edla_jax.plots.plot_trajectory` (altitude-speed, time histories, ground track,
controls, with limit lines) for a synthetic trajectory of N points, and, as the baseline
measured in the same run, four bare matplotlib figures of one line of the same N points
each, saved at the same resolution. Prints both and their ratio: the cost of the panels,
labels and limit lines over matplotlib's own floor.

    python experiments/bench_plots.py [--points 5000] [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

from edla_jax.plots.trajectory import plot_trajectory

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "plots"))
from test_plots import LIMITS, synthetic_arrays  # noqa: E402  (the tests' synthetic entry)


def _bare_figures(arrays, folder: Path) -> None:
    for k in range(4):
        fig = Figure(figsize=(8, 6), dpi=120)
        FigureCanvasAgg(fig)
        fig.add_subplot().plot(arrays["v_mps"], arrays["h_m"])
        fig.savefig(folder / f"bare{k}.png")


def _best(fn, repeats: int) -> float:
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append(time.perf_counter() - start)
    return min(times), statistics.median(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--points", type=int, default=5000)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    arrays = synthetic_arrays(n=args.points)
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        plot_trajectory(arrays, lambda name: folder / "warm.png")  # font cache, imports
        _bare_figures(arrays, folder)
        ours = _best(lambda: plot_trajectory(arrays, lambda name: folder / name, limits=LIMITS), args.repeats)
        bare = _best(lambda: _bare_figures(arrays, folder), args.repeats)
    print(f"{args.points} points, best / median of {args.repeats}:")
    print(f"  plot_trajectory (4 figures):       {ours[0]:.3f} s / {ours[1]:.3f} s")
    print(f"  bare matplotlib, 4 one-line figures: {bare[0]:.3f} s / {bare[1]:.3f} s")
    print(f"  ratio (best): {ours[0] / bare[0]:.2f}x")


if __name__ == "__main__":
    main()
