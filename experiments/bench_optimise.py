"""Benchmark of `edla-jax optimise` on the Shuttle maximum-crossrange problem (Betts 6.1).

For both cases (no heating limit; q <= 70 BTU/ft^2/s) it measures, in one process:
  * compile: the first iteration (trace + XLA compile of the SQP step + one iteration);
  * solve: the remaining iterations to convergence, and their number;
  * re-simulation: the dense adaptive re-simulation of the optimum (compile + run),
    reported apart: it checks the answer;
and, for the transcription, the cost of one gradient (value_and_grad of the objective),
of the SQP's structured Jacobian of every row (`fixed_step_jacobian`) and of jacfwd of
every row, relative to one forward flight, for the fixed-step RK4 transcription (and
value_and_grad / jacrev for the adaptive diffrax one).

Ratios are printed against the peer measured on the same kind of machine: CasADi + IPOPT
on a Hermite-Simpson collocation (200 intervals), 0.3 s solve after a 0.5-0.9 s build;
the target is 5x the peer's build + solve (4-6 s), compile included. The peer's script is
``experiments/peer_casadi_shuttle.py`` (it needs only casadi and numpy, so it runs in an
environment of its own); ``experiments/bench_latency.py --peer`` runs it beside the CLI.

    python experiments/bench_optimise.py            # both cases, full
    python experiments/bench_optimise.py --quick    # case (a) only, fewer timing repeats
    python experiments/bench_optimise.py --warm     # also: each case in a fresh process,
                                                    # cold then warm persistent cache

The persistent compilation cache is off in the main run (cold compile). The CLI turns it
on (EDLA_JAX_CACHE_DIR); `--warm` shows what a repeated run gains (tracing and lowering
still run; XLA compilation is read from the cache).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import jax

jax.config.update("jax_enable_x64", True)

import equinox as eqx
import jax.numpy as jnp

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from edla_jax.config import load_config, optimisation_of, optimisation_spec
from edla_jax.optimise import finish, fixed_step_jacobian, init_optimisation_state, optimisation_step
from edla_jax.simulation import simulate

PEER_SOLVE_S = 0.3
PEER_BUILD_S = (0.5, 0.9)


def _time(fn, *args, repeats=5):
    jax.block_until_ready(fn(*args))  # compile
    best = math.inf
    for _ in range(repeats):
        t = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t)
    return best


def optimise_case(name: str) -> dict:
    cfg = load_config(ROOT / "configs" / f"{name}.toml")
    t0 = time.perf_counter()
    prob, options = optimisation_of(cfg)
    solver = options.solver()
    setup_s = time.perf_counter() - t0

    @eqx.filter_jit
    def stepj(state):
        return optimisation_step(prob, solver, state)[0]

    state = init_optimisation_state(prob, solver)
    t = time.perf_counter()
    state = jax.block_until_ready(stepj(state))
    compile_s = time.perf_counter() - t
    t = time.perf_counter()
    iterations = optimisation_spec(cfg).iterations
    while int(state.status) == 0 and int(state.iteration) < iterations:
        state = stepj(state)
    state = jax.block_until_ready(finish(state, iterations))
    solve_s = time.perf_counter() - t
    best_z = state.best.z
    info = eqx.filter_jit(prob.evaluate)(best_z).info
    problem = prob.optimum(best_z)
    t = time.perf_counter()
    traj = jax.block_until_ready(eqx.filter_jit(simulate)(problem))
    resim_s = time.perf_counter() - t
    return {
        "case": name, "status": int(state.status), "iterations": int(state.iteration),
        "setup_s": setup_s, "compile_s": compile_s, "solve_s": solve_s, "resim_s": resim_s,
        "lat_deg": math.degrees(float(traj.final_state[2])), "t_final_s": float(traj.t_final_s),
        "transcription_lat_deg": math.degrees(float(info.final_state[2])),
        "h_err_m": float(traj.final_state[0]) - 24384.0, "v_err_mps": float(traj.final_state[3]) - 762.0,
        "gamma_err_deg": math.degrees(float(traj.final_state[4])) + 5.0,
        "peak_q_btu": float(traj.peak_heat_rate_W_m2) / 11356.53,
        "prob": prob, "z": best_z,
    }


def gradient_costs(prob, z, repeats) -> dict:
    """Forward flight, value_and_grad of the objective and the Jacobian of every row,
    fixed-step and adaptive transcriptions, at the same decision vector."""
    out = {}
    for transcription in ("fixed_step", "adaptive"):
        p = _with_transcription(prob, transcription)

        def objective(z, p=p):
            return p.evaluate(z).objective

        def rows(z, p=p):
            e = p.evaluate(z)
            return jnp.concatenate([e.objective[None], e.equalities, e.inequalities])

        fwd = _time(jax.jit(objective), z, repeats=repeats)
        vg = _time(jax.jit(jax.value_and_grad(objective)), z, repeats=repeats)
        jac_fn = jax.jacfwd if transcription == "fixed_step" else jax.jacrev
        jac = _time(jax.jit(jac_fn(rows)), z, repeats=max(1, repeats // 2))
        structured = (_time(jax.jit(lambda z, p=p: fixed_step_jacobian(p, z)[:2]), z, repeats=repeats)
                      if transcription == "fixed_step" else None)
        out[transcription] = (fwd, vg, jac, structured)
    return out


def _with_transcription(prob, transcription):
    # `transcription` is a static field: rebuild the module with the other value.
    import dataclasses

    return dataclasses.replace(prob, transcription=transcription)


def _warm_runs(case: str) -> list[dict]:
    """The case in two fresh processes sharing a new persistent compilation cache:
    cold (it fills the cache), then warm."""
    out = []
    with tempfile.TemporaryDirectory() as cache:
        for label in ("cold", "warm"):
            env = dict(os.environ, EDLA_JAX_BENCH_CACHE=cache)
            res = subprocess.run([sys.executable, __file__, "--one", case], env=env, capture_output=True, text=True)
            line = [ln for ln in res.stdout.splitlines() if ln.startswith("{")]
            if res.returncode != 0 or not line:
                raise RuntimeError(res.stderr[-2000:])
            out.append({"label": label, **json.loads(line[-1])})
    return out


def _one(case: str) -> None:
    cache = os.environ.get("EDLA_JAX_BENCH_CACHE")
    if cache:  # as the CLI sets it up (edla_jax.cli.main)
        jax.config.update("jax_compilation_cache_dir", cache)
        jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)
        jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    r = optimise_case(case)
    print(json.dumps({k: v for k, v in r.items() if k not in ("prob", "z")}))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--quick", action="store_true", help="case (a) only, fewer repeats")
    parser.add_argument("--warm", action="store_true", help="also run each case cold and warm (persistent cache)")
    parser.add_argument("--one", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.one:
        _one(args.one)
        return
    cases = ["shuttle_crossrange"] if args.quick else ["shuttle_crossrange", "shuttle_crossrange_heat"]
    print(f"jax {jax.__version__}, devices {jax.devices()}")
    results = [optimise_case(c) for c in cases]
    peer_total = (PEER_SOLVE_S + PEER_BUILD_S[0], PEER_SOLVE_S + PEER_BUILD_S[1])
    for r in results:
        total = r["setup_s"] + r["compile_s"] + r["solve_s"]
        print(f"\n== {r['case']}: status {r['status']} (1 = converged), {r['iterations']} SQP iterations")
        print(f"   final latitude {r['lat_deg']:.4f} deg (transcription {r['transcription_lat_deg']:.4f}), "
              f"t_f {r['t_final_s']:.2f} s, peak heat rate {r['peak_q_btu']:.3f} BTU/ft^2/s")
        print(f"   dense re-simulation end errors: h {r['h_err_m']:+.3f} m, v {r['v_err_mps']:+.2e} m/s, "
              f"gamma {r['gamma_err_deg']:+.2e} deg")
        print(f"   setup {r['setup_s']:.2f} s, compile (first iteration) {r['compile_s']:.2f} s, "
              f"solve {r['solve_s']:.2f} s ({1e3 * r['solve_s'] / max(r['iterations'] - 1, 1):.1f} ms/iteration), "
              f"re-simulation {r['resim_s']:.2f} s (apart)")
        print(f"   total (setup + compile + solve) {total:.2f} s; vs peer build+solve {peer_total[0]:.1f}-"
              f"{peer_total[1]:.1f} s: {total / peer_total[1]:.1f}-{total / peer_total[0]:.1f}x (target 5x); "
              f"solve only vs peer solve: {r['solve_s'] / PEER_SOLVE_S:.1f}x")
    costs = gradient_costs(results[0]["prob"], results[0]["z"], repeats=3 if args.quick else 10)
    print("\n== cost of derivatives relative to one forward flight (at the case (a) optimum)")
    for transcription, (fwd, vg, jac, structured) in costs.items():
        name = "jacfwd" if transcription == "fixed_step" else "jacrev"
        line = (f"   {transcription:10s}: forward {1e3 * fwd:.2f} ms; value_and_grad {1e3 * vg:.2f} ms "
                f"= {vg / fwd:.1f}x forward; {name} of every row {1e3 * jac:.2f} ms = {jac / fwd:.1f}x forward")
        if structured is not None:
            line += f"; SQP's structured Jacobian {1e3 * structured:.2f} ms = {structured / fwd:.1f}x forward"
        print(line)
    if args.warm:
        print("\n== fresh processes, persistent compilation cache cold then warm")
        for case in cases:
            for r in _warm_runs(case):
                total = r["setup_s"] + r["compile_s"] + r["solve_s"]
                print(f"   {case} {r['label']}: compile (first iteration) {r['compile_s']:.2f} s, solve "
                      f"{r['solve_s']:.2f} s, total {total:.2f} s ({total / peer_total[1]:.1f}-"
                      f"{total / peer_total[0]:.1f}x the peer); re-simulation {r['resim_s']:.2f} s")


if __name__ == "__main__":
    main()
