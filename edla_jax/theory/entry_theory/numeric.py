"""Full equations of motion set up as the first-order theory assumes, for comparisons
(lecture notes §2.5, §2.6 against §1.4).

The closed forms of chapter 2 describe a vehicle of constant aerodynamic coefficients in
a strictly exponential atmosphere over a non-rotating planet. The functions here build
:class:`edla_jax.simulation.EntryProblem` s for exactly that vehicle and atmosphere, with the
project's full equations of motion (``"nonrotating"`` spherical, or ``"flat"``, with or
without gravity), and read Chapman's variables (u, Z, gamma, range angle) back from a
simulated trajectory — so the theory can be checked where its assumptions hold and
shown where they fail.
"""

from __future__ import annotations

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jax.typing import ArrayLike

from ...models import EARTH, SUTTON_GRAVES_K_EARTH, ConstantAero, Exponential, Planet, SuttonGraves, Vehicle
from ...simulation import EntryProblem, SolverSettings, Termination, Trajectory, constant_controls, simulate
from .glide import glide_altitude_variable, glide_flight_path_rad
from .nondimensional import density_from_altitude_variable

# r0/H = 900, the average of Earth's r/H quoted in §2.3, with Earth's mean radius.
THEORY_RADIUS_OVER_SCALE_HEIGHT = 900.0
THEORY_SCALE_HEIGHT_M = float(EARTH.radius_m) / THEORY_RADIUS_OVER_SCALE_HEIGHT
SEA_LEVEL_DENSITY_KG_M3 = 1.225


def theory_planet(gravity: bool = True) -> Planet:
    """Earth (mean radius, WGS-84 mu) without rotation, as chapter 2 assumes; ``gravity=False``
    sets mu = 0 (the Allen–Eggers exact limit)."""
    mu = float(EARTH.mu_m3_s2) if gravity else 0.0
    return Planet(radius_m=float(EARTH.radius_m), mu_m3_s2=mu, omega_rad_s=0.0)


def theory_atmosphere(scale_height_m: float = THEORY_SCALE_HEIGHT_M, rho0_kg_m3: float = SEA_LEVEL_DENSITY_KG_M3) -> Exponential:
    """Strictly exponential atmosphere rho = rho0 exp(-h/H) (§2.2)."""
    return Exponential(rho0_kg_m3=rho0_kg_m3, scale_height_m=scale_height_m)


def _vehicle(ballistic_coefficient_kg_m2, lift_to_drag, nose_radius_m, k) -> Vehicle:
    # S = 1 m^2, C_D = 1: the ballistic coefficient m/(S C_D) is the mass.
    return Vehicle(
        mass_kg=ballistic_coefficient_kg_m2,
        reference_area_m2=1.0,
        aero=ConstantAero(lift_coefficient=lift_to_drag, drag_coefficient=1.0),
        heating=SuttonGraves(k=k, nose_radius_m=nose_radius_m),
    )


def ballistic_problem(
    speed_entry_mps: ArrayLike,
    gamma_entry_rad: ArrayLike,
    ballistic_coefficient_kg_m2: ArrayLike,
    *,
    altitude_entry_m: ArrayLike = 120e3,
    final_speed_mps: ArrayLike = 0.0,
    final_altitude_m: ArrayLike = 0.0,
    skip_altitude_m: ArrayLike | None = None,
    dynamics: str = "nonrotating",
    gravity: bool = True,
    scale_height_m: float = THEORY_SCALE_HEIGHT_M,
    nose_radius_m: ArrayLike = 1.0,
    sutton_graves_k: ArrayLike = SUTTON_GRAVES_K_EARTH,
    max_time_s: float = 4000.0,
    save_dt_s: float = 0.5,
    rtol: float = 1e-10,
    atol: float = 1e-10,
) -> EntryProblem:
    """A non-lifting entry (C_L = 0) of ballistic coefficient m/(S C_D), kg/m^2, heading East
    along the equator, from ``altitude_entry_m`` at ``speed_entry_mps`` and
    ``gamma_entry_rad`` (< 0). Sutton–Graves heating of nose radius ``nose_radius_m``.
    A trajectory that climbs 10 km above its start ends as a skip-out
    (``skip_altitude_m`` overrides that altitude)."""
    skip = jnp.asarray(altitude_entry_m, float) + 10e3 if skip_altitude_m is None else skip_altitude_m
    state = jnp.stack([
        jnp.asarray(altitude_entry_m, float), jnp.asarray(0.0), jnp.asarray(0.0),
        jnp.asarray(speed_entry_mps, float), jnp.asarray(gamma_entry_rad, float),
        jnp.asarray(0.5 * np.pi), jnp.asarray(ballistic_coefficient_kg_m2, float),
    ])
    return EntryProblem(
        planet=theory_planet(gravity),
        atmosphere=theory_atmosphere(scale_height_m),
        vehicle=_vehicle(ballistic_coefficient_kg_m2, 0.0, nose_radius_m, sutton_graves_k),
        controls=constant_controls(0.0, 0.0),
        initial_state=state,
        termination=Termination(altitude_m=final_altitude_m, speed_mps=final_speed_mps, skip_altitude_m=skip,
                                max_time_s=max_time_s),
        settings=SolverSettings(dynamics=dynamics, rtol=rtol, atol=atol, save_dt_s=save_dt_s, max_steps=200_000),
    )


def equilibrium_glide_state(
    u_entry: float,
    lift_to_drag: float,
    wing_loading_kg_m2: float,
    scale_height_m: float = THEORY_SCALE_HEIGHT_M,
    rho0_kg_m3: float = SEA_LEVEL_DENSITY_KG_M3,
) -> tuple[float, float, float]:
    """(altitude_m, speed_mps, gamma_rad) on the first-order equilibrium glide at u_entry (§2.5),
    over :func:`theory_planet`: Zbar(u) gives the density, hence the altitude (solved with
    the local r in sqrt(r H) and in u = v^2 r / mu by fixed-point iteration)."""
    planet = theory_planet()
    r0, mu = float(planet.radius_m), float(planet.mu_m3_s2)
    rh = r0 / scale_height_m
    z = float(glide_altitude_variable(u_entry, rh, lift_to_drag))  # fixed by u, r/H and E alone
    h = 60e3
    for _ in range(50):
        r = r0 + h
        rho = float(density_from_altitude_variable(z, wing_loading_kg_m2, 1.0, 1.0, r, scale_height_m))
        h = scale_height_m * np.log(rho0_kg_m3 / rho)
    r = r0 + h
    speed = np.sqrt(u_entry * mu / r)
    gamma = float(glide_flight_path_rad(u_entry, rh, lift_to_drag))
    return float(h), float(speed), gamma


def glide_problem(
    lift_to_drag: ArrayLike,
    altitude_entry_m: ArrayLike,
    speed_entry_mps: ArrayLike,
    gamma_entry_rad: ArrayLike,
    *,
    wing_loading_kg_m2: ArrayLike = 300.0,
    final_speed_mps: ArrayLike = 1000.0,
    final_altitude_m: ArrayLike = 0.0,
    scale_height_m: float = THEORY_SCALE_HEIGHT_M,
    nose_radius_m: ArrayLike = 1.0,
    sutton_graves_k: ArrayLike = SUTTON_GRAVES_K_EARTH,
    max_time_s: float = 12000.0,
    save_dt_s: float = 2.0,
    rtol: float = 1e-9,
    atol: float = 1e-9,
) -> EntryProblem:
    """A lifting entry at constant C_L/C_D and zero bank over :func:`theory_planet`
    (``"nonrotating"`` equations), heading East along the equator (the range angle is the
    longitude). The skip-out event is off: a phugoid may climb above the start."""
    state = jnp.stack([
        jnp.asarray(altitude_entry_m, float), jnp.asarray(0.0), jnp.asarray(0.0),
        jnp.asarray(speed_entry_mps, float), jnp.asarray(gamma_entry_rad, float),
        jnp.asarray(0.5 * np.pi), jnp.asarray(wing_loading_kg_m2, float),
    ])
    return EntryProblem(
        planet=theory_planet(),
        atmosphere=theory_atmosphere(scale_height_m),
        vehicle=_vehicle(wing_loading_kg_m2, lift_to_drag, nose_radius_m, sutton_graves_k),
        controls=constant_controls(0.0, 0.0),
        initial_state=state,
        termination=Termination(altitude_m=final_altitude_m, speed_mps=final_speed_mps, max_time_s=max_time_s),
        settings=SolverSettings(dynamics="nonrotating", rtol=rtol, atol=atol, save_dt_s=save_dt_s, max_steps=200_000),
    )


def stack_problems(problems: list[EntryProblem]) -> EntryProblem:
    """Stack problems of one structure (same static settings) along a new leading axis, for
    ``jax.vmap(simulate)``."""
    return jax.tree.map(lambda *xs: jnp.stack(xs), *problems)


def unstack(tree, i: int):
    """The ``i``-th member of a stacked pytree (e.g. a vmapped :class:`Trajectory`)."""
    return jax.tree.map(lambda x: x[i], tree)


def nondimensional_history(traj: Trajectory, problem: EntryProblem, scale_height_m: float | None = None) -> dict[str, np.ndarray]:
    """Chapman's variables along a simulated trajectory (the flown grid points and the end).

    Returns NumPy arrays: ``t_s, h_m, v_mps, gamma_rad, range_rad`` (great-circle angle
    flown: the longitude for an equatorial, eastward flight; the flat model's x/r0),
    ``u`` = v^2 r / mu (0 without gravity), ``z`` = rho S C_D sqrt(r H)/(2 m) with the
    local r, ``load_factor_g, heat_rate_W_m2, deceleration_mps2`` (drag per unit mass).
    """
    valid = np.asarray(traj.valid)
    state = np.concatenate([np.asarray(traj.state)[valid], np.asarray(traj.final_state)[None]], axis=0)
    t = np.concatenate([np.asarray(traj.t_s)[valid], np.asarray(traj.t_final_s)[None]])
    cond = {
        name: np.concatenate([np.asarray(getattr(traj.condition, name))[valid],
                              np.asarray(getattr(traj.final_condition, name))[None]])
        for name in ("density_kg_m3", "drag_N", "load_factor_g", "heat_rate_W_m2")
    }
    h, v, gamma, m = state[:, 0], state[:, 3], state[:, 4], state[:, 6]
    r0 = float(problem.planet.radius_m)
    mu = float(problem.planet.mu_m3_s2)
    r = r0 + h
    H = float(problem.atmosphere.scale_height_m) if scale_height_m is None else scale_height_m
    S = float(problem.vehicle.reference_area_m2)
    _, cd = problem.vehicle.aero(0.0, 1.0)
    z = cond["density_kg_m3"] * S * float(cd) * np.sqrt(r * H) / (2.0 * m)
    return {
        "t_s": t,
        "h_m": h,
        "v_mps": v,
        "gamma_rad": gamma,
        "range_rad": state[:, 1] - float(problem.initial_state[1]),
        "u": v**2 * r / mu if mu > 0 else np.zeros_like(v),
        "z": z,
        "load_factor_g": cond["load_factor_g"],
        "heat_rate_W_m2": cond["heat_rate_W_m2"],
        "deceleration_mps2": cond["drag_N"] / m,
    }


def peak_along(x: np.ndarray, t: np.ndarray, *others: np.ndarray) -> tuple[float, ...]:
    """Peak of the sampled ``x(t)`` by the parabola through its largest sample and the two
    neighbours, and the ``others`` at that time (quadratic interpolation on the same three
    points). Returns ``(t_peak, x_peak, *others_at_peak)``; at an end of the record the end
    sample is returned."""
    k = int(np.argmax(x))
    if k == 0 or k == len(x) - 1:
        return (float(t[k]), float(x[k]), *(float(o[k]) for o in others))
    ts = t[k - 1:k + 2]
    c = np.polyfit(ts - ts[1], x[k - 1:k + 2], 2)
    tau = -c[1] / (2.0 * c[0]) if c[0] < 0 else 0.0
    tau = float(np.clip(tau, ts[0] - ts[1], ts[2] - ts[1]))
    values = [float(np.polyval(np.polyfit(ts - ts[1], o[k - 1:k + 2], 2), tau)) for o in others]
    return (float(ts[1] + tau), float(np.polyval(c, tau)), *values)


simulate_batch = eqx.filter_jit(jax.vmap(simulate))
"""``jax.vmap(simulate)``, jitted: one compile per batch shape and static settings."""
