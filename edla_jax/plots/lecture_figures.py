"""The lecture notes' figures regenerated from the theory, with the full equations of motion
overlaid (``edla-jax figures --out DIR``).

=========  =================================================================  =====================
figure     what (lecture-note section)                                          numerical overlay
=========  =================================================================  =====================
Fig. 1.1   acceleration terms against g at 20 km, v/v_orb in 0-1 and 0-0.25    terms read off the
           (§1.4.3)                                                             rotating/non-rotating EOM
Fig. 2.1   equilibrium glide Z sqrt(r/H) against v/v_c, E = 1..5 (§2.5)         full-EOM glides
Fig. 2.2   glide flight-path angle against v/v_c, E = 1..5 (§2.5)               full-EOM glides
Fig. 2.3   ballistic Z sqrt(H/r) against v/v_E, gamma_E = -5..-89 deg (§2.6)    full-EOM entries
Fig. 2.4   ballistic Z sqrt(H/r) against a H/(u_E g r), same angles (§2.6)      full-EOM entries
Fig. 3.2   ideal velocity increment / (g0 Isp) against payload ratio,           vacuum burns of the
           structural ratio 0.1..0.5 (§3.2.2)                                    full EOM
=========  =================================================================  =====================

The analytic curves use r/H = 900 (the notes' Earth average). The overlays fly the
project's equations of motion over a non-rotating Earth with a strictly exponential
atmosphere of that scale height (H = 7079 m), constant aerodynamic coefficients and zero
bank — the theory's assumptions except the ones each figure is about (gravity, curvature,
the variation of gamma): the dots show how far the first-order curves are from the full
solution. ``docs/entry_theory.md`` says what was chosen where the OCR'd notes lose a
figure's axes or labels (e.g. the y-axis of Figs. 2.3 and 2.4 is Z sqrt(H/r), not the
printed Z sqrt(r/H)).

Figures are drawn on Agg-canvas :class:`matplotlib.figure.Figure` objects (no pyplot).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from ..dynamics import SpecificForce, nonrotating, rotating
from ..models import EARTH, ConstantAero, NoHeating, Planet, Propulsion, Vacuum, Vehicle
from ..models.constants import G0_STANDARD_MPS2
from ..simulation import EntryProblem, SolverSettings, Termination, constant_controls, simulate, simulate_fixed_step
from ..theory import entry_theory as et
from ..theory import ideal_velocity_increment_mps
from ..theory.entry_theory import numeric as nm
from .style import new_figure, save_figure

__all__ = [
    "FIGURE_NAMES",
    "NumericalOverlays",
    "compute_overlays",
    "figure_1_1",
    "figure_2_1",
    "figure_2_2",
    "figure_2_3",
    "figure_2_4",
    "figure_3_2",
    "run_figures",
    "tables_markdown",
    "write_figures",
]

RADIUS_OVER_SCALE_HEIGHT = nm.THEORY_RADIUS_OVER_SCALE_HEIGHT
GLIDE_LIFT_TO_DRAG = (1.0, 2.0, 3.0, 4.0, 5.0)
BALLISTIC_GAMMAS_DEG = (-5.0, -10.0, -20.0, -30.0, -40.0, -60.0, -89.0)
BALLISTIC_SPEED_MPS = 7500.0
BALLISTIC_COEFFICIENT_KG_M2 = 100.0
ROCKET_STRUCTURAL_RATIOS = (0.1, 0.2, 0.3, 0.4, 0.5)
FIGURE_ALTITUDE_M = 20e3  # Fig. 1.1
FIGURE_NAMES = ("fig_1_1.png", "fig_2_1.png", "fig_2_2.png", "fig_2_3.png", "fig_2_4.png", "fig_3_2.png")
_DOT = {"linestyle": "none", "marker": "o", "markersize": 3.5, "markerfacecolor": "none"}


def _subsample(n: int, count: int = 30) -> np.ndarray:
    return np.unique(np.linspace(0, n - 1, min(n, count)).round().astype(int))


# ---------------------------------------------------------------------------------------
# Numerical solutions of the full equations of motion
# ---------------------------------------------------------------------------------------


@dataclass
class NumericalOverlays:
    """Full-EOM data for the overlays (NumPy arrays, keyed by the curve's parameter)."""

    glides: dict[float, dict[str, np.ndarray]] = field(default_factory=dict)  # E -> history
    ballistic: dict[float, dict[str, np.ndarray]] = field(default_factory=dict)  # gamma_E deg -> history
    rockets: dict[float, tuple[np.ndarray, np.ndarray]] = field(default_factory=dict)  # eps -> (lambda, dv/(g0 Isp))
    terms: dict[str, np.ndarray] = field(default_factory=dict)  # Fig. 1.1: v/v_orb and terms / g


def _simulate_batch(stacked):
    """The overlays' flights, vmapped; a repeated ``edla-jax figures`` loads the compiled
    program instead of tracing the adaptive solver again (the kept executables of
    :func:`edla_jax.simulation.executable_cache.call_cached`, where the command line turned the cache on)."""
    from ..simulation.executable_cache import call_cached

    return call_cached(jax.vmap(simulate), nm.simulate_batch, stacked, name="figures-overlay")


def _entry_histories(lift_to_drag: tuple[float, ...], gammas_deg: tuple[float, ...],
                     save_dt_s: float = 0.25) -> tuple[dict[float, dict[str, np.ndarray]], dict[float, dict[str, np.ndarray]]]:
    """The equilibrium glides (one per L/D) and the ballistic entries (one per entry angle)
    as one vmapped batch: both are constant-coefficient vehicles over the theory planet
    and atmosphere, so with one save grid (the ballistic entries' fine one), one tolerance
    (1e-10) and one longest time (the glides' 12 000 s) they are one program, traced and
    compiled once. The glides keep their 800 m/s end and no skip-out; the ballistic
    entries end at 3 % of their entry speed."""
    glides = []
    for e in lift_to_drag:
        h, v, gam = nm.equilibrium_glide_state(0.95, e, 300.0)
        glides.append(nm.glide_problem(e, h, v, gam, final_speed_mps=800.0, max_time_s=12000.0, save_dt_s=save_dt_s,
                                       rtol=1e-10, atol=1e-10))
    entries = [
        nm.ballistic_problem(BALLISTIC_SPEED_MPS, np.deg2rad(g), BALLISTIC_COEFFICIENT_KG_M2,
                             final_speed_mps=0.03 * BALLISTIC_SPEED_MPS, max_time_s=12000.0, save_dt_s=save_dt_s,
                             rtol=1e-10, atol=1e-10)
        for g in gammas_deg
    ]
    problems = glides + entries
    # Read back once: the histories are cut from NumPy arrays, not by an eager gather per
    # leaf and flight.
    traj = jax.device_get(_simulate_batch(nm.stack_problems(problems)))
    histories = [nm.nondimensional_history(nm.unstack(traj, i), p) for i, p in enumerate(problems)]
    n = len(glides)
    return dict(zip(lift_to_drag, histories[:n])), dict(zip(gammas_deg, histories[n:]))


#: The burns' RK4 step, s: the error of dv / (g0 Isp) is below 1e-9 (it grows as the step
#: to the fourth: 1.4e-7 at 1 s, where the last tenth of the mass burns in 10 s).
BURN_STEP_S = 0.25


def _fly_burns(stacked):
    return jax.vmap(lambda p: simulate_fixed_step(p, BURN_STEP_S))(stacked)


_fly_burns_jit = jax.jit(_fly_burns)


def _rocket_burns(structural_ratios: tuple[float, ...], payload_ratios: np.ndarray) -> dict[float, tuple[np.ndarray, np.ndarray]]:
    """Constant-thrust burns in force-free vacuum (mu = 0, no atmosphere) with the project's
    equations of motion: the propellant m_f = (1 - eps)(1 - lambda) m0 burns in t_b = 100 s
    (thrust chosen so; then every case has the same static end time and one compile
    serves all), and the speed gained is compared with -g0 Isp log(eps(1-lambda)+lambda).

    The burns are flown by the fixed-step RK4 integrator (:func:`simulate_fixed_step`, the
    same vector field as the adaptive solver) at :data:`BURN_STEP_S`: smooth and without
    events, they need no step control, and the fixed-step program traces and compiles in
    a fraction of the adaptive solver's time."""

    isp, m0, t_burn, v0 = 300.0, 1000.0, 100.0, 1.0
    cases, problems = [], []
    for eps in structural_ratios:
        for lam in payload_ratios:
            phi = (1.0 - eps) * (1.0 - lam)
            thrust = phi * m0 / t_burn * G0_STANDARD_MPS2 * isp
            vehicle = Vehicle(m0, 1.0, ConstantAero(0.0, 0.0), NoHeating(), Propulsion(thrust_N=thrust, isp_s=isp))
            problems.append(EntryProblem(
                planet=Planet(radius_m=6371e3, mu_m3_s2=0.0, omega_rad_s=0.0),
                atmosphere=Vacuum(),
                vehicle=vehicle,
                controls=constant_controls(0.0, 0.0),
                initial_state=jnp.array([1000.0, 0.0, 0.0, v0, 0.0, 0.5 * np.pi, m0]),
                termination=Termination(altitude_m=0.0, speed_mps=0.0, max_time_s=t_burn),
                settings=SolverSettings(dynamics="flat"),  # the fixed-step flight reads the dynamics only
            ))
            cases.append((eps, lam))
    from ..simulation.executable_cache import call_cached

    end = call_cached(_fly_burns, _fly_burns_jit, nm.stack_problems(problems), name="figures-burns",
                      extra=f"dt={BURN_STEP_S!r}")
    dv = (np.asarray(end.final_state)[:, 3] - v0) / (G0_STANDARD_MPS2 * isp)
    out: dict[float, tuple[np.ndarray, np.ndarray]] = {}
    for eps in structural_ratios:
        idx = [i for i, c in enumerate(cases) if c[0] == eps]
        out[eps] = (np.array([cases[i][1] for i in idx]), dv[idx])
    return out


def _eom_terms(altitude_m: float, speed_ratio: np.ndarray) -> dict[str, np.ndarray]:
    """Fig. 1.1's terms read off the equations of motion: on the equator, flying East and
    level with no force, v dgamma/dt of the rotating model minus the non-rotating one is
    2 omega v + omega^2 r, and the non-rotating v dgamma/dt + g is v^2/r."""

    v_orb = float(et.orbital_speed_mps(altitude_m, EARTH))
    r = float(EARTH.radius_m) + altitude_m
    g = float(EARTH.gravity_mps2(r))
    zero = jnp.asarray(0.0)
    force = SpecificForce(zero, zero, zero, zero)

    def v_gamma_dot(v):
        state = jnp.stack([jnp.asarray(altitude_m), zero, zero, v, zero, jnp.asarray(0.5 * np.pi), jnp.asarray(1.0)])
        return v * rotating(state, force, EARTH)[4], v * nonrotating(state, force, EARTH)[4]

    rot, non = jax.jit(jax.vmap(v_gamma_dot))(jnp.asarray(speed_ratio * v_orb))
    transport = float(EARTH.omega_rad_s) ** 2 * r
    return {
        "speed_ratio": speed_ratio,
        "centrifugal": (np.asarray(non) + g) / g,
        "coriolis": (np.asarray(rot) - np.asarray(non) - transport) / g,
    }


def compute_overlays(quick: bool = False) -> NumericalOverlays:
    """Simulate every overlay (two vmapped batches: the glides with the ballistic entries by
    the adaptive solver, and the burns by fixed RK4 steps).
    ``quick`` flies fewer cases on coarser save grids (same compiles, smaller programs)."""
    glide_e = (1.0, 3.0, 5.0) if quick else GLIDE_LIFT_TO_DRAG
    gammas = (-5.0, -20.0, -89.0) if quick else BALLISTIC_GAMMAS_DEG
    lambdas = np.linspace(0.0, 0.2, 3 if quick else 6)
    glides, ballistic = _entry_histories(glide_e, gammas, 1.0 if quick else 0.25)
    return NumericalOverlays(
        glides=glides,
        ballistic=ballistic,
        rockets=_rocket_burns((0.1, 0.3, 0.5) if quick else ROCKET_STRUCTURAL_RATIOS, lambdas),
        terms=_eom_terms(FIGURE_ALTITUDE_M, np.linspace(0.05, 1.0, 8 if quick else 20)),
    )


# ---------------------------------------------------------------------------------------
# Figures
# ---------------------------------------------------------------------------------------


def figure_1_1(path: str | os.PathLike[str], overlays: NumericalOverlays | None = None) -> None:
    """Fig. 1.1: v^2/r, 2 omega v, omega^2 r and g0 - g as % of g at 20 km against v/v_orb (§1.4.3);
    right panel the low-speed range 0-0.25 up to 7%."""

    v_orb = float(et.orbital_speed_mps(FIGURE_ALTITUDE_M, EARTH))
    fig = new_figure(11.0, 4.5)
    axes = fig.subplots(1, 2)
    for ax, (x_max, y_max) in zip(axes, ((1.0, 100.0), (0.25, 7.0))):
        x = np.linspace(0.0, x_max, 200)
        t = et.acceleration_terms(x * v_orb, FIGURE_ALTITUDE_M, EARTH)
        ax.plot(x, 100 * np.asarray(t.centrifugal_over_g), label="$v^2/r$ (centrifugal)")
        ax.plot(x, 100 * np.asarray(t.coriolis_over_g), label=r"$2\omega v$ (Coriolis, max)")
        ax.plot(x, 100 * np.asarray(t.transport_over_g), label=r"$\omega^2 r$ (transport)")
        ax.plot(x, 100 * np.asarray(t.gravity_variation_over_g), label="$g_0 - g$")
        if overlays is not None and overlays.terms:
            s = overlays.terms["speed_ratio"]
            keep = s <= x_max
            ax.plot(s[keep], 100 * overlays.terms["centrifugal"][keep], color="k", **_DOT)
            ax.plot(s[keep], 100 * overlays.terms["coriolis"][keep], color="k", label="from the EOM", **_DOT)
        ax.set_xlim(0, x_max)
        ax.set_ylim(0, y_max)
        ax.set_xlabel(r"$v/v_{orb}$")
        ax.set_ylabel("a/g (%)")
        ax.grid(True, alpha=0.4)
    axes[0].legend(fontsize="small", loc="upper left")
    fig.suptitle(f"Fig. 1.1: acceleration terms at {FIGURE_ALTITUDE_M / 1e3:.0f} km (% of g), Earth")
    save_figure(fig, path)


def figure_2_1(path: str | os.PathLike[str], overlays: NumericalOverlays | None = None) -> None:
    """Fig. 2.1: equilibrium glide Z sqrt(r/H) = (1 - u)/(u E) against v/v_c (§2.5)."""
    fig = new_figure(7.0, 5.0)
    ax = fig.subplots()
    x = np.linspace(0.02, 1.0, 400)
    rh = RADIUS_OVER_SCALE_HEIGHT
    for i, e in enumerate(GLIDE_LIFT_TO_DRAG):
        colour = f"C{i}"
        ax.plot(x, np.asarray(et.glide_altitude_variable(x**2, rh, e)) * np.sqrt(rh), color=colour, label=f"E = {e:g}")
        if overlays is not None and e in overlays.glides:
            h = overlays.glides[e]
            k = _subsample(len(h["u"]))
            ax.plot(np.sqrt(h["u"][k]), h["z"][k] * np.sqrt(rh), color=colour, **_DOT)
    ax.plot([], [], color="k", label="full EOM", **_DOT)
    ax.set_xlim(0, 1)
    ax.set_ylim(0, 50)
    ax.set_xlabel(r"$v/v_c$")
    ax.set_ylabel(r"$Z\,(r/H)^{1/2}$")
    ax.grid(True, alpha=0.4)
    ax.legend()
    ax.set_title("Fig. 2.1: altitude variable of the equilibrium glide (r/H = 900)")
    save_figure(fig, path)


def figure_2_2(path: str | os.PathLike[str], overlays: NumericalOverlays | None = None) -> None:
    """Fig. 2.2: flight-path angle of the equilibrium glide against v/v_c, degrees (§2.5)."""
    fig = new_figure(7.0, 5.0)
    ax = fig.subplots()
    x = np.linspace(0.005, 0.999, 400)
    rh = RADIUS_OVER_SCALE_HEIGHT
    for i, e in enumerate(GLIDE_LIFT_TO_DRAG):
        colour = f"C{i}"
        ax.plot(x, np.rad2deg(np.asarray(et.glide_flight_path_rad(x**2, rh, e))), color=colour, label=f"E = {e:g}")
        if overlays is not None and e in overlays.glides:
            h = overlays.glides[e]
            k = _subsample(len(h["u"]))
            ax.plot(np.sqrt(h["u"][k]), np.rad2deg(h["gamma_rad"][k]), color=colour, **_DOT)
    ax.plot([], [], color="k", label="full EOM", **_DOT)
    ax.set_xlim(0, 1)
    ax.set_ylim(-20, 0)
    ax.set_xlabel(r"$v/v_c$")
    ax.set_ylabel(r"$\gamma$ (deg)")
    ax.grid(True, alpha=0.4)
    ax.legend(loc="lower right")
    ax.set_title("Fig. 2.2: flight-path angle of the equilibrium glide (r/H = 900)")
    save_figure(fig, path)


def _ballistic_axes(ax, ylabel: str) -> None:
    ax.set_yscale("log")
    ax.set_ylim(1e-3, 1e1)
    ax.set_ylabel(ylabel)
    ax.grid(True, which="both", alpha=0.3)


def figure_2_3(path: str | os.PathLike[str], overlays: NumericalOverlays | None = None) -> None:
    """Fig. 2.3: ballistic entry, Z sqrt(H/r) = sin(gamma_E) log(v/v_E) against v/v_E (§2.6)."""
    fig = new_figure(7.0, 5.0)
    ax = fig.subplots()
    ratio = np.linspace(1e-3, 0.9999, 500)
    for i, g in enumerate(BALLISTIC_GAMMAS_DEG):
        colour = f"C{i}"
        zeta = np.asarray(et.ballistic_altitude_variable(ratio, 1.0, np.deg2rad(g)))  # r/H = 1: Z sqrt(H/r)
        ax.plot(ratio, zeta, color=colour, label=rf"$\gamma_E$ = {g:g}°")
        if overlays is not None and g in overlays.ballistic:
            h = overlays.ballistic[g]
            zeta_num = h["z"] / np.sqrt((nm.theory_planet().radius_m + h["h_m"]) / nm.THEORY_SCALE_HEIGHT_M)
            k = _subsample(len(zeta_num), 200)
            k = k[zeta_num[k] > 1e-3]
            k = k[_subsample(len(k), 25)] if len(k) else k
            ax.plot(h["v_mps"][k] / h["v_mps"][0], zeta_num[k], color=colour, **_DOT)
    ax.plot([], [], color="k", label="full EOM", **_DOT)
    ax.set_xlim(0, 1)
    _ballistic_axes(ax, r"$Z\,(H/r)^{1/2}$")
    ax.set_xlabel(r"$v/v_E$")
    ax.legend(fontsize="small", loc="lower left")
    ax.set_title(f"Fig. 2.3: ballistic entry (EOM: $v_E$ = {BALLISTIC_SPEED_MPS / 1e3:g} km/s)")
    save_figure(fig, path)


def figure_2_4(path: str | os.PathLike[str], overlays: NumericalOverlays | None = None) -> None:
    """Fig. 2.4: ballistic deceleration a H/(u_E g r) = Z sqrt(H/r) exp(2 Z sqrt(H/r)/sin gamma_E)
    against Z sqrt(H/r), with the envelope of the peaks, a H/(u_E g r) = Z sqrt(H/r)/e (§2.6)."""
    fig = new_figure(7.0, 5.0)
    ax = fig.subplots()
    zeta = np.logspace(-3, 1, 500)
    for i, g in enumerate(BALLISTIC_GAMMAS_DEG):
        colour = f"C{i}"
        x = np.asarray(et.ballistic_deceleration_g(zeta, 1.0, 1.0, np.deg2rad(g)))  # u_E = 1, r/H = 1
        ax.plot(x, zeta, color=colour, label=rf"$\gamma_E$ = {g:g}°")
        if overlays is not None and g in overlays.ballistic:
            h = overlays.ballistic[g]
            zeta_num = h["z"] / np.sqrt((nm.theory_planet().radius_m + h["h_m"]) / nm.THEORY_SCALE_HEIGHT_M)
            x_num = h["deceleration_mps2"] * nm.THEORY_SCALE_HEIGHT_M / h["v_mps"][0] ** 2
            k = np.nonzero(zeta_num > 1e-3)[0]
            k = k[_subsample(len(k), 25)] if len(k) else k
            ax.plot(x_num[k], zeta_num[k], color=colour, **_DOT)
    z_env = np.linspace(0.0, 0.5, 100)
    ax.plot(z_env / np.e, z_env, "k:", label="peaks")
    ax.plot([], [], color="k", label="full EOM", **_DOT)
    ax.set_xlim(0, 0.2)
    _ballistic_axes(ax, r"$Z\,(H/r)^{1/2}$")
    ax.set_xlabel(r"$aH/(u_E\,g\,r)$")
    ax.legend(fontsize="small", loc="upper right")
    ax.set_title("Fig. 2.4: deceleration of the ballistic entry")
    save_figure(fig, path)


def figure_3_2(path: str | os.PathLike[str], overlays: NumericalOverlays | None = None) -> None:
    """Fig. 3.2: ideal velocity increment / (g0 Isp) = -log(eps(1 - lambda) + lambda) against the
    payload ratio lambda, for structural ratios eps = 0.1..0.5 (§3.2.2)."""

    fig = new_figure(7.0, 5.0)
    ax = fig.subplots()
    lam = np.linspace(0.0, 0.2, 200)
    g0_isp = 9.80665 * 300.0
    for i, eps in enumerate(ROCKET_STRUCTURAL_RATIOS):
        colour = f"C{i}"
        ax.plot(lam, np.asarray(ideal_velocity_increment_mps(eps, lam, 300.0)) / g0_isp, color=colour,
                label=rf"$\varepsilon$ = {eps:g}")
        if overlays is not None and eps in overlays.rockets:
            lam_num, dv = overlays.rockets[eps]
            ax.plot(lam_num, dv, color=colour, **_DOT)
    ax.plot([], [], color="k", label="full EOM (vacuum burn)", **_DOT)
    ax.set_xlim(0, 0.2)
    ax.set_ylim(0, 2.5)
    ax.set_xlabel(r"payload ratio $\lambda$")
    ax.set_ylabel(r"ideal velocity increment $\Delta v_{id}/(g_0 I_{sp})$")
    ax.grid(True, alpha=0.4)
    ax.legend()
    ax.set_title("Fig. 3.2: ideal velocity increment")
    save_figure(fig, path)


def tables_markdown() -> str:
    """Tables 2.2 and 2.3 evaluated at r/H = 900 (glide at E = 1, 3; ballistic at u_E = 1,
    gamma_E = -10, -45 deg), Markdown."""
    parts = ["# Tables 2.2 and 2.3 (r/H = 900)\n"]
    for e in (1.0, 3.0):
        parts.append(et.maxima_table_markdown(et.glide_maxima_table(RADIUS_OVER_SCALE_HEIGHT, e), f"Table 2.2, glide, E = {e:g}"))
    for g in (-10.0, -45.0):
        parts.append(et.maxima_table_markdown(
            et.ballistic_maxima_table(1.0, RADIUS_OVER_SCALE_HEIGHT, np.deg2rad(g)),
            f"Table 2.3, ballistic, u_E = 1, gamma_E = {g:g} deg"))
    return "\n".join(parts)


_FIGURES = {
    "fig_1_1.png": figure_1_1,
    "fig_2_1.png": figure_2_1,
    "fig_2_2.png": figure_2_2,
    "fig_2_3.png": figure_2_3,
    "fig_2_4.png": figure_2_4,
    "fig_3_2.png": figure_3_2,
}


def write_figures(path_for, overlays: NumericalOverlays | None) -> list[Path]:
    """Draw every figure and ``tables.md`` at ``path_for(name)``; returns the paths."""
    paths = []
    for name, draw in _FIGURES.items():
        path = Path(path_for(name))
        draw(path, overlays)
        paths.append(path)
    path = Path(path_for("tables.md"))
    path.write_text(tables_markdown())
    paths.append(path)
    return paths


def run_figures(out_dir: str | os.PathLike[str], numeric: bool = True, quick: bool = False) -> list[Path]:
    """Write every figure (``fig_1_1.png`` ... ``fig_3_2.png``) and ``tables.md`` into
    ``out_dir`` (created if needed); returns the paths. ``numeric=False`` draws the
    analytic curves only (no simulation); ``quick`` flies fewer overlay cases."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    overlays = compute_overlays(quick) if numeric else None
    return write_figures(lambda name: out / name, overlays)
