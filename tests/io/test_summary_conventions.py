"""Every command's ``summary.json`` in one convention (docs/outputs.md, "Units of
``summary.json``"): angles in degrees under ``_deg`` keys and no radians anywhere,
longitudes in [-180, 180), headings in [0, 360), every peak beside its time and altitude,
a unit suffix on every numeric key (or the key in the documented dimensionless list),
and the resolved config.

Each summary comes from the command's job function (what the command writes, less the
disk), on the smallest run that still exercises it: short optimisations, a handful of
samples. The robust optimisation's summary is checked on the run its own tests make
(tests/optimise/test_robust.py), the optimisation's in the default suite on the glide
run of tests/optimise/test_optimise.py, the flights to the ground on every shipped
config's (tests/cli/test_cli.py), with the same :func:`summary_conventions.check_summary`.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from edla_jax.config import load_ascent_config, load_config, parse_config, read_toml
from edla_jax.jobs import (
    run_ascent,
    run_dispersion,
    run_optimise,
    run_optimise_batch,
    run_simulate,
    run_staging,
)

from summary_conventions import check_final as _check_final
from summary_conventions import check_peaks_in_flight as _with_peaks_in_flight
from summary_conventions import check_summary

ROOT = Path(__file__).resolve().parents[2]
CONFIGS, DATA = ROOT / "configs", ROOT / "tests" / "data"


@pytest.fixture(scope="module")
def simulate_summary():
    run = run_simulate(load_config(CONFIGS / "apollo10.toml"))
    return run.summary, run.arrays


def test_simulate(simulate_summary):
    summary, arrays = simulate_summary
    check_summary(summary)
    _check_final(summary)
    _with_peaks_in_flight(summary, arrays)
    # The flight crosses the antimeridian and turns past North: the state's angles do not
    # wrap (trajectory.npz keeps them), the summary's do.
    assert arrays["lon_rad"][-1] > math.pi and arrays["psi_rad"][-1] > 2 * math.pi
    assert summary["final"]["longitude_deg"] == pytest.approx(math.degrees(arrays["lon_rad"][-1]) - 360.0)
    assert summary["final"]["heading_deg"] == pytest.approx(math.degrees(arrays["psi_rad"][-1]) - 360.0)
    # The peak load is at its largest saved value's neighbourhood.
    k = int(np.argmax(arrays["load_factor_g"]))
    assert abs(summary["peak_load_factor_time_s"] - arrays["t_s"][k]) <= 2.0 * float(np.max(np.diff(arrays["t_s"])))


@pytest.mark.slow  # a guided flight of its own program; tests/cli/test_cli.py::test_every_shipped_config_runs[shuttle_guided] checks a guided flight's summary by default
def test_guided_simulate():
    run = run_simulate(load_config(CONFIGS / "msl_guided.toml"))
    check_summary(run.summary)
    _check_final(run.summary)
    _with_peaks_in_flight(run.summary, run.arrays)


@pytest.mark.slow  # an optimisation of its own; tests/optimise/test_optimise.py::test_the_optimise_summary_follows_the_conventions checks the same checks on the glide's optimisation by default
def test_optimise():
    result = run_optimise(load_config(DATA / "glide_max_range.toml"), iterations=2)
    check_summary(result.summary)
    _check_final(result.summary)
    _with_peaks_in_flight(result.summary, result.arrays)


@pytest.mark.slow
def test_dispersion():
    result = run_dispersion(load_config(DATA / "dispersion_small.toml"), samples=8, batch_size=8)
    check_summary(result.summary)
    stats = result.summary["statistics"]
    assert "final_lon_deg" in stats and "final_lon_rad" not in stats
    assert -180.0 <= stats["final_lon_deg"]["mean"] < 180.0
    # The spread is the same angle as the samples', in degrees.
    lon = np.degrees(result.samples["final_lon_rad"][result.samples["success"]])
    assert stats["final_lon_deg"]["std"] == pytest.approx(float(np.std(lon, ddof=1)), rel=1e-9)


@pytest.mark.slow
def test_guided_dispersion():
    result = run_dispersion(load_config(CONFIGS / "apollo10_guided.toml"), samples=4, batch_size=4,
                            history_samples=0)
    check_summary(result.summary)


@pytest.mark.slow
def test_ascent():
    result = run_ascent(load_ascent_config(CONFIGS / "two_stage_200km.toml"))
    check_summary(result.summary)
    _check_final(result.summary)
    for stem in ("peak_dynamic_pressure", "peak_acceleration", "peak_sensed_acceleration"):
        assert result.summary[f"{stem}_time_s"] in result.arrays["t_s"]


def test_staging():
    check_summary(run_staging(load_ascent_config(CONFIGS / "staging_saturn_v.toml")).summary)


@pytest.mark.slow  # a batched optimisation; tests/optimise/test_optimise_batch.py checks the batch summary's keys by default
def test_batch():
    data = read_toml(DATA / "glide_max_range.toml")
    data["batch"] = {"mode": "zip", "single_member": 0,
                     "values": {"initial.flight_path_deg": [-1.0, -1.5], "initial.speed_mps": [5000.0, 4800.0]}}
    result = run_optimise_batch(parse_config(data, source="batch.toml"), iterations=2, driver="steps")
    check_summary(result.summary)
    for member in result.summary["members"]:
        assert -180.0 <= member["final_longitude_deg"] < 180.0
