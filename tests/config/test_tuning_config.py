"""The ``[tuning]`` table: the shipped guided config's reads with its defaults; a bad value
is one ConfigError naming ``tuning.<key>`` (and exit 2 before any work from ``tune``); the
tuned values written back into ``[guidance]`` (``tuned_guidance.toml``) read as the same
law, degrees and radians included. No flight is flown here."""

import math
import tomllib
from pathlib import Path

import numpy as np
import pytest

from edla_jax.cli import main
from edla_jax.config import (
    ConfigError,
    guidance_of,
    parse_config,
    parse_tuning,
    read_toml,
    resolved_values,
    tuned_guidance_table,
)
from edla_jax.io import toml_text
from edla_jax.optimise import TUNABLE_PARAMETERS

ROOT = Path(__file__).resolve().parents[2]
APOLLO_GUIDED = ROOT / "configs" / "apollo10_guided.toml"


def _config(edit=None):
    data = read_toml(APOLLO_GUIDED)
    if edit is not None:
        edit(data)
    return parse_config(data, source="guided.toml")


def test_the_shipped_table_reads_with_its_defaults_and_the_constraints_load_limit():
    setup = parse_tuning(_config())
    assert setup.spec.parameters == ["final_bank_rad", "corridor.width_at_zero", "corridor.width_per_mps",
                                     "hold_speed_mps"]
    assert setup.bounds["final_bank_rad"] == (0.0, 1.5708)  # rad: the parameter's own unit
    assert setup.parameters["final_bank_rad"].key == "final_bank_deg"
    assert setup.max_load_factor_g == 10.0  # [constraints].max_load_factor_g
    assert (setup.spec.train_samples, setup.spec.first_train_sample, setup.spec.iterations) == (48, 1_000_000, 8)

    def no_limit(d):
        del d["constraints"]["max_load_factor_g"]
        d["tuning"] = {"parameters": ["final_bank_rad"]}

    setup = parse_tuning(_config(no_limit))
    assert setup.max_load_factor_g is None
    assert setup.bounds == {"final_bank_rad": (0.0, math.pi)}  # the range of guidance.final_bank_deg
    assert (setup.spec.validate_samples, setup.spec.percentile, setup.spec.load_percentile) == (2000, 99.0, 99.9)
    assert (setup.spec.trust_radius, setup.spec.miss_tau_m) == (0.5, 200.0)


def _set(key, value):
    def edit(d):
        d["tuning"][key] = value
        if key == "parameters":
            d["tuning"]["bounds"] = {}
    return edit


BAD = {
    "unknown parameter": (_set("parameters", ["final_bank_deg"]), "tuning.parameters", "final_bank_rad"),
    "no parameter": (_set("parameters", []), "tuning.parameters", "at least 1"),
    "a parameter of the other law": (_set("parameters", ["gain"]), "tuning.parameters", "hold_speed_mps"),
    "misspelt key": (_set("iteratoins", 3), "tuning.iteratoins", "iterations"),
    "one training sample": (_set("train_samples", 1), "tuning.train_samples", ">= 2"),
    "negative validation": (_set("validate_samples", -1), "tuning.validate_samples", ">= 0"),
    "percentile 100": (_set("percentile", 100.0), "tuning.percentile", "< 100"),
    "nan radius": (_set("trust_radius", float("nan")), "tuning.trust_radius", "finite"),
    "bounds reversed": (_set("bounds", {"final_bank_rad": [1.0, 0.5]}), "tuning.bounds.final_bank_rad", "lower < upper"),
    "bounds in degrees": (_set("bounds", {"final_bank_rad": [0.0, 90.0]}), "tuning.bounds.final_bank_rad",
                          "within [0, 3.14159] rad"),
    "bounds without the start": (_set("bounds", {"hold_speed_mps": [400.0, 800.0]}), "tuning.bounds.hold_speed_mps",
                                 "starting value 300"),
    "bounds of an untuned parameter": (_set("bounds", {"filter_gain": [0.0, 1.0]}), "tuning.bounds.filter_gain",
                                       "tuned parameter"),
    "bounds of one number": (_set("bounds", {"final_bank_rad": [0.5]}), "tuning.bounds.final_bank_rad", "list"),
    "training on validation samples": (_set("first_train_sample", 10), "tuning.first_train_sample", ">= validate"),
}


@pytest.mark.parametrize("case", sorted(BAD))
def test_a_bad_value_is_one_error_naming_the_key(case):
    edit, key, expected = BAD[case]
    with pytest.raises(ConfigError) as err:
        parse_tuning(_config(edit))
    assert err.value.key == key, str(err.value)
    assert expected in str(err.value), str(err.value)
    assert not err.value.others


def _without_tables(text: str, prefix: str) -> str:
    """``text`` less every table whose header starts with ``prefix``."""
    kept, skip = [], False
    for line in text.splitlines():
        if line.startswith("["):
            skip = line.startswith(prefix)
        if not skip:
            kept.append(line)
    return "\n".join(kept) + "\n"


def test_tune_without_dispersion_or_with_a_bad_override_exits_2_in_one_line_before_any_work(tmp_path, capsys):
    text = APOLLO_GUIDED.read_text()
    for name, body, args, key in (
        ("nodisp.toml", _without_tables(text, "[dispersion"), [], "dispersion"),
        ("bad.toml", text.replace("iterations = 8", "iterations = 0", 1), [], "tuning.iterations"),
        ("ok.toml", text, ["--train-samples", "1"], "tuning.train_samples"),
    ):
        path = tmp_path / name
        path.write_text(body)
        out = tmp_path / f"out_{name}"
        assert main(["tune", str(path), "--out", str(out), *args]) == 2
        err = capsys.readouterr().err.strip()
        assert len(err.splitlines()) == 1 and f"'{key}'" in err and str(path) in err, err
        assert not out.exists()


def _round_trip(cfg, setup, values):
    text = toml_text("guidance", tuned_guidance_table(cfg, setup, values), "a comment\nof two lines")
    data = read_toml(APOLLO_GUIDED)
    data["guidance"] = tomllib.loads(text)["guidance"]
    return parse_config(data, source="tuned.toml")


@pytest.mark.parametrize("kind", ["crossrange", "heading"])
def test_tuned_values_written_into_guidance_read_back_as_the_same_law(kind):
    def edit(d):
        d["tuning"]["bounds"] = {}
        if kind == "heading":
            d["guidance"]["corridor"] = {"kind": "heading", "width_at_zero_deg": 1.0, "width_deg_per_mps": 0.0008}

    cfg = _config(edit)
    setup = parse_tuning(cfg)
    start = resolved_values(setup.guidance, setup.parameters)
    loop = guidance_of(cfg)
    for name, value in start.items():  # the starting values are the loop's own
        assert float(TUNABLE_PARAMETERS[name][0](loop)) == pytest.approx(value, rel=1e-12)
    values = {"final_bank_rad": 0.9, "corridor.width_at_zero": 1234.5 if kind == "crossrange" else 0.03,
              "corridor.width_per_mps": 3.25 if kind == "crossrange" else 1.1e-5, "hold_speed_mps": 412.0}
    tuned = _round_trip(cfg, setup, values)
    tuned_loop = guidance_of(tuned)
    for name, value in values.items():
        assert float(TUNABLE_PARAMETERS[name][0](tuned_loop)) == pytest.approx(value, rel=1e-12), name
    # Every other key is the config's: the rest of the law is unchanged.
    before, after = tuned_guidance_table(cfg, setup, {}), tuned.guidance
    assert {k: v for k, v in before.items() if k not in ("final_bank_deg", "hold_speed_mps", "corridor")} == \
        {k: v for k, v in after.items() if k not in ("final_bank_deg", "hold_speed_mps", "corridor")}
    assert np.isclose(after["final_bank_deg"], math.degrees(0.9))
