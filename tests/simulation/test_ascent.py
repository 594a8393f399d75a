"""Staged ascent (§3.3-3.4): closed forms against the integration, the Δv budget, gradients,
the shipped configs and the two commands."""

import json
import math
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from edla_jax.simulation import ascent as A
from edla_jax.simulation import AscentStatus
from edla_jax.theory import bounded_lagrange_staging, rocket
from edla_jax.models.aero import ConstantAero
from edla_jax.jobs import run_ascent, run_staging
from edla_jax.config import load_ascent_config, parse_ascent_config
from edla_jax.models.atmosphere import Vacuum
from edla_jax.cli import main
from edla_jax.config import ConfigError
from edla_jax.models.constants import G0_STANDARD_MPS2 as G0
from edla_jax.models.planet import Planet

CONFIGS = Path(__file__).resolve().parents[2] / "configs"
# Free space: no gravity (mu = 0), no atmosphere. The radius only sets the frame.
FREE_SPACE = Planet(radius_m=6.4e6, mu_m3_s2=0.0, omega_rad_s=0.0)

@eqx.filter_jit
def _fly(problem):
    traj = A.simulate_ascent(problem)
    return traj, A.delta_v_budget(problem, traj)


def _free_space_problem(stages, v0=100.0, gamma0=0.3, rise_s=0.0):
    return A.AscentProblem(
        planet=FREE_SPACE, atmosphere=Vacuum(), aero=ConstantAero(0.0, 0.0), stages=tuple(stages),
        payload_kg=jnp.asarray(1500.0), guidance=A.Guidance(vertical_rise_s=rise_s),
        initial_state=jnp.array([0.0, 0.0, 0.0, v0, gamma0, 1.0, 0.0]),
        settings=A.AscentSettings(dynamics="nonrotating", rtol=1e-11, atol=1e-11, points_per_segment=20),
    )


STAGES = (
    A.Stage(thrust_N=9.0e5, isp_s=290.0, propellant_kg=40_000.0, dry_mass_kg=4_000.0, reference_area_m2=5.0, coast_s=4.0),
    A.Stage(thrust_N=2.0e5, isp_s=350.0, propellant_kg=9_000.0, dry_mass_kg=1_000.0, reference_area_m2=5.0, coast_s=2.0),
    A.Stage(thrust_N=4.0e4, isp_s=440.0, propellant_kg=2_000.0, dry_mass_kg=300.0, reference_area_m2=5.0,
            limit_mode="throttle", max_acceleration_g=1.5),
)


@pytest.fixture(scope="module")
def free_flight():
    problem = _free_space_problem(STAGES)
    return problem, *_fly(problem)


def test_free_space_staged_flight_reproduces_tsiolkovsky(free_flight):
    _problem, traj, budget = free_flight
    # Sum of g0 Isp_i log mu_i from the stage masses alone (independent of the integration).
    stack = 1500.0 + sum(s.propellant_kg + s.dry_mass_kg for s in STAGES)
    expected = 0.0
    for s in STAGES:
        expected += G0 * float(s.isp_s) * math.log(float(stack / (stack - s.propellant_kg)))
        stack -= float(s.propellant_kg + s.dry_mass_kg)
    gained = float(traj.final_state[A.V]) - 100.0
    # Tolerance: the integration runs at rtol 1e-11; 1e-8 leaves room for 10^3 steps.
    assert gained == pytest.approx(expected, rel=1e-8)
    assert float(budget.characteristic_mps) == pytest.approx(expected, rel=1e-12)
    assert float(budget.thrust_integral_mps) == pytest.approx(expected, rel=1e-8)
    assert float(traj.final_state[A.MASS]) == pytest.approx(1500.0 + 300.0, rel=1e-10)
    assert traj.status == AscentStatus.burnout


def test_separation_drops_mass_without_a_reaction(free_flight):
    _, traj, _ = free_flight
    seg = traj.segments
    ys = np.asarray(traj.state)
    for k in np.flatnonzero(np.asarray(seg.drop_kg) > 0):
        # Speed continuous across the separation, mass down by the dry mass.
        assert ys[k + 1, 0, A.V] == pytest.approx(ys[k, -1, A.V], rel=1e-14)
        assert ys[k, -1, A.MASS] - ys[k + 1, 0, A.MASS] == pytest.approx(float(seg.drop_kg[k]), rel=1e-12)
        # A coast keeps the speed in free space.
        assert ys[k, 0, A.V] == pytest.approx(ys[k, -1, A.V], rel=1e-12)


def test_throttled_burn_time_matches_its_closed_form(free_flight):
    _, traj, _ = free_flight
    # Last stage (T/m = 1.07 g at ignition, 2.3 g at burnout at full thrust): full thrust
    # until T/m = n g0 at m_s = T/(n g0), then T = n g0 m, so
    # m = m_s exp(-n t / Isp): t = (m0 - m_s) g0 Isp / T + (Isp / n) log(m_s / m_bo).
    m0 = 1500.0 + 2300.0
    m_bo = m0 - 2000.0
    n = 1.5
    m_s = 4.0e4 / (n * G0)
    assert m_bo < m_s < m0
    expected = (m0 - m_s) * G0 * 440.0 / 4.0e4 + 440.0 / n * math.log(m_s / m_bo)
    k = int(np.flatnonzero(np.asarray(traj.segments.stage) == 2)[0])
    duration = float(traj.segment_end_s[k] - traj.segment_start_s[k])
    assert duration == pytest.approx(expected, rel=1e-8)


@pytest.mark.slow
def test_vertical_burn_in_free_space_gives_the_burnout_range():
    # One stage from rest, held vertical for the whole burn: the height gained is
    # the burnout range of §3.2.4, the speed is g0 Isp log(Lambda).
    stage = A.Stage(thrust_N=3.0e5, isp_s=320.0, propellant_kg=15_000.0, dry_mass_kg=2_000.0, reference_area_m2=1.0)
    problem = _free_space_problem([stage], v0=0.0, gamma0=0.5 * math.pi, rise_s=1e4)
    traj, _ = _fly(problem)
    m0 = 1500.0 + 17_000.0
    big_lambda = m0 / (m0 - 15_000.0)
    tw0 = 3.0e5 / (G0 * m0)
    # The rise ends at burnout: its segment holds the whole burn.
    y_burnout = np.asarray(traj.state)[0, -1]
    assert y_burnout[A.H] == pytest.approx(float(rocket.burnout_range_m(320.0, tw0, big_lambda)), rel=1e-8)
    assert y_burnout[A.V] == pytest.approx(G0 * 320.0 * math.log(big_lambda), rel=1e-9)
    assert float(traj.segment_end_s[0]) == pytest.approx(float(rocket.burnout_time_s(320.0, tw0, big_lambda)), rel=1e-12)


def test_throttled_vertical_rise_lasts_the_throttled_burn():
    # A rise longer than a throttled stage's burn ends at its burnout, which the throttle
    # delays beyond the full-thrust burn time: T = min(T_max, n g0 m) in the rise too.
    stage = A.Stage(thrust_N=3.0e5, isp_s=320.0, propellant_kg=15_000.0, dry_mass_kg=2_000.0, reference_area_m2=1.0,
                    limit_mode="throttle", max_acceleration_g=3.0)
    problem = _free_space_problem([stage], v0=0.0, gamma0=0.5 * math.pi, rise_s=1e4)
    settings = A.AscentSettings(dynamics="nonrotating", rtol=1e-11, atol=1e-11, points_per_segment=20,
                                max_acceleration_g=3.0 * (1 + 1e-9))
    traj, _ = _fly(eqx.tree_at(lambda p: p.settings, problem, settings))
    m0 = 1500.0 + 17_000.0
    m_bo = m0 - 15_000.0
    n = 3.0
    m_s = 3.0e5 / (n * G0)
    assert m_bo < m_s < m0
    expected = (m0 - m_s) * G0 * 320.0 / 3.0e5 + 320.0 / n * math.log(m_s / m_bo)
    assert float(traj.segment_end_s[0]) == pytest.approx(expected, rel=1e-12)
    # The throttled burn after it starts at the burnout mass to the integration's accuracy
    # and ends on its event at once.
    assert float(traj.t_final_s) == pytest.approx(expected, rel=1e-9)
    y = np.asarray(traj.state)[0, -1]
    assert y[A.MASS] == pytest.approx(m_bo, rel=1e-9)
    assert y[A.V] == pytest.approx(G0 * 320.0 * math.log(m0 / m_bo), rel=1e-9)
    # The throttle held T/m at n g0 (8.7 g at burnout unthrottled): no excess over it.
    assert float(traj.final_state[A.ACC_EXCESS]) == 0.0
    assert traj.status == AscentStatus.burnout


@pytest.fixture(scope="module")
def lunar():
    cfg = load_ascent_config(CONFIGS / "lunar_ascent.toml")
    return run_ascent(cfg)


def test_lunar_ascent_budget_closes_and_reaches_orbit(lunar):
    b = lunar.summary["delta_v_budget"]
    assert b["closure_error_fraction"] < 1e-6
    assert b["drag_loss_mps"] == 0.0 and b["rotation_mps"] == pytest.approx(0.0, abs=1e-9)
    assert lunar.summary["status"] == "orbit_cutoff"


@pytest.mark.slow
def test_gradient_of_the_final_state_matches_central_differences(lunar):
    problem = eqx.tree_at(lambda p: p.settings, lunar.problem,
                          A.AscentSettings(dynamics="nonrotating", rtol=1e-11, atol=1e-11, points_per_segment=0, cutoff="orbit"))

    def final(kick_rad, pitch_rad):
        p = eqx.tree_at(lambda p: (p.guidance.kick_rad, p.guidance.pitch.values_rad), problem, (kick_rad, pitch_rad))
        y = A.simulate_ascent(p).final_state
        return jnp.stack([y[A.H] / 1e3, y[A.GAMMA], y[A.MASS] / 1e3])

    k0, p0 = problem.guidance.kick_rad, problem.guidance.pitch.values_rad
    jac = eqx.filter_jit(jax.jacrev(final, argnums=(0, 1)))(k0, p0)
    f = eqx.filter_jit(final)
    h = 1e-6
    fd_kick = (f(k0 + h, p0) - f(k0 - h, p0)) / (2 * h)
    # The cut-off time moves with the parameters (an event): the derivative includes it.
    # Central differences at h = 1e-6 rad: truncation ~h^2 and rounding ~1e-11/h relative
    # (rtol 1e-11 integration), both far below 1e-6; the solver steps onto the pitch
    # program's kinks, so the difference quotient does not see step changes across them.
    np.testing.assert_allclose(jac[0], fd_kick, rtol=1e-6, atol=1e-9)
    e = jnp.zeros_like(p0).at[1].set(h)
    fd_node = (f(k0, p0 + e) - f(k0, p0 - e)) / (2 * h)
    np.testing.assert_allclose(jac[1][:, 1], fd_node, rtol=1e-6, atol=1e-9)


@pytest.fixture(scope="module")
def saturn():
    return run_ascent(load_ascent_config(CONFIGS / "saturn_v.toml"))


def test_saturn_v_budget_closes_and_is_of_the_notes_order(saturn):
    s, b = saturn.summary, saturn.summary["delta_v_budget"]
    assert s["status"] == "orbit_cutoff"
    assert b["closure_error_fraction"] < 0.005
    # Notes' table (§3.4.3): characteristic 9-10.5 km/s, gravity loss 1.8-2.4 km/s,
    # drag about 60 m/s (0.5-0.6 %). Gained is the speed relative to the rotating Earth
    # (about 0.4 km/s below the inertial orbital speed at 28.6 deg, 72 deg azimuth).
    assert 9000.0 < b["characteristic_mps"] < 10500.0
    assert 1000.0 < b["gravity_loss_mps"] < 2400.0
    assert 20.0 < b["drag_loss_mps"] < 0.01 * b["characteristic_mps"]
    assert s["orbit"]["inertial_speed_mps"] == pytest.approx(s["orbit"]["circular_speed_mps"], rel=1e-6)
    assert abs(s["final_altitude_m"] / 1e3 - 185.0) < 5.0
    assert abs(s["final_flight_path_deg"]) < 0.5
    # The S-IC's centre engine goes out at 3.9 g; T/m stays below it after (3.5 g at burnout).
    assert s["peak_acceleration_g"] <= 3.9 * (1 + 1e-9)


@pytest.mark.slow  # an optimised ascent of its own; the Saturn V and lunar ascents run by default
def test_two_stage_reaches_its_orbit_within_its_limits():
    cfg = load_ascent_config(CONFIGS / "two_stage_200km.toml")
    result = run_ascent(cfg)
    s, b = result.summary, result.summary["delta_v_budget"]
    assert b["closure_error_fraction"] < 0.005
    assert s["status"] == "orbit_cutoff"
    # The shipped (optimised) kick and pitch program reach the target: 200 km, gamma = 0,
    # circular speed (the cut-off event), before the upper stage's propellant runs out.
    assert abs(s["final_altitude_m"] / 1e3 - 200.0) < 0.05
    assert abs(s["final_flight_path_deg"]) < 0.01
    assert s["orbit"]["inertial_speed_mps"] == pytest.approx(s["orbit"]["circular_speed_mps"], rel=1e-9)
    assert s["orbit"]["eccentricity"] < 1e-5
    assert s["propellant_remaining_kg"] > 0.0
    # ... and respect the config's own limits: max q <= 35 kPa (34.95 kPa at the saved
    # points: the optimum touches the limit), T/m <= 4 g by the throttle (the saved points
    # resolve it to rounding) and so under the 4.5 g of [constraints].
    limits = cfg.constraints
    assert limits.max_dynamic_pressure_Pa == 35_000.0 and limits.max_acceleration_g == 4.5
    assert s["peak_dynamic_pressure_Pa"] <= limits.max_dynamic_pressure_Pa
    # Between the saved points too: the integral of the squared relative excess over the
    # limit is what the optimiser's penalty weighs, so at an optimum that touches the
    # limit it is small, not zero: below 1e-6 s bounds the excess to 0.1 % of 35 kPa
    # held for a second (measured 5.9e-7 s).
    assert result.problem.settings.max_dynamic_pressure_Pa == 35_000.0
    assert float(result.trajectory.final_state[A.Q_EXCESS]) < 1e-6
    assert float(result.trajectory.final_state[A.ACC_EXCESS]) == 0.0
    assert s["peak_acceleration_g"] <= 4.0 * (1 + 1e-9)
    assert s["peak_sensed_acceleration_g"] <= limits.max_acceleration_g


@pytest.fixture(scope="module")
def saturn_staging():
    return run_staging(load_ascent_config(CONFIGS / "staging_saturn_v.toml")).summary


def _without_limits(path):
    import tomllib

    data = tomllib.loads(path.read_text())
    for stage in data["stages"]:
        stage.pop("min_thrust_to_weight", None)
    return parse_ascent_config(data, str(path))


def test_staging_headline_is_the_best_feasible_design(saturn_staging):
    summary = saturn_staging
    design = summary["design"]
    for key in ("mass_ratios", "stage_to_payload", "total_to_payload", "lagrange_multiplier_s_m", "stage_masses_kg"):
        assert key in summary and key in summary["methods"]["lagrange"]
        assert summary[key] == design[key]  # the top-level keys are the design's
    assert summary["methods"]["closed_form"]["form"] == "not_applicable"
    # The shipped config's design is feasible and, with its thrust-to-weight limits, keeps
    # the S-IC (a positive first stage) with every limit met and the S-II's binding.
    assert summary["feasible"] and design["feasible"] and design["method"] == "gradient"
    assert design["mass_ratios"][0] > 1.1 and min(design["stage_masses_kg"]) > 0
    assert all(row["met"] for row in design["limits"])
    assert [row["binding"] for row in design["limits"]] == [False, True, False]
    assert design["thrust_to_weight_at_ignition"][1] == pytest.approx(0.75, rel=1e-6)
    # The unconstrained Lagrange optimum is a reference, labelled infeasible (a negative S-IC).
    ref = summary["lagrange"]
    assert not ref["feasible"] and "S-IC has negative mass" in ref["label"] and ref["stage_masses_kg"][0] < 0
    assert "unconstrained Lagrange optimum is infeasible" in summary["note"]


def test_the_staging_design_does_not_follow_a_rounding_level_change_of_the_inputs(saturn_staging):
    """The design above, from the delta-v or the payload changed by a relative 1e-12: the
    same limits met and binding, and the mass ratios and the thrust-to-weight ratios
    within the 1e-6 (relative) that the tests assert."""
    import tomllib

    from helpers import ROUNDING, assert_rounding_robust, perturbed

    path = CONFIGS / "staging_saturn_v.toml"

    def run(change):
        data = tomllib.loads(path.read_text())
        key, relative = change
        data["staging"][key] = perturbed(data["staging"][key], relative)
        return run_staging(parse_ascent_config(data, str(path))).summary

    def quantities(summary):
        d = summary["design"]
        return {"mass_ratios": d["mass_ratios"], "thrust_to_weight": d["thrust_to_weight_at_ignition"]}

    def check(summary):
        d = summary["design"]
        assert summary["feasible"] and d["method"] == "gradient" and all(row["met"] for row in d["limits"])
        assert [row["binding"] for row in d["limits"]] == [False, True, False]
        assert d["thrust_to_weight_at_ignition"][1] == pytest.approx(0.75, rel=1e-6)

    d = saturn_staging["design"]
    tol = {"mass_ratios": 1e-6 * max(d["mass_ratios"]), "thrust_to_weight": 1e-6 * max(d["thrust_to_weight_at_ignition"])}
    assert_rounding_robust(run, [("delta_v_mps", ROUNDING), ("payload_kg", -ROUNDING)], quantities, tol,
                           reference=saturn_staging, check=check)


def test_staging_without_thrust_limits_drops_the_first_stage():
    # The ideal-delta-v model alone: the bounded optimum flies two hydrogen stages, the
    # exact optimum of the box (every subset of kept stages solved by Lagrange).
    summary = run_staging(_without_limits(CONFIGS / "staging_saturn_v.toml")).summary
    exact = bounded_lagrange_staging(9490.0, summary["isp_s"], summary["structural_ratio"])
    assert summary["feasible"] and summary["design"]["method"] == "gradient"
    assert summary["mass_ratios"][0] == pytest.approx(1.0, abs=1e-6) and "limits" not in summary["design"]
    assert summary["total_to_payload"] == pytest.approx(float(exact.total_to_payload), rel=1e-6)


def test_staging_runs_the_gradient_method_for_the_design_when_no_listed_method_is_feasible():
    cfg = load_ascent_config(CONFIGS / "staging_saturn_v.toml")
    data = cfg.model_dump(exclude_none=True)
    data["staging"]["methods"] = ["lagrange"]
    summary = run_staging(parse_ascent_config(data, "x.toml")).summary
    assert summary["design"]["method"] == "gradient" and summary["feasible"]
    assert "run_for" in summary["methods"]["gradient"] and not summary["methods"]["lagrange"]["feasible"]


def test_staging_with_limits_no_design_meets_is_labelled_infeasible():
    cfg = load_ascent_config(CONFIGS / "staging_saturn_v.toml")
    data = cfg.model_dump(exclude_none=True)
    for stage in data["stages"]:  # three 10 t stages cannot give a 47 t payload 9.49 km/s
        stage["max_gross_mass_kg"] = 10e3
    summary = run_staging(parse_ascent_config(data, "x.toml")).summary
    assert not summary["feasible"] and summary["note"].startswith("no feasible design")
    assert "delta-v" in summary["design"]["label"] and "S-II max_gross_mass_kg" in summary["design"]["label"]


def test_staging_feasible_lagrange_optimum_is_the_design():
    data = {"staging": {"delta_v_mps": 9300.0, "payload_kg": 1000.0},
            "stages": [{"isp_s": x, "structural_ratio": b} for x, b in ((300.0, 0.08), (350.0, 0.10), (420.0, 0.12))]}
    summary = run_staging(parse_ascent_config(data, "x.toml")).summary
    assert summary["design"]["method"] == "lagrange" and summary["feasible"] and summary["lagrange"]["feasible"]
    assert "note" not in summary and "label" not in summary["lagrange"]


def test_staging_limit_config_errors_name_the_key(tmp_path):
    from edla_jax.config import require_staging

    stage = {"isp_s": 300.0, "structural_ratio": 0.1}
    with pytest.raises(ConfigError, match=r"staging\.payload_kg"):
        require_staging(parse_ascent_config({"staging": {"delta_v_mps": 5000.0}, "stages": [dict(stage, min_gross_mass_kg=1.0)]}, "x.toml"))
    with pytest.raises(ConfigError, match=r"stages\[0\]\.thrust_N"):
        require_staging(parse_ascent_config({"staging": {"delta_v_mps": 5000.0, "payload_kg": 10.0},
                                             "stages": [dict(stage, min_thrust_to_weight=1.2)]}, "x.toml"))
    with pytest.raises(ConfigError, match=r"stages\.0\.min_thrust_to_weight.*<= max_thrust_to_weight"):
        parse_ascent_config({"stages": [dict(stage, min_thrust_to_weight=2.0, max_thrust_to_weight=1.0)]}, "x.toml")
    with pytest.raises(ConfigError, match=r"stages\.0\.min_gross_mass_kg"):
        parse_ascent_config({"stages": [dict(stage, min_gross_mass_kg=-1.0)]}, "x.toml")
    path = tmp_path / "no_thrust.toml"
    path.write_text((CONFIGS / "staging_saturn_v.toml").read_text().replace("thrust_N = 5.1e6", ""))
    out = tmp_path / "out"
    assert main(["staging", str(path), "--out", str(out)]) == 2
    assert not out.exists()


def test_config_errors_are_one_line_and_name_the_key(tmp_path):
    base = {"stages": [{"isp_s": 300.0, "structural_ratio": 0.1}]}
    with pytest.raises(ConfigError, match="staging"):
        from edla_jax.config import require_staging

        require_staging(parse_ascent_config(base, "x.toml"))
    bad = {"stages": [{"isp_s": 300.0, "limit": "throttle"}]}
    with pytest.raises(ConfigError, match=r"stages\.0\.max_acceleration_g"):
        parse_ascent_config(bad, "x.toml")
    with pytest.raises(ConfigError, match=r"stages\.0\.isp_sp.*did you mean 'isp_s'"):
        parse_ascent_config({"stages": [{"isp_sp": 300.0}]}, "x.toml")
    text = (CONFIGS / "lunar_ascent.toml").read_text().replace("thrust_N = 15600.0\n", "")
    path = tmp_path / "no_thrust.toml"
    path.write_text(text)
    out = tmp_path / "out"
    assert main(["ascent", str(path), "--out", str(out)]) == 2
    assert not out.exists()


def test_cli_staging_writes_summary_and_plots(tmp_path, capsys):
    out = tmp_path / "staging"
    assert main(["staging", str(CONFIGS / "staging_saturn_v.toml"), "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert len(summary["mass_ratios"]) == 3 and summary["feasible"]
    assert (out / "staging_stage_masses.png").stat().st_size > 0
    printed = capsys.readouterr().out
    assert "design (gradient)" in printed and "reference, the unconstrained Lagrange optimum" in printed


def test_cli_ascent_writes_trajectory_summary_and_plots(tmp_path, lunar):
    out = tmp_path / "ascent"
    assert main(["ascent", str(CONFIGS / "lunar_ascent.toml"), "--out", str(out), "--format", "parquet,netcdf"]) == 0
    data = np.load(out / "trajectory.npz")
    for name in ("t_s", "h_m", "v_mps", "gamma_rad", "m_kg", "acceleration_g", "dynamic_pressure_Pa"):
        assert name in data.files
    # The same points as a tidy table (tests/io/test_ascent_table.py checks the formats).
    rows = np.loadtxt(out / "trajectory.csv", delimiter=",", skiprows=1)
    assert rows.shape[0] == data["t_s"].size
    np.testing.assert_array_equal(rows[:, 0], data["t_s"])
    assert (out / "trajectory.parquet").stat().st_size > 0 and (out / "trajectory.nc").stat().st_size > 0
    summary = json.loads((out / "summary.json").read_text())
    for key in ("characteristic_mps", "gravity_loss_mps", "drag_loss_mps", "steering_loss_mps", "gained_mps"):
        assert key in summary["delta_v_budget"]
    for name in ("ascent_time_histories.png", "ascent_delta_v_budget.png"):
        assert (out / name).stat().st_size > 0


def _lunar_ascent_optimum(change=None):
    """The lunar ascent optimised from an untuned start (kick 8 deg, zero pitch nodes),
    the start's kick or payload changed by ``change`` = (what, relative) (None: as is)."""
    from edla_jax.config import build_ascent_problem, build_ascent_target
    from edla_jax.optimise import optimise_ascent

    cfg = load_ascent_config(CONFIGS / "lunar_ascent.toml")
    problem = build_ascent_problem(cfg)
    kick, payload = math.radians(8.0), float(problem.payload_kg)
    if change is not None:
        what, relative = change
        kick, payload = (kick * (1 + relative), payload) if what == "kick" else (kick, payload * (1 + relative))
    start = eqx.tree_at(
        lambda p: (p.guidance.kick_rad, p.guidance.pitch.values_rad, p.payload_kg), problem,
        (jnp.asarray(kick), jnp.zeros_like(problem.guidance.pitch.values_rad), jnp.asarray(payload)),
    )
    result = optimise_ascent(start, build_ascent_target(cfg), free=("kick", "pitch"), outer_iterations=4, inner_iterations=15)
    traj, _ = _fly(result.problem)
    return result, traj


def _check_lunar_ascent(result, traj):
    y = traj.final_state
    assert traj.status == AscentStatus.orbit_cutoff
    assert abs(float(y[A.H]) - 18_000.0) < 50.0  # 5e-3 of the scaled residual
    assert abs(math.degrees(float(y[A.GAMMA]))) < 0.05
    # Cut off before the propellant ran out: the optimum keeps a margin.
    stage = result.problem.stages[-1]
    assert float(y[A.MASS]) > float(result.problem.payload_kg + stage.dry_mass_kg)


@pytest.mark.slow
def test_optimiser_reaches_the_lunar_target_from_an_untuned_start():
    # About a minute of compilation and 60 Levenberg-Marquardt steps: deselected by default
    # (experiments/ascent_optimisation.py measures the same on the Saturn V-like case).
    _check_lunar_ascent(*_lunar_ascent_optimum())


@pytest.mark.slow
def test_the_lunar_ascent_optimum_does_not_follow_a_rounding_level_change_of_the_start():
    """A relative 1e-12 on the start's kick or on the payload: the same assertions hold,
    and the cut-off altitude and flight-path angle move by less than a tenth of their
    tolerances (5 m, 0.005 deg)."""
    from helpers import ROUNDING, assert_rounding_robust

    def quantities(run):
        y = run[1].final_state
        return {"h_m": float(y[A.H]), "gamma_deg": math.degrees(float(y[A.GAMMA]))}

    assert_rounding_robust(_lunar_ascent_optimum, [("kick", ROUNDING), ("payload", -ROUNDING)], quantities,
                           {"h_m": 5.0, "gamma_deg": 0.005}, check=lambda run: _check_lunar_ascent(*run))
