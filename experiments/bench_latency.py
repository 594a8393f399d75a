"""Benchmark: how long the ``edla-jax`` commands make a user wait, each from a fresh process.

Every figure is one command run as a user runs it (``python -m edla_jax ...`` in a new
process, its own ``--out``), wall time and CPU time (user + system of the child, which
stays meaningful on a loaded machine where the wall time does not), with JAX's persistent
compilation cache in a fresh folder:

* ``edla-jax --help`` (no JAX start-up);
* ``simulate configs/apollo10.toml --no-plots``, cold cache (first run) and warm (repeated);
  target warm <= 2.5 s, cold <= 8 s;
* the figures' extra time: the warm ``simulate`` with figures minus without (target <= 1.5 s);
* the quick-start ``optimise configs/shuttle_crossrange.toml``, cold and warm, beside the
  CasADi/IPOPT peer's whole script on the same problem, also a fresh process; target
  edla-jax / peer wall time warm <= 1x, cold <= 2x; and a fresh process that only
  imports JAX and starts its backend, the floor of any command that computes;
* ``figures`` (the lecture notes' figures), cold and warm; target <= 20 s;
* ``--dispersion``: the whole ``edla-jax dispersion`` command on a config without an
  ``integrator`` key (``configs/apollo10_dispersion.toml`` with its ``integrator`` and
  ``rk4_dt_s`` removed), ``--samples`` samples, cold cache and warm, against a NumPy RK4
  of the same dynamics at its largest step landing within 100 m of the adaptive
  reference (:func:`dispersion_section`); target >= 3x warm, >= 2x cold.
* with ``--served``: the same warm commands answered by a resident server (``edla-jax
  serve``, started on the same cache folder once the other parts have run), each still a
  fresh client process, with the same ratios (the optimisation beside the peer, the
  dispersion beside NumPy, where those parts ran), and ``optimise --no-plots`` served
  too: the peer's script writes no figures.
* with ``--distributed``: the small test dispersion (tests/data/dispersion_small.toml on
  the fixed-step integrator, ``--no-plots``) as two processes of one CPU device each
  (``--coordinator``, Gloo on this machine) beside one process of two devices, compiles
  included (no persistent cache: with a warm one, process 1 still compiled afresh on
  this machine), and their ratio.

The CasADi/IPOPT peer of the optimisation (``experiments/peer_casadi_shuttle.py``:
Hermite-Simpson, N = 200) runs where a peer script is given (``--peer SCRIPT``) and an
interpreter with ``casadi`` is at hand: ``--peer-python PYTHON`` (casadi may live in an
environment of its own), else this interpreter if casadi imports in it. The script is run
as ``PYTHON SCRIPT --json PATH``, and the optimum it writes is printed beside edla-jax's.
Otherwise the line says it was skipped and prints the peer's figures recorded in
``experiments/bench_optimise.py``.

    python experiments/bench_latency.py                 # everything (several minutes on 2 cores)
    python experiments/bench_latency.py --only simulate,help
    python experiments/bench_latency.py --repeats 3     # warm runs repeated, median kept
    python experiments/bench_latency.py --tree ../other # another checkout's code (before/after)
    python experiments/bench_latency.py --only dispersion --samples 10000   # the dispersion section alone
    python experiments/bench_latency.py --only help --distributed   # the two-process section
    python experiments/bench_latency.py --only simulate,optimise --served   # and through a server
    python experiments/bench_latency.py --only optimise --peer experiments/peer_casadi_shuttle.py \
        --peer-python /path/to/casadi-venv/bin/python
"""

from __future__ import annotations

import argparse
import json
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
PARTS = ("help", "simulate", "optimise", "figures", "dispersion")


def _load() -> str:
    try:
        return subprocess.run(["uptime"], capture_output=True, text=True).stdout.strip()
    except OSError:
        return "load: unknown (no uptime)"


def _timed(run):
    """``run()``'s result and the wall and CPU seconds it took, the CPU time that of the
    child processes it waited for (user + system)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    result = run()
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return result, wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def _run(argv: list[str], env: dict, tree: Path = ROOT) -> tuple[float, float, str]:
    """Wall and CPU seconds of one fresh ``python -m edla_jax`` process, and its stderr."""
    done, wall, cpu = _timed(lambda: subprocess.run([sys.executable, "-m", "edla_jax", *argv], capture_output=True,
                                                    text=True, env=env, cwd=tree))
    if done.returncode not in (0, 1):  # optimise exits 1 on a non-converged run: still a timing
        raise SystemExit(f"edla-jax {' '.join(argv)} failed ({done.returncode}):\n{done.stderr[-2000:]}")
    return wall, cpu, done.stderr


def _jax_start(env: dict, repeats: int = 3) -> tuple[float, float]:
    """The median wall and CPU seconds of a fresh process that imports JAX and starts its
    CPU backend, and does nothing else: the least any ``edla-jax`` command that computes
    can take in a fresh process."""
    code = "import jax, jax.numpy as jnp; jnp.zeros(1).block_until_ready()"
    runs = []
    for _ in range(repeats):
        _, wall, cpu = _timed(lambda: subprocess.run([sys.executable, "-c", code], check=True, env=env,
                                                     capture_output=True))
        runs.append((wall, cpu))
    return statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs)


def _line(label: str, wall: float, cpu: float, target: str = "") -> None:
    print(f"  {label:<44} wall {wall:6.2f} s   cpu {cpu:6.2f} s{('   target ' + target) if target else ''}",
          flush=True)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--only", default=",".join(PARTS), help=f"comma-separated subset of {', '.join(PARTS)}")
    parser.add_argument("--repeats", type=int, default=1, help="warm runs of each command (median kept)")
    parser.add_argument("--peer", default=None, help="the CasADi/IPOPT peer script of the Shuttle problem")
    parser.add_argument("--peer-python", default=None, metavar="PYTHON",
                        help="the interpreter with casadi that runs the peer (default: this one, if casadi imports)")
    parser.add_argument("--tree", default=str(ROOT), help="the checkout whose code and configs run (default: this one)")
    parser.add_argument("--dispersion", action="store_true", help="add the dispersion section (also: --only dispersion)")
    parser.add_argument("--samples", type=int, default=100_000, help="dispersion section: samples of the command")
    parser.add_argument("--served", action="store_true",
                        help="also time the warm commands answered by a resident server (edla-jax serve)")
    parser.add_argument("--distributed", action="store_true",
                        help="also time a small dispersion as two processes against one process")
    args = parser.parse_args()
    tree = Path(args.tree).resolve()
    parts = [p.strip() for p in args.only.split(",") if p.strip()]
    if args.only == parser.get_default("only") and not args.dispersion:
        parts.remove("dispersion")  # minutes of its own: asked for by --dispersion or --only
    bad = [p for p in parts if p not in PARTS]
    if bad:
        parser.error(f"unknown part {bad[0]!r} (expected some of {', '.join(PARTS)})")

    scratch = Path(tempfile.mkdtemp(prefix="edla_bench_latency_"))
    env = {k: v for k, v in os.environ.items() if k not in ("JAX_LOG_COMPILES", "EQX_ON_ERROR")}
    env["EDLA_JAX_CACHE_DIR"] = str(scratch / "cache")
    env["PYTHONPATH"] = os.pathsep.join([str(tree), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
    runs = iter(range(10**6))

    outs: list[Path] = []

    def out() -> str:
        outs.append(scratch / f"out{next(runs)}")
        return str(outs[-1])

    def warm(argv: list[str]) -> tuple[float, float]:
        times = [_run(argv + ["--out", out()], env, tree)[:2] for _ in range(max(1, args.repeats))]
        return statistics.median(t[0] for t in times), statistics.median(t[1] for t in times)

    measured: dict = {}  # what the served section compares against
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
            cold_out = out()
            cold = _run(opt + ["--out", cold_out], env, tree)[:2]
            _line("optimise shuttle_crossrange, cold cache", *cold)
            hot = warm(opt)
            _line("optimise shuttle_crossrange, warm cache", *hot)
            _optimum_line("edla-jax optimum", _edla_optimum(Path(cold_out)))
            for label, folder in (("cold", Path(cold_out)), ("warm", outs[-1])):
                t = _edla_optimum(folder).get("times", {})
                if t and all(isinstance(v, (int, float)) for v in t.values()):
                    print(f"  {'  of which (' + label + ', in the command)':<44} setup {t['setup_s']:.2f} s, first "
                          f"iteration {t['first_iteration_s']:.2f} s, the rest {t['iterations_s']:.2f} s, "
                          f"re-simulation {t['resimulation_s']:.2f} s; job {t['command_s']:.2f} s", flush=True)
            peer = _peer(args.peer, args.peer_python, scratch, args.repeats)
            measured["optimise"] = hot
            floor = _jax_start(env)
            _line("import jax and start its backend, alone", *floor)
            if peer is not None:
                measured["peer"] = peer
                for label, ours, target in (("cold", cold, 2.0), ("warm", hot, 1.0)):
                    print(f"  edla-jax / peer, {label}: wall {ours[0] / peer[0]:5.2f}x   cpu {ours[1] / peer[1]:5.2f}x"
                          f"   target wall <= {target:g}x", flush=True)
                print(f"  JAX's start alone / peer: wall {floor[0] / peer[0]:5.2f}x", flush=True)
        if "figures" in parts:
            wall, cpu, _ = _run(["figures", "--out", out()], env, tree)
            _line("figures, cold cache", wall, cpu, "<= 20 s")
            _line("figures, warm cache", *warm(["figures"]), "<= 20 s")
        if "dispersion" in parts:
            measured["dispersion"] = dispersion_section(args.samples, scratch, env, tree)
        if args.served:
            served_section(parts, args.samples, args.repeats, scratch, env, tree, measured)
        if args.distributed:
            _distributed(env, tree, scratch)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    print(f"after: {_load()}")


def dispersion_section(samples: int, scratch: Path, env: dict, tree: Path = ROOT, numpy_samples: int | None = None,
                       reference_samples: int = 20, steps_s: tuple[float, ...] = (32.0, 16.0, 8.0, 4.0, 2.0, 1.0, 0.5, 0.25),
                       landing_m: float = 100.0) -> None:
    """The whole ``edla-jax dispersion`` command on a config without an ``integrator`` key,
    against a NumPy RK4 of the same dynamics (``experiments/bench_dispersion.py``'s, in
    the spherical and the Cartesian state, the faster kept).

    The config is ``configs/apollo10_dispersion.toml`` with its ``integrator`` and
    ``rk4_dt_s`` lines removed (so the command chooses its own step), run with
    ``--samples samples --no-plots`` from a fresh process twice, with a persistent cache
    of its own: cold (empty) and warm. The NumPy RK4's step is the largest of ``steps_s``
    at which every one of the first ``reference_samples`` samples lands within
    ``landing_m`` of the adaptive reference (``simulate`` at rtol = atol = 1e-11, as
    bench_dispersion's reference). It then integrates all ``samples`` samples, timed
    (wall and CPU); with ``numpy_samples`` fewer, the time of ``samples`` is extrapolated
    from their rate (every sample is integrated the same way, so the time grows
    linearly) and the line says so."""
    import numpy as np

    sys.path.insert(0, str(ROOT / "experiments"))
    from bench_dispersion import NumpyApollo, NumpyApolloCartesian, numpy_rk4, position_error_m

    import equinox as eqx
    import jax
    import jax.numpy as jnp

    import edla_jax as ej
    from edla_jax.config import build_problem, parse_dispersion
    from edla_jax.dispersion import nominal_problem
    from edla_jax.simulation import SolverSettings, simulate

    source = tree / "configs" / "apollo10_dispersion.toml"
    config = scratch / "apollo10_dispersion_auto.toml"
    lines = source.read_text().splitlines(keepends=True)
    config.write_text("".join(ln for ln in lines if not ln.lstrip().startswith(("integrator", "rk4_dt_s"))))
    denv = dict(env, EDLA_JAX_CACHE_DIR=str(scratch / "cache_dispersion"))  # its own, so cold is cold
    print(f"  dispersion: {samples} samples, {config.name} (configs/apollo10_dispersion.toml without "
          f"integrator / rk4_dt_s), --no-plots", flush=True)
    runs = {}
    for label in ("cold", "warm"):
        out = scratch / f"dispersion_{label}"
        wall, cpu, _ = _run(["dispersion", str(config), "--samples", str(samples), "--no-plots", "--out", str(out)],
                            denv, tree)
        summary = json.loads((out / "summary.json").read_text())
        runs[label] = (wall, cpu, summary)
        _line(f"dispersion {samples} samples, {label} cache", wall, cpu)
    summary = runs["warm"][2]
    sel = summary.get("integrator_selection", {})
    print(f"    integrator used: {summary.get('integrator')} at rk4_dt_s {summary.get('rk4_dt_s')} (selection: "
          f"landing within {sel.get('worst_landing_difference_m')} m, peaks within "
          f"{sel.get('worst_peak_relative_difference')} of the adaptive solver on {sel.get('checked_samples')} samples)",
          flush=True)
    for label in ("cold", "warm"):
        s_ = runs[label][2]
        print(f"    {label}: in-process {s_.get('total_wall_time_s', float('nan')):.1f} s of the command's "
              f"{runs[label][0]:.1f} s (step selection {s_['integrator_selection'].get('wall_time_s', 0.0):.1f} s, "
              f"first batch {s_.get('first_batch_s') or float('nan'):.1f} s, "
              f"{s_.get('samples_per_second_after_first_batch') or float('nan'):.0f} samples/s after it)", flush=True)
    with np.load(scratch / "dispersion_warm" / "samples.npz") as f:
        cmd_final = np.stack([f[k] for k in ("final_h_m", "final_lon_rad", "final_lat_rad")])

    # The same samples as the command (same seed and order), as batched problems.
    cfg = ej.load_config(config)
    spec, model = parse_dispersion(cfg)
    problem = nominal_problem(build_problem(cfg), model)
    n_np = samples if numpy_samples is None else min(samples, max(numpy_samples, reference_samples))
    problems = jax.vmap(lambda x: model.apply(problem, x))(model.sample_batch(jnp.arange(n_np)))
    y0 = np.concatenate([np.asarray(problems.initial_state).T, np.zeros((1, n_np))])
    tight = eqx.filter_jit(simulate)
    settings = SolverSettings(dynamics=problem.settings.dynamics, rtol=1e-11, atol=1e-11,
                              save_dt_s=problem.settings.save_dt_s)
    k = min(reference_samples, n_np)
    ref = np.stack([np.asarray(tight(eqx.tree_at(lambda q: q.settings, jax.tree.map(lambda a, i=i: a[i], problems),
                                                 settings)).final_state[:3]) for i in range(k)], axis=1)
    radius = float(problem.planet.radius_m)
    err_cmd = position_error_m(cmd_final[:, :k], ref, radius)
    print(f"    the command's landing points vs the rtol 1e-11 reference ({k} samples): max {np.max(err_cmd):.2f} m",
          flush=True)

    t_max = float(problem.termination.max_time_s)
    best = None
    for form, cls in (("spherical", NumpyApollo), ("cartesian", NumpyApolloCartesian)):
        full = cls(problems, problem.termination)
        dt_ok, err_ok = None, None
        for dt in steps_s:  # largest first: the first step landing within landing_m
            m = full.take(np.arange(k))
            start = m.to_cartesian(y0[:, :k]) if form == "cartesian" else y0[:, :k]
            final, _ = numpy_rk4(m, start, dt, t_max)
            if form == "cartesian":
                final = m.to_spherical(final)
            err = float(np.max(position_error_m(final[:, :k], ref, radius)))  # NaN (a failure) rejects the step
            if err <= landing_m:
                dt_ok, err_ok = dt, err
                same = float(np.max(position_error_m(final[:, :k], cmd_final[:, :k], radius)))
                break
        if dt_ok is None:
            print(f"    NumPy RK4 {form}: no step of {steps_s} lands within {landing_m:g} m", flush=True)
            continue
        start = full.to_cartesian(y0) if form == "cartesian" else y0
        t0, c0 = time.perf_counter(), time.process_time()
        numpy_rk4(full, start, dt_ok, t_max)
        rate = n_np / (time.perf_counter() - t0)
        cpu_s = (time.process_time() - c0) * samples / n_np
        print(f"    NumPy RK4 {form} state: largest step within {landing_m:g} m: {dt_ok:g} s (max {err_ok:.1f} m on "
              f"{k} samples; {same:.2g} m from the command's at the same samples); {n_np} samples at {rate:.0f} samples/s -> {samples / rate:.1f} s for {samples}"
              f"{' (extrapolated)' if n_np < samples else ''}, cpu {cpu_s:.1f} s", flush=True)
        if best is None or rate > best[1]:
            best = (form, rate, cpu_s)
    if best is None:
        return {"config": config, "numpy_s": None}
    numpy_s = samples / best[1]
    for label, target in (("warm", 3.0), ("cold", 2.0)):
        ratio = numpy_s / runs[label][0]
        print(f"  dispersion whole command {label} vs NumPy RK4 ({best[0]}): {ratio:.2f}x wall, "
              f"{best[2] / runs[label][1]:.2f}x cpu   target >= {target:g}x ({'met' if ratio >= target else 'NOT met'})",
              flush=True)
    print(f"  dispersion command's own rate (warm, in-process): {summary.get('samples_per_second', float('nan')):.0f}"
          f" samples/s = {summary.get('samples_per_second', float('nan')) / best[1]:.2f}x NumPy", flush=True)
    return {"config": config, "numpy_s": numpy_s, "warm": runs["warm"][:2]}


def served_section(parts: list[str], samples: int, repeats: int, scratch: Path, env: dict, tree: Path,
                   measured: dict) -> None:
    """The warm commands of ``parts`` through a resident server (``edla-jax serve`` on the
    bench's cache folder, all flavours), each from a fresh client process: the median of
    ``repeats`` runs after one that loads the server's programs."""
    sys.path.insert(0, str(tree))
    try:
        from edla_jax.cli.main import SERVED_COMMANDS, flavour_of
        from edla_jax.cli.server import socket_path
    except ImportError:
        print("  served: skipped (this tree has no edla-jax serve)", flush=True)
        return
    log = scratch / "server.log"
    with open(log, "w") as f:
        server = subprocess.Popen([sys.executable, "-m", "edla_jax", "serve", "--idle-timeout", "900"], env=env,
                                  cwd=tree, stdout=f, stderr=subprocess.STDOUT)
    try:
        # One server process per flavour of the commands it serves (a flavour no command
        # has is not started).
        sockets = [socket_path(flavour, env) for flavour in sorted({flavour_of(c) for c in SERVED_COMMANDS})]
        deadline = time.monotonic() + 300
        while not all(p.exists() for p in sockets) and server.poll() is None and time.monotonic() < deadline:
            time.sleep(0.2)
        if not all(p.exists() for p in sockets):
            print(f"  served: the server did not start:\n{log.read_text()[-2000:]}", flush=True)
            return
        commands = []
        if "simulate" in parts:
            commands += [("simulate-bare", "simulate apollo10 --no-plots, served",
                          ["simulate", "configs/apollo10.toml", "--no-plots"]),
                         ("simulate", "simulate apollo10 with figures, served", ["simulate", "configs/apollo10.toml"])]
        if "optimise" in parts:
            # The peer's script writes no figures: --no-plots is the like-for-like command.
            commands += [("optimise-bare", "optimise shuttle_crossrange --no-plots, served",
                          ["optimise", "configs/shuttle_crossrange.toml", "--no-plots"]),
                         ("optimise", "optimise shuttle_crossrange, served",
                          ["optimise", "configs/shuttle_crossrange.toml"])]
        if "figures" in parts:
            commands.append(("figures", "figures, served", ["figures"]))
        if "dispersion" in parts and measured.get("dispersion"):
            commands.append(("dispersion", f"dispersion {samples} samples, served",
                             ["dispersion", str(measured["dispersion"]["config"]), "--samples", str(samples),
                              "--no-plots"]))
        times = {}
        for key, label, argv in commands:
            out = str(scratch / f"served_{key}")
            _run(argv + ["--out", out], env, tree)  # loads the programs into the server
            runs = [_run(argv + ["--out", out], env, tree)[:2] for _ in range(max(1, repeats))]
            times[key] = (statistics.median(t[0] for t in runs), statistics.median(t[1] for t in runs))
            _line(label, *times[key])
        answered = sum(1 for ln in log.read_text().splitlines() if " -> exit 0 " in ln)
        print(f"    (the server answered {answered} of the {len(commands) * (1 + max(1, repeats))} runs; the cpu column "
              f"is the client's alone)", flush=True)
        if "optimise" in times and measured.get("peer"):
            print(f"  served optimise / peer, warm: wall {times['optimise'][0] / measured['peer'][0]:5.2f}x   "
                  f"target wall <= 1x", flush=True)
            print(f"  served optimise --no-plots / peer, warm: wall "
                  f"{times['optimise-bare'][0] / measured['peer'][0]:5.2f}x", flush=True)
        numpy_s = (measured.get("dispersion") or {}).get("numpy_s")
        if "dispersion" in times and numpy_s:
            ratio = numpy_s / times["dispersion"][0]
            print(f"  served dispersion vs NumPy RK4, warm: {ratio:.2f}x wall   target >= 3x "
                  f"({'met' if ratio >= 3 else 'NOT met'})", flush=True)
    finally:
        server.terminate()
        try:
            server.wait(timeout=60)
        except subprocess.TimeoutExpired:
            server.kill()


def _distributed(env: dict, tree: Path, scratch: Path) -> None:
    """The small dispersion as one process of two CPU devices and as two processes of one
    device each (the same global device count, so the same samples), cold."""
    import socket

    text = (tree / "tests" / "data" / "dispersion_small.toml").read_text()
    config = scratch / "dispersion_small_rk4.toml"
    config.write_text(text.replace('integrator = "diffrax"', 'integrator = "rk4"\nrk4_dt_s = 4.0'))
    base = {k: v for k, v in env.items() if not k.startswith(("SLURM_", "OMPI_", "JAX_COORDINATOR"))}
    base.update(EDLA_JAX_CACHE_DIR="off", JAX_PLATFORMS="cpu")
    argv = [sys.executable, "-m", "edla_jax", "dispersion", str(config), "--no-plots"]

    def timed(commands: list[tuple[list[str], dict]]) -> tuple[float, float]:
        def together():
            procs = [subprocess.Popen(c, env=e, cwd=tree, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                      text=True) for c, e in commands]
            return procs, [p.communicate()[1] for p in procs]

        (procs, errs), wall, cpu = _timed(together)
        for p, err in zip(procs, errs):
            if p.returncode != 0:
                raise SystemExit(f"{' '.join(p.args)} failed ({p.returncode}):\n{err[-2000:]}")
        return wall, cpu

    one = timed([(argv + ["--out", str(scratch / "dist_one")],
                  {**base, "XLA_FLAGS": "--xla_force_host_platform_device_count=2"})])
    _line("dispersion small, 1 process x 2 devices", *one)
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        address = f"127.0.0.1:{s.getsockname()[1]}"
    two = timed([(argv + ["--out", str(scratch / "dist_two"), "--coordinator", address, "--processes", "2",
                          "--process-id", str(i)], {**base, "XLA_FLAGS": "--xla_force_host_platform_device_count=1"})
                 for i in (0, 1)])
    _line("dispersion small, 2 processes x 1 device", *two)
    print(f"  {'  two processes / one process':<44} wall {two[0] / one[0]:6.2f} x   cpu {two[1] / one[1]:6.2f} x",
          flush=True)


def _edla_optimum(out_dir: Path) -> dict:
    """The optimum ``edla-jax optimise`` wrote (summary.json), in the peer's keys."""
    try:
        whole = json.loads((out_dir / "summary.json").read_text())
        summary = whole["optimisation"]
    except (OSError, KeyError, ValueError):
        return {}
    times = {k: summary.get(k) for k in ("setup_s", "first_iteration_s", "iterations_s", "resimulation_s")}
    times["command_s"] = whole.get("wall_time_s")
    return {"final_latitude_deg": summary.get("final_latitude_deg"), "final_time_s": summary.get("t_final_s"),
            "status": summary.get("status"), "iterations": summary.get("iterations"), "times": times}


def _optimum_line(label: str, optimum: dict) -> None:
    if optimum.get("final_latitude_deg") is None or optimum.get("final_time_s") is None:
        print(f"  {label}: not reported", flush=True)
        return
    print(f"  {label:<44} final latitude {optimum['final_latitude_deg']:.5f} deg, t_f {optimum['final_time_s']:.2f} s"
          f" ({optimum.get('status')}, {optimum.get('iterations')} iterations)", flush=True)


def _peer_python(peer_python: str | None) -> tuple[str | None, str]:
    """The interpreter that runs the peer and, where there is none, why."""
    if peer_python is None:
        try:
            import casadi  # noqa: F401
        except ImportError:
            return None, "casadi is not installed here (give --peer-python)"
        return sys.executable, ""
    try:
        ok = subprocess.run([peer_python, "-c", "import casadi"], capture_output=True).returncode == 0
    except OSError:
        return None, f"--peer-python {peer_python} does not run"
    return (peer_python, "") if ok else (None, f"casadi does not import in {peer_python}")


def _peer(script: str | None, peer_python: str | None, scratch: Path, repeats: int) -> tuple[float, float] | None:
    """The CasADi/IPOPT peer's whole script in a fresh process, where it can run: (wall, cpu) seconds."""
    python, why = _peer_python(peer_python) if script is not None else (None, "no --peer script given")
    if python is None:
        sys.path.insert(0, str(ROOT / "experiments"))
        try:
            from bench_optimise import PEER_BUILD_S, PEER_SOLVE_S

            recorded = (f"; recorded peer (bench_optimise.py): build {PEER_BUILD_S[0]}-{PEER_BUILD_S[1]} s + "
                        f"solve {PEER_SOLVE_S} s")
        except Exception:
            recorded = ""
        print(f"  CasADi/IPOPT peer: skipped ({why}){recorded}", flush=True)
        return None
    script_path = str(Path(script).resolve())
    times, result = [], {}
    for k in range(max(1, repeats)):
        report = scratch / f"peer{k}.json"
        done, wall, cpu = _timed(lambda: subprocess.run([python, script_path, "--json", str(report)],
                                                        capture_output=True, text=True, cwd=ROOT))
        if done.returncode != 0:
            raise SystemExit(f"peer {script} failed ({done.returncode}):\n{done.stderr[-2000:]}{done.stdout[-2000:]}")
        times.append((wall, cpu))
        result = json.loads(report.read_text()) if report.exists() else {}
    wall, cpu = statistics.median(t[0] for t in times), statistics.median(t[1] for t in times)
    _line("CasADi/IPOPT peer, whole script", wall, cpu)
    if result:
        _optimum_line("CasADi/IPOPT peer optimum", {"final_latitude_deg": result.get("final_latitude_deg"),
                                                    "final_time_s": result.get("final_time_s"),
                                                    "status": result.get("ipopt_status"),
                                                    "iterations": result.get("ipopt_iterations")})
        if "build_s" in result and "solve_s" in result:
            print(f"  {'  of which (in the script)':<44} import {result.get('import_s', float('nan')):.2f} s, "
                  f"build {result['build_s']:.2f} s, IPOPT {result['solve_s']:.2f} s", flush=True)
    return wall, cpu


if __name__ == "__main__":
    main()
