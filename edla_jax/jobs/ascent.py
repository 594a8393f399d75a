"""``edla-jax staging`` and ``edla-jax ascent`` (chapter 3).

:func:`run_staging` returns the ``summary.json`` dict of ``edla-jax staging``;
:func:`run_ascent` returns the ``trajectory.npz`` arrays and the ``summary.json`` dict of
``edla-jax ascent``. Both take a loaded chapter-3 config and write nothing.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import equinox as eqx
import jax
import numpy as np

from .. import theory as st
from ..config import (
    AscentFileConfig,
    build_ascent_problem,
    build_ascent_target,
    build_staging_constraints,
    require_staging,
    stage_isp_s,
    stage_structural_ratios,
)
from ..io import FLIGHT_STATE_COLUMNS, final_fields, first_nonfinite, peak_entry, table_of
from ..dynamics import MASS, relative_to_inertial
from ..models.constants import G0_STANDARD_MPS2
from ..optimise import gradient_staging, optimise_ascent
from ..simulation import AscentStatus, ascent_forces, delta_v_budget, inertial_speed_mps, simulate_ascent
from ..simulation.ascent import DRAG, GRAVITY, ROTATION, STEERING, THRUST
from ..simulation.executable_cache import call_cached

__all__ = ["ASCENT_TABLE_COLUMNS", "AscentResult", "StagingResult", "ascent_table", "run_ascent", "run_staging"]


# ------------------------------------------------------------------------- staging

@dataclass(frozen=True)
class StagingResult:
    """What ``edla-jax staging`` writes: the ``summary.json`` dict (and the data of its plots)."""

    summary: dict


# A design meets the Δv and its limits when each scaled excess (relative to the Δv, to the
# bound) is below this: far above the augmented Lagrangian's converged residuals (about
# 1e-9) and far below any excess that matters to a design.
FEASIBILITY_TOLERANCE = 1e-6
_PREFERENCE = ("lagrange", "closed_form", "gradient")  # exact forms first among equals


def _staging_entry(sol, payload_kg: float | None, betas: list[float], dv: float, constraints, names) -> dict[str, Any]:
    mu = np.asarray(sol.mass_ratios, float)
    w = np.asarray(sol.stage_to_payload, float)
    entry: dict[str, Any] = {
        "mass_ratios": mu.tolist(),
        "stage_to_payload": w.tolist(),
        "stack_to_payload": np.asarray(sol.stack_to_payload, float).tolist(),
        "total_to_payload": float(sol.total_to_payload),
        "lagrange_multiplier_s_m": float(sol.lagrange_multiplier_s_m),
        "delta_v_mps": float(sol.delta_v_mps),
        "stage_ratios": (np.asarray(sol.stack_to_payload)[:-1] / np.asarray(sol.stack_to_payload)[1:]).tolist(),
    }
    if payload_kg is not None:
        gross = w * payload_kg
        beta = np.asarray(betas)
        entry["stage_masses_kg"] = gross.tolist()
        entry["stage_propellant_kg"] = ((1.0 - beta) * gross).tolist()
        entry["stage_structure_kg"] = (beta * gross).tolist()
        entry["liftoff_mass_kg"] = float(sol.total_to_payload) * payload_kg
    reasons = []
    if not bool(sol.feasible):
        bad = [i for i in range(mu.size) if not mu[i] >= 1.0]
        if bad:
            reasons += [f"{names[i]} has negative mass (mu = {mu[i]:.4g} < 1)" for i in bad]
        else:
            reasons.append("the delta-v is beyond these stages (max_delta_v_mps)")
    if abs(float(sol.delta_v_mps) - dv) > FEASIBILITY_TOLERANCE * dv:
        reasons.append(f"delta-v {float(sol.delta_v_mps):.1f} m/s instead of {dv:.1f}")
    if constraints is not None:
        report = _limits_report(sol, constraints, betas, names)
        entry["limits"] = report
        reasons += [f"{r['stage']} {r['limit']} {r['bound']:.4g} not met ({r['value']:.4g})" for r in report if not r["met"]]
        tw = st.thrust_to_weight_at_ignition(sol.mass_ratios, betas, constraints.thrust_N, constraints.payload_kg)
        entry["thrust_to_weight_at_ignition"] = np.asarray(tw, float).tolist()
    entry["feasible"] = not reasons
    if reasons:
        entry["label"] = "infeasible: " + "; ".join(reasons)
    return entry


def _limits_report(sol, constraints, betas, names) -> list[dict[str, Any]]:
    """Each given limit: its bound, the design's value, whether it is met and binding."""
    n = len(betas)
    rows = np.asarray(constraints.rows(sol.mass_ratios, betas), float)
    present = np.asarray(constraints.present())
    tw = np.asarray(st.thrust_to_weight_at_ignition(sol.mass_ratios, betas, constraints.thrust_N, constraints.payload_kg))
    mass = np.asarray(sol.stage_to_payload) * float(constraints.payload_kg)
    kinds = [
        ("min_thrust_to_weight", constraints.min_thrust_to_weight, tw),
        ("max_thrust_to_weight", constraints.max_thrust_to_weight, tw),
        ("min_gross_mass_kg", constraints.min_stage_mass_kg, mass),
        ("max_gross_mass_kg", constraints.max_stage_mass_kg, mass),
    ]
    out = []
    for k, (limit, bounds, values) in enumerate(kinds):
        for i in range(n):
            j = k * n + i
            if present[j]:
                out.append({"stage": names[i], "limit": limit, "bound": float(bounds[i]), "value": float(values[i]),
                            "met": bool(rows[j] <= FEASIBILITY_TOLERANCE),
                            "binding": bool(abs(rows[j]) <= FEASIBILITY_TOLERANCE)})
    return out


def run_staging(config: AscentFileConfig) -> StagingResult:
    """Optimal staging of the config's ``[[stages]]`` for ``[staging] delta_v_mps`` (§3.5).

    Runs each method of ``staging.methods``: ``lagrange`` (exact, any stages, no bounds),
    ``closed_form`` (equal Isp and β: the geometric series; two stages: the linear
    relation; else reported as not applicable) and ``gradient`` (augmented Lagrangian in
    the box ``1 <= mu_i < 1/beta_i``, with the stages' design limits). The headline design
    (the top-level keys and ``design``) is the lightest of them that is feasible — every
    stage of non-negative mass, the Δv met, every limit met; the gradient method is run for
    it when no listed method gives one. The unconstrained Lagrange optimum is reported under
    ``lagrange`` as a reference, with ``feasible`` and, when infeasible, a ``label``.
    """
    table = require_staging(config)
    constraints = build_staging_constraints(config)
    isp = stage_isp_s(config)
    beta = stage_structural_ratios(config)
    names = [s.name or f"stage {i + 1}" for i, s in enumerate(config.stages)]
    n = len(isp)
    dv, payload = table.delta_v_mps, table.payload_kg
    start = time.perf_counter()

    def entry_of(sol):
        return _staging_entry(sol, payload, beta, dv, constraints, names)

    def gradient():
        sol = gradient_staging(
            dv, isp, beta, method=table.optimiser, penalty_weight=table.penalty_weight,
            outer_iterations=table.outer_iterations, inner_iterations=table.inner_iterations,
            learning_rate=table.learning_rate, constraints=constraints,
        )
        e = entry_of(sol)
        e["relative_difference_from_lagrange"] = float(sol.total_to_payload / exact.total_to_payload - 1.0)
        return dict(e, optimiser=table.optimiser)

    methods: dict[str, Any] = {}
    exact = st.lagrange_staging(dv, isp, beta)
    reference = entry_of(exact)
    if "lagrange" in table.methods:
        methods["lagrange"] = reference
    if "closed_form" in table.methods:
        if len(set(isp)) == 1 and len(set(beta)) == 1:
            methods["closed_form"] = dict(entry_of(st.equal_stage_staging(dv, n, isp[0], beta[0])), form="equal_stages")
        elif n == 2:
            methods["closed_form"] = dict(entry_of(st.two_stage_staging(dv, isp, beta)), form="two_stages")
        else:
            methods["closed_form"] = {"form": "not_applicable", "reason": "needs equal Isp and structural ratio, or two stages"}
    if "gradient" in table.methods:
        methods["gradient"] = gradient()
    candidates = {k: v for k, v in methods.items() if v.get("feasible")}
    if not candidates and "gradient" not in methods:
        methods["gradient"] = dict(gradient(), run_for="design: no listed method gave a feasible one")
        candidates = {"gradient": methods["gradient"]} if methods["gradient"]["feasible"] else {}
    if candidates:
        # Compared at the required delta-v: a design that falls short of it by d (within
        # its solver's tolerance) is lighter by about -lambda d relative, where
        # d ln(total)/d(delta-v) = -lambda at the optimum (the envelope theorem; lambda < 0,
        # s/m). Uncorrected, a shortfall of a few micrometres per second outweighs the
        # tie tolerance and passes for an optimum.
        slope = -float(exact.lagrange_multiplier_s_m)
        at_required = {k: v["total_to_payload"] * math.exp(slope * max(dv - v["delta_v_mps"], 0.0))
                       for k, v in candidates.items()}
        best = min(at_required.values())
        chosen = next(k for k in _PREFERENCE if k in candidates and at_required[k] <= best * (1 + 1e-9))
    else:  # nothing feasible: the bounded optimum is the nearest to a design
        chosen = "gradient"
    design = dict(methods[chosen], method=chosen)
    flat = {k: v for k, v in design.items() if k not in ("method", "label", "limits", "relative_difference_from_lagrange",
                                                          "optimiser", "form", "run_for")}
    summary: dict[str, Any] = {
        **flat,
        "design": design,
        "lagrange": dict(reference, role="reference: the unconstrained optimum of section 3.5 (no bounds, no limits)"),
        "max_delta_v_mps": float(st.max_delta_v_mps(isp, beta)),
        "isp_s": isp,
        "structural_ratio": beta,
        "stage_names": names,
        "required_delta_v_mps": dv,
        "payload_kg": payload,
        "methods": methods,
        "wall_time_s": time.perf_counter() - start,
        "config": config.model_dump(),
    }
    if not design["feasible"]:
        summary["note"] = f"no feasible design: the nearest (the {chosen} method's) is {design['label']}"
    elif not reference["feasible"]:
        summary["note"] = (f"the unconstrained Lagrange optimum is {reference['label']}; the design is the "
                           f"{chosen} method's optimum within the bounds and limits")
    return StagingResult(summary=summary)


# -------------------------------------------------------------------------- ascent

@dataclass(frozen=True)
class AscentResult:
    """What ``edla-jax ascent`` writes: ``trajectory.npz`` arrays and ``summary.json``."""

    arrays: dict[str, np.ndarray]
    summary: dict
    problem: Any
    trajectory: Any


def _fly(problem):
    traj = simulate_ascent(problem)
    return traj, delta_v_budget(problem, traj)


_fly_jit = eqx.filter_jit(_fly)


def _derived(problem, traj):
    """Thrust, thrust angle, drag, q, Mach along the saved points (vmapped)."""
    def one_segment(seg, ts, ys):
        def at(t, y):
            loc = ascent_forces(t, y[:7], problem, seg)
            return (loc.thrust_N, loc.thrust_angle_rad, loc.drag_N, loc.dynamic_pressure_Pa, loc.mach,
                    inertial_speed_mps(y[:7], problem.planet))

        return jax.vmap(at)(ts, ys)

    return jax.vmap(one_segment)(traj.segments, traj.t_s, traj.state)


_derived_jit = eqx.filter_jit(_derived)


def _orbit(problem, y) -> dict[str, float]:
    """Osculating orbit of the final state (inertial speed and flight-path angle)."""
    planet = problem.planet
    mu, radius = float(planet.mu_m3_s2), float(planet.radius_m)
    r = radius + float(y[0])
    v, gamma, _ = (float(x) for x in relative_to_inertial(y[3], y[4], y[5], r, y[2], planet.omega_rad_s))
    energy = 0.5 * v**2 - mu / r
    h = r * v * math.cos(gamma)
    out = {"inertial_speed_mps": v, "inertial_flight_path_deg": math.degrees(gamma),
           "circular_speed_mps": math.sqrt(mu / r), "specific_energy_J_kg": energy}
    if energy < 0:
        a = -mu / (2.0 * energy)
        e = math.sqrt(max(0.0, 1.0 - h**2 / (mu * a)))
        out.update(semi_major_axis_m=a, eccentricity=e, perigee_altitude_m=a * (1 - e) - radius,
                   apogee_altitude_m=a * (1 + e) - radius)
    return out


def _arrays(problem, traj) -> dict[str, np.ndarray]:
    thrust, eps, drag, q, mach, v_in = (np.asarray(x, float) for x in call_cached(_derived, _derived_jit, problem, traj,
                                                                                  name="ascent-derived"))
    ts = np.asarray(traj.t_s, float)
    ys = np.asarray(traj.state, float)
    starts, ends = np.asarray(traj.segment_start_s), np.asarray(traj.segment_end_s)
    stage = np.asarray(traj.segments.stage, float)
    keep_seg = ends > starts
    rows = []
    for k in np.flatnonzero(keep_seg):
        sl = slice(None) if not rows else slice(1, None)  # the first point repeats the last
        rows.append((ts[k, sl], ys[k, sl], thrust[k, sl], eps[k, sl], drag[k, sl], q[k, sl], mach[k, sl], v_in[k, sl],
                     np.full(ts[k, sl].shape, stage[k])))
    if not rows:  # nothing flown: the initial point
        rows.append((ts[0, :1], ys[0, :1], thrust[0, :1], eps[0, :1], drag[0, :1], q[0, :1], mach[0, :1], v_in[0, :1], stage[:1]))
    t, y, T, e, D, qq, M, vi, st = (np.concatenate(c) for c in zip(*rows))
    m = y[:, 6]
    out = {
        "t_s": t, "h_m": y[:, 0], "lon_rad": y[:, 1], "lat_rad": y[:, 2], "v_mps": y[:, 3], "gamma_rad": y[:, 4],
        "psi_rad": y[:, 5], "m_kg": m, "alpha_rad": np.zeros_like(t), "sigma_rad": np.zeros_like(t),
        "dynamic_pressure_Pa": qq, "load_factor_g": D / (m * G0_STANDARD_MPS2), "mach": M,
        "thrust_N": T, "thrust_angle_rad": e, "drag_N": D,
        "acceleration_g": T / (m * G0_STANDARD_MPS2),
        "sensed_acceleration_g": np.hypot(T * np.cos(e) - D, T * np.sin(e)) / (m * G0_STANDARD_MPS2),
        "inertial_speed_mps": vi, "stage": st,
        "gravity_loss_mps": y[:, GRAVITY], "drag_loss_mps": y[:, DRAG], "steering_loss_mps": y[:, STEERING],
        "rotation_mps": y[:, ROTATION], "thrust_integral_mps": y[:, THRUST],
    }
    return out


#: ``trajectory.csv`` of an ascent: the time and state as every flight's table has them
#: (:data:`edla_jax.io.FLIGHT_STATE_COLUMNS`), then the ascent's own (column,
#: ``trajectory.npz`` array, factor or angle conversion). The angle of attack and bank of
#: the entry table are left out: an ascent flies neither.
ASCENT_TABLE_COLUMNS = (
    *FLIGHT_STATE_COLUMNS,
    ("stage", "stage", 1.0),
    ("thrust_N", "thrust_N", 1.0),
    ("thrust_angle_deg", "thrust_angle_rad", "deg"),
    ("drag_N", "drag_N", 1.0),
    ("dynamic_pressure_Pa", "dynamic_pressure_Pa", 1.0),
    ("mach", "mach", 1.0),
    ("load_factor_g", "load_factor_g", 1.0),
    ("acceleration_g", "acceleration_g", 1.0),
    ("sensed_acceleration_g", "sensed_acceleration_g", 1.0),
    ("inertial_speed_mps", "inertial_speed_mps", 1.0),
    ("gravity_loss_mps", "gravity_loss_mps", 1.0),
    ("drag_loss_mps", "drag_loss_mps", 1.0),
    ("steering_loss_mps", "steering_loss_mps", 1.0),
    ("rotation_mps", "rotation_mps", 1.0),
    ("thrust_integral_mps", "thrust_integral_mps", 1.0),
)


def ascent_table(arrays: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """The tidy ``trajectory.csv`` table of an ascent's ``trajectory.npz`` arrays: one row
    per point, the unit in each column's name, angles in degrees (longitude wrapped to
    [-180, 180), heading to [0, 360)), float64; ``stage`` the stage index flown."""
    return table_of(arrays, ASCENT_TABLE_COLUMNS)


def _events(problem, traj) -> list[dict[str, Any]]:
    seg = traj.segments
    starts, ends = np.asarray(traj.segment_start_s), np.asarray(traj.segment_end_s)
    m0, m1 = np.asarray(traj.segment_start_mass_kg), np.asarray(traj.segment_end_mass_kg)
    kinds = {0: "coast", 1: "burn", 2: "throttled_burn"}
    events = []
    for k in range(starts.shape[0]):
        if ends[k] <= starts[k]:
            continue
        kind = "vertical_rise" if float(seg.hold[k]) > 0 else kinds[int(seg.kind[k])]
        events.append({
            "segment": kind, "stage": int(seg.stage[k]), "start_s": float(starts[k]), "end_s": float(ends[k]),
            "start_mass_kg": float(m0[k]), "end_mass_kg": float(m1[k]), "thrust_N": float(seg.thrust_N[k]),
            "dropped_at_end_kg": float(seg.drop_kg[k]),
        })
    return events


def run_ascent(config: AscentFileConfig) -> AscentResult:
    """Fly the config's staged ascent (tuning it first when ``[target] optimise = true``)."""
    problem = build_ascent_problem(config)
    target = build_ascent_target(config)
    optimisation = None
    start = time.perf_counter()
    if target is not None and config.target.optimise:
        t = config.target
        result = optimise_ascent(
            problem, target, free=tuple(t.free), method=t.method, outer_iterations=t.outer_iterations,
            inner_iterations=t.inner_iterations, penalty_weight=t.penalty_weight, learning_rate=t.learning_rate,
        )
        problem = result.problem
        optimisation = {
            "free": list(t.free),
            "kick_deg": math.degrees(float(problem.guidance.kick_rad)),
            "pitch_thrust_angle_deg": np.degrees(np.asarray(problem.guidance.pitch.values_rad)).tolist(),
            "coast_s": [float(s.coast_s) for s in problem.stages[:-1]],
            "objective_history": np.asarray(result.objective).reshape(-1).tolist(),
            "residual_history": np.asarray(result.residuals).tolist(),
            "residual_scales": {"altitude_m": 1e4, "flight_path_deg": 1.0, "speed_deficit_mps": 100.0},
        }
    # The flight and its derived quantities are kept where the command line keeps
    # executables: a repeated command loads them instead of tracing the staged flight.
    traj, budget = jax.block_until_ready(call_cached(_fly, _fly_jit, problem, name="ascent-flight"))
    wall = time.perf_counter() - start
    arrays = _arrays(problem, traj)
    y = np.asarray(traj.final_state, float)
    status = AscentStatus(int(traj.status)).name
    nonfinite = first_nonfinite(arrays)
    if nonfinite is not None and status not in ("non_finite", "solver_failure"):
        nonfinite["status_of_flight"], status = status, "non_finite"
    b = {k: float(getattr(budget, k)) for k in (
        "characteristic_mps", "gravity_loss_mps", "drag_loss_mps", "steering_loss_mps", "gained_mps",
        "rotation_mps", "thrust_integral_mps", "closure_error_mps")}
    b["characteristic_by_stage_mps"] = np.asarray(budget.characteristic_by_stage_mps).tolist()
    b["closure_error_fraction"] = abs(b["closure_error_mps"]) / b["characteristic_mps"] if b["characteristic_mps"] > 0 else 0.0
    for key in ("gravity_loss_mps", "drag_loss_mps", "steering_loss_mps", "gained_mps"):
        b[key.replace("_mps", "_fraction")] = b[key] / b["characteristic_mps"] if b["characteristic_mps"] > 0 else 0.0
    last = problem.stages[-1]
    final_stage_dry_plus_payload = float(problem.payload_kg + last.dry_mass_kg)
    summary: dict[str, Any] = {
        "status": status,
        "t_final_s": float(traj.t_final_s),
        **final_fields(arrays),
        "orbit": _orbit(problem, y),
        "delta_v_budget": b,
        "liftoff_mass_kg": float(problem.liftoff_mass_kg),
        "payload_kg": float(problem.payload_kg),
        "propellant_remaining_kg": float(y[MASS]) - final_stage_dry_plus_payload,
        **peak_entry(arrays, "peak_dynamic_pressure_Pa", column="dynamic_pressure_Pa"),
        **peak_entry(arrays, "peak_acceleration_g", column="acceleration_g"),
        **peak_entry(arrays, "peak_sensed_acceleration_g", column="sensed_acceleration_g"),
        "liftoff_thrust_to_weight": float(problem.stages[0].thrust_N / (problem.liftoff_mass_kg * 9.80665)),
        "segments": _events(problem, traj),
        "nonfinite": nonfinite,
        "wall_time_s": wall,
        "config": config.model_dump(),
    }
    if optimisation is not None:
        summary["optimisation"] = optimisation
    return AscentResult(arrays=arrays, summary=summary, problem=problem, trajectory=traj)


