"""``edla-jax tune`` on a tiny setting (4 training samples, 2 SQP iterations, 8 fresh
validation samples, a 2 s step and the coarse 16 s predictor): the files and the summary's
keys and units, a training objective no worse than the default's (the SQP keeps its best
iterate, and the first iterate is the default law), a ``tuned_guidance.toml`` that reads
back as the tuned law, and the figures."""

import csv
import json
import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from edla_jax.cli import main
from edla_jax.config import guidance_of, parse_config, read_toml
from edla_jax.optimise import TUNABLE_PARAMETERS

ROOT = Path(__file__).resolve().parents[2]
APOLLO_GUIDED = ROOT / "configs" / "apollo10_guided.toml"
TRAIN, ITERATIONS, VALIDATE = 4, 2, 8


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


def test_tune_writes_its_files_with_units(run, capsys):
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
