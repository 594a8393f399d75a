"""Where first-order entry theory holds and where it breaks: the full equations of motion
against Allen–Eggers (§2.6, §2.7.2) and the equilibrium glide (§2.5, §2.7.1).

Ballistic: entries at v_E = 7.5 and 11 km/s, gamma_E from -1 to -90 deg, ballistic
coefficients 100 and 1000 kg/m^2: the peak deceleration, the speed at which it occurs,
the peak heat flux and the heat load, numerical vs closed form.

Glides: C_L/C_D = 0.5, 1, 2, 3, 5 at zero bank and constant alpha from u = 0.95, started
(a) on the first-order equilibrium glide and (b) at a 120 km entry interface at -1 deg:
Z(u) and gamma(u) against §2.5, the speed at the peak heat flux against u = 2/3, the
range against theta(u), the peak heat flux and the heat load.

The full equations: spherical non-rotating Earth with inverse-square gravity
(``dynamics = "nonrotating"``), strictly exponential atmosphere rho0 = 1.225 kg/m^3,
H = r0/900 = 7079 m (so r/H = 900 as in the closed forms), constant C_L, C_D,
Sutton–Graves heating with R_n = 1 m.

Writes ``entry_theory_vs_numeric.md`` (tables) and ``ballistic_errors.png``,
``glide_profiles.png`` into ``--out`` (default ``results/entry_theory/``)::

    python experiments/entry_theory_vs_numeric.py [--quick] [--out DIR]
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

import edla_jax  # noqa: F401  (turns on float64)
from edla_jax.theory import entry_theory as et
from edla_jax.theory.entry_theory import numeric as nm
from edla_jax.models.heating import SUTTON_GRAVES_K_EARTH
from edla_jax.simulation import STATUS_NAMES

H = nm.THEORY_SCALE_HEIGHT_M
RH = nm.THEORY_RADIUS_OVER_SCALE_HEIGHT
R0 = float(nm.theory_planet().radius_m)
MU = float(nm.theory_planet().mu_m3_s2)
G0 = MU / R0**2
RHO0 = nm.SEA_LEVEL_DENSITY_KG_M3
K_SG = SUTTON_GRAVES_K_EARTH
NOSE_M = 1.0
ENTRY_ALTITUDE_M = 120e3


def pct(num: float, ref: float) -> float:
    return 100.0 * (num / ref - 1.0)


# ---------------------------------------------------------------------------------------
# Ballistic entries
# ---------------------------------------------------------------------------------------


def ballistic_study(speeds, gammas_deg, betas) -> list[dict]:
    cases = [(v, g, b) for v in speeds for b in betas for g in gammas_deg]
    problems = [
        nm.ballistic_problem(v, np.deg2rad(g), b, altitude_entry_m=ENTRY_ALTITUDE_M, final_speed_mps=0.05 * v,
                             save_dt_s=0.25, max_time_s=3000.0, sutton_graves_k=K_SG, nose_radius_m=NOSE_M)
        for v, g, b in cases
    ]
    traj = nm.simulate_batch(nm.stack_problems(problems))
    rows = []
    for i, (v, g, b) in enumerate(cases):
        tr = nm.unstack(traj, i)
        status = STATUS_NAMES[int(tr.status)]
        hist = nm.nondimensional_history(tr, problems[i])
        gam = np.deg2rad(g)
        _, a_num, v_at_a = nm.peak_along(hist["deceleration_mps2"], hist["t_s"], hist["v_mps"])
        a_cf = float(et.ballistic_max_deceleration_mps2(v, H, gam))
        q_cf = float(et.ballistic_peak_heat_flux_W_m2(v, gam, H, b, NOSE_M, K_SG))
        v_final = float(hist["v_mps"][-1])
        Q_cf = float(et.ballistic_heat_load_J_m2(v, gam, H, b, NOSE_M, K_SG, max(v_final, 1e-6)))
        peak_param = float(et.ballistic_peak_parameter(RHO0, 1.0, 1.0, H, b, gam))
        # Share of the erf heat load (which integrates from rho = 0) that Allen–Eggers puts
        # above the 120 km start, where the simulation does not fly: heat rate ~ sqrt(rho),
        # so it is 2 sqrt(H rho_E / (pi beta |sin g|)) of the whole load.
        rho_entry = RHO0 * np.exp(-ENTRY_ALTITUDE_M / H)
        above = 2.0 * np.sqrt(H * rho_entry / (np.pi * b * abs(np.sin(gam))))
        rows.append({
            "v_E": v, "gamma_E": g, "beta": b, "status": status,
            "peak_parameter": peak_param,
            "a_num_g": a_num / 9.80665, "a_cf_g": a_cf / 9.80665, "a_err": pct(a_num, a_cf),
            "v_at_a_err": pct(v_at_a, float(et.ballistic_peak_deceleration_speed_mps(v))),
            "q_num": float(tr.peak_heat_rate_W_m2), "q_cf": q_cf, "q_err": pct(float(tr.peak_heat_rate_W_m2), q_cf),
            "Q_num": float(tr.heat_load_J_m2), "Q_cf": Q_cf, "Q_err": pct(float(tr.heat_load_J_m2), Q_cf),
            "gamma_at_peak_deg": float(np.rad2deg(hist["gamma_rad"][np.argmax(hist["deceleration_mps2"])])),
            "Q_above_entry": 100.0 * above,
        })
    return rows


# ---------------------------------------------------------------------------------------
# Glides
# ---------------------------------------------------------------------------------------


def _glide_closed_form_heat(e: float, u_entry: float, u_final: float, wing_loading: float) -> tuple[float, float]:
    """Peak heat flux (at u = 2/3) and the heat load from u_entry to u_final of the
    equilibrium glide, W/m^2 and J/m^2 (§2.7.1 with §2.3's factors, reference r0, g0)."""
    K = float(et.chapman_constant(K_SG, RHO0, np.sqrt(G0 * R0)))
    vehicle = float(et.heat_vehicle_factor(wing_loading, NOSE_M, 1.0, 1.0))
    q = float(et.heat_flux_W_m2(et.glide_altitude_variable(2 / 3, RH, e), 2 / 3,
                                et.heat_flux_planet_factor(K, RHO0, R0, H), vehicle))
    Q = float(et.heat_load_J_m2(et.glide_heat_load_bar(u_final, u_entry, RH, e),
                                et.heat_load_planet_factor(K, RHO0, R0, H, G0), vehicle))
    return q, Q


def glide_study(lift_to_drag, wing_loading=300.0, u_entry=0.95, interface_gamma_deg=-1.0):
    starts = {}
    problems, keys = [], []
    for e in lift_to_drag:
        h, v, gam = nm.equilibrium_glide_state(u_entry, e, wing_loading)
        starts[("equilibrium", e)] = (h, v, gam)
        v_if = np.sqrt(u_entry * MU / (R0 + ENTRY_ALTITUDE_M))
        starts[("interface", e)] = (ENTRY_ALTITUDE_M, v_if, np.deg2rad(interface_gamma_deg))
    for (kind, e), (h, v, gam) in starts.items():
        problems.append(nm.glide_problem(e, h, v, gam, wing_loading_kg_m2=wing_loading, final_speed_mps=800.0,
                                         max_time_s=14000.0, save_dt_s=2.0, sutton_graves_k=K_SG, nose_radius_m=NOSE_M))
        keys.append((kind, e))
    traj = nm.simulate_batch(nm.stack_problems(problems))
    rows, histories = [], {}
    for i, (kind, e) in enumerate(keys):
        tr = nm.unstack(traj, i)
        hist = nm.nondimensional_history(tr, problems[i])
        histories[kind, e] = hist
        u = hist["u"]
        # after the first pass below u = 0.9 (skips the interface's initial dive)
        band = (u > 0.2) & (u < 0.9) & (np.arange(len(u)) > np.argmax(u < 0.9))
        z_ratio = hist["z"][band] / np.asarray(et.glide_altitude_variable(u[band], RH, e))
        g_ratio = hist["gamma_rad"][band] / np.asarray(et.glide_flight_path_rad(u[band], RH, e))
        # the closed forms are referenced to where the flight starts (u_E of the run)
        u0 = float(u[0])
        k2 = int(np.argmax(u < 0.2))
        theta_cf = float(et.glide_range_rad(u[k2], u0, e))
        _, q_num, u_at_q = nm.peak_along(hist["heat_rate_W_m2"], hist["t_s"], u)
        q_cf, Q_cf = _glide_closed_form_heat(e, u0, float(u[-1]), wing_loading)
        rows.append({
            "start": kind, "E": e, "status": STATUS_NAMES[int(tr.status)],
            "z_err_max": 100 * float(np.max(np.abs(z_ratio - 1))) if band.any() else np.nan,
            "gamma_err_max": 100 * float(np.max(np.abs(g_ratio - 1))) if band.any() else np.nan,
            "u_at_qmax": u_at_q, "u_at_qmax_err": pct(u_at_q, 2 / 3),
            "q_num": q_num, "q_cf": q_cf, "q_err": pct(q_num, q_cf),
            "range_err_at_u02": pct(float(hist["range_rad"][k2]), theta_cf),
            "range_u02_deg": float(np.rad2deg(hist["range_rad"][k2])),
            "Q_err": pct(float(tr.heat_load_J_m2), Q_cf),
            # load factor in local g (the simulation's is in standard g) at u = 0.2
            "load_at_u02_err": pct(float(hist["load_factor_g"][k2]) * 9.80665 * (R0 + hist["h_m"][k2]) ** 2 / MU,
                                   float(et.glide_load_factor_g(u[k2], e))),
            "phugoid_gamma_span_deg": float(np.rad2deg(np.ptp(hist["gamma_rad"][u > 0.85]))) if (u > 0.85).any() else 0.0,
        })
    return rows, histories


# ---------------------------------------------------------------------------------------
# Report
# ---------------------------------------------------------------------------------------


def ballistic_table(rows: list[dict]) -> str:
    lines = [
        ("| v_E km/s | gamma_E deg | beta kg/m^2 | status | rho0 S C_D H/(m abs(sin g)) | peak a num g | Allen–Eggers g | "
        "err % | gamma at peak deg | v at peak err % | peak q err % | heat load err % | (erf load above 120 km %) |"),
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['v_E'] / 1e3:g} | {r['gamma_E']:g} | {r['beta']:g} | {r['status']} | {r['peak_parameter']:.3g} | "
            f"{r['a_num_g']:.3f} | {r['a_cf_g']:.3f} | {r['a_err']:+.2f} | {r['gamma_at_peak_deg']:.2f} | "
            f"{r['v_at_a_err']:+.2f} | {r['q_err']:+.2f} | {r['Q_err']:+.2f} | {r['Q_above_entry']:.2f} |"
        )
    return "\n".join(lines) + "\n"


def glide_table(rows: list[dict]) -> str:
    lines = [
        ("| start | E | status | max Z/Zbar err % (0.2<u<0.9) | max gamma err % | u at q_max | (vs 2/3) % | "
        "peak q err % | range err % at u=0.2 | heat load err % | load factor err % at u=0.2 | phugoid gamma span deg (u>0.85) |"),
        "|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r['start']} | {r['E']:g} | {r['status']} | {r['z_err_max']:.2f} | {r['gamma_err_max']:.1f} | "
            f"{r['u_at_qmax']:.3f} | {r['u_at_qmax_err']:+.2f} | {r['q_err']:+.2f} | {r['range_err_at_u02']:+.2f} | "
            f"{r['Q_err']:+.2f} | {r['load_at_u02_err']:+.2f} | {r['phugoid_gamma_span_deg']:.2f} |"
        )
    return "\n".join(lines) + "\n"


def plot_ballistic(rows: list[dict], path: Path) -> None:
    fig = Figure(figsize=(12, 4.5), dpi=120, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(1, 3)
    for (v, b), style in zip(sorted({(r["v_E"], r["beta"]) for r in rows}), ("o-", "s--", "^-", "v--")):
        sel = [r for r in rows if r["v_E"] == v and r["beta"] == b and r["status"] in ("speed_reached", "altitude_reached")]
        g = [abs(r["gamma_E"]) for r in sel]
        label = f"{v / 1e3:g} km/s, beta {b:g}"
        axes[0].plot(g, [r["a_err"] for r in sel], style, label=label)
        axes[1].plot(g, [r["v_at_a_err"] for r in sel], style, label=label)
        axes[2].plot(g, [r["Q_err"] for r in sel], style, label=label)
    for ax, title in zip(axes, ("peak deceleration", "speed at the peak", "heat load")):
        ax.axhspan(-5, 5, color="0.9")
        ax.set_xscale("log")
        ax.set_xlabel(r"$|\gamma_E|$ [deg]")
        ax.set_ylabel("full EOM vs closed form [%]")
        ax.set_ylim(-40, 40)
        ax.set_title(title)
        ax.grid(True, which="both", alpha=0.3)
    axes[0].legend(fontsize="small")
    fig.suptitle("Ballistic entry: full equations of motion vs Allen–Eggers (grey: within 5%)")
    fig.savefig(path)


def plot_glides(histories: dict, path: Path) -> None:
    fig = Figure(figsize=(12, 8), dpi=120, layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(2, 2)
    for j, kind in enumerate(("equilibrium", "interface")):
        for i, e in enumerate(sorted({k[1] for k in histories})):
            h = histories[kind, e]
            u = h["u"]
            sel = (u > 0.02) & (u < 0.99)
            axes[0, j].plot(u[sel], h["z"][sel] / np.asarray(et.glide_altitude_variable(u[sel], RH, e)), color=f"C{i}",
                            label=f"E = {e:g}")
            axes[1, j].plot(u[sel], h["gamma_rad"][sel] / np.asarray(et.glide_flight_path_rad(u[sel], RH, e)),
                            color=f"C{i}", label=f"E = {e:g}")
        axes[0, j].set_title(f"Z / Zbar(u), start: {kind}")
        axes[1, j].set_title(f"gamma / gamma(u), start: {kind}")
        for ax in axes[:, j]:
            ax.axhspan(0.95, 1.05, color="0.9")
            ax.set_xlim(1, 0)
            ax.set_ylim(0, 2)
            ax.set_xlabel("u = v^2/(g r)")
            ax.grid(True, alpha=0.3)
    axes[0, 0].legend(fontsize="small")
    fig.suptitle("Equilibrium glide: full equations of motion against §2.5 (grey: within 5%)")
    fig.savefig(path)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default="results/entry_theory", help="output folder (default: results/entry_theory)")
    parser.add_argument("--quick", action="store_true", help="a few cases only")
    args = parser.parse_args()
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    start = time.perf_counter()
    if args.quick:
        b_rows = ballistic_study((7500.0, 11000.0), (-5.0, -30.0, -90.0), (100.0,))
        g_rows, hists = glide_study((1.0, 3.0))
    else:
        b_rows = ballistic_study((7500.0, 11000.0), (-1.0, -2.0, -5.0, -10.0, -20.0, -30.0, -45.0, -60.0, -90.0), (100.0, 1000.0))
        g_rows, hists = glide_study((0.5, 1.0, 2.0, 3.0, 5.0))
    wall = time.perf_counter() - start
    text = (
        "# Entry theory vs the full equations of motion\n\n"
        "Generated by `python experiments/entry_theory_vs_numeric.py`"
        f"{' --quick' if args.quick else ''} ({wall:.0f} s). Non-rotating spherical Earth with gravity, "
        "exponential atmosphere (rho0 = 1.225 kg/m^3, H = 7079 m, r0/H = 900), constant C_L and C_D, "
        "Sutton–Graves heating (k = 1.7415e-4, R_n = 1 m), entry at 120 km. Errors are (numerical / closed form - 1).\n\n"
        "## Ballistic entries (Allen–Eggers, §2.6 and §2.7.2)\n\n"
        "Closed forms: a_max = -v_E^2 sin(gamma_E)/(2 e H), v* = v_E/sqrt(e), "
        "q_max = k sqrt(rho*/R_n) v*^3 at Z* = -sin(gamma_E) sqrt(r/H)/6, and the heat load through erf to the run's final speed "
        "(5% of v_E). `rho0 S C_D H/(m abs(sin g))` is the feasibility parameter of §2.6 (>= 1: the peak is above ground). "
        "The erf heat load integrates from rho = 0, the simulation from 120 km: the last column is the share of the closed-form "
        "load that lies above 120 km (heat rate ~ sqrt(rho) decays slowly), a bias of the comparison, not of the theory. "
        "`skip_out`: the trajectory climbed 10 km above the start (it leaves the atmosphere).\n\n"
        + ballistic_table(b_rows)
        + "\n## Equilibrium glides (§2.5 and §2.7.1), sigma = 0, constant alpha, u_E = 0.95, to 800 m/s\n\n"
        "`equilibrium`: started on the first-order glide (altitude from Zbar(0.95), gamma from gamma(0.95)); "
        "`interface`: started at 120 km with gamma = -1 deg. Z and gamma errors are the largest over 0.2 < u < 0.9 "
        "(after the first pass below u = 0.9); range, heat load and peak heat flux are referred to the run's own u_E.\n\n"
        + glide_table(g_rows)
    )
    (out / "entry_theory_vs_numeric.md").write_text(text)
    plot_ballistic(b_rows, out / "ballistic_errors.png")
    plot_glides(hists, out / "glide_profiles.png")
    print(text)
    print(f"wrote {out / 'entry_theory_vs_numeric.md'}, ballistic_errors.png, glide_profiles.png in {wall:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
