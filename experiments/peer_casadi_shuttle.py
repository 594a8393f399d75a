"""The CasADi/IPOPT peer of ``edla-jax optimise configs/shuttle_crossrange.toml``.

A standalone script (it imports nothing from edla_jax, so it runs in an environment that
has only ``casadi`` and ``numpy``): the Space Shuttle maximum-crossrange entry of Betts
(*Practical Methods for Optimal Control*, Example 6.1; ``../shared/problems/shuttle_reentry.md``),
with the data of ``configs/shuttle_crossrange.toml`` in SI:

* non-rotating spherical Earth, R = 6371203.92 m, mu = 3.986031954093051e14 m^3/s^2,
  g = mu / r^2 (the config's ``omega_rad_s = 0``, ``dynamics.model = "nonrotating"``);
* exponential atmosphere, rho = 1.225570827 exp(-h / 7254.24 m) kg/m^3;
* m = 92079.25 kg, S = 249.9091776 m^2, C_L = -0.20704 + 0.029244 a,
  C_D = 0.07854 - 0.61592e-2 a + 0.621408e-3 a^2 (a = angle of attack in degrees);
* initial state h = 79248 m, longitude 0, latitude 0, v = 7802.88 m/s, gamma = -1 deg,
  heading 90 deg (east); final h = 24384 m, v = 762 m/s, gamma = -5 deg, the rest free;
* alpha in [-90, 90] deg, bank sigma in [-1, 90] deg with edla-jax's sign (``v dpsi/dt``
  contains ``-L/m sin(sigma) / cos(gamma)``: Betts' beta = -sigma);
* maximise the final latitude, final time free; no heating limit (case (a)) unless
  ``--heating-limit`` is given (case (b): q <= 70 BTU/ft^2/s at every collocation point).

Transcription: Hermite-Simpson, separated form (states and controls at the N + 1 nodes
and the N interval midpoints are unknowns), N = 200 intervals of equal length in
normalised time t / t_f. Initial guess: constant alpha = 20 deg, sigma = 45 deg and
t_f = 2000 s, as edla-jax's config starts from; the states are the straight line from
the initial to the final conditions (latitude and longitude: from 0 to 30 deg, heading
from 90 to 0 deg), the usual guess of a direct collocation. Solved by IPOPT (MUMPS, the
wheel's bundled linear solver) with its default tolerance, exact Hessian from CasADi's
algorithmic differentiation.

    python experiments/peer_casadi_shuttle.py                 # prints the optimum and the times
    python experiments/peer_casadi_shuttle.py --json out.json # also writes them
    python experiments/peer_casadi_shuttle.py --check         # also re-flies the optimum by RK4
    python experiments/peer_casadi_shuttle.py --heating-limit 70  # case (b)
"""

from __future__ import annotations

import time

_START = time.perf_counter()

import argparse  # noqa: E402
import json  # noqa: E402
import math  # noqa: E402

import casadi as ca  # noqa: E402
import numpy as np  # noqa: E402

_IMPORTED = time.perf_counter()

# The problem's data (SI), as in configs/shuttle_crossrange.toml.
RADIUS_M = 6371203.92
MU_M3_S2 = 3.986031954093051e14
RHO0_KG_M3 = 1.225570827
SCALE_HEIGHT_M = 7254.24
MASS_KG = 92079.25
AREA_M2 = 249.9091776
CL = (-0.20704, 0.029244)
CD = (0.07854, -0.61592e-2, 0.621408e-3)
HEAT_ALPHA = (1.0672181, -0.19213774e-1, 0.21286289e-3, -0.10117249e-5)
SLUG_FT3_PER_KG_M3 = 0.002378 / 1.225570827  # Betts' heating formula is in English units
FT_PER_M = 1.0 / 0.3048
DEG = math.pi / 180.0

X0 = (79248.0, 0.0, 0.0, 7802.88, -1.0 * DEG, 90.0 * DEG)  # h, lon, lat, v, gamma, psi
XF = {0: 24384.0, 3: 762.0, 4: -5.0 * DEG}  # the fixed final components
ALPHA_BOUNDS_DEG = (-90.0, 90.0)
BANK_BOUNDS_DEG = (-1.0, 90.0)
GUESS = {"alpha_deg": 20.0, "bank_deg": 45.0, "tf_s": 2000.0}

# Unknowns are scaled to order one for IPOPT: state_i = scale_i * unknown_i.
X_SCALE = np.array([1e5, 1.0, 1.0, 1e4, 1.0, 1.0])
TF_SCALE_S = 1e3


def _dynamics(x, u):
    """d(state)/dt (SI per second) at states ``x`` (6 x n) and controls ``u`` (2 x n, rad)."""
    h, lat, v, gamma, psi = x[0, :], x[2, :], x[3, :], x[4, :], x[5, :]
    alpha_deg, sigma = u[0, :] / DEG, u[1, :]
    r = RADIUS_M + h
    g = MU_M3_S2 / r**2
    rho = RHO0_KG_M3 * ca.exp(-h / SCALE_HEIGHT_M)
    qbar_s_m = 0.5 * rho * v**2 * AREA_M2 / MASS_KG
    lift = qbar_s_m * (CL[0] + CL[1] * alpha_deg)  # L/m, m/s^2
    drag = qbar_s_m * (CD[0] + CD[1] * alpha_deg + CD[2] * alpha_deg**2)
    sg, cg, sp, cp = ca.sin(gamma), ca.cos(gamma), ca.sin(psi), ca.cos(psi)
    return ca.vertcat(
        v * sg,
        v * cg * sp / (r * ca.cos(lat)),
        v * cg * cp / r,
        -drag - g * sg,
        (lift * ca.cos(sigma) - (g - v**2 / r) * cg) / v,
        (-lift * ca.sin(sigma) / cg + v**2 / r * cg * sp * ca.tan(lat)) / v,
    )


def _heating_btu(x, u):
    """Betts' heating rate q = q_a(alpha) 17700 sqrt(rho) (1e-4 v)^3.07 (BTU/ft^2/s, English inside)."""
    a = u[0, :] / DEG
    rho_slug = RHO0_KG_M3 * SLUG_FT3_PER_KG_M3 * ca.exp(-x[0, :] / SCALE_HEIGHT_M)
    v_fps = x[3, :] * FT_PER_M
    q_a = HEAT_ALPHA[0] + HEAT_ALPHA[1] * a + HEAT_ALPHA[2] * a**2 + HEAT_ALPHA[3] * a**3
    return q_a * 17700.0 * ca.sqrt(rho_slug) * (1e-4 * v_fps) ** 3.07


def _rate(x, alpha_rad, sigma):
    """The same vector field as :func:`_dynamics`, for one state, in plain floats (the check)."""
    h, _, lat, v, gamma, psi = x
    alpha_deg = alpha_rad / DEG
    r = RADIUS_M + h
    g = MU_M3_S2 / r**2
    qbar_s_m = 0.5 * RHO0_KG_M3 * math.exp(-h / SCALE_HEIGHT_M) * v**2 * AREA_M2 / MASS_KG
    lift = qbar_s_m * (CL[0] + CL[1] * alpha_deg)
    drag = qbar_s_m * (CD[0] + CD[1] * alpha_deg + CD[2] * alpha_deg**2)
    sg, cg, sp, cp = math.sin(gamma), math.cos(gamma), math.sin(psi), math.cos(psi)
    return (v * sg, v * cg * sp / (r * math.cos(lat)), v * cg * cp / r, -drag - g * sg,
            (lift * math.cos(sigma) - (g - v**2 / r) * cg) / v,
            (-lift * math.sin(sigma) / cg + v**2 / r * cg * sp * math.tan(lat)) / v)


def resimulate(u: np.ndarray, tf_s: float, substeps: int = 8) -> list[float]:
    """The optimum's controls re-flown by RK4, independently of the collocation.

    The controls are Hermite-Simpson's own interpolant: on each interval the quadratic
    through the node, midpoint and next node values. ``substeps`` RK4 steps per interval.
    Returns the final state (SI, rad).
    """
    intervals = (u.shape[1] - 1) // 2
    dt = tf_s / intervals / substeps
    x = list(X0)

    def control(k: int, s: float) -> tuple[float, float]:
        a, b, c = u[:, 2 * k], u[:, 2 * k + 1], u[:, 2 * k + 2]
        w = (2 * (s - 0.5) * (s - 1.0), -4 * s * (s - 1.0), 2 * s * (s - 0.5))
        return tuple(float(w[0] * a[i] + w[1] * b[i] + w[2] * c[i]) for i in range(2))

    for k in range(intervals):
        for j in range(substeps):
            s0, s1 = j / substeps, (j + 1) / substeps
            k1 = _rate(x, *control(k, s0))
            k2 = _rate([xi + 0.5 * dt * ki for xi, ki in zip(x, k1)], *control(k, 0.5 * (s0 + s1)))
            k3 = _rate([xi + 0.5 * dt * ki for xi, ki in zip(x, k2)], *control(k, 0.5 * (s0 + s1)))
            k4 = _rate([xi + dt * ki for xi, ki in zip(x, k3)], *control(k, s1))
            x = [xi + dt / 6.0 * (a + 2 * b + 2 * c + d) for xi, a, b, c, d in zip(x, k1, k2, k3, k4)]
    return x


def build(intervals: int, heating_limit_btu: float | None):
    """The NLP (Hermite-Simpson, separated) and its IPOPT solver, bounds and initial guess."""
    n_pts = 2 * intervals + 1  # nodes at even indices, midpoints at odd ones
    xs = ca.SX.sym("x", 6, n_pts)
    us = ca.SX.sym("u", 2, n_pts)
    tf_s = ca.SX.sym("tf")
    x = ca.diag(ca.DM(X_SCALE)) @ xs
    tf = TF_SCALE_S * tf_s
    # d(x_scaled)/d(tau), tau = t / t_f in [0, 1]
    f = tf * (ca.diag(ca.DM(1.0 / X_SCALE)) @ _dynamics(x, us))
    dtau = 1.0 / intervals
    k, m, k1 = slice(0, n_pts - 2, 2), slice(1, n_pts - 1, 2), slice(2, n_pts, 2)
    simpson = xs[:, k1] - xs[:, k] - dtau / 6.0 * (f[:, k] + 4.0 * f[:, m] + f[:, k1])
    hermite = xs[:, m] - 0.5 * (xs[:, k] + xs[:, k1]) - dtau / 8.0 * (f[:, k] - f[:, k1])
    g = [ca.vec(simpson), ca.vec(hermite)]
    lbg = [np.zeros(6 * intervals * 2)]
    ubg = [np.zeros(6 * intervals * 2)]
    if heating_limit_btu is not None:
        g.append(ca.vec(_heating_btu(x, us)) / heating_limit_btu)
        lbg.append(np.full(n_pts, -np.inf))
        ubg.append(np.ones(n_pts))
    z = ca.vertcat(ca.vec(xs), ca.vec(us), tf_s)
    nlp = {"x": z, "f": -xs[2, n_pts - 1], "g": ca.vertcat(*g)}

    # Bounds: the fixed ends, controls, and a box that keeps the coordinates regular.
    lo_x = np.tile(np.array([0.0, -math.pi, -89 * DEG, 10.0, -89 * DEG, -math.pi])[:, None], (1, n_pts))
    hi_x = np.tile(np.array([1.2 * X0[0], math.pi, 89 * DEG, 1.1 * X0[3], 89 * DEG, math.pi])[:, None], (1, n_pts))
    lo_x[:, 0] = hi_x[:, 0] = X0
    for i, value in XF.items():
        lo_x[i, -1] = hi_x[i, -1] = value
    lo_u = np.tile(np.array([ALPHA_BOUNDS_DEG[0], BANK_BOUNDS_DEG[0]])[:, None] * DEG, (1, n_pts))
    hi_u = np.tile(np.array([ALPHA_BOUNDS_DEG[1], BANK_BOUNDS_DEG[1]])[:, None] * DEG, (1, n_pts))
    lbz = np.concatenate([(lo_x / X_SCALE[:, None]).ravel(order="F"), lo_u.ravel(order="F"), [100.0 / TF_SCALE_S]])
    ubz = np.concatenate([(hi_x / X_SCALE[:, None]).ravel(order="F"), hi_u.ravel(order="F"), [4000.0 / TF_SCALE_S]])

    # Initial guess: constant controls and t_f; states on the straight line between the ends.
    s = np.linspace(0.0, 1.0, n_pts)
    x_end = np.array([XF[0], 30 * DEG, 30 * DEG, XF[3], XF[4], 0.0])
    x_guess = np.array(X0)[:, None] * (1.0 - s) + x_end[:, None] * s
    u_guess = np.tile(np.array([GUESS["alpha_deg"], GUESS["bank_deg"]])[:, None] * DEG, (1, n_pts))
    z0 = np.concatenate([(x_guess / X_SCALE[:, None]).ravel(order="F"), u_guess.ravel(order="F"),
                         [GUESS["tf_s"] / TF_SCALE_S]])

    solver = ca.nlpsol("shuttle", "ipopt", nlp, {
        "ipopt.print_level": 0, "print_time": False, "ipopt.sb": "yes",
        "ipopt.max_iter": 3000,
    })
    bounds = {"lbx": lbz, "ubx": ubz, "lbg": np.concatenate(lbg), "ubg": np.concatenate(ubg)}
    return solver, bounds, z0, n_pts


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--intervals", type=int, default=200, help="Hermite-Simpson intervals N (default 200)")
    parser.add_argument("--heating-limit", type=float, default=None, metavar="BTU_FT2_S",
                        help="heating-rate limit, case (b) uses 70 (default: none, case (a))")
    parser.add_argument("--check", action="store_true",
                        help="also re-fly the optimum's controls by RK4 and print the final errors (not timed)")
    parser.add_argument("--json", default=None, metavar="PATH", help="also write the results as JSON")
    args = parser.parse_args()

    built = time.perf_counter()
    solver, bounds, z0, n_pts = build(args.intervals, args.heating_limit)
    solve_start = time.perf_counter()
    sol = solver(x0=z0, **bounds)
    done = time.perf_counter()
    stats = solver.stats()

    z = np.asarray(sol["x"]).ravel()
    x = z[: 6 * n_pts].reshape((6, n_pts), order="F") * X_SCALE[:, None]
    u = z[6 * n_pts: 8 * n_pts].reshape((2, n_pts), order="F")
    tf_s = float(z[-1] * TF_SCALE_S)
    result = {
        "problem": "shuttle maximum crossrange (Betts 6.1), case " + ("(a)" if args.heating_limit is None else "(b)"),
        "transcription": f"Hermite-Simpson (separated), N = {args.intervals}",
        "final_latitude_deg": float(x[2, -1] / DEG),
        "final_longitude_deg": float(x[1, -1] / DEG),
        "final_time_s": tf_s,
        "final_altitude_m": float(x[0, -1]),
        "final_speed_mps": float(x[3, -1]),
        "final_flight_path_deg": float(x[4, -1] / DEG),
        "alpha_deg_median": float(np.median(u[0] / DEG)),
        "bank_deg_first_last": [float(u[1, 0] / DEG), float(u[1, -1] / DEG)],
        "ipopt_iterations": int(stats["iter_count"]),
        "ipopt_status": str(stats["return_status"]),
        "success": bool(stats["success"]),
        "import_s": _IMPORTED - _START,
        "build_s": solve_start - built,
        "solve_s": done - solve_start,
        "script_s": done - _START,
        "casadi_version": ca.__version__,
    }
    print(f"{result['problem']}; {result['transcription']}; IPOPT (casadi {ca.__version__})")
    print(f"  status {result['ipopt_status']} after {result['ipopt_iterations']} iterations")
    reference = " (Betts' case (a): 34.1412 deg, 2008.59 s)" if args.heating_limit is None else ""
    print(f"  final latitude {result['final_latitude_deg']:.5f} deg, t_f {tf_s:.2f} s{reference}")
    print(f"  import {result['import_s']:.2f} s, build {result['build_s']:.2f} s, "
          f"solve {result['solve_s']:.2f} s, script {result['script_s']:.2f} s")
    if args.check:
        xf = resimulate(u, tf_s)
        result["check_final_errors"] = {"altitude_m": xf[0] - XF[0], "speed_mps": xf[3] - XF[3],
                                        "flight_path_deg": (xf[4] - XF[4]) / DEG,
                                        "latitude_deg": (xf[2] - x[2, -1]) / DEG}
        print("  RK4 re-flight (8 steps per interval) minus the collocation's end: "
              + ", ".join(f"{k} {v:+.3g}" for k, v in result["check_final_errors"].items()))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(result, fh, indent=2)
    if not result["success"]:
        raise SystemExit(1)


if __name__ == "__main__":
    main()
