"""Every command's ``summary.json`` in one convention (docs/outputs.md, "Units of
``summary.json``"): angles in degrees under ``_deg`` keys and no radians anywhere,
longitudes in [-180, 180), headings in [0, 360), every peak beside its time and altitude,
a unit suffix on every numeric key (or the key in the documented dimensionless list),
and the resolved config.

Each summary comes from the command's job function (what the command writes, less the
disk), on the smallest run that still exercises it: short optimisations, a handful of
samples.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest

from edla_jax.config import load_ascent_config, load_config, parse_config, read_toml
from edla_jax.io import UNIT_SUFFIXES, to_jsonable, unit_stem
from edla_jax.jobs import (
    run_ascent,
    run_dispersion,
    run_optimise,
    run_optimise_batch,
    run_robust,
    run_simulate,
    run_staging,
)

ROOT = Path(__file__).resolve().parents[2]
CONFIGS, DATA = ROOT / "configs", ROOT / "tests" / "data"

#: Keys of plain numbers without a unit (counts, ratios, codes, indices, flags), as
#: docs/outputs.md lists them; any key ending in ``_fraction``, ``_ratio``, ``_count``,
#: ``_counts``, ``_index``, ``_probability`` or starting with ``num_`` is one too.
DIMENSIONLESS = {
    # counts, codes, indices
    "status_code", "samples", "samples_requested", "resumed_samples", "successful", "failed", "batches",
    "batch_size", "devices", "iterations", "members", "member", "chunk", "count", "cycles", "reversals",
    "stage", "segment", "phase", "validation_samples", "seed", "validation_seed", "max_iterations",
    "resumed_from_iteration", "history_samples", "samples_per_second", "samples_per_second_after_first_batch",
    # ratios and scaled quantities
    "mach", "start_mach", "open_mach", "eccentricity", "speedup", "objective", "objective_scale",
    "objective_statistic", "objective_empirical", "worst_violation", "constraint_tolerance", "value", "empirical",
    "percentile", "confidence", "limit", "weight", "total_to_payload", "payload_ratio", "liftoff_thrust_to_weight",
    "structural_ratio", "mass_ratio", "density_ratio", "lift_drag_ratio", "mean_ratio", "sigma_level",
    "level", "samples_used", "n_sigma", "stage_to_payload", "stack_to_payload", "thrust_to_weight_at_ignition",
    "relative_difference_from_lagrange", "inside_fraction_if_normal", "max_abs_decision_vector",
}
DIMENSIONLESS_ENDINGS = ("_fraction", "_ratio", "_ratios", "_count", "_counts", "_index", "_probability",
                         "_over_limit", "_history", "_scales", "_coefficient", "_norm")
#: Blocks whose keys are names (statuses, failure kinds, percentiles, outcome names):
#: their leaves take the unit of the block (a count, or the quantity the block describes).
NAME_KEYED = {"status_codes", "status_counts", "failures", "percentiles", "percentile_intervals", "violations",
              "kernel_scales", "constraints", "statistics", "exceedance", "transcription_final_errors",
              "dense_check", "values", "axes", "compile_s", "timing_s", "inputs", "sample_axes",
              # a staging limit's bound and value are in the unit its ``limit`` names
              "limits"}
PEAK_EXEMPT_BLOCKS = {"statistics", "members", "inputs", "exceedance", "optimisation_samples", "validation",
                      "guidance", "design", "methods", "lagrange"}


def _has_unit(key: str) -> bool:
    """A unit suffix, or a difference in that unit (``final_altitude_m_error``)."""
    return key.removesuffix("_error").endswith(UNIT_SUFFIXES)


def _leaves(tree, path=()):
    """(path of keys, value) of every leaf outside ``config``; list items keep their
    list's key."""
    if isinstance(tree, dict):
        for k, v in tree.items():
            if not path and k == "config":
                continue
            yield from _leaves(v, (*path, k))
    elif isinstance(tree, list):
        for v in tree:
            yield from _leaves(v, path)
    else:
        yield path, tree


def _dicts(tree, path=()):
    if isinstance(tree, dict):
        yield path, tree
        for k, v in tree.items():
            if not (not path and k == "config"):
                yield from _dicts(v, (*path, k))
    elif isinstance(tree, list):
        for v in tree:
            yield from _dicts(v, path)


def _dimensionless(key: str) -> bool:
    return key in DIMENSIONLESS or key.endswith(DIMENSIONLESS_ENDINGS) or key.startswith("num_")


def check_summary(summary: dict) -> None:
    summary = json.loads(json.dumps(to_jsonable(summary)))  # what the file holds
    assert isinstance(summary.get("config"), dict) and summary["config"], "the resolved config is missing"
    for path, tree in _dicts(summary):
        for key in tree:
            assert not str(key).endswith("_rad"), ("radians in summary.json", (*path, key))
    for path, value in _leaves(summary):
        key = path[-1]
        if key.endswith("_deg") and ("lon" in key or key == "longitude_deg") and value is not None:
            assert -180.0 <= value < 180.0, (path, value)
        if key.endswith("_deg") and "heading" in key and value is not None:
            assert 0.0 <= value < 360.0, (path, value)
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            continue
        # The unit is the key's suffix, or (inside a block keyed by names or a block of
        # statistics) the suffix of the nearest enclosing key.
        ok = any(_has_unit(k) or _dimensionless(k) or k in NAME_KEYED for k in path)
        assert ok, ("a number without a unit suffix", path)
    for path, tree in _dicts(summary):
        if any(k in PEAK_EXEMPT_BLOCKS for k in path):
            continue
        for key in tree:
            if key.startswith("peak_") and _has_unit(key) and not key.endswith(("_time_s", "_altitude_m")):
                stem = unit_stem(key)
                assert f"{stem}_time_s" in tree and f"{stem}_altitude_m" in tree, ("peak without its time", path, key)


def _check_final(summary: dict) -> None:
    final = summary["final"]
    for key in ("t_s", "altitude_m", "longitude_deg", "latitude_deg", "speed_mps", "flight_path_deg", "heading_deg",
                "mass_kg"):
        assert key in final, key
    assert summary["final_lon_deg"] == final["longitude_deg"]
    assert summary["final_heading_deg"] == final["heading_deg"]


def _with_peaks_in_flight(summary: dict, arrays: dict) -> None:
    """The peak times lie in the flight, and their altitude is the trajectory's there."""
    t, h = np.asarray(arrays["t_s"]), np.asarray(arrays["h_m"])
    for stem in ("peak_heat_rate", "peak_load_factor", "peak_dynamic_pressure"):
        if f"{stem}_time_s" not in summary:
            continue
        ts = summary[f"{stem}_time_s"]
        assert t[0] <= ts <= t[-1], stem
        assert summary[f"{stem}_altitude_m"] == pytest.approx(float(np.interp(ts, t, h)), rel=1e-12), stem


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


def test_guided_simulate():
    run = run_simulate(load_config(CONFIGS / "msl_guided.toml"))
    check_summary(run.summary)
    _check_final(run.summary)
    _with_peaks_in_flight(run.summary, run.arrays)


def test_simulate_to_the_ground():
    run = run_simulate(load_config(CONFIGS / "msl_to_ground.toml"))
    check_summary(run.summary)
    _check_final(run.summary)
    landing = run.summary["landing"]
    assert landing["longitude_deg"] == run.summary["final_lon_deg"]
    assert landing["speed_mps"] == run.summary["final"]["speed_mps"]


def test_optimise():
    result = run_optimise(load_config(DATA / "glide_max_range.toml"), iterations=2)
    check_summary(result.summary)
    _check_final(result.summary)
    _with_peaks_in_flight(result.summary, result.arrays)


def test_dispersion():
    result = run_dispersion(load_config(DATA / "dispersion_small.toml"), samples=8, batch_size=8)
    check_summary(result.summary)
    stats = result.summary["statistics"]
    assert "final_lon_deg" in stats and "final_lon_rad" not in stats
    assert -180.0 <= stats["final_lon_deg"]["mean"] < 180.0
    # The spread is the same angle as the samples', in degrees.
    lon = np.degrees(result.samples["final_lon_rad"][result.samples["success"]])
    assert stats["final_lon_deg"]["std"] == pytest.approx(float(np.std(lon, ddof=1)), rel=1e-9)


def test_guided_dispersion():
    result = run_dispersion(load_config(CONFIGS / "apollo10_guided.toml"), samples=4, batch_size=4,
                            history_samples=0)
    check_summary(result.summary)


def test_ascent():
    result = run_ascent(load_ascent_config(CONFIGS / "two_stage_200km.toml"))
    check_summary(result.summary)
    _check_final(result.summary)
    for stem in ("peak_dynamic_pressure", "peak_acceleration", "peak_sensed_acceleration"):
        assert result.summary[f"{stem}_time_s"] in result.arrays["t_s"]


def test_staging():
    check_summary(run_staging(load_ascent_config(CONFIGS / "staging_saturn_v.toml")).summary)


def test_robust():
    check_summary(run_robust(load_config(DATA / "apollo_robust_small.toml"), iterations=1,
                             validation_samples=8).summary)


def test_batch():
    data = read_toml(DATA / "glide_max_range.toml")
    data["batch"] = {"mode": "zip", "single_member": 0,
                     "values": {"initial.flight_path_deg": [-1.0, -1.5], "initial.speed_mps": [5000.0, 4800.0]}}
    result = run_optimise_batch(parse_config(data, source="batch.toml"), iterations=2, driver="steps")
    check_summary(result.summary)
    for member in result.summary["members"]:
        assert -180.0 <= member["final_longitude_deg"] < 180.0
