"""Robust optimisation (``edla-jax optimise`` with ``[robust]``): the robust schedule beats
the nominal-optimal one on fresh samples, the command's files and keys, resume, and bad
input."""

import json
from pathlib import Path

import numpy as np
import pytest
from helpers import ROUNDING, assert_rounding_robust, perturbed

from edla_jax.cli import main
from edla_jax.config import ConfigError, load_config, parse_config, read_robust_spec, read_toml
from summary_conventions import check_summary

ROOT = Path(__file__).resolve().parents[2]
SMALL = ROOT / "tests" / "data" / "apollo_robust_small.toml"


@pytest.fixture(scope="module")
def robust_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("robust")
    code = main(["optimise", str(SMALL), "--out", str(out)])
    return code, out, json.loads((out / "summary.json").read_text())


def _check_robust_beats_nominal(s):
    """The assertions on a robust run's summary ``s`` (the command's, or run_robust's)."""
    v = s["validation"]
    # Fresh samples: another seed than the optimisation's, and other numbers.
    assert v["seed"] != s["robust"]["seed"]
    assert v["samples"] == 400
    nominal, robust = v["nominal"], v["robust"]
    # The objective statistic (smoothed 99th percentile of the miss, m) on the same fresh
    # samples, lower is better; the empirical percentile agrees in direction. The
    # nominal-optimal open-loop schedule hits the target only when nothing is dispersed
    # (its 99th-percentile miss is 424 km). The robust SQP on 24 samples brings it to
    # 0.58x here. Where it ends follows the machine's rounding: the samples' outcomes are
    # only piecewise smooth, and the smoothed percentile has several local minima, so a
    # relative 1e-12 on an input (the rounding test below) sends the SQP to another one.
    # Under six such changes it converged at 0.577-0.625x (31-42 iterations; a tighter
    # objective tolerance, 1e-6, reaches the same 0.624x point in 98), and once it stopped
    # at its 60 iterations with its best feasible iterate at 0.660x. So the status is not
    # asserted, and the bound, 0.8x, lies past the worst of these by 1.7 times their
    # spread (0.083): a 20 % cut of the nominal schedule's 99th-percentile miss.
    assert robust["objective"] < 0.8 * nominal["objective"]
    # The schedule returned is the best iterate that meets the robust constraints on the
    # optimisation samples (to the constraint tolerance), converged or not.
    o = s["optimisation"]
    assert o["worst_violation"] <= o["constraint_tolerance"]
    assert robust["objective_empirical"] < nominal["objective_empirical"]
    # The nominal stage met its deterministic target.
    assert s["nominal_stage"]["status"] == "converged"
    # The load-factor exceedance falls too (the constraint P(n > 8 g) <= 0.1 %).
    key = "exceedance_peak_load_factor_g_above_8"
    assert robust["statistics"][key]["value"] < nominal["statistics"][key]["value"]
    # The optimisation-sample statistics are reported beside the validation's.
    assert s["optimisation_samples"]["robust"]["objective"] < s["optimisation_samples"]["nominal"]["objective"]


@pytest.mark.slow
def test_robust_schedule_beats_the_nominal_on_fresh_samples(robust_run):
    code, out, s = robust_run
    assert code == 0
    _check_robust_beats_nominal(s)


#: A relative 1e-12 on the bank guess, the entry speed and the flight-path angle, each
#: way (another CPU's rounding).
ROBUST_CHANGES = [(keys, sign * ROUNDING) for keys in (("controls", "bank_deg", "values"), ("initial", "speed_mps"),
                                                       ("initial", "flight_path_deg")) for sign in (1, -1)]


def _robust_quantities(s):
    v = s["validation"]
    return {"ratio": v["robust"]["objective"] / v["nominal"]["objective"],
            "optimisation_objective": s["optimisation"]["objective"]}


@pytest.mark.slow  # a robust optimisation per change (~25 s each, ~3 min where the change recompiles the flights)
@pytest.mark.parametrize("change", ROBUST_CHANGES, ids=lambda c: f"{c[0][-1]}{c[1]:+g}" if isinstance(c, tuple) else None)
def test_the_robust_answer_does_not_follow_a_rounding_level_change_of_the_inputs(robust_run, change):
    """Every assertion on the result holds from the perturbed inputs too, and the
    validation ratio stays within the margin of the 0.8x bound, the optimisation
    objective (the smoothed percentile on the optimisation samples, scaled by its starting
    value) within 0.15 of the unperturbed run's. The SQP may end at another local minimum
    or at its iteration limit (see the command test), so these are properties with a
    margin, not one converged answer: the six changes moved the ratio by at most 0.081
    and the objective by at most 0.079."""
    from edla_jax.jobs.robust import run_robust

    _, _, reference = robust_run

    def run(c):
        data = read_toml(SMALL)
        keys, relative = c
        table = data
        for key in keys[:-1]:
            table = table[key]
        value = perturbed(table[keys[-1]], relative)
        table[keys[-1]] = value.tolist() if isinstance(value, np.ndarray) else value
        return run_robust(parse_config(data, source=str(SMALL))).summary

    def check(s):
        assert s["optimisation"]["status"] in ("converged", "max_iterations"), s["optimisation"]
        _check_robust_beats_nominal(s)

    margin = 0.8 - _robust_quantities(reference)["ratio"]
    assert_rounding_robust(run, [change], _robust_quantities, {"ratio": margin, "optimisation_objective": 0.15},
                           reference=reference, check=check)


@pytest.mark.slow  # the robust command run: a minute and a half of tracing and compiling on two cores
def test_robust_command_files(robust_run):
    _, out, s = robust_run
    check_summary(s)
    for name in ("summary.json", "controls.npz", "history.csv", "validation_samples.npz",
                 "robust_miss_distribution.png", "robust_loads.png", "robust_footprint.png",
                 "robust_controls.png", "robust_convergence.png"):
        assert (out / name).is_file(), name
    c = np.load(out / "controls.npz")
    assert c["robust_bank_nodes_deg"].shape == c["nominal_bank_nodes_deg"].shape == (10,)
    # The robust span is the nominal optimum's [0, t_f].
    assert c["robust_bank_node_positions_s"][-1] == pytest.approx(s["nominal_stage"]["t_final_s"], rel=1e-12)
    v = np.load(out / "validation_samples.npz")
    assert v["robust_miss_distance_m"].shape == (400,)
    assert float(np.percentile(v["robust_miss_distance_m"], 99)) == pytest.approx(
        s["validation"]["robust"]["miss_distance_m_percentiles"]["percentiles"]["99"], rel=1e-12)
    assert s["optimisation"]["iterations"] <= 60
    assert s["robust"]["samples"] == 24


@pytest.mark.slow  # the robust command run: a minute and a half of tracing and compiling on two cores
def test_resume_continues_from_the_checkpoint(robust_run, tmp_path):
    """--resume after a finished run reruns no iteration and gives the same schedule."""
    _, out, s = robust_run
    import shutil

    copy = tmp_path / "again"
    shutil.copytree(out, copy)
    assert main(["optimise", str(SMALL), "--out", str(copy), "--resume", "--no-plots"]) == 0
    s2 = json.loads((copy / "summary.json").read_text())
    assert s2["optimisation"]["iterations"] == s["optimisation"]["iterations"]
    c1, c2 = np.load(out / "controls.npz"), np.load(copy / "controls.npz")
    np.testing.assert_array_equal(c1["robust_bank_nodes_deg"], c2["robust_bank_nodes_deg"])
    assert s2["validation"]["robust"]["objective"] == s["validation"]["robust"]["objective"]


@pytest.mark.parametrize(
    "old, new, key",
    [
        ("validation_seed = 2", "validation_seed = 1", "robust.validation_seed"),
        ('outcome = "miss_distance_m"', 'outcome = "miss_m"', "robust.objective.outcome"),
        ("percentile = 99.0\n", "\n", "robust.objective.percentile"),
        ("threshold = 8.0\n", "\n", "robust.constraints.0.threshold"),
        ('method = "sqp"', 'method = "lbfgs"', "optimiser.method"),
        ("samples = 24\n", "samples = 1\n", "robust.samples"),
        # Every table is checked before the nominal stage starts, not when it is read.
        ("latitude_deg = -15.4121", "latitud_deg = -15.4121", "objective.latitud_deg"),
        ("batch_size = 20000", "batch_sise = 20000", "dispersion.batch_sise"),
        ("rk4_dt_s = 4.0                   #", "rk4_dt_s = 1e-6                  #", "robust.rk4_dt_s"),
    ],
)
def test_bad_robust_input_exits_2_naming_the_key(old, new, key, tmp_path, capsys):
    text = SMALL.read_text()
    assert old in text
    bad = tmp_path / "bad.toml"
    bad.write_text(text.replace(old, new, 1))
    out = tmp_path / "out"
    assert main(["optimise", str(bad), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and str(bad) in err[0] and key in err[0], err
    assert not out.exists() or not any(out.iterdir())


def test_spec_reads_the_target_from_the_objective():
    cfg = load_config(SMALL)
    spec = read_robust_spec(cfg)
    assert spec.objective.percentile == 99.0
    table = read_toml(SMALL)
    table.pop("objective")
    table["robust"].pop("target_latitude_deg", None)
    cfg2 = parse_config(table, source="x.toml")
    with pytest.raises(ConfigError, match="robust.target_latitude_deg"):
        read_robust_spec(cfg2)


def test_validation_path_equals_the_optimisation_path():
    """The fresh-sample validation (the lane-streamed path of edla-jax dispersion) and the
    optimisation's vmapped flights give the same outcomes for the same samples, and the
    miss distance equals the great-circle angle between unit vectors (an independent
    formula: arccos of the dot product) times the radius."""
    import equinox as eqx

    from edla_jax.config import build_problem, build_robust_problem, model_with_seed
    from edla_jax.optimise import validation_outcomes

    cfg = load_config(SMALL)
    spec = read_robust_spec(cfg)
    prob = build_robust_problem(cfg, spec, samples=8)
    # Building the problem flew its samples (to set the kernel bandwidths) by this program.
    out, status = eqx.filter_jit(prob.outcomes)(prob.base)
    # The validation path with the optimisation's seed: the same samples.
    val = validation_outcomes(build_problem(cfg), model_with_seed(cfg, spec.seed), prob.base.controls, samples=8,
                              rk4_dt_s=prob.dt_s, target_rad=tuple(float(x) for x in prob.target_rad),
                              state_form=spec.state_form)
    np.testing.assert_array_equal(val["status"], np.asarray(status))
    # The two paths run the same step function; vectorised code of another batch shape
    # may round differently in the last bits, hence 1e-12.
    for key in ("miss_distance_m", "downrange_m", "peak_load_factor_g", "peak_heat_rate_W_m2", "heat_load_J_m2", "t_final_s"):
        np.testing.assert_allclose(val[key], np.asarray(getattr(out, key)), rtol=1e-12, err_msg=key)

    lat, lon = np.radians(val["final_latitude_deg"]), np.radians(val["final_longitude_deg"])
    lat_t, lon_t = np.radians(spec.target_latitude_deg or -15.4121), np.radians(spec.target_longitude_deg or 194.8501)
    u = np.stack([np.cos(lat) * np.cos(lon), np.cos(lat) * np.sin(lon), np.sin(lat)], axis=1)
    ut = np.array([np.cos(lat_t) * np.cos(lon_t), np.cos(lat_t) * np.sin(lon_t), np.sin(lat_t)])
    angle = np.arccos(np.clip(u @ ut, -1.0, 1.0))
    radius = float(prob.base.planet.radius_m)
    # arccos loses digits near zero separation (misses here are > 10 km): 1e-3 m.
    np.testing.assert_allclose(val["miss_distance_m"], radius * angle, atol=1e-3)


def test_samples_outside_the_physical_range_enter_no_robust_statistic():
    """A wide normal on the drag coefficient draws some samples with C_D <= 0: the robust
    problem leaves them out of its fixed samples (and counts them), and the validation
    path classes them invalid_input, as a Monte Carlo does, so none counts as a success."""
    from edla_jax.config import build_problem, build_robust_problem, model_with_seed
    from edla_jax.optimise import validation_outcomes
    from edla_jax.simulation import TrajectoryStatus

    table = read_toml(SMALL)
    table["dispersion"]["vary"]["vehicle.aero.drag_coefficient"] = {"distribution": "normal", "relative_std": 0.6}
    cfg = parse_config(table, source=str(SMALL))
    spec = read_robust_spec(cfg)
    model = model_with_seed(cfg, spec.seed)
    # Ten samples, eight of them valid, and eight validation samples: the shapes of the
    # test above, whose compiled flights this one reuses.
    n = 10
    drawn = np.asarray(model.sample_batch(np.arange(n)).values)
    column = model.keys.index("vehicle.aero.drag_coefficient")
    bad = drawn[:, column] <= 0.0
    # With a 0.6 relative sigma, P(C_D <= 0) = 5 %: seed 1 draws it at samples 6 and 7.
    np.testing.assert_array_equal(np.flatnonzero(bad), [6, 7])
    np.testing.assert_array_equal(model.out_of_range(drawn), bad)

    prob = build_robust_problem(cfg, spec, samples=n)
    assert prob.invalid_input_samples == int(bad.sum())
    assert prob.num_samples == n - int(bad.sum())
    # The samples kept are the valid draws, in order, unchanged.
    np.testing.assert_array_equal(np.asarray(prob.inputs.values), drawn[~bad])
    assert np.all(np.asarray(prob.inputs.values)[:, column] > 0.0)

    val = validation_outcomes(build_problem(cfg), model, prob.base.controls, samples=8, rk4_dt_s=prob.dt_s,
                              target_rad=tuple(float(x) for x in prob.target_rad), state_form=spec.state_form)
    np.testing.assert_array_equal(val["status"] == TrajectoryStatus.invalid_input, bad[:8])
    assert not np.any(np.isin(val["status"][bad[:8]], prob.success_codes))
