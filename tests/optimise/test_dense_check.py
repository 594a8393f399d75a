"""The optimiser's re-simulation check: the RK4 flight (the default) against the adaptive
solve it replaces, and the ``[optimiser] dense_check`` key."""

from pathlib import Path

import equinox as eqx
import jax
import numpy as np
import pytest

from edla_jax.cli import main
from edla_jax.config import ConfigError, build_problem, load_config, parse_config, read_optimise_tables, read_toml
from edla_jax.dynamics import GAMMA, LAT, LON, H, V
from edla_jax.jobs import run_optimise
from edla_jax.jobs.optimise import default_check_step_s, rk4_trajectory
from edla_jax.simulation import simulate, simulate_fixed_step

ROOT = Path(__file__).resolve().parents[2]
GLIDE = ROOT / "tests" / "data" / "glide_max_range.toml"
SLOTS = (H, V, GAMMA, LAT, LON)


@pytest.fixture(scope="module")
def flights():
    """The glide of the test config (its own bank schedule, to the altitude event) by the
    adaptive solver, by the RK4 check at the default step for the optimiser's 200 steps,
    and the end of the RK4 check at half that step (the check's end is
    :func:`simulate_fixed_step`'s, so the half step needs no saved history)."""
    problem = build_problem(load_config(GLIDE))
    adaptive = jax.jit(simulate)(problem)
    dt_s = default_check_step_s(float(adaptive.t_final_s), 200)
    coarse = eqx.filter_jit(rk4_trajectory)(problem, dt_s)
    return problem, adaptive, dt_s, coarse, eqx.filter_jit(simulate_fixed_step)(problem, dt_s / 2)


def test_default_step_is_an_eighth_of_the_optimisers_rounded_down():
    assert default_check_step_s(2008.48, 200) == 1.2
    assert default_check_step_s(1000.0, 400) == 0.31
    assert default_check_step_s(99.0, 10) == 1.2
    assert default_check_step_s(8000.0, 100) == 10.0


def test_rk4_check_ends_where_the_adaptive_solve_ends_within_its_step_error(flights):
    """The terminal state of the RK4 flight differs from the adaptive solve's (rtol 1e-10)
    by no more than twice its Richardson error estimate, 16/15 |y(dt) - y(dt/2)| for a
    fourth-order method, plus a floor for the adaptive solve's own error (1e-6 m, 1e-9 m/s
    and rad: far above its tolerance, far below the reported precision). Both end on the
    altitude event at the termination altitude."""
    problem, adaptive, _, coarse, fine = flights
    ya, yc, yf = (np.asarray(t.final_state) for t in (adaptive, coarse, fine))
    assert int(coarse.status) == int(adaptive.status)
    floor = {H: 1e-6, V: 1e-9, GAMMA: 1e-9, LAT: 1e-9, LON: 1e-9}
    for slot in SLOTS:
        estimate = 16.0 / 15.0 * abs(yc[slot] - yf[slot])
        assert abs(yc[slot] - ya[slot]) <= 2.0 * estimate + floor[slot], (slot, yc[slot], ya[slot], estimate)
    assert abs(yc[H] - float(problem.termination.altitude_m)) < 1e-6
    assert abs(float(coarse.t_final_s) - float(adaptive.t_final_s)) < 1e-6 * float(adaptive.t_final_s)


def test_rk4_check_history_and_peaks_follow_the_adaptive_trajectory(flights):
    """The saved history is the same flight: every grid point both flew agrees to 1e-6
    of the quantity's scale (the RK4 step error at dt <= save_dt is ~1e-9), and the peaks
    to 1e-6 relative; points after the end are masked."""
    _, adaptive, _, coarse, _ = flights
    valid = np.asarray(adaptive.valid) & np.asarray(coarse.valid)
    assert np.array_equal(np.asarray(adaptive.valid), np.asarray(coarse.valid))
    sa, sc = np.asarray(adaptive.state)[valid], np.asarray(coarse.state)[valid]
    scale = np.max(np.abs(sa), axis=0) + 1e-30
    assert np.all(np.abs(sa - sc) <= 1e-6 * scale)
    for name in ("peak_load_factor_g", "peak_dynamic_pressure_Pa"):
        a, c = float(getattr(adaptive, name)), float(getattr(coarse, name))
        assert abs(a - c) <= 1e-6 * abs(a), name
    qa = np.asarray(adaptive.condition.dynamic_pressure_Pa)[valid]
    qc = np.asarray(coarse.condition.dynamic_pressure_Pa)[valid]
    assert np.all(np.abs(qa - qc) <= 1e-6 * np.max(qa))


def test_dense_check_key_is_validated(tmp_path, capsys):
    data = read_toml(GLIDE)
    data["optimiser"]["dense_check"] = "dense"
    with pytest.raises(ConfigError) as err:
        read_optimise_tables(parse_config(data, "x.toml"))
    assert "optimiser.dense_check" in str(err.value)
    data["optimiser"]["dense_check"] = "rk4"
    data["optimiser"]["dense_check_dt_s"] = 0.0
    with pytest.raises(ConfigError) as err:
        read_optimise_tables(parse_config(data, "x.toml"))
    assert "optimiser.dense_check_dt_s" in str(err.value)
    text = GLIDE.read_text().replace('method = "sqp"', 'method = "sqp"\ndense_check = "euler"')
    path = tmp_path / "bad.toml"
    path.write_text(text)
    assert main(["optimise", str(path), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err.strip()
    assert "optimiser.dense_check" in err and "\n" not in err, err


@pytest.mark.slow
def test_the_adaptive_check_runs_on_request_and_is_reported():
    """``dense_check = "adaptive"``: the check is the adaptive solve of the returned
    controls (its final altitude lands on the event to the root finder's tolerance), and
    the summary names it; a configured RK4 step is reported as given."""
    data = read_toml(GLIDE)
    data["optimiser"]["dense_check"] = "adaptive"
    result = run_optimise(parse_config(data, str(GLIDE)), iterations=2)
    check = result.summary["optimisation"]["dense_check"]
    assert check["method"] == "adaptive" and "dt_s" not in check
    traj = jax.jit(simulate)(result.problem)
    assert check["final_altitude_m_error"] == pytest.approx(float(traj.final_state[H]) - 25000.0, abs=1e-9)
    data["optimiser"]["dense_check"] = "rk4"
    data["optimiser"]["dense_check_dt_s"] = 1.5
    check = run_optimise(parse_config(data, str(GLIDE)), iterations=2).summary["optimisation"]["dense_check"]
    assert check["method"] == "rk4" and check["dt_s"] == 1.5
