"""The ``summary.json`` convention every command follows (docs/outputs.md, "Units of
``summary.json``"), as one check the tests of each command call on its summary."""

from __future__ import annotations

import json

import numpy as np
import pytest

from edla_jax.io import UNIT_SUFFIXES, to_jsonable, unit_stem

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
    "objective_ratio_robust_to_nominal",
}
DIMENSIONLESS_ENDINGS = ("_fraction", "_ratio", "_ratios", "_count", "_counts", "_index", "_probability",
                         "_over_limit", "_history", "_scales", "_coefficient", "_norm")
#: Blocks whose keys are names (statuses, failure kinds, percentiles, outcome names):
#: their leaves take the unit of the block (a count, or the quantity the block describes).
NAME_KEYED = {"status_codes", "status_counts", "failures", "percentiles", "percentile_intervals", "violations",
              "kernel_scales", "constraints", "statistics", "exceedance", "transcription_final_errors",
              "dense_check", "values", "axes", "compile_s", "timing_s", "inputs", "sample_axes",
              # a staging limit's bound and value are in the unit its ``limit`` names
              "limits", "load_factor_exceedance"}
PEAK_EXEMPT_BLOCKS = {"statistics", "members", "inputs", "exceedance", "optimisation_samples", "validation",
                      "guidance", "design", "methods", "lagrange"}


def _has_unit(key: str) -> bool:
    """A unit suffix, or a difference or statistics in that unit (``final_altitude_m_error``,
    ``miss_distance_m_percentiles``)."""
    return key.removesuffix("_error").removesuffix("_percentiles").endswith(UNIT_SUFFIXES)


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


def check_final(summary: dict) -> None:
    """The final state's block, and the wrapped longitude and heading beside it."""
    final = summary["final"]
    for key in ("t_s", "altitude_m", "longitude_deg", "latitude_deg", "speed_mps", "flight_path_deg", "heading_deg",
                "mass_kg"):
        assert key in final, key
    assert summary["final_lon_deg"] == final["longitude_deg"]
    assert summary["final_heading_deg"] == final["heading_deg"]


def check_peaks_in_flight(summary: dict, arrays: dict) -> None:
    """The peak times lie in the flight, and their altitude is the trajectory's there."""
    t, h = np.asarray(arrays["t_s"]), np.asarray(arrays["h_m"])
    for stem in ("peak_heat_rate", "peak_load_factor", "peak_dynamic_pressure"):
        if f"{stem}_time_s" not in summary:
            continue
        ts = summary[f"{stem}_time_s"]
        assert t[0] <= ts <= t[-1], stem
        assert summary[f"{stem}_altitude_m"] == pytest.approx(float(np.interp(ts, t, h)), rel=1e-12), stem
