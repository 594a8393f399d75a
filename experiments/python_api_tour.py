"""A tour of the Python API: every job built in code, no file read, one line printed per job.

    python experiments/python_api_tour.py

1. the Space Shuttle maximum-crossrange reentry (Betts, *Practical Methods for Optimal
   Control*, Example 6.1): the optimal final latitude, against Betts' 34.1412 deg;
2. a 1,000-sample Monte Carlo of the Apollo 10 entry: the 99th percentile of the miss
   distance from the undispersed landing point;
3. the Saturn V-like staging optimum (§3.5): the total-to-payload mass ratio;
4. the Saturn V-like staged ascent (§3.3-3.4): the cut-off altitude.

It runs from a copy of this script alone, in an empty folder.
"""

from __future__ import annotations

import math
import time

import numpy as np

import edla_jax as ej

DEG = math.pi / 180.0


def shuttle_crossrange() -> str:
    """Betts' Example 6.1 in SI units (the benchmark's English units converted)."""
    planet = ej.Planet(radius_m=6371203.92, mu_m3_s2=3.986031954093051e14, omega_rad_s=0.0)
    vehicle = ej.Vehicle(
        mass_kg=92079.25, reference_area_m2=249.9091776,
        aero=ej.PolynomialAero(lift_coefficients=[-0.20704, 0.029244], drag_coefficients=[0.07854, -0.61592e-2, 0.621408e-3]),
        heating=ej.PolynomialAlpha(),
    )
    nodes = 30
    controls = ej.ControlSchedules(
        alpha=ej.Schedule(np.full(nodes, 20.0 * DEG), 0.0, 2000.0, -90.0 * DEG, 90.0 * DEG, interpolation="cubic"),
        bank=ej.Schedule(np.full(nodes, 45.0 * DEG), 0.0, 2000.0, -1.0 * DEG, 90.0 * DEG, interpolation="cubic"),
    )
    problem = ej.EntryProblem(
        planet=planet, atmosphere=ej.Exponential(rho0_kg_m3=1.225570827, scale_height_m=7254.24), vehicle=vehicle,
        controls=controls,
        initial_state=np.asarray([79248.0, 0.0, 0.0, 7802.88, -1.0 * DEG, 90.0 * DEG, 92079.25]),
        termination=ej.Termination(altitude_m=15000.0, speed_mps=762.0, max_time_s=4000.0),
        settings=ej.SolverSettings(dynamics="nonrotating", rtol=1e-10, atol=1e-8),
    )
    result = ej.optimise_nominal(
        problem,
        objective=ej.ObjectiveTerm("max_final_latitude"),
        constraints=ej.Constraints(final=ej.FinalConditions(altitude_m=24384.0, speed_mps=762.0,
                                                            flight_path_rad=-5.0 * DEG)),
        free=ej.FreeControls(alpha=True, bank=True, final_time=True, bounds="clip"),
        transcription=ej.Transcription("fixed_step", steps=200),
        options=ej.SolverOptions(method="sqp", constraint_tolerance=1e-5, objective_tolerance=1e-8),
        iterations=300,
    )
    latitude = math.degrees(float(result.evaluation.info.final_state[2]))
    return (f"Shuttle maximum crossrange: final latitude {latitude:.4f} deg (Betts: 34.1412 deg), "
            f"{result.status.name} after {result.iterations} iterations")


def apollo_dispersion() -> str:
    """Apollo 10's entry (Hicks, NASA TN D-6725) and a 1,000-sample dispersion of it."""
    earth = ej.planet_preset("earth")
    radius, lat = 6498270.0, -23.51457 * DEG
    # The published entry state is inertial: the equations of motion use the relative one.
    v, gamma, psi = ej.inertial_to_relative(11067.15, -6.6198381 * DEG, 71.9317 * DEG, radius, lat, earth.omega_rad_s)
    problem = ej.EntryProblem(
        planet=earth, atmosphere=ej.USSA1976(),
        vehicle=ej.Vehicle(mass_kg=5498.22, reference_area_m2=12.017,
                           aero=ej.ConstantAero(lift_coefficient=0.40815, drag_coefficient=1.2569),
                           heating=ej.SuttonGraves(k=1.7415e-4, nose_radius_m=4.69)),
        controls=ej.ControlSchedules(alpha=ej.Schedule(0.0),
                                     bank=ej.Schedule(np.radians([55.0, 65.0, 80.0, -70.0, -70.0]), 0.0, 400.0)),
        initial_state=np.asarray([radius - float(earth.radius_m), 174.24384 * DEG, lat, float(v), float(gamma),
                                  float(psi), 5498.22]),
        termination=ej.Termination(altitude_m=5683.0, speed_mps=119.67, skip_altitude_m=radius - float(earth.radius_m)
                                   + 10_000.0, max_time_s=2000.0),
        settings=ej.SolverSettings(dynamics="rotating"),
    )
    dispersion = ej.Dispersion(
        vary={
            "initial.flight_path_deg": ej.Normal(std=0.1),
            "initial.speed_mps": ej.Normal(std=5.0),
            "vehicle.mass_kg": ej.Uniform(relative_half_width=0.01),
            "vehicle.aero.drag_coefficient": ej.Normal(relative_std=0.016667),
            "vehicle.aero.lift_coefficient": ej.Normal(relative_std=0.016667),
        },
        density=ej.DensityPerturbation(sigma=0.033333, correlation_length_m=8000.0),
        seed=0,
    )
    mc = ej.monte_carlo(problem, dispersion, 1000, batch_size=1000, integrator="rk4", rk4_dt_s=4.0)
    nominal = ej.simulate_fixed_step(problem, 4.0)
    lat0, lon0 = float(nominal.final_state[2]), float(nominal.final_state[1])
    ok = mc.ok
    miss = float(earth.radius_m) * np.asarray(ej.great_circle_angle_rad(
        lat0, lon0, mc.columns["final_lat_rad"][ok], mc.columns["final_lon_rad"][ok]))
    return (f"Apollo 10 dispersion: {int(ok.sum())}/{mc.num_samples} successful samples, 99th percentile of the "
            f"miss from the undispersed landing point {np.percentile(miss, 99) / 1e3:.1f} km")


def saturn_v_staging() -> str:
    """The Saturn V-like stages (Isp 263/421/421 s; structural ratios from their masses)."""
    isp = [263.0, 421.0, 421.0]
    beta = [130000.0 / (130000.0 + 2160000.0), 40100.0 / (40100.0 + 456100.0), 13500.0 / (13500.0 + 109500.0)]
    exact = ej.lagrange_staging(9490.0, isp, beta)
    bounded = ej.gradient_staging(9490.0, isp, beta)
    # Thrust-to-weight at each ignition (F-1s and J-2s, 47 t payload): the S-II's engines
    # cannot lift the whole vehicle, so the S-IC comes back.
    limits = ej.StagingConstraints(47000.0, thrust_N=[34.0e6, 5.1e6, 1.0e6], min_thrust_to_weight=[1.15, 0.75, 0.5])
    limited = ej.gradient_staging(9490.0, isp, beta, constraints=limits)
    mu = ", ".join(f"{m:.4f}" for m in np.asarray(bounded.mass_ratios))
    mu_limited = ", ".join(f"{m:.4f}" for m in np.asarray(limited.mass_ratios))
    return (f"Saturn V-like staging: total-to-payload {float(bounded.total_to_payload):.3f} at mass ratios [{mu}] "
            f"(the Lagrange optimum is {'feasible' if bool(exact.feasible) else 'infeasible: a stage of negative mass'}); "
            f"with thrust-to-weight limits {float(limited.total_to_payload):.3f} at [{mu_limited}]")


def saturn_v_ascent() -> str:
    """The Saturn V-like ascent from Kennedy LC-39A to a 185 km circular orbit."""
    drag = ej.TableAero(alpha_deg=[0.0], mach=[0.0, 0.8, 1.0, 1.2, 1.5, 2.0, 3.0, 5.0, 10.0], lift=[[0.0] * 9],
                        drag=[[0.30, 0.35, 0.55, 0.60, 0.50, 0.40, 0.30, 0.25, 0.22]])
    stages = (
        ej.Stage(thrust_N=34.0e6, isp_s=263.0, propellant_kg=2160000.0, dry_mass_kg=130000.0, reference_area_m2=80.1,
                 coast_s=1.0, max_acceleration_g=3.9, shutdown_thrust_fraction=0.8, limit_mode="shutdown"),
        ej.Stage(thrust_N=5.1e6, isp_s=421.0, propellant_kg=456100.0, dry_mass_kg=40100.0, reference_area_m2=80.1,
                 coast_s=1.0),
        ej.Stage(thrust_N=1.0e6, isp_s=421.0, propellant_kg=109500.0, dry_mass_kg=13500.0, reference_area_m2=34.2),
    )
    pitch = ej.Schedule(np.radians([-6.985650122396605, 8.11571273135671, 16.048394947464814, 13.617204253840297,
                                    15.782961126579501]), 165.0, 720.0, -45.0 * DEG, 45.0 * DEG)
    problem = ej.AscentProblem(
        planet=ej.planet_preset("earth"), atmosphere=ej.USSA1976(), aero=drag, stages=stages, payload_kg=47000.0,
        guidance=ej.Guidance(vertical_rise_s=20.0, kick_rad=0.25 * DEG, pitch=pitch),
        initial_state=np.asarray([0.0, -80.6 * DEG, 28.6 * DEG, 0.0, 90.0 * DEG, 72.0 * DEG, 0.0]),
        settings=ej.AscentSettings(dynamics="rotating", cutoff="orbit", max_dynamic_pressure_Pa=40000.0,
                                   max_acceleration_g=4.5),
    )
    traj = ej.simulate_ascent(problem)
    return (f"Saturn V-like ascent: {ej.AscentStatus(int(traj.status)).name} at {float(traj.final_state[0]) / 1e3:.2f} km "
            f"after {float(traj.t_final_s):.1f} s")


def main() -> None:
    for job in (shuttle_crossrange, apollo_dispersion, saturn_v_staging, saturn_v_ascent):
        start = time.perf_counter()
        line = job()
        print(f"{line} [{time.perf_counter() - start:.1f} s]", flush=True)


if __name__ == "__main__":
    main()
