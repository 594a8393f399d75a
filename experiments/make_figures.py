"""Regenerate the lecture notes' figures (Figs. 1.1, 2.1-2.4, 3.2) and Tables 2.2/2.3 with
the full-equation-of-motion overlays, as ``edla-jax figures`` does.

    python experiments/make_figures.py                 # results/figures/
    python experiments/make_figures.py --out DIR --quick
    python experiments/make_figures.py --no-numeric    # analytic curves only (seconds)
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import edla_jax  # noqa: F401  (turns on float64)
from edla_jax.plots import lecture_figures


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="results/figures", help="output folder (default: results/figures)")
    parser.add_argument("--quick", action="store_true", help="fewer numerical cases per figure")
    parser.add_argument("--no-numeric", action="store_true", help="analytic curves only")
    args = parser.parse_args()
    start = time.perf_counter()
    paths = lecture_figures.run_figures(args.out, numeric=not args.no_numeric, quick=args.quick)
    print(f"wrote {len(paths)} files to {Path(args.out).resolve()} in {time.perf_counter() - start:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
