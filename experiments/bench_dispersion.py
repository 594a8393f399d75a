"""Benchmark: samples per second of the dispersion against NumPy and SciPy baselines.

One run, the same dispersed Apollo 10 entries (configs/apollo10_dispersion.toml: rotating
Earth, USSA 1976 with the altitude-correlated density perturbation, bank schedule,
Sutton–Graves heating) for all, each integrated to the same terminal event:

1. ``edla-jax dispersion`` on ``--samples`` samples (default 10^5): the command itself,
   run as a subprocess (``python -m edla_jax dispersion ... --no-plots``) twice with a
   fresh persistent compilation cache: cold (JAX's start and compilation included) and
   warm (compilation cached, as every later run of the same config), with one forced host
   device per CPU core (``--host-devices``); and the in-process samples/s after the first
   batch from its summary.
2. A NumPy-vectorised RK4 of the same equations (written here, independently, in NumPy:
   USSA 1976 layers, the perturbation spline, the bank schedule, the rotating-planet
   equations), with the same step and event location, on ``--numpy-samples``: in the
   spherical state of §1.3.4 and in the planet-fixed Cartesian state that edla_jax
   integrates; the ratios are against the faster of the two.
3. A SciPy ``solve_ivp`` (RK45, rtol 1e-8) loop over ``--scipy-samples`` samples, with
   the same right-hand side (one sample at a time) and terminal events.

Accuracy, for all three: the landing point (position at the terminal event) of the first
``--reference-samples`` samples against the tight-tolerance diffrax reference
(``simulate`` with rtol = atol = 1e-11). Prints the device kind, every rate and the
ratios. Runs unchanged on a GPU (the JAX parts use whatever device JAX sees).

    python experiments/bench_dispersion.py [--samples 100000] [--quick] [--host-devices N]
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

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import equinox as eqx
import jax
import jax.numpy as jnp

import edla_jax as ej
from edla_jax.models import atmosphere as atm
from edla_jax.config import build_problem
from edla_jax.config import parse_dispersion
from edla_jax.dispersion import nominal_problem
from edla_jax.simulation import SolverSettings, simulate

# ----------------------------------------------------------------- NumPy model


class NumpyApollo:
    """The Apollo 10 dispersion's right-hand side, vectorised over samples in NumPy."""

    def __init__(self, problems, termination):
        leaf = lambda a: np.asarray(a, dtype=float)
        self.R = float(problems.planet.radius_m[0])
        self.mu = float(problems.planet.mu_m3_s2[0])
        self.w = float(problems.planet.omega_rad_s[0])
        self.S = leaf(problems.vehicle.reference_area_m2)
        self.cl = leaf(problems.vehicle.aero.base.lift_coefficient) * leaf(problems.vehicle.aero.lift_scale)
        self.cd = leaf(problems.vehicle.aero.base.drag_coefficient) * leaf(problems.vehicle.aero.drag_scale)
        self.k = leaf(problems.vehicle.heating.base.k) * leaf(problems.vehicle.heating.scale)
        self.rn = leaf(problems.vehicle.heating.base.nose_radius_m)
        a = problems.atmosphere
        self.scale = leaf(a.scale) * leaf(a.base.density_scale)
        self.nodes = leaf(a.log_density_nodes)
        self.h0n, self.dhn = float(a.start_m[0]), float(a.spacing_m[0])
        b = problems.controls.bank
        self.bank_nodes = np.clip(leaf(b.values_rad), leaf(b.lower_rad)[:, None], leaf(b.upper_rad)[:, None])
        self.t0, self.t1 = float(b.start[0]), float(b.end[0])
        self.h_end, self.v_end = float(termination.altitude_m), float(termination.speed_mps)
        self.h_skip = float(termination.skip_altitude_m)

    def take(self, idx):
        out = object.__new__(type(self))
        out.__dict__ = {k: (v[idx] if isinstance(v, np.ndarray) and v.shape[:1] == self.S.shape else v) for k, v in self.__dict__.items()}
        return out

    def density(self, h):
        """USSA 1976 (geopotential layers, exponential above 86 km) times the perturbation."""
        r0 = atm.USSA_EARTH_RADIUS_M
        top = atm.USSA_TOP_ALTITUDE_M
        hl = np.minimum(h, top)
        H = r0 * hl / (r0 + hl)
        i = np.clip(np.searchsorted(atm._H_BASE_M[1:7], H, side="right"), 0, 6)
        Tb, L, pb, dH = atm._T_BASE_K[i], atm._LAPSE_K_M[i], atm._P_BASE_PA[i], H - atm._H_BASE_M[i]
        R, g0 = atm.USSA_GAS_CONSTANT_J_KGK, atm.USSA_G0_MPS2
        T = Tb + L * dH
        iso = L == 0.0
        with np.errstate(divide="ignore", invalid="ignore"):
            p = np.where(iso, pb * np.exp(-g0 * dH / (R * Tb)), pb * (Tb / np.where(iso, Tb, T)) ** (g0 / (R * np.where(iso, 1.0, L))))
        rho = p / (R * T) * np.exp(-np.maximum(h - top, 0.0) / atm.USSA_TOP_SCALE_HEIGHT_M)
        # Catmull-Rom spline of the log-density perturbation.
        n = self.nodes.shape[-1]
        s = np.clip((h - self.h0n) / self.dhn, 0.0, n - 1.0)
        j = np.clip(np.floor(s), 0, n - 2).astype(int)
        u = s - j
        nodes = self.nodes if self.nodes.ndim == 2 else self.nodes[None, :]
        rows = np.arange(nodes.shape[0]) if nodes.shape[0] > 1 else np.zeros(np.shape(h), dtype=int)
        p0, p1 = nodes[rows, np.maximum(j - 1, 0)], nodes[rows, j]
        p2, p3 = nodes[rows, j + 1], nodes[rows, np.minimum(j + 2, n - 1)]
        m1, m2 = 0.5 * (p2 - p0), 0.5 * (p3 - p1)
        delta = (2 * u**3 - 3 * u**2 + 1) * p1 + (u**3 - 2 * u**2 + u) * m1 + (-2 * u**3 + 3 * u**2) * p2 + (u**3 - u**2) * m2
        return self.scale * rho * np.exp(delta)

    def bank(self, t):
        nodes = self.bank_nodes if self.bank_nodes.ndim == 2 else self.bank_nodes[None, :]
        n = nodes.shape[1]
        x = np.clip((t - self.t0) / (self.t1 - self.t0), 0.0, 1.0) * (n - 1)
        i = np.clip(np.floor(x), 0, n - 2).astype(int)
        rows = np.arange(nodes.shape[0]) if nodes.shape[0] > 1 else np.zeros(np.shape(x), dtype=int)
        return nodes[rows, i] + (x - i) * (nodes[rows, i + 1] - nodes[rows, i])

    def rhs(self, t, y):
        """d[h, lon, lat, v, gamma, psi, m, Q]/dt, y of shape (8, N): §1.3.4 with m dv/dt = f."""
        h, lat, v, gam, psi, m = y[0], y[2], y[3], y[4], y[5], y[6]
        rho = self.density(h)
        q = 0.5 * rho * v * v
        lift, drag = q * self.S * self.cl / m, q * self.S * self.cd / m
        sigma = self.bank(t)
        r = self.R + h
        g = self.mu / r**2
        sg, cg, sp, cp, sl, cl = np.sin(gam), np.cos(gam), np.sin(psi), np.cos(psi), np.sin(lat), np.cos(lat)
        w = self.w
        vdot = -drag - g * sg + w**2 * r * cl * (cl * sg - cg * cp * sl)
        gdot = (lift * np.cos(sigma) - (g - v**2 / r) * cg + 2 * w * v * cl * sp + w**2 * r * cl * (cg * cl + cp * sg * sl)) / v
        pdot = (-lift * np.sin(sigma) / cg + v**2 / r * cg * sp * sl / cl + w**2 * r * cl * sl * sp / cg
                + 2 * w * v * (sl - cl * cp * sg / cg)) / v
        heat = self.k * np.sqrt(rho / self.rn) * v**3
        return np.stack([v * sg, v * cg * sp / (r * cl), v * cg * cp / r, vdot, gdot, pdot, np.zeros_like(v), heat])

    def events(self, y):
        return np.stack([y[0] - self.h_end, y[3] - self.v_end, self.h_skip - y[0]])


class NumpyApolloCartesian(NumpyApollo):
    """The same model in the planet-fixed Cartesian state ``[x, y, z, w_x, w_y, w_z, m, Q, lon]``
    (the equations edla_jax.fixed_step integrates by default: no sines of the state),
    written here again in NumPy."""

    def to_cartesian(self, y):
        h, lon, lat, v, gam, psi, m, q = y
        r = self.R + h
        cl, sl, co, so = np.cos(lat), np.sin(lat), np.cos(lon), np.sin(lon)
        vu, ve, vn = v * np.sin(gam), v * np.cos(gam) * np.sin(psi), v * np.cos(gam) * np.cos(psi)
        up, east, north = (cl * co, cl * so, sl), (-so, co, 0 * co), (-sl * co, -sl * so, cl)
        pos = [r * up[i] for i in range(3)]
        vel = [vu * up[i] + ve * east[i] + vn * north[i] for i in range(3)]
        return np.stack(pos + vel + [m, q, lon])

    def to_spherical(self, y):
        """h, lon, lat, v (the rows the landing error reads), lon on the integrated branch."""
        x, yy, z = y[0], y[1], y[2]
        rxy = np.hypot(x, yy)
        lon = np.arctan2(yy, x)
        lon = lon + 2 * np.pi * np.round((y[8] - lon) / (2 * np.pi))
        return np.stack([np.hypot(rxy, z) - self.R, lon, np.arctan2(z, rxy), np.sqrt(y[3] ** 2 + y[4] ** 2 + y[5] ** 2)])

    def rhs(self, t, y):
        x, yy, z, wx, wy, wz, m = y[0], y[1], y[2], y[3], y[4], y[5], y[6]
        rn = np.sqrt(x * x + yy * yy + z * z)
        v = np.sqrt(wx * wx + wy * wy + wz * wz)
        rho = self.density(rn - self.R)
        q = 0.5 * rho * v * v
        lift, drag = q * self.S * self.cl / m, q * self.S * self.cd / m
        sigma = self.bank(t)
        inv = 1.0 / (rn * v)
        cx, cy, cz = (yy * wz - z * wy) * inv, (z * wx - x * wz) * inv, (x * wy - yy * wx) * inv
        sg = (x * wx + yy * wy + z * wz) * inv
        cg = np.sqrt(cx * cx + cy * cy + cz * cz)
        fv, fs = lift * np.cos(sigma) / cg, lift * np.sin(sigma) / cg
        kr = fv / rn - self.mu / rn**3
        kw = (-drag - fv * sg) / v
        w = self.w
        ax = kr * x + kw * wx + fs * cx + 2 * w * wy + w * w * x
        ay = kr * yy + kw * wy + fs * cy - 2 * w * wx + w * w * yy
        az = kr * z + kw * wz + fs * cz
        heat = self.k * np.sqrt(rho / self.rn) * v**3
        return np.stack([wx, wy, wz, ax, ay, az, np.zeros_like(v), heat, (x * wy - yy * wx) / (x * x + yy * yy)])

    def events(self, y):
        h = np.sqrt(y[0] ** 2 + y[1] ** 2 + y[2] ** 2) - self.R
        v = np.sqrt(y[3] ** 2 + y[4] ** 2 + y[5] ** 2)
        return np.stack([h - self.h_end, v - self.v_end, self.h_skip - h])


def numpy_rk4(model: NumpyApollo, y0: np.ndarray, dt_s: float, max_time_s: float):
    """Vectorised RK4 with the events of edla_jax.fixed_step: returns final (8, N) and codes."""
    n_steps = max(math.ceil(max_time_s / dt_s - 1e-9), 1)
    dt = max_time_s / n_steps
    y = y0.copy()
    n = y.shape[1]
    final = np.full_like(y, np.nan)
    code = np.full(n, -1)
    active = np.arange(n)
    f = model.rhs(0.0, y)
    for k in range(n_steps):
        if active.size == 0:
            break
        m = model.take(active)
        t = k * dt
        ya, fa = y[:, active], f[:, active]
        k2 = m.rhs(t + dt / 2, ya + dt / 2 * fa)
        k3 = m.rhs(t + dt / 2, ya + dt / 2 * k2)
        k4 = m.rhs(t + dt, ya + dt * k3)
        yn = ya + dt / 6 * (fa + 2 * k2 + 2 * k3 + k4)
        fn = m.rhs(t + dt, yn)
        g_old, g_new = m.events(ya), m.events(yn)
        crossed = (g_new <= 0) & (g_old > 0)
        done = crossed.any(axis=0) | ~np.isfinite(yn).all(axis=0)
        if done.any():
            with np.errstate(divide="ignore", invalid="ignore"):
                frac = np.where(crossed, g_old / (g_old - g_new), np.inf)
            which = np.argmin(frac, axis=0)[done]
            idx = active[done]
            y_a, f_a, y_b, f_b = ya[:, done], fa[:, done], yn[:, done], fn[:, done]
            cols = np.arange(idx.size)
            s = np.clip(frac[which, np.flatnonzero(done)], 0, 1)

            def herm(s, y_a=y_a, f_a=f_a, y_b=y_b, f_b=f_b):
                return ((2 * s**3 - 3 * s**2 + 1) * y_a + (s**3 - 2 * s**2 + s) * dt * f_a
                        + (-2 * s**3 + 3 * s**2) * y_b + (s**3 - s**2) * dt * f_b)

            sub = m.take(np.flatnonzero(done))
            for _ in range(4):  # Newton on the Hermite interpolant (finite-difference slope)
                e = 1e-7
                g = sub.events(herm(s))[which, cols]
                gp = (sub.events(herm(s + e))[which, cols] - g) / e
                with np.errstate(divide="ignore", invalid="ignore"):
                    s = np.clip(np.where(gp != 0, s - g / gp, s), 0, 1)
            final[:, idx] = herm(s)
            code[idx] = np.where(np.isfinite(yn[:, done]).all(axis=0), np.array([0, 1, 3])[which], 4)
            keep = ~done
            active, yn, fn = active[keep], yn[:, keep], fn[:, keep]
        y[:, active], f[:, active] = yn, fn
    final[:, active] = y[:, active]
    code[active] = 2
    return final, code


def scipy_loop(model: NumpyApollo, y0: np.ndarray, max_time_s: float, rtol: float = 1e-8):
    from scipy.integrate import solve_ivp

    finals = []
    for i in range(y0.shape[1]):
        m = model.take(np.array([i]))

        def f(t, y, m=m):
            return m.rhs(t, y[:, None])[:, 0]

        evs = []
        for j in range(3):
            def ev(t, y, m=m, j=j):
                return m.events(y[:, None])[j, 0]

            ev.terminal, ev.direction = True, -1
            evs.append(ev)
        sol = solve_ivp(f, (0.0, max_time_s), y0[:, i], method="RK45", rtol=rtol, atol=1e-6, events=evs)
        finals.append(sol.y[:, -1])
    return np.stack(finals, axis=1)


# ----------------------------------------------------------------- main


def position_error_m(a, b, radius):
    """Distance between final points (h, lon, lat rows first), m (small-angle on the sphere)."""
    return np.hypot(radius * (a[1] - b[1]) * np.cos(b[2]), radius * (a[2] - b[2]))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--config", default=str(ROOT / "configs" / "apollo10_dispersion.toml"))
    parser.add_argument("--samples", type=int, default=100_000)
    parser.add_argument("--batch-size", type=int, default=None)
    parser.add_argument("--numpy-samples", type=int, default=10_000)
    parser.add_argument("--scipy-samples", type=int, default=20)
    parser.add_argument("--reference-samples", type=int, default=20)
    parser.add_argument("--host-devices", type=int, default=None,
                        help="CPU only: run the command on this many forced host devices (XLA_FLAGS="
                             "--xla_force_host_platform_device_count), default one per core; 1 = JAX's default")
    parser.add_argument("--accuracy-steps", type=float, nargs="*", default=[1.0, 2.0, 4.0],
                        help="RK4 steps (s) at which to measure the nominal's error against the reference")
    parser.add_argument("--quick", action="store_true", help="10^4 samples in batches of 2 000, 2 000 NumPy, 5 SciPy, 5 reference")
    args = parser.parse_args()
    if args.quick:
        args.samples, args.numpy_samples, args.scipy_samples, args.reference_samples = 10_000, 2_000, 5, 5
        args.batch_size = args.batch_size or 2_000  # several batches: a rate after the first

    cfg = ej.load_config(args.config)
    spec, model = parse_dispersion(cfg)
    problem = nominal_problem(build_problem(cfg), model)
    print(f"device: {jax.devices()[0].device_kind} ({jax.devices()[0].platform}), {os.cpu_count()} CPU cores")
    print(f"config: {args.config}; integrator {spec.integrator}, rk4_dt_s {spec.rk4_dt_s}")

    # 1. The command, as a user runs it: twice, with a fresh persistent compilation cache,
    # so the first run is cold (JAX start + compilation + run) and the second warm.
    def command(tmp: str, out: str):
        env = dict(os.environ, PYTHONPATH=str(ROOT), EDLA_JAX_CACHE_DIR=str(Path(tmp) / "xla-cache"))
        # XLA runs one CPU device's program on one core: a device per core lets the
        # sharded batch use them all (the documented way to run on a multi-core CPU).
        host_devices = args.host_devices or (os.cpu_count() or 1)
        if jax.devices()[0].platform == "cpu" and host_devices > 1:
            env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={host_devices}").strip()
        cmd = [sys.executable, "-m", "edla_jax", "dispersion", args.config, "--samples", str(args.samples),
               "--no-plots", "--out", str(Path(tmp) / out)]
        if args.batch_size:
            cmd += ["--batch-size", str(args.batch_size)]
        start = time.perf_counter()
        proc = subprocess.run(cmd, env=env, capture_output=True, text=True, check=False)
        wall = time.perf_counter() - start
        if proc.returncode != 0:
            raise SystemExit(proc.stderr)
        summary = json.loads((Path(tmp) / out / "summary.json").read_text())
        with np.load(Path(tmp) / out / "samples.npz") as s:
            final = np.stack([s[k] for k in ("final_h_m", "final_lon_rad", "final_lat_rad", "final_v_mps")])
        return wall, summary, final

    with tempfile.TemporaryDirectory() as tmp:
        cold_wall, summary, cmd_final = command(tmp, "cold")
        warm_wall, warm_summary, warm_final = command(tmp, "warm")
    assert np.array_equal(cmd_final, warm_final, equal_nan=True), "a warm run must reproduce the cold one"
    rate_cmd = args.samples / warm_wall
    print(f"\nedla-jax dispersion, {args.samples} samples on {summary['devices']} device(s):")
    for what, wall, s in (("cold (compiles)", cold_wall, summary), ("warm (cached compilation)", warm_wall, warm_summary)):
        print(f"  {what}: {wall:.1f} s wall for the whole command = {args.samples / wall:.0f} samples/s; in-process "
              f"{s['samples_per_second']:.0f}/s, {s['samples_per_second_after_first_batch'] or float('nan'):.0f}/s after the "
              f"first batch (first batch {s['first_batch_s']:.1f} s); failures {s['failed']}")

    # The dispersed problems of the first samples, as pytrees with a batch axis.
    n_np = max(args.numpy_samples, args.scipy_samples, args.reference_samples)
    inputs = model.sample_batch(jnp.arange(n_np))
    problems = jax.vmap(lambda x: model.apply(problem, x))(inputs)
    np_model = NumpyApollo(problems, problem.termination)
    y0 = np.concatenate([np.asarray(problems.initial_state).T, np.zeros((1, n_np))])

    # Reference: plain simulate at rtol = atol = 1e-11 on the first samples.
    tight = eqx.filter_jit(simulate)
    settings = SolverSettings(dynamics=problem.settings.dynamics, rtol=1e-11, atol=1e-11, save_dt_s=problem.settings.save_dt_s)
    ref = []
    for i in range(args.reference_samples):
        p = jax.tree_util.tree_map(lambda a, i=i: a[i], problems)
        ref.append(np.asarray(tight(eqx.tree_at(lambda q: q.settings, p, settings)).final_state[:7]))
    ref = np.stack(ref, axis=1)
    radius = float(problem.planet.radius_m)
    k = args.reference_samples
    err_cmd = position_error_m(cmd_final[:, :k], ref, radius)
    print(f"  landing point vs rtol 1e-11 reference ({k} samples): max {err_cmd.max():.2f} m, mean {err_cmd.mean():.2f} m")

    # The fixed-step integrator's own accuracy on the nominal against the same reference.
    from edla_jax.simulation.fixed_step import simulate_fixed_step

    nominal = build_problem(cfg)
    nom_ref = tight(eqx.tree_at(lambda q: q.settings, nominal, settings))
    for dt_s in args.accuracy_steps:
        r = eqx.filter_jit(lambda q, dt_s=dt_s: simulate_fixed_step(q, dt_s))(nominal)
        d = position_error_m(np.asarray(r.final_state), np.asarray(nom_ref.final_state), radius)
        rel = {name: float(getattr(r, name) / getattr(nom_ref, name) - 1.0)
               for name in ("peak_heat_rate_W_m2", "peak_load_factor_g", "peak_dynamic_pressure_Pa", "heat_load_J_m2")}
        print(f"  nominal, RK4 dt {dt_s:g} s: landing point {d:.3f} m from the reference; relative errors "
              + ", ".join(f"{k} {v:+.1e}" for k, v in rel.items()))

    # 2. NumPy-vectorised RK4, in both state forms (the spherical equations of §1.3.4 and
    # the Cartesian ones edla_jax integrates); the faster one is the baseline.
    numpy_rates = {}
    for form, cls in (("spherical", NumpyApollo), ("cartesian", NumpyApolloCartesian)):
        m = cls(problems, problem.termination).take(np.arange(args.numpy_samples))
        y_start = y0[:, : args.numpy_samples]
        if form == "cartesian":
            y_start = m.to_cartesian(y_start)
        start = time.perf_counter()
        final_np, code_np = numpy_rk4(m, y_start, spec.rk4_dt_s, problem.termination.max_time_s)
        t_np = time.perf_counter() - start
        if form == "cartesian":
            final_np = m.to_spherical(final_np)
        numpy_rates[form] = args.numpy_samples / t_np
        err_np = position_error_m(final_np[:, :k], ref, radius)
        same = position_error_m(final_np[:, : args.numpy_samples], cmd_final[:, : args.numpy_samples], radius)
        print(f"NumPy RK4 {form} state (dt {spec.rk4_dt_s} s), {args.numpy_samples} samples: {t_np:.1f} s = "
              f"{numpy_rates[form]:.0f} samples/s; vs reference max {err_np.max():.2f} m; vs edla-jax max "
              f"{np.nanmax(same):.2e} m; statuses {np.bincount(code_np, minlength=6).tolist()}")
    rate_np = max(numpy_rates.values())

    # 3. SciPy solve_ivp loop.
    start = time.perf_counter()
    final_sp = scipy_loop(np_model.take(np.arange(args.scipy_samples)), y0[:, : args.scipy_samples], problem.termination.max_time_s)
    t_sp = time.perf_counter() - start
    rate_sp = args.scipy_samples / t_sp
    kk = min(k, args.scipy_samples)
    err_sp = position_error_m(final_sp[:, :kk], ref[:, :kk], radius)
    print(f"SciPy solve_ivp RK45 rtol 1e-8 loop, {args.scipy_samples} samples: {t_sp:.1f} s = {rate_sp:.1f} samples/s; "
          f"vs reference max {err_sp.max():.2f} m")

    rate_cold = args.samples / cold_wall
    # The command's own rate (summary.json: the sampling loop, first batch included; not
    # the interpreter's start, JAX's import and the config) is the like-for-like one for
    # the in-process NumPy and SciPy rates; the whole command's wall time is what a user
    # waits for.
    rate_inproc = warm_summary["samples_per_second"]
    rate_steady = warm_summary["samples_per_second_after_first_batch"] or math.nan
    print(f"\nratios vs NumPy RK4 ({rate_np:.0f}/s): whole command warm {rate_cmd / rate_np:.1f}x, cold "
          f"{rate_cold / rate_np:.1f}x; the command's own rate (warm) {rate_inproc / rate_np:.1f}x, after the first "
          f"batch {rate_steady / rate_np:.1f}x")
    print(f"ratios vs the SciPy loop ({rate_sp:.1f}/s): whole command warm {rate_cmd / rate_sp:.0f}x, cold "
          f"{rate_cold / rate_sp:.0f}x; the command's own rate {rate_inproc / rate_sp:.0f}x")
    print(f"target 10^5 samples in <= 30 s (>= 3300/s): warm {'met' if rate_cmd >= 3300 else 'NOT met'} "
          f"({warm_wall:.1f} s), cold {'met' if rate_cold >= 3300 else 'NOT met'} ({cold_wall:.1f} s) for {args.samples}; "
          f">= 3x NumPy: whole command {'met' if rate_cmd >= 3 * rate_np else 'NOT met'}, the command's own rate "
          f"{'met' if rate_inproc >= 3 * rate_np else 'NOT met'}; >= 200x SciPy: "
          f"{'met' if rate_cmd >= 200 * rate_sp else 'NOT met'}; landing within 100 m: {'met' if err_cmd.max() <= 100 else 'NOT met'}")

if __name__ == "__main__":
    main()
