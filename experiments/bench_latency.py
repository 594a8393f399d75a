"""Benchmark: how long the ``edla-jax`` commands make a user wait, each from a fresh process.

Every figure is one command run as a user runs it (``python -m edla_jax ...`` in a new
process, its own ``--out``), wall time and CPU time (user + system of the child, which
stays meaningful on a loaded machine where the wall time does not), with JAX's persistent
compilation cache in a fresh folder:

* ``edla-jax --help`` (no JAX start-up);
* ``simulate configs/apollo10.toml --no-plots``, cold cache (first run) and warm (repeated);
  target warm <= 2.5 s, cold <= 8 s;
* the figures' extra time: the warm ``simulate`` with figures minus without (target <= 1.5 s);
* the quick-start ``optimise configs/shuttle_crossrange.toml``, cold and warm;
* ``figures`` (the lecture notes' figures), cold and warm; target <= 20 s.

The CasADi/IPOPT peer of the optimisation (Hermite-Simpson, N = 200) runs only where
``casadi`` imports and a peer script is given (``--peer SCRIPT``); otherwise the line says
it was skipped and prints the peer's figures recorded in ``experiments/bench_optimise.py``.

    python experiments/bench_latency.py                 # everything (several minutes on 2 cores)
    python experiments/bench_latency.py --only simulate,help
    python experiments/bench_latency.py --repeats 3     # warm runs repeated, median kept
    python experiments/bench_latency.py --tree ../other # another checkout's code (before/after)
"""

from __future__ import annotations

import argparse
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PARTS = ("help", "simulate", "optimise", "figures")


def _load() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    except OSError:
        return "load: unknown (no uptime)"


def _run(argv: list[str], env: dict, tree: Path = ROOT) -> tuple[float, float, str]:
    """Wall and CPU seconds of one fresh ``python -m edla_jax`` process, and its stderr."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    done = subprocess.run([sys.executable, "-m", "edla_jax", *argv], capture_output=True, text=True, env=env,
                          cwd=tree)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)
    if done.returncode not in (0, 1):  # optimise exits 1 on a non-converged run: still a timing
        raise SystemExit(f"edla-jax {' '.join(argv)} failed ({done.returncode}):\n{done.stderr[-2000:]}")
    return wall, cpu, done.stderr


def _line(label: str, wall: float, cpu: float, target: str = "") -> None:
    print(f"  {label:<44} wall {wall:6.2f} s   cpu {cpu:6.2f} s{('   target ' + target) if target else ''}",
          flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default=",".join(PARTS), help=f"comma-separated subset of {', '.join(PARTS)}")
    parser.add_argument("--repeats", type=int, default=1, help="warm runs of each command (median kept)")
    parser.add_argument("--peer", default=None, help="the CasADi/IPOPT peer script of the Shuttle problem")
    parser.add_argument("--tree", default=str(ROOT), help="the checkout whose code and configs run (default: this one)")
    args = parser.parse_args()
    tree = Path(args.tree).resolve()
    parts = [p.strip() for p in args.only.split(",") if p.strip()]
    bad = [p for p in parts if p not in PARTS]
    if bad:
        parser.error(f"unknown part {bad[0]!r} (expected some of {', '.join(PARTS)})")

    scratch = Path(tempfile.mkdtemp(prefix="edla_bench_latency_"))
    env = {k: v for k, v in os.environ.items() if k not in ("JAX_LOG_COMPILES", "EQX_ON_ERROR")}
    env["EDLA_JAX_CACHE_DIR"] = str(scratch / "cache")
    env["PYTHONPATH"] = os.pathsep.join([str(tree), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    runs = iter(range(10**6))

    def out() -> str:
        return str(scratch / f"out{next(runs)}")

    def warm(argv: list[str]) -> tuple[float, float]:
        times = [_run(argv + ["--out", out()], env, tree)[:2] for _ in range(max(1, args.repeats))]
        return statistics.median(t[0] for t in times), statistics.median(t[1] for t in times)

    print(f"machine: {os.cpu_count()} cores; {_load()}")
    print(f"code: {tree}; python: {sys.executable}; cache: {env['EDLA_JAX_CACHE_DIR']} (fresh)")
    try:
        if "help" in parts:
            times = [_run(["--help"], env, tree)[:2] for _ in range(3)]
            _line("edla-jax --help", statistics.median(t[0] for t in times), statistics.median(t[1] for t in times))
        if "simulate" in parts:
            sim = ["simulate", "configs/apollo10.toml"]
            wall, cpu, _ = _run(sim + ["--no-plots", "--out", out()], env, tree)
            _line("simulate apollo10 --no-plots, cold cache", wall, cpu, "<= 8 s")
            bare = warm(sim + ["--no-plots"])
            _line("simulate apollo10 --no-plots, warm cache", *bare, "<= 2.5 s")
            drawn = warm(sim)
            _line("simulate apollo10 with figures, warm cache", *drawn)
            _line("  the figures' extra time", drawn[0] - bare[0], drawn[1] - bare[1], "<= 1.5 s")
        if "optimise" in parts:
            opt = ["optimise", "configs/shuttle_crossrange.toml"]
            wall, cpu, _ = _run(opt + ["--out", out()], env, tree)
            _line("optimise shuttle_crossrange, cold cache", wall, cpu)
            _line("optimise shuttle_crossrange, warm cache", *warm(opt))
            _peer(args.peer)
        if "figures" in parts:
            wall, cpu, _ = _run(["figures", "--out", out()], env, tree)
            _line("figures, cold cache", wall, cpu, "<= 20 s")
            _line("figures, warm cache", *warm(["figures"]), "<= 20 s")
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    print(f"after: {_load()}")


def _peer(script: str | None) -> None:
    """The CasADi/IPOPT peer's whole script, where it can run here."""
    try:
        import casadi  # noqa: F401
    except ImportError:
        casadi = None
    if casadi is None or script is None:
        why = "casadi is not installed" if casadi is None else "no --peer script given"
        sys.path.insert(0, str(ROOT / "experiments"))
        try:
            from bench_optimise import PEER_BUILD_S, PEER_SOLVE_S

            recorded = (f"; recorded peer (bench_optimise.py): build {PEER_BUILD_S[0]}-{PEER_BUILD_S[1]} s + "
                        f"solve {PEER_SOLVE_S} s")
        except Exception:
            recorded = ""
        print(f"  CasADi/IPOPT peer: skipped ({why}){recorded}", flush=True)
        return
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    subprocess.run([sys.executable, script], check=True, capture_output=True, cwd=ROOT)
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    _line("CasADi/IPOPT peer, whole script", time.perf_counter() - start,
          (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime))


if __name__ == "__main__":
    main()
