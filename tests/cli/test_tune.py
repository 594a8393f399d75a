"""``edla-jax tune``.

Fast: the command with the job's two heavy calls (the SQP and the validation's Monte
Carlo) replaced by stand-ins, so every file, key, unit and figure of the command and the
job is written from a result of the right shape without compiling the closed loop.

Slow (``-m slow``: the first SQP iteration compiles the closed loop with its tangents,
minutes on a CPU): the real command on a tiny setting (4 training samples, 2 SQP
iterations, 8 fresh validation samples, a 2 s step and the coarse 16 s predictor): a
training objective no worse than the default's (the SQP keeps its best feasible iterate,
and the first iterate is the default law), and a ``tuned_guidance.toml`` that reads back as
the tuned law the validation flew.
"""

import csv
import json
import math
import tomllib
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from edla_jax.cli import main
from edla_jax.config import guidance_of, parse_config, read_toml
from edla_jax.jobs import tuning as tuning_job
from edla_jax.optimise import TUNABLE_PARAMETERS, History

ROOT = Path(__file__).resolve().parents[2]
APOLLO_GUIDED = ROOT / "configs" / "apollo10_guided.toml"
TRAIN, ITERATIONS, VALIDATE = 4, 2, 8


def _fake_tune(tuning, options, iterations, on_step=None, **kwargs):
    """The SQP's stand-in: ``iterations`` steps of +0.05 on every scaled parameter, each
    objective lower than the last (the point a step starts from, as the SQP reports it)."""
    z0 = np.asarray(tuning.initial_z(), dtype=float)
    history = History(columns=["iteration", "line_search_halvings", "objective", "merit", "merit_weight",
                               "worst_violation", "grad_norm", "violation_q99.9_peak_load_factor_g", "wall_time_s"])
    for k in range(iterations):
        z = z0 + 0.05 * k
        history.rows.append([k, 0, 1.5 - 0.1 * k, 1.5 - 0.1 * k, 1.0, 0.0, 1.0, 0.0, 0.1 * (k + 1)])
        on_step(None, SimpleNamespace(z=z, objective=history.rows[-1][2], worst_violation=0.0), history)
    z = z0 + 0.05 * (iterations - 1)
    info = {"miss_quantile_m": 1000.0 * history.rows[-1][2], "load_quantile_g": 8.0, "mean_miss_m": 700.0}
    return SimpleNamespace(z=z, problem=tuning.loop_at(z), history=history, state=None, iterations=iterations,
                           evaluation=SimpleNamespace(info=info), status=SimpleNamespace(name="max_iterations"),
                           message="", worst_violation=0.0, violations={"q99.9_peak_load_factor_g": 0.0},
                           first_step_s=1.0, loop_s=0.5)


def _fake_monte_carlo(problem, model, samples, guidance=None, on_batch=None, **kwargs):
    """The validation's stand-in: misses that shrink with the final bank, one failure."""
    rng = np.random.default_rng(0)
    scale = 2000.0 * math.radians(50.0) / float(guidance.law.final_bank_rad)
    ok = np.ones(samples, dtype=bool)
    ok[-1] = False
    columns = {"miss_m": scale * rng.random(samples), "peak_load_factor_g": 7.0 + rng.random(samples) * 4.0,
               "reversals": rng.integers(2, 7, samples).astype(float), "miss_downrange_m": rng.random(samples),
               "miss_crossrange_m": rng.random(samples)}
    return SimpleNamespace(ok=ok, columns=columns, status=np.where(ok, 1, 3),
                           failures={"crash": 0, "skip_out": 1, "max_time": 0, "non_finite": 0})


def test_tune_writes_every_file_and_key_with_units(tmp_path, monkeypatch, capsys):
    monkeypatch.setattr(tuning_job, "tune_guidance", _fake_tune)
    monkeypatch.setattr(tuning_job, "monte_carlo", _fake_monte_carlo)
    out = tmp_path / "out"
    assert main(["tune", str(APOLLO_GUIDED), "--out", str(out), "--iterations", "3", "--train-samples", "2",
                 "--validate-samples", "40"]) == 0
    report = capsys.readouterr().out
    assert "tuning max_iterations after 3 iterations on 2 samples" in report and "on 40 fresh samples" in report
    assert {p.name for p in out.iterdir()} == {
        "summary.json", "history.csv", "tuned_guidance.toml", "validation_samples.npz",
        "tuning_miss_distribution.png", "tuning_convergence.png", "tuning_parameters.png"}
    s = json.loads((out / "summary.json").read_text())
    assert s["config"]["tuning"]["iterations"] == 3  # the config as run, overrides included
    assert s["tuning"]["max_load_factor_g"] == 10.0 and s["tuning"]["train_samples"] == 2
    p = s["parameters"]["final_bank_rad"]
    assert (p["unit"], p["config_unit"], p["guidance_key"]) == ("rad", "deg", "guidance.final_bank_deg")
    assert p["before"] == pytest.approx(math.radians(50.0)) and p["config_before"] == pytest.approx(50.0)
    assert p["after"] == pytest.approx(math.radians(50.0) + 0.1 * 0.2)  # two steps of 0.05 x the 0.2 rad scale
    assert p["config_after"] == pytest.approx(math.degrees(p["after"]))
    assert (p["lower"], p["upper"]) == (0.0, 1.5708)
    w = s["parameters"]["corridor.width_at_zero"]
    assert (w["unit"], w["guidance_key"], w["after"]) == ("m", "guidance.corridor.width_at_zero_m", pytest.approx(550.0))
    assert s["training"]["objective_before_m"] == pytest.approx(1500.0)
    assert s["training"]["objective_after_m"] == pytest.approx(1300.0)
    v = s["validation"]
    assert (v["samples"], v["first_sample"], v["seed"]) == (40, 0, 0)
    for law in ("default", "tuned"):
        x = v[law]
        assert (x["successful"], x["failed"], x["failures"]["skip_out"]) == (39, 1, 1)
        assert 0 < x["miss_median_m"] <= x["miss_p90_m"] <= x["miss_p99_m"] <= x["miss_max_m"]
        assert x["load_factor_exceedance"]["limit"] == 10.0 and 0 < x["load_factor_exceedance"]["probability"] < 1
        assert x["peak_load_factor_percentile"] == 99.9 and 2 <= x["mean_reversals"] <= 6
    assert v["tuned"]["miss_p99_m"] < v["default"]["miss_p99_m"]
    with (out / "history.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == 3 and float(rows[0]["objective_m"]) == pytest.approx(1500.0)
    assert float(rows[2]["hold_speed_mps"]) == pytest.approx(310.0)  # 300 + 2 x 0.05 x 100 m/s
    arrays = np.load(out / "validation_samples.npz")
    assert arrays["tuned_miss_m"].shape == (40,) and not arrays["default_success"][-1]
    # The written [guidance] reads back as the law with the tuned values.
    data = read_toml(APOLLO_GUIDED)
    data["guidance"] = tomllib.loads((out / "tuned_guidance.toml").read_text())["guidance"]
    loop = guidance_of(parse_config(data, source="tuned.toml"))
    for name, q in s["parameters"].items():
        assert float(TUNABLE_PARAMETERS[name][0](loop)) == pytest.approx(q["after"], rel=1e-12), name


def test_tune_without_validation_writes_no_validation_files(tmp_path, monkeypatch):
    monkeypatch.setattr(tuning_job, "tune_guidance", _fake_tune)
    out = tmp_path / "out"
    assert main(["tune", str(APOLLO_GUIDED), "--out", str(out), "--iterations", "1", "--train-samples", "2",
                 "--validate-samples", "0"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["validation"] is None
    assert {p.name for p in out.iterdir()} == {"summary.json", "history.csv", "tuned_guidance.toml",
                                               "tuning_convergence.png", "tuning_parameters.png"}


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    folder = tmp_path_factory.mktemp("tune")
    # The shipped config with a 2 s true-flight step (the predictor is already 16 s, 50 steps).
    text = APOLLO_GUIDED.read_text().replace("dt_s = 1.0 ", "dt_s = 2.0 ", 1)
    config = folder / "guided.toml"
    config.write_text(text)
    out = folder / "out"
    code = main(["tune", str(config), "--out", str(out), "--iterations", str(ITERATIONS),
                 "--train-samples", str(TRAIN), "--validate-samples", str(VALIDATE)])
    return code, config, out


@pytest.mark.slow
def test_a_real_tuning_writes_its_files(run, capsys):
    code, _, out = run
    assert code == 0
    names = {p.name for p in out.iterdir()}
    assert {"summary.json", "history.csv", "tuned_guidance.toml", "validation_samples.npz", "tuning_miss_distribution.png",
            "tuning_convergence.png", "tuning_parameters.png"} <= names
    s = json.loads((out / "summary.json").read_text())
    assert s["tuning"]["train_samples"] == TRAIN and s["tuning"]["max_load_factor_g"] == 10.0
    assert s["config"]["tuning"]["iterations"] == ITERATIONS  # the config as run, overrides included
    p = s["parameters"]["final_bank_rad"]
    assert (p["unit"], p["config_unit"], p["guidance_key"]) == ("rad", "deg", "guidance.final_bank_deg")
    assert p["config_before"] == pytest.approx(50.0) and p["before"] == pytest.approx(math.radians(50.0))
    assert p["config_after"] == pytest.approx(math.degrees(p["after"]))
    assert s["parameters"]["corridor.width_at_zero"]["unit"] == "m"
    for name, q in s["parameters"].items():
        assert q["lower"] <= q["after"] <= q["upper"], name
    assert s["optimisation"]["status"] in ("converged", "max_iterations")
    assert 1 <= s["optimisation"]["iterations"] <= ITERATIONS
    v = s["validation"]
    assert v["samples"] == VALIDATE and v["first_sample"] == 0
    for law in ("default", "tuned"):
        x = v[law]
        assert x["successful"] + x["failed"] == VALIDATE
        assert 0 < x["miss_median_m"] <= x["miss_p90_m"] <= x["miss_p99_m"] <= x["miss_max_m"]
        assert 0 < x["peak_load_factor_at_percentile_g"] <= x["peak_load_factor_max_g"]
        assert x["load_factor_exceedance"]["limit"] == 10.0 and x["mean_reversals"] >= 0
    samples = np.load(out / "validation_samples.npz")
    assert samples["default_miss_m"].shape == (VALIDATE,)
    assert np.nanmax(samples["default_miss_m"]) == pytest.approx(v["default"]["miss_max_m"])


@pytest.mark.slow
def test_the_training_objective_does_not_get_worse(run):
    _, _, out = run
    s = json.loads((out / "summary.json").read_text())
    t = s["training"]
    # The first SQP iteration evaluates the default law; the run returns its best
    # feasible iterate, so with a feasible start the objective cannot increase.
    assert s["optimisation"]["worst_violation"] == 0.0
    assert t["objective_after_m"] <= t["objective_before_m"] * (1 + 1e-9)
    with (out / "history.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == s["optimisation"]["iterations"]
    assert float(rows[0]["objective_m"]) == pytest.approx(t["objective_before_m"])
    assert float(rows[0]["final_bank_rad"]) == pytest.approx(math.radians(50.0))
    assert {"objective", "worst_violation", "violation_q99.9_peak_load_factor_g", "hold_speed_mps"} <= set(rows[0])


@pytest.mark.slow
def test_tuned_guidance_toml_reads_back_as_the_tuned_law(run):
    _, config, out = run
    s = json.loads((out / "summary.json").read_text())
    table = tomllib.loads((out / "tuned_guidance.toml").read_text())
    assert set(table) == {"guidance"}
    data = read_toml(config)
    data["guidance"] = table["guidance"]
    tuned = parse_config(data, source="tuned.toml")
    loop = guidance_of(tuned)
    for name, p in s["parameters"].items():
        assert float(TUNABLE_PARAMETERS[name][0](loop)) == pytest.approx(p["after"], rel=1e-12), name
    assert table["guidance"]["final_bank_deg"] == pytest.approx(s["parameters"]["final_bank_rad"]["config_after"])
