"""The optimiser: a problem with a known answer, non-finite handling, the CLI command
(files, checkpoints and --resume, bad input), and (slow) the Shuttle benchmark."""

import csv
import json
import math
from pathlib import Path

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import ROUNDING, assert_a_nan_iterate_stops_with_the_best, assert_rounding_robust, perturbed

from edla_jax.cli import main
from edla_jax.config import (
    ConfigError,
    build_problem,
    load_config,
    optimisation_of,
    parse_config,
    read_optimise_tables,
    read_toml,
)
from edla_jax.jobs import run_optimise
from edla_jax.optimise.solvers import driver
from edla_jax.simulation import simulate
from summary_conventions import check_final, check_peaks_in_flight, check_summary

ROOT = Path(__file__).resolve().parents[2]
GLIDE = ROOT / "tests" / "data" / "glide_max_range.toml"


@pytest.fixture(scope="module")
def glide_config():
    return load_config(GLIDE)


@pytest.fixture(scope="module")
def zero_bank_range(glide_config):
    """The known answer: the range of the same glide at zero bank, by the adaptive solver
    (a different integrator from the optimiser's fixed-step RK4), ending on the
    altitude event at the terminal altitude."""
    problem = build_problem(glide_config)
    problem = eqx.tree_at(lambda p: p.controls.bank.values_rad, problem, jnp.zeros(4))
    traj = jax.jit(simulate)(problem)
    lat, lon = float(traj.final_state[2]), float(traj.final_state[1])
    angle = math.acos(math.cos(lat) * math.cos(lon))  # from (0, 0)
    return angle * float(problem.planet.radius_m), traj


@pytest.fixture(scope="module")
def glide_result(glide_config):
    return run_optimise(glide_config)


def test_sqp_reaches_the_known_maximum_range(glide_result, zero_bank_range):
    expected_m, _ = zero_bank_range
    o = glide_result.summary["optimisation"]
    assert o["status"] == "converged", o
    # Range: the fixed-step RK4 (200 steps of ~5.5 s) against the adaptive solver at
    # rtol 1e-10; their difference is the RK4 truncation error, ~1e-7 of the range. The
    # optimum is flat (range ~ R0 (1 - k sigma^2)), so a bank of 0.5 deg costs < 1e-6.
    got_m = glide_result.summary["downrange_m"]
    assert abs(got_m - expected_m) / expected_m < 2e-6, (got_m, expected_m)
    bank = glide_result.controls["bank_nodes_deg"]
    assert np.max(np.abs(bank)) < 0.5, bank
    # Chapter 2's equilibrium-glide range, R = (L/D)(r/2) ln[(1 - v_f^2/(g r)) /
    # (1 - v_0^2/(g r))], with the flight's own final speed: the glide starts 1 deg
    # below equilibrium and its phugoid is lightly damped, so within 10 %.
    r = 6371000.0 + 0.5 * (60000.0 + 25000.0)
    g = 3.986004418e14 / r ** 2
    v0, vf = 5000.0, glide_result.summary["final_speed_mps"]
    equilibrium = 2.0 * r / 2.0 * math.log((1 - vf ** 2 / (g * r)) / (1 - v0 ** 2 / (g * r)))
    assert abs(got_m - equilibrium) / equilibrium < 0.10, (got_m, equilibrium)


def _config_with(path, change, edit=None):
    """The config file ``path`` read as a table, ``edit(table)`` applied, then ``change`` =
    (path of keys, relative) applied to a number or a list of numbers of it (None:
    unchanged)."""
    data = read_toml(path)
    if edit is not None:
        edit(data)
    if change is not None:
        keys, relative = change
        table = data
        for key in keys[:-1]:
            table = table[key]
        value = perturbed(table[keys[-1]], relative)
        table[keys[-1]] = value.tolist() if isinstance(value, np.ndarray) else value
    return parse_config(data, str(path))


def _glide_with(change, edit=None):
    return _config_with(GLIDE, change, edit)


def _glide_quantities(result):
    s = result.summary
    return {"objective": s["optimisation"]["objective"], "t_final_s": s["optimisation"]["t_final_s"],
            "downrange_m": s["downrange_m"], "bank_nodes_deg": result.controls["bank_nodes_deg"]}


#: A rounding-level change of the guess and of the entry state (another CPU's rounding).
GLIDE_CHANGES = [(("controls", "bank_deg", "values"), ROUNDING), (("initial", "speed_mps"), -ROUNDING),
                 (("initial", "flight_path_deg"), ROUNDING)]


def test_the_glide_optimum_does_not_follow_a_rounding_level_change_of_the_inputs(glide_result, zero_bank_range):
    """The SQP converges (its objective_tolerance is 1e-10), so a relative 1e-12 on the
    guess or the entry state moves the optimum by far less than the tolerances the tests
    above assert: 1e-6 in the objective, 1e-6 of the final time and the range, and the
    bank within 0.5 deg of zero (here to within 0.05 deg of the unperturbed nodes)."""
    expected_m, _ = zero_bank_range

    def run(change):
        return run_optimise(_glide_with(change))

    def check(result):
        assert result.summary["optimisation"]["status"] == "converged", result.summary["optimisation"]
        assert abs(result.summary["downrange_m"] - expected_m) / expected_m < 2e-6
        assert np.max(np.abs(result.controls["bank_nodes_deg"])) < 0.5

    s = glide_result.summary
    tol = {"objective": 1e-6, "t_final_s": 1e-6 * s["optimisation"]["t_final_s"], "downrange_m": 1e-6 * s["downrange_m"],
           "bank_nodes_deg": 0.05}
    assert_rounding_robust(run, GLIDE_CHANGES, _glide_quantities, tol, reference=glide_result, check=check)


def test_the_figures_data_of_a_result_holds_no_jax_array(glide_result):
    # What a console run hands its figure helper, which never imports JAX: NumPy and
    # Python values only (tests/plots/test_figure_helper.py draws it in such a process).
    from edla_jax.plots.optimise_data import figure_data

    leaves = jax.tree_util.tree_leaves(figure_data(glide_result))
    assert leaves and not any(isinstance(leaf, jax.Array) for leaf in leaves)


def test_the_optimise_summary_follows_the_conventions(glide_result):
    """The checks of tests/io/test_summary_conventions.py on the command's summary, on the
    glide run the tests above share."""
    check_summary(glide_result.summary)
    check_final(glide_result.summary)
    check_peaks_in_flight(glide_result.summary, glide_result.arrays)


def test_terminal_condition_met_by_the_dense_resimulation(glide_result):
    check = glide_result.summary["optimisation"]["dense_check"]
    # The default check is the RK4 flight at an eighth of the optimiser's step
    # (tests/optimise/test_dense_check.py: it ends where the adaptive solve ends, to its
    # step error). It ends on the altitude event, located inside the step, so h is met
    # exactly; the time and position agree with the optimiser's flight to its truncation
    # error.
    assert check["method"] == "rk4"
    t_f, steps = glide_result.summary["optimisation"]["t_final_s"], 200
    assert 0.9 * t_f / steps / 8 < check["dt_s"] <= t_f / steps / 8
    assert abs(check["final_altitude_m_error"]) < 1e-6
    assert glide_result.summary["status"] == "altitude_reached"
    assert abs(glide_result.summary["t_final_s"] - glide_result.summary["optimisation"]["t_final_s"]) < 0.05


def test_history_and_controls(glide_result):
    header = glide_result.history_header
    for column in ("iteration", "objective", "worst_violation", "grad_norm", "wall_time_s",
                   "violation_final_altitude_m"):
        assert column in header
    rows = np.asarray(glide_result.history)
    assert rows.shape[0] == glide_result.summary["optimisation"]["iterations"]
    assert np.all(np.diff(rows[:, header.index("wall_time_s")]) >= 0)
    assert np.all(np.isfinite(rows[:, header.index("objective")]))
    c = glide_result.controls
    assert c["bank_nodes_deg"].shape == (4,) and float(c["t_final_s"]) > 0


def _lbfgs(data):
    data["optimiser"].update(method="lbfgs", iterations=400, inner_iterations=40, constraint_tolerance=1e-6,
                             objective_tolerance=1e-12, gradient_tolerance=1e-7, penalty_initial=100.0)


def _check_lbfgs(result, expected_m):
    o = result.summary["optimisation"]
    # Converged, not stopped at the limit (86-130 of the 400 iterations under a 1e-12
    # change of the guess or the entry state), so the answer below is the converged one.
    assert o["status"] == "converged", o
    assert o["worst_violation"] <= 1e-6, o
    # Penalty/multiplier convergence is slower than SQP's: 1e-5 of the range here.
    assert abs(result.summary["downrange_m"] - expected_m) / expected_m < 1e-5
    assert np.max(np.abs(result.controls["bank_nodes_deg"])) < 1.0


@pytest.mark.slow  # ~30 s: 400 L-BFGS iterations; the SQP test above is the default check
def test_lbfgs_augmented_lagrangian_reaches_the_same_answer(glide_config, zero_bank_range):
    _check_lbfgs(run_optimise(_glide_with(None, _lbfgs)), zero_bank_range[0])


@pytest.mark.slow  # four L-BFGS runs
def test_the_lbfgs_answer_does_not_follow_a_rounding_level_change_of_the_inputs(zero_bank_range):
    """Each run converges and meets the assertions above; the range moves by less than
    the 1e-5 of it that they assert, the bank nodes by less than 0.5 deg."""
    expected_m = zero_bank_range[0]
    reference = run_optimise(_glide_with(None, _lbfgs))
    tol = {"downrange_m": 1e-5 * expected_m, "bank_nodes_deg": 0.5}
    assert_rounding_robust(lambda c: run_optimise(_glide_with(c, _lbfgs)), GLIDE_CHANGES, _glide_quantities, tol,
                           reference=reference, check=lambda r: _check_lbfgs(r, expected_m))


@pytest.mark.parametrize("method", [
    "sqp",
    # The L-BFGS step of the glide compiles a program of its own;
    # tests/optimise/test_solvers.py::test_a_non_finite_step_of_the_lbfgs_augmented_lagrangian_stops_with_the_best_iterate
    # checks the same stop through the driver's step by default.
    pytest.param("lbfgs", marks=pytest.mark.slow),
])
def test_a_non_finite_step_stops_with_the_best_iterate(glide_config, method):
    data = read_toml(GLIDE)
    data["optimiser"]["method"] = method
    cfg = parse_config(data, str(GLIDE))
    prob, options = optimisation_of(cfg)
    assert_a_nan_iterate_stops_with_the_best(prob, options.solver())


def test_driver_reports_a_failed_flight_and_returns_the_best_iterate(glide_config, monkeypatch):
    real = driver._step_jit

    def failing(prob, solver, state):
        if int(state.iteration) == 2:
            state = eqx.tree_at(lambda s: s.inner.z, state, jnp.full_like(state.z, jnp.nan))
        return real(prob, solver, state)

    monkeypatch.setattr(driver, "_step_program", lambda *args: failing)
    result = run_optimise(glide_config)
    o = result.summary["optimisation"]
    assert o["status"] == "non_finite"
    assert "non-finite" in o["message"] and "best iterate" in o["message"]
    assert all(np.all(np.isfinite(v)) for k, v in result.arrays.items())
    assert np.all(np.isfinite(result.controls["bank_nodes_deg"]))


def test_cli_writes_every_file_and_resumes_from_the_checkpoint(tmp_path, capsys):
    out = tmp_path / "opt"
    assert main(["optimise", str(GLIDE), "--out", str(out), "--iterations", "3"]) == 0
    for name in ("trajectory.npz", "summary.json", "controls.npz", "history.csv", "checkpoint.ckpt",
                 "optimal_controls.png", "altitude_speed_limits.png", "path_constraints.png",
                 "convergence.png", "ground_track.png", "time_histories.png"):
        assert (out / name).exists(), name
    first = list(csv.reader((out / "history.csv").read_text().splitlines()))
    assert len(first) == 1 + 3
    assert json.loads((out / "summary.json").read_text())["optimisation"]["status"] == "max_iterations"
    assert main(["optimise", str(GLIDE), "--out", str(out), "--resume", "--no-plots"]) == 0
    second = list(csv.reader((out / "history.csv").read_text().splitlines()))
    assert second[:4] == first  # the first three iterations are the checkpoint's
    assert len(second) > 4
    summary = json.loads((out / "summary.json").read_text())
    assert summary["optimisation"]["status"] == "converged"
    assert summary["optimisation"]["iterations"] == len(second) - 1


@pytest.mark.parametrize(
    "old, new, key",
    [
        ('kind = "max_downrange"', 'kind = "max_crossrange"', "objective.kind"),
        ('[objective]\nkind = "max_downrange"', "", "objective"),
        ("optimise = true", "optimise = false", "controls.bank_deg.optimise"),
        ('method = "sqp"', 'method = "newton"', "optimiser.method"),
        ("[constraints.final]\naltitude_m = 25000.0", "", "constraints.final"),
        ("[constraints.final]", "[constraints]\nmax_heat_rate_W_m2 = -1.0\n[constraints.final]",
         "constraints.max_heat_rate_W_m2"),
        ("[constraints.final]", "[constraints]\nmax_bank_rate_deg_s = 2.0\n[constraints.final]\n", None),
        ('kind = "max_downrange"', 'kind = "target"', "objective.latitude_deg"),
    ],
)
def test_bad_tables_exit_2_with_one_line_and_no_files(tmp_path, capsys, old, new, key):
    text = GLIDE.read_text()
    assert old in text
    path = tmp_path / "bad.toml"
    if key is None:  # a valid rate limit, but on an energy schedule
        text = text.replace('independent = "time"', 'independent = "energy"').replace(
            "span = [0.0, 600.0]\noptimise_final_time = true", "span = [-3.0e7, -6.0e7]")
        key = "constraints.max_bank_rate_deg_s"
    path.write_text(text.replace(old, new))
    out = tmp_path / "out"
    assert main(["optimise", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert key in err and "\n" not in err, err
    assert not out.exists()


def test_bad_tables_raise_config_error_in_python(glide_config):
    data = read_toml(GLIDE)
    data["optimiser"]["iterations"] = 0
    with pytest.raises(ConfigError) as err:
        read_optimise_tables(parse_config(data, "x.toml"))
    assert "optimiser.iterations" in str(err.value)


# ------------------------------------------------------------------ the Shuttle benchmark

@pytest.mark.slow
@pytest.mark.parametrize("name", ["shuttle_crossrange", "shuttle_crossrange_heat"])
def test_shuttle_benchmark_converges_and_meets_the_end_conditions(name):
    _check_shuttle(run_optimise(load_config(ROOT / "configs" / f"{name}.toml")), name)


def _check_shuttle(result, name):
    o, s = result.summary["optimisation"], result.summary
    assert o["status"] == "converged", o
    dense = o["dense_check"]
    # The problem's acceptance: h and v within 0.1 %, gamma within 0.05 deg, on the
    # dense re-simulation of the returned controls (RK4 at an eighth of the optimiser's
    # step, which agrees with the adaptive solve to its step error); Betts' optima: 34.1412 deg
    # (no heating limit), about 30.6 deg (q <= 70 BTU/ft^2/s).
    assert abs(dense["final_altitude_m_error"]) < 1e-3 * 24384.0
    assert abs(dense["final_speed_mps_error"]) < 1e-3 * 762.0
    assert abs(dense["final_flight_path_deg_error"]) < 0.05
    if name.endswith("heat"):
        assert dense["max_heat_rate_W_m2_peak_over_limit"] < 1.005
    assert abs(s["final_lat_deg"] - (30.6 if name.endswith("heat") else 34.1412)) < 0.1, s["final_lat_deg"]


@pytest.mark.slow
@pytest.mark.parametrize("name", ["shuttle_crossrange", "shuttle_crossrange_heat"])
def test_the_shuttle_optimum_does_not_follow_a_rounding_level_change_of_the_inputs(name):
    """Under a relative 1e-12 on the guesses and the entry state each run converges and
    meets the benchmark's acceptance above, and the crossrange moves by less than a tenth
    of its 0.1 deg tolerance (a converged optimum moves by about the SQP's tolerances)."""
    path = ROOT / "configs" / f"{name}.toml"
    reference = run_optimise(load_config(path))
    changes = [(("controls", "bank_deg", "values"), ROUNDING), (("controls", "alpha_deg", "values"), -ROUNDING),
               (("initial", "speed_mps"), ROUNDING)]
    assert_rounding_robust(lambda c: run_optimise(_config_with(path, c)), changes,
                           lambda r: {"final_lat_deg": r.summary["final_lat_deg"]}, {"final_lat_deg": 0.01},
                           reference=reference, check=lambda r: _check_shuttle(r, name))


def test_qp_subproblem_matches_a_reference_solution():
    """The SQP's interior-point QP (equalities, general inequalities and bounds) against
    scipy's SLSQP on a small convex QP whose solution has active bounds and rows."""
    from scipy.optimize import minimize

    from edla_jax.optimise import interior_point_qp

    B = np.array([[2.0, 0.5, 0.0], [0.5, 1.0, 0.2], [0.0, 0.2, 3.0]])
    q = np.array([-1.0, -2.0, -3.0])
    E, e = np.array([[1.0, 1.0, 1.0]]), np.array([1.0])
    G, h = np.array([[1.0, -1.0, 0.0]]), np.array([-0.1])
    lo, hi = np.array([-1.0, -1.0, -1.0]), np.array([1.0, 1.0, 0.3])
    d, lam, y = jax.jit(interior_point_qp)(*(jnp.asarray(a) for a in (B, q, E, e, G, h, lo, hi)))
    ref = minimize(lambda x: 0.5 * x @ B @ x + q @ x, np.zeros(3), jac=lambda x: B @ x + q, method="SLSQP",
                   bounds=list(zip(lo, hi)), tol=1e-14,
                   constraints=[{"type": "eq", "fun": lambda x: E @ x - e, "jac": lambda x: E},
                                {"type": "ineq", "fun": lambda x: h - G @ x, "jac": lambda x: -G}])
    np.testing.assert_allclose(np.asarray(d), ref.x, atol=1e-8)
    assert abs(float(d[2]) - 0.3) < 1e-8  # the bound is active
    # KKT: stationarity with the returned multipliers, y >= 0.
    y = np.asarray(y)
    A = np.concatenate([G, np.eye(3), -np.eye(3)])
    np.testing.assert_allclose(B @ np.asarray(d) + q + E.T @ np.asarray(lam) + A.T @ y, 0.0, atol=1e-8)
    assert np.all(y >= 0.0)


def test_fixed_step_field_is_the_simulators_vector_field():
    """The fixed-step transcription's field (controls given as values, plus the path
    quantities) is :func:`edla_jax.simulation.vector_field` with the same controls."""
    from edla_jax.optimise import PATH_ROWS, extended_field
    from edla_jax.simulation import constant_controls, flight_condition, vector_field

    cfg = load_config(ROOT / "configs" / "shuttle_crossrange_heat.toml")
    prob, _ = optimisation_of(cfg)
    problem = eqx.tree_at(lambda p: p.controls, prob.base, constant_controls(math.radians(17.0), math.radians(60.0)))
    y = jnp.concatenate([problem.initial_state, jnp.zeros(1)]).at[0].set(60_000.0).at[4].set(math.radians(-1.5))
    ext = extended_field(problem, y, jnp.asarray(math.radians(17.0)), jnp.asarray(math.radians(60.0)))
    np.testing.assert_allclose(np.asarray(ext[:8]), np.asarray(vector_field(0.0, y, problem)), rtol=1e-14, atol=0.0)

    cond = flight_condition(0.0, y[:7], problem.vehicle, problem.controls, problem.atmosphere, problem.planet)[1]
    np.testing.assert_allclose(np.asarray(ext[PATH_ROWS]), [float(cond.heat_rate_W_m2), float(cond.load_factor_g),
                                                             float(cond.dynamic_pressure_Pa)], rtol=1e-14)


def test_glide_reproduces_the_optimum_before_the_library_redesign(glide_result):
    """The same problem, the same SQP: the optimum of the code before the layers were
    reorganised (tests/data/baseline_results.json), to 1e-6 in the objective (its
    objective_tolerance is 1e-10: what the convergence test fixes)."""
    want = json.loads((ROOT / "tests" / "data" / "baseline_results.json").read_text())["optimise_glide"]
    o = glide_result.summary["optimisation"]
    assert o["status"] == want["status"]
    assert o["objective"] == pytest.approx(want["objective"], abs=1e-6)
    assert o["t_final_s"] == pytest.approx(want["t_final_s"], rel=1e-6)
    assert glide_result.summary["downrange_m"] == pytest.approx(want["downrange_m"], rel=1e-6)
